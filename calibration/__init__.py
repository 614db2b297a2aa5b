"""armcal's numerical and vision core: arrays in, arrays out, no I/O and no hardware.

The one exception is :mod:`armcal.calibration.routine`, the automated routine, which drives
hardware through the abstract interfaces of :mod:`armcal.drivers`.
"""
