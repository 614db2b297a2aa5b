"""Robot controllers: the abstract :class:`RobotController` and its backends.

Backends (``controller.backend`` in a cell, resolved by :mod:`armcal.drivers.registry`):
``modbus_tcp`` (:mod:`.modbus_tcp`), ``serial`` (:mod:`.serial_line`) and ``replay``
(:mod:`armcal.drivers.session.replay`). Docs: docs/drivers-controller.md.

Synopsis::

    from armcal.drivers.controller import open_controller
    with open_controller(cell, "cells/sim-edv6007.yaml", robot=robot, recorder=rec) as ctrl:
        q = ctrl.read_joints()
"""

from __future__ import annotations

from armcal.calibration.fields import Fields

from .base import (CommandResult, ControllerStatus, RobotController, SafetyLimits,
                   error_from_reply, error_reply)


def open_controller(cell: dict, source: str, *, robot, recorder=None, **kwargs) -> RobotController:
    """The controller backend a parsed cell names, built from its ``controller`` and ``safety``
    sections (not yet connected: use it as a context manager or call ``connect()``).

    robot: the cell's nominal RobotModel. recorder: ``record_controller(op, request, reply)``.
    kwargs go to the backend's constructor (e.g. ``sleep=`` for replay).
    """
    from armcal.drivers.registry import controller_class

    backend = Fields(cell, source).sub("controller").str("backend")
    cls = controller_class(backend)
    return cls.from_cell(cell, source, robot=robot, recorder=recorder, **kwargs)


__all__ = ["CommandResult", "ControllerStatus", "RobotController", "SafetyLimits",
           "error_from_reply", "error_reply", "open_controller"]
