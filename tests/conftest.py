"""Shared fixtures. Area-specific fixtures live in the test modules that use them."""

from __future__ import annotations

import contextlib
import fcntl
import gc
import io
import json
import os
import shutil
import signal
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.cell_config import load_yaml

# Under xdist (make test runs two workers on a 2-core machine) every worker gets one BLAS and
# OpenMP thread: two workers whose OpenBLAS threads each want every core spend their time
# spinning, not computing (measured on two workers: the three end-to-end modules took about
# 500 CPU seconds with the default threads, 100 with one; docs/development.md, "Tests"). Set
# before the workers start, so they inherit it; a value set by the caller is kept. One process
# without xdist keeps the libraries' defaults.
_ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def pytest_configure(config):
    config.addinivalue_line("markers", "long_run: the test runs a whole routine (tens of CPU seconds); "
                            "it is scheduled before the short tests (conftest.py)")
    if getattr(config.option, "numprocesses", None) and "PYTEST_XDIST_WORKER" not in os.environ:
        for name in _ONE_THREAD:
            os.environ.setdefault(name, "1")


def pytest_collection_modifyitems(items):
    """The tests marked long_run first, else in collection order. Under ``--dist loadgroup``
    xdist hands out the xdist groups first (the larger first) and then single tests in
    collection order: a whole routine run collected late (test_routine_charuco.py,
    test_sim_placement.py) would start when the other worker has little left and end the run
    alone. Moved to the front of the single tests, it runs while the other worker works
    through the short ones."""
    items.sort(key=lambda item: item.get_closest_marker("long_run") is None)


def _recorded_once(tmp_path_factory, name: str, record: Callable[[Path], None]) -> Path:
    """The folder ``name`` that ``record(folder)`` filled, recorded ONCE per test session even
    under xdist: the first worker to ask records it (holding a lock on a file beside the
    workers' own temporary folders) and the others wait for it and read the same folder
    (the recipe of pytest-xdist's docs, "Making session-scoped fixtures execute only once").
    ``record`` must leave everything the tests read in ``folder`` (a session; printed lines as
    a file, _write_printed): a worker that did not record it has nothing else. A recording that
    failed in one worker is recorded again by the next one to ask, so each sees the failure.
    Without xdist: one recording in a fresh folder of this process."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        folder = tmp_path_factory.mktemp(name)
        record(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent        # pytest-N/, the parent of popen-gwK/
    folder, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)                 # released when the file closes
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)    # what a failed recording left
            folder.mkdir()
            record(folder)
            done.touch()
    return folder


@pytest.fixture(scope="session")
def recorded_once(tmp_path_factory):
    """The function (name, record) -> folder of _recorded_once: ``record(folder)`` run once per
    test session, whichever xdist worker asks first."""
    return lambda name, record: _recorded_once(tmp_path_factory, name, record)


def _write_printed(folder: Path, code: int, printed: list[str]) -> None:
    """A command's exit code and printed lines as folder/printed.json (what _recorded_once's readers in
    another worker read back with _read_printed)."""
    (folder / "printed.json").write_text(json.dumps({"code": code, "out": printed}))


def _read_printed(folder: Path) -> tuple[int, list[str]]:
    data = json.loads((folder / "printed.json").read_text())
    return data["code"], data["out"]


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


@contextlib.contextmanager
def no_leaks():
    """Fails if the threads started or the sockets and ptys opened inside the block are still
    there after it. A thread that is still finishing after its owner's close() gets a moment to end."""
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


@pytest.fixture(autouse=True)
def no_leaked_threads_sockets_or_ptys():
    """Every test must stop the threads and close the sockets and ptys it opened (the session
    fixtures below that run the routine check their own run the same way)."""
    with no_leaks():
        yield


_INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.fixture(autouse=True)
def no_leaked_signal_handling():
    """Every test must leave the interrupt signals' handlers and this thread's signal mask as
    it found them: a child process inherits an ignored or blocked signal, and a later test's
    Ctrl-C to its child would then go unheard (it is put back, and the test that changed it fails)."""
    handlers = {s: signal.getsignal(s) for s in _INTERRUPTS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    yield
    changed = {signal.Signals(s).name: (before, signal.getsignal(s)) for s, before in handlers.items()
               if signal.getsignal(s) != before}
    now = signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    for s, before in handlers.items():
        if before is not None:
            signal.signal(s, before)
    assert not changed, f"signal handlers left changed (before, after): {changed}"
    assert now == mask, f"signal mask left changed: {sorted(mask)} -> {sorted(now)}"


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



def _joint_model_derivatives_hold(m, x, rng) -> None:
    """Assert that a JointModel's analytic Jacobian at ``x`` (n_total,) matches central finite
    differences column by column (relative error under 1e-6), and that its per-view
    accumulated normal equations equal J^T W J and J^T W r for weights drawn from ``rng``:
    the check of either setup's chain (eye-in-hand, eye-to-hand)."""
    J = m.dense_jacobian(x)
    Jn = np.zeros_like(J)
    linear = set(range(m.s_geom.start + 2, m.s_geom.stop)) | set(range(m.s_intr.start, m.s_intr.stop))
    for i in range(m.n_total):
        # pixels are linear in the intrinsics and nearly so in the shape terms, whose columns
        # are tiny near the image centre: a larger step keeps FD rounding out of the comparison
        h = 1e-3 if i in linear else 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        Jn[:, i] = (m.residuals(xp) - m.residuals(xm)).ravel() / (2 * h)
    names = m.names + [f"dq{k}" for k in range(m.n_total - m.n)]
    scale = np.linalg.norm(Jn, axis=0)
    assert np.all(scale > 0)
    err = np.linalg.norm(J - Jn, axis=0) / scale
    worst = int(np.argmax(err))
    assert err.max() < 1e-6, f"{names[worst]}: relative error {err[worst]:.2e}"
    w = rng.uniform(0.2, 1.0, len(m.data.view))
    r, H, g = m.normal_equations(x, w)
    W = np.repeat(w, 2)
    np.testing.assert_allclose(H, J.T @ (J * W[:, None]), rtol=1e-9, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(g, J.T @ (W * r.ravel()), rtol=1e-9, atol=1e-9 * np.abs(g).max())


@pytest.fixture(scope="session")
def joint_model_derivatives_hold():
    """The function (JointModel, x, rng) that asserts its Jacobian against finite differences
    and its normal equations against J^T W J (see the function)."""
    return _joint_model_derivatives_hold


def _sigint_as_in_a_terminal() -> None:
    """A child's SIGINT as a terminal delivers it (a Popen ``preexec_fn``): a shell's background
    job, and some CI runners, start the tests with SIGINT (and SIGQUIT) ignored, every child
    inherits that, and Python then never raises KeyboardInterrupt in it, so a test's Ctrl-C to
    its child goes unheard until the child's own time limit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def sigint_as_in_a_terminal():
    """The Popen ``preexec_fn`` of a child that a test stops with SIGINT (see the function)."""
    return _sigint_as_in_a_terminal


SMALL_CELL_TIME_SCALE = 100.0
"""The reduced cells' simulated arm runs this many times faster than wall time (the shipped
cells: 10 or 25), the routine's wall settle scaled to the same simulated seconds: seconds of
waiting less per run, and the results do not depend on it (tests/test_sim_determinism.py)."""


def with_fast_arm(cell: dict) -> dict:
    """``cell`` (a cell file's mapping, changed in place and returned) with its simulated arm at
    SMALL_CELL_TIME_SCALE and its routine's wall settle scaled to the same simulated seconds."""
    faster = SMALL_CELL_TIME_SCALE / cell["simulation"]["time_scale"]
    cell["simulation"]["time_scale"] = SMALL_CELL_TIME_SCALE
    cell["routine"]["settle_s"] = cell["routine"]["settle_s"] / faster
    return cell


def _small_cell(tmp_path: Path, cell_name: str = "sim-edv6007-ideal.yaml", **routine) -> Path:
    """A shipped simulated cell (default the ideal one) with a smaller routine (5 + 5 hand-eye,
    5 + 5 board-frame, 36 sphere and 8 verification poses) and a faster simulated arm
    (SMALL_CELL_TIME_SCALE), written as tmp_path/cell.yaml. ``routine``: more of the routine
    section, replacing its keys."""
    cell = load_yaml(CELL_CONFIG_ROOT / "cells" / cell_name)
    cell["routine"]["hand_eye"] = {"joint6_deg": [-60, -30, 0, 30, 60], "joint5_deg": [-45, -20, 0, 20, 45]}
    cell["routine"]["board_frame"] = {"travel_mm": 100, "steps": 5}
    cell["routine"]["sphere"]["points"] = 36
    cell["routine"]["verification_points"] = 8
    with_fast_arm(cell)
    cell["routine"].update(routine)
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def _at_half_resolution(cell_path: Path) -> Path:
    """The cell file at ``cell_path`` rewritten with its simulated camera at half resolution
    (1920 x 1080 -> 960 x 540, the focal lengths halved, the principal point on the same spot
    of the sensor): a quarter of the pixels to render and detect, for end-to-end tests whose
    point is not the corners' precision. The camera file is written beside the cell."""
    cell = load_yaml(cell_path)
    section = cell["camera"]
    source = Path(section["simulated_model"])
    camera = load_yaml(source if source.is_absolute() else CELL_CONFIG_ROOT / source)
    w, h = (n // 2 for n in camera["image_size"])
    K = [list(map(float, row)) for row in camera["camera_matrix"]]
    K[0][0], K[1][1] = K[0][0] / 2, K[1][1] / 2
    K[0][2], K[1][2] = (K[0][2] + 0.5) / 2 - 0.5, (K[1][2] + 0.5) / 2 - 0.5
    camera.update(name=f"{camera.get('name', 'camera')}-half", image_size=[w, h], camera_matrix=K)
    path = cell_path.parent / "camera-half.yaml"
    path.write_text(yaml.safe_dump(camera, sort_keys=False))
    section["simulated_model"] = str(path)
    if "model" in section:
        section["model"] = str(path)
    section["settings"].update(width=w, height=h)
    cell_path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return cell_path


@pytest.fixture(scope="session")
def at_half_resolution():
    """The function (cell path) -> the same path, its simulated camera at half resolution (see
    the function)."""
    return _at_half_resolution


@pytest.fixture(scope="session")
def small_cell():
    """The function (tmp_path, cell_name="sim-edv6007-ideal.yaml", **routine) -> cell path of
    the end-to-end tests' reduced cells (the shipped cell, a shorter routine)."""
    return _small_cell


@pytest.fixture
def half_resolution():
    """The function (cell path) -> the cell rewritten with its simulated camera at half
    resolution (``_at_half_resolution``)."""
    return _at_half_resolution


def _cli(main, argv: list[str]) -> tuple[int, list[str]]:
    """(exit code, printed lines) of an ``armcal`` command's main(argv)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue().splitlines()


def _recorded_run(tmp: Path, cell: Path) -> dict:
    """ONE ``armcal run --yes`` of ``cell`` into tmp/session: {"cell", "session", "code", "out"
    (the printed lines), "tmp"}."""
    from armcal.tools import run

    session = tmp / "session"
    with no_leaks():
        code, out = _cli(run.main, ["--cell", str(cell), "--session", str(session), "--yes"])
    return {"cell": cell, "session": session, "code": code, "out": out, "tmp": tmp}


@pytest.fixture(scope="session")
def recorded_run():
    """The function (tmp, cell path) -> {"cell", "session", "code", "out", "tmp"}: one ``armcal
    run --yes`` recorded (the end-to-end tests of the standard-target and any-arm cells)."""
    return _recorded_run


def _true_error_is_well_below_nominal(truth: dict, ratio: float = 0.2, limit_mm: float = 0.04) -> None:
    """results.json's ``truth`` (any flange point, approached as the routine approaches, 200
    fresh poses): below ``ratio`` x nominal in both regions and below ``limit_mm`` in the
    calibrated one."""
    for region in ("calibrated_region", "twice_region"):
        u = truth[region]["unidirectional"]
        nominal, corrected = u["nominal"]["any_flange_point"], u["corrected"]["any_flange_point"]
        assert corrected["n"] == 200
        assert corrected["mean_mm"] < ratio * nominal["mean_mm"], (region, nominal, corrected)
    assert truth["calibrated_region"]["unidirectional"]["corrected"]["any_flange_point"]["mean_mm"] < limit_mm


def _completed_with_step0(run: dict) -> dict:
    """A recorded run's results.json, after checking what every end-to-end run asserts first:
    it exited 0 (when the run dict has its code), its session ends ``completed``, and step 0
    calibrated the camera (the shipped simulated cells give no camera model)."""
    from armcal.drivers.session.reader import SessionReader
    from armcal.tools.routine.live import COMPLETED
    from armcal.tools.routine.report import RESULTS

    if "code" in run:
        assert run["code"] == 0, run["out"][-5:]
    assert SessionReader(run["session"]).events[-1]["kind"] == COMPLETED
    data = json.loads((run["session"] / "results" / RESULTS).read_text())
    assert data["camera_calibration"] is not None
    return data


@pytest.fixture(scope="session")
def completed_with_step0():
    """The check (run) -> results.json of a recorded run that completed with step 0 (see the function)."""
    return _completed_with_step0


@pytest.fixture(scope="session")
def true_error_is_well_below_nominal():
    """The check (truth, ratio=0.2, limit_mm=0.04) of a run's TRUE error (see the function)."""
    return _true_error_is_well_below_nominal


def _record_realistic_run(folder: Path) -> None:
    from armcal.tools import run

    cell = _at_half_resolution(_small_cell(folder, "sim-edv6007.yaml"))
    with no_leaks():
        code, out = _cli(run.main, ["--cell", str(cell), "--session", str(folder / "session"), "--yes"])
    _write_printed(folder, code, out)


@pytest.fixture(scope="session")
def realistic_run(recorded_once):
    """ONE ``armcal run --yes`` of the realistic sim-edv6007 cell (every error source of a real
    cell at mid values, no camera model: step 0 calibrates the intrinsics), with the reduced
    routine of ``small_cell`` and the camera at half resolution (``_at_half_resolution``: none of
    these tests asserts a figure of the 1080p run, which docs/benchmarks.md has), recorded once
    per test session for the tests that inspect and replay it (tests/test_routine_e2e.py: its
    TRUE error; tests/test_run_summary.py: what it prints last; tests/test_robot_time.py,
    tests/test_sim_determinism.py). {"cell", "session",
    "code", "out": the printed lines, "tmp"}. Under xdist these tests share the group
    "realistic_run", so that one worker reads it while the other runs the rest of the suite."""
    folder = recorded_once("realistic", _record_realistic_run)
    code, out = _read_printed(folder)
    return {"cell": folder / "cell.yaml", "session": folder / "session", "code": code, "out": out, "tmp": folder}


@pytest.fixture(scope="session")
def realistic_replay(realistic_run, recorded_once):
    """ONE ``armcal replay --quiet`` of realistic_run's session: {"out": its folder, "code",
    "printed": its lines}."""
    from armcal.tools import replay

    def record(folder: Path) -> None:
        with no_leaks():
            code, printed = _cli(replay.main, [str(realistic_run["session"]), "--out", str(folder / "replay"),
                                               "--quiet"])
        _write_printed(folder, code, printed)

    folder = recorded_once("realistic_replay", record)
    code, printed = _read_printed(folder)
    return {"out": folder / "replay", "code": code, "printed": printed}
