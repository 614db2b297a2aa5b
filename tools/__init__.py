"""The ``armcal`` command line and the routine's orchestration.

``armcal.tools.routine`` drives the hardware through the abstract interfaces of
:mod:`armcal.drivers`, records sessions and writes reports; the command modules beside it
(``armcal.tools.run``, ``armcal.tools.identify``, ...) are thin over it and over
:mod:`armcal.calibration`. Imports point one way: ``cell_config`` (errors, fields, YAML) ←
``calibration`` ← ``drivers`` ← ``tools.routine`` ← the commands.
"""
