"""The automated routine's orchestration: the layer above the core and the drivers.

It drives a :class:`~armcal.drivers.controller.base.RobotController` and a
:class:`~armcal.drivers.camera.base.Camera` through steps 0-7 (docs/routine.md), records the
session, writes the report, and replays recorded sessions. The numbers it computes come from
:mod:`armcal.calibration`; the commands in :mod:`armcal.tools` are thin over it.
"""
