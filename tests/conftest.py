"""Shared fixtures. Area-specific fixtures live in the test modules that use them."""

from __future__ import annotations

import gc
import os
import threading
from pathlib import Path

import pytest

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT


def _links() -> dict[str, str]:
    """Open file descriptors of this process that are sockets or terminals: {fd: target}."""
    out = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:      # closed meanwhile (the listing's own descriptor)
            continue
        if target.startswith(("socket:", "/dev/pts/", "/dev/ptmx")):
            out[fd] = target
    return out


@pytest.fixture(autouse=True)
def no_leaked_threads_sockets_or_ptys():
    """Every test must stop the threads and close the sockets and ptys it opened.

    A thread that is still finishing after its owner's close() gets a moment to end.
    """
    threads = set(threading.enumerate())
    links = _links()
    yield
    leaked = [t for t in threading.enumerate() if t not in threads and t.is_alive()]
    for t in leaked:
        t.join(timeout=2.0)
    leaked = [t for t in leaked if t.is_alive()]
    assert not leaked, f"leaked threads: {leaked}"
    gc.collect()
    new = {fd: target for fd, target in _links().items() if links.get(fd) != target}
    assert not new, f"leaked sockets or ptys: {sorted(new.values())}"


@pytest.fixture
def edv6007():
    """The shipped nominal EDV6007 model."""
    from armcal.cell_config import load_robot

    return load_robot(CELL_CONFIG_ROOT / "robots" / "edv6007.yaml")


@pytest.fixture
def cell_config_root() -> Path:
    return CELL_CONFIG_ROOT


@pytest.fixture(scope="session")
def layout():
    """The shipped default board (57 x 37 squares of 20 mm, 4 x 9 windows)."""
    from armcal.calibration.vision.board import board_from_dict
    from armcal.cell_config import load_yaml

    return board_from_dict(load_yaml(CELL_CONFIG_ROOT / "boards" / "default.yaml"), "default.yaml")


@pytest.fixture(scope="session")
def camera():
    """The simulated cell's 1920x1080, 120 deg camera."""
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_yaml

    return CameraModel.from_dict(load_yaml(CELL_CONFIG_ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")


@pytest.fixture
def run_to_confirmation():
    """A function (cell_path, session) -> (said, moves): run the cell's routine up to the
    confirmation asked before the first motion and refuse it there (past the pre-flight,
    before anything moves). said: the lines the run printed; moves: the moves the simulated
    arm accepted."""
    from armcal.cell_config.errors import RoutineError
    from armcal.tools.routine.live import LiveSession
    from armcal.tools.routine.progress import Progress

    def refuse(summary):
        raise RoutineError("stop here")

    def run(cell_path, session):
        said: list[str] = []
        progress = Progress(quiet=True)
        progress.say = said.append
        with LiveSession.open(str(cell_path), str(session), progress=progress) as live:
            with pytest.raises(RoutineError, match="stop here"):
                live.run(confirm=refuse)
            live.aborted(RoutineError("stopped at the confirmation"))
            moves = live.sim.arm.move_count
        return said, moves

    return run

