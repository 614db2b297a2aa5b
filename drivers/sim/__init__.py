"""Simulated hardware: a simulated arm in a simulated cell, served over real wires, and what
its camera sees.

- :mod:`.arm`: :class:`SimulatedArm`, joint motion, settling, faults, e-stop, reading noise.
- :mod:`.world`: :class:`SimulatedWorld`, true geometry, board pose, camera mount, T_board_cam.
- :mod:`.render`: synthetic camera images of the coded board (the simulated camera's frames).
- :mod:`.target_scene`: the simulated camera's scene of a ChArUco board or a chessboard.
- :mod:`.target_render`: synthetic pinhole views of a printed target image (tests, benchmarks).
- :mod:`.modbus_server`: the arm behind a real pymodbus Modbus/TCP server (loopback).
- :mod:`.serial_server`: the arm behind a real pseudo-terminal with the line protocol.
- :mod:`.ur_server`: the arm as a simulated Universal Robots controller (RTDE, script
  interface, dashboard) on loopback sockets.
- :mod:`.controller`: :class:`SimulatedController` / :func:`start_sim_controller`, both servers
  for one world (what ``armcal sim-controller`` and ``armcal run`` on a simulated cell use).

The names below are imported when first used, so that importing one module of the package
(the renderer, in a render worker process) does not import the servers and the world with it.

Test-only hooks are named ``sim_*``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .arm import SimulatedArm
    from .controller import SimulatedController, start_sim_controller
    from .world import SimulatedWorld

_HOME = {"SimulatedArm": ".arm", "SimulatedController": ".controller",
         "start_sim_controller": ".controller", "SimulatedWorld": ".world"}

__all__ = ["SimulatedArm", "SimulatedController", "SimulatedWorld", "start_sim_controller"]


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOME[name], __name__), name)
