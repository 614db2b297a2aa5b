"""armcal's numerical and vision core: arrays in, arrays out, no I/O and no hardware.

Nothing here imports :mod:`armcal.drivers` or :mod:`armcal.tools`, opens a file or a
device; errors and the validated field readers come from :mod:`armcal.cell_config`, the
bottom layer every part of armcal may import. The automated routine that drives hardware
through the abstract interfaces lives in :mod:`armcal.tools.routine`.
"""
