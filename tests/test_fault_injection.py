"""Fault injection: the simulated cell interrupted by SIGINT and SIGKILL at many points, each
session resumed to the end and replayed (docs/reliability.md, the fault matrix).

A shortened cell keeps this to a few runs' worth of work: 768x432 images (the shipped camera
scaled by 0.4), 4 + 4 hand-eye poses, 3 + 3 board-frame poses, 20 sphere points, 3
verification poses, no held-out points, no pixel noise (blur and vignetting stay). Each
interruption is a real signal sent by the run's own process at a chosen instant (a hook wraps
the session recorder's append): right after an event is appended, or inside the append,
between the line reaching the file and the recorder's bookkeeping. Two chains of
interruptions (one per signal) each end in a resume that finishes; every session is then
replayed, and its results must equal the uninterrupted run's.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from armcal.cell_config import ROOT
from armcal.drivers.session import SessionReader
from armcal.drivers.session import format as fmt

# Every test here reads the module's ``baseline`` run, recorded once per session whichever worker
# asks first (conftest.py's recorded_once). Under xdist (make test) the tests form two groups of
# about the same CPU time, the interruption chains and the refusals, so that two workers share
# them (docs/development.md, "Tests"); a group's tests run on one worker, one after another.
FAULT_CHAINS = pytest.mark.xdist_group("fault_chains")
FAULT_REFUSALS = pytest.mark.xdist_group("fault_refusals")

SCALE = 0.4
SPHERE_POINTS = 20
VERIFICATION_POINTS = 3

# The child: `armcal run` with a hook at one append of its session recorder. At the chosen
# append the hook signals its own process ("signal"), tells the test on stderr and waits for
# a line on stdin ("hold") or for a signal from the test ("await_signal"); "enospc" makes that
# append's write fail as on a full disk (an injected writer). "fail_write" names a file whose
# atomic write fails that way instead (results.json).
CHILD = r"""
import errno, json, os, signal, sys, time
import armcal.cell_config
from armcal.drivers.session.recorder import SessionRecorder
spec = json.loads(sys.argv[1])
original = SessionRecorder._append_locked
seen = [0]

def disk_full():
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

def matches(kind, body):
    if kind != spec.get("kind"):
        return False
    want = spec.get("match", {})
    if kind == "observation":
        return all(body["payload"].get(k) == v for k, v in want.items())
    if kind == "frame":
        return all(body["meta"].get(k) == v for k, v in want.items())
    return all(body.get(k) == v for k, v in want.items())

def act():
    action = spec.get("action", "signal")
    if action == "signal":
        os.kill(os.getpid(), getattr(signal, spec["signal"]))
    elif action == "hold":
        print("HOLDING", file=sys.stderr, flush=True)
        sys.stdin.readline()
    elif action == "await_signal":
        print("WAITING", file=sys.stderr, flush=True)
        while True:
            time.sleep(0.05)

class SignalAfterWrite:
    def __init__(self, real): self.real = real
    def write(self, data):
        n = self.real.write(data)
        act()
        return n
    def __getattr__(self, name): return getattr(self.real, name)

class FullDisk:
    def __init__(self, real): self.real = real
    def write(self, data): raise disk_full()
    def __getattr__(self, name): return getattr(self.real, name)

def hooked(self, kind, body, *, durable):
    fire = matches(kind, body)
    if fire:
        seen[0] += 1
        fire = seen[0] == spec.get("nth", 1)
    if fire and spec["mode"] == "inside":
        real = self._log
        self._log = (FullDisk if spec.get("action") == "enospc" else SignalAfterWrite)(real)
        try:
            return original(self, kind, body, durable=durable)
        finally:
            self._log = real
    seq = original(self, kind, body, durable=durable)
    if fire:
        act()
    return seq

SessionRecorder._append_locked = hooked

if "fail_write" in spec:
    real_write_atomic = armcal.cell_config.write_atomic
    def failing_write_atomic(path, data, **kw):
        if os.path.basename(str(path)) == spec["fail_write"]:
            raise disk_full()
        return real_write_atomic(path, data, **kw)
    armcal.cell_config.write_atomic = failing_write_atomic

from armcal.tools.cli import main
sys.exit(main(sys.argv[2:]))
"""


def small_cell(d: Path) -> Path:
    cam = yaml.safe_load((ROOT / "cameras" / "sim-1080p-120.yaml").read_text())
    w, h = round(1920 * SCALE), round(1080 * SCALE)
    f = 554.26 * SCALE
    cam.update(name="sim-768x432-120", image_size=[w, h],
               camera_matrix=[[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    (d / "camera.yaml").write_text(yaml.safe_dump(cam, sort_keys=False))
    # the ideal world: its camera model fits, and a pose visited again gives the same image
    cell = yaml.safe_load((ROOT / "cells" / "sim-edv6007-ideal.yaml").read_text())
    cell["camera"].update(model="camera.yaml", simulated_model="camera.yaml")
    cell["camera"]["settings"].update(width=w, height=h)
    r = cell["routine"]
    r["hand_eye"] = {"joint6_deg": [-60, -20, 20, 60], "joint5_deg": [-45, -15, 15, 45]}
    r["board_frame"] = {"travel_mm": 100, "steps": 3}
    r["sphere"]["points"] = SPHERE_POINTS
    r["verification_points"] = VERIFICATION_POINTS
    r["holdout_fraction"] = 0.0
    cell["simulation"]["time_scale"] = 100
    # No pixel noise: a pose captured again after an interruption (its frame number, and so
    # its noise draw, moved on) then gives the same image, so results compare bit for bit.
    cell["simulation"]["image"]["noise_sigma"] = 0.0
    path = d / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def _command(argv, hook: dict | None) -> list[str]:
    if hook is None:
        return [sys.executable, "-c",
                "import sys; from armcal.tools.cli import main; sys.exit(main(sys.argv[1:]))", *argv]
    return [sys.executable, "-c", CHILD, json.dumps(hook), *argv]


def _default_signals() -> None:
    """The interrupt signals as a terminal delivers them: a shell's background job (and some
    CI runners) start children with SIGINT ignored, and Python then never raises
    KeyboardInterrupt; a runner started under nohup ignores SIGHUP."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")


def armcal(*argv, hook: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(_command(argv, hook), capture_output=True, text=True, timeout=600, env=ENV,
                          preexec_fn=_default_signals)


def armcal_here(*argv) -> subprocess.CompletedProcess:
    """``armcal`` without a hook, run in this process (``armcal run`` or ``armcal replay``): the
    resumes that finish a session and the replays, a process's start and imports fewer each;
    what they are tested for (the session they read, the results they write) is the same, and
    conftest.py's autouse fixtures check that nothing (thread, socket, signal handler) is left."""
    from armcal.tools import replay, run

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = {"run": run.main, "replay": replay.main}[argv[0]](list(argv[1:]))
    return subprocess.CompletedProcess(list(argv), code, out.getvalue(), err.getvalue())


def armcal_started(*argv, hook: dict) -> subprocess.Popen:
    """``armcal`` with ``hook`` as a running process whose stdin the test writes."""
    return subprocess.Popen(_command(argv, hook), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=_default_signals)


def wait_for(child: subprocess.Popen, line: str) -> None:
    """Read the child's stderr up to ``line`` (its hook reached the chosen append)."""
    assert child.stderr is not None
    seen = []
    for got in child.stderr:
        if got.strip() == line:
            return
        seen.append(got)
    raise AssertionError(f"the child ended (exit {child.wait()}) before {line}: {''.join(seen)[-2000:]}")


def observations(session: Path) -> list[tuple[str, str]]:
    return [(e["payload"]["step"], e["payload"]["label"]) for e in SessionReader(session).events
            if e["kind"] == "observation"]


def _record_baseline(d: Path) -> None:
    done = armcal("run", "--cell", str(small_cell(d)), "--session", str(d / "baseline"), "--quiet")
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def baseline(recorded_once):
    """The uninterrupted run of the shortened cell, recorded once for both xdist groups
    (conftest.py's recorded_once); each test writes its own sessions beside it, under names
    of its own."""
    d = recorded_once("fault", _record_baseline)
    session = d / "baseline"
    return {"dir": d, "cell": d / "cell.yaml", "session": session, "observations": observations(session),
            "results": (session / "results" / "results.json").read_bytes()}


def _run_chain(baseline, name: str, hooks: list[dict]) -> tuple[Path, list[int]]:
    """Interrupt the run at each hook in turn (each time resuming the session), then resume
    to the end. Returns the session and the exit codes of the interrupted runs."""
    session = baseline["dir"] / name
    cell = str(baseline["cell"])
    codes = []
    for i, hook in enumerate(hooks):
        argv = ["run", "--cell", cell, "--session", str(session), "--quiet"] + (["--resume"] if i else [])
        codes.append(armcal(*argv, hook=hook).returncode)
    final = armcal_here("run", "--cell", cell, "--session", str(session), "--quiet", "--resume")
    assert final.returncode == 0, final.stderr
    return session, codes


def _check_resumed_and_replayed(baseline, session: Path, n_runs: int) -> str:
    s = SessionReader(session)
    assert len(s.runs()) == n_runs
    assert [e["seq"] for e in s.events] == list(range(len(s.events)))
    # every pose measured exactly once over all runs, the same poses as the uninterrupted run
    assert sorted(observations(session)) == sorted(baseline["observations"])
    assert (session / "results" / "results.json").read_bytes() == baseline["results"]
    replayed = armcal_here("replay", str(session), "--quiet")
    assert replayed.returncode == 0, replayed.stderr
    assert "results.json is byte-identical to the live run's" in replayed.stdout
    return replayed.stdout


@FAULT_CHAINS
def test_sigint_at_many_points_then_resume_and_replay(baseline):
    obs = baseline["observations"]
    hooks = [
        # Ctrl-C inside an observation's append (the seq race the signal-safe append closes)
        {"signal": "SIGINT", "mode": "inside", "kind": "observation", "match": {"step": obs[3][0], "label": obs[3][1]}},
        # right after a frame event, before its observation
        {"signal": "SIGINT", "mode": "after", "kind": "frame", "match": {"step": "/".join(obs[10]) + "/0"}},
        # right after a move was recorded: the arm is in motion
        {"signal": "SIGINT", "mode": "after", "kind": "controller", "match": {"op": "move"}, "nth": 6},
        # right after the last measurement: while identifying
        {"signal": "SIGINT", "mode": "after", "kind": "observation",
         "match": {"step": obs[-1][0], "label": obs[-1][1]}},
    ]
    session, codes = _run_chain(baseline, "sigint", hooks)
    assert codes == [130] * len(hooks)   # each hook fired: every run was interrupted
    kinds = [e["kind"] for e in SessionReader(session).events]
    assert kinds.count("interrupted") == len(hooks)
    printed = _check_resumed_and_replayed(baseline, session, len(hooks) + 1)
    # the replay names how each recorded run ended (what tests/test_routine_e2e.py once checked
    # on its in-process Ctrl-C and resume)
    assert f"replayed {len(hooks) + 1} run(s): {', '.join(['interrupted'] * len(hooks) + ['completed'])}" in printed


@FAULT_CHAINS
def test_sigkill_at_many_points_then_resume_and_replay(baseline):
    obs = baseline["observations"]
    hooks = [
        # as soon as the session exists
        {"signal": "SIGKILL", "mode": "after", "kind": "run_start"},
        # inside an observation's append: the line is written, the process gone
        {"signal": "SIGKILL", "mode": "inside", "kind": "observation",
         "match": {"step": obs[7][0], "label": obs[7][1]}},
        # right after a sphere frame, before its observation
        {"signal": "SIGKILL", "mode": "after", "kind": "frame", "match": {"step": "/".join(obs[20]) + "/0"}},
        # right after the last measurement (a torn tail after the last measurement)
        {"signal": "SIGKILL", "mode": "after", "kind": "observation",
         "match": {"step": obs[-1][0], "label": obs[-1][1]}},
    ]
    session, codes = _run_chain(baseline, "sigkill", hooks)
    assert codes == [-signal.SIGKILL] * len(hooks)
    _check_resumed_and_replayed(baseline, session, len(hooks) + 1)


@FAULT_CHAINS
def test_torn_completed_line_replays_and_resumes(baseline):
    """A copy of the finished session whose last line, `completed`, was cut mid-write."""
    session = baseline["dir"] / "torn"
    shutil.copytree(baseline["session"], session, ignore=shutil.ignore_patterns("replay"))
    epath = session / fmt.EVENTS
    data = epath.read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    assert json.loads(data[last:])["kind"] == "completed"
    epath.write_bytes(data[: last + 12])
    assert SessionReader(session).torn_tail
    replayed = armcal_here("replay", str(session), "--quiet")
    assert replayed.returncode == 0, replayed.stderr
    assert "never completed" in replayed.stdout
    resumed = armcal_here("run", "--cell", str(baseline["cell"]), "--session", str(session), "--quiet", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    _check_resumed_and_replayed(baseline, session, 2)


# ---------------------------------------------------------------------------- issue 23

def _one_error_line(stderr: str, *needles: str) -> str:
    """The ``armcal run: error:`` line of a failed run: one, no traceback, naming ``needles``."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1, stderr
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


@FAULT_REFUSALS
def test_a_second_run_on_a_session_being_recorded_is_refused(baseline):
    """Two real `armcal run` processes on one session: the second (resume, or a new run on the
    same folder) is refused naming the first one's pid, and the first records on undisturbed."""
    session = baseline["dir"] / "locked"
    cell = str(baseline["cell"])
    first = armcal_started("run", "--cell", cell, "--session", str(session), "--quiet",
                           hook={"action": "hold", "mode": "after", "kind": "controller",
                                 "match": {"op": "move"}, "nth": 6})
    try:
        wait_for(first, "HOLDING")           # recording, the arm on its way to a pose
        for extra in (["--resume"], []):
            second = armcal("run", "--cell", cell, "--session", str(session), "--quiet", *extra)
            assert second.returncode == 4, second.stderr
            _one_error_line(second.stderr, f"another armcal run (pid {first.pid}) is recording this session")
        assert first.stdin is not None
        first.stdin.write("\n")
        first.stdin.flush()
        _, err = first.communicate(timeout=600)
        assert first.returncode == 0, err
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    _check_resumed_and_replayed(baseline, session, 1)


@FAULT_REFUSALS
def test_sigterm_and_sighup_stop_the_arm_like_ctrl_c(baseline):
    """A real SIGTERM, then (in the resumed run) a real SIGHUP, sent by the test to `armcal run`
    while it waits for a move: each run sends the interrupt's stop, records `interrupted` and
    exits 128 + the signal; the session resumes to the uninterrupted results and replays."""
    session = baseline["dir"] / "terminated"
    cell = str(baseline["cell"])
    for i, name in enumerate(["SIGTERM", "SIGHUP"]):
        argv = ["run", "--cell", cell, "--session", str(session), "--quiet"] + (["--resume"] if i else [])
        child = armcal_started(*argv, hook={"action": "await_signal", "mode": "after", "kind": "controller",
                                            "match": {"op": "move"}, "nth": 6})
        try:
            wait_for(child, "WAITING")
            os.kill(child.pid, getattr(signal, name))
            _, err = child.communicate(timeout=600)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        assert child.returncode == 128 + getattr(signal, name), err
        assert f"armcal run: interrupted by {name}; the arm was stopped and the session is kept." in err
        assert "Traceback" not in err
        events = SessionReader(session).events
        *_, stop, marker = events
        # the signal came while the move was under way: nothing reached the controller between
        # the move and the stop (the pipelined measurement of the pose before was recorded)
        last_move = max(i for i, e in enumerate(events) if e.get("op") == "move")
        assert [e["kind"] for e in events[last_move + 1:-2]] in ([], ["observation"])
        assert (stop["op"], stop["request"], stop["reply"]["accepted"]) == ("stop", {"reason": "interrupt"}, True)
        assert marker["kind"] == "interrupted" and marker["payload"] == {"reason": name}
    final = armcal_here("run", "--cell", cell, "--session", str(session), "--quiet", "--resume")
    assert final.returncode == 0, final.stderr
    _check_resumed_and_replayed(baseline, session, 3)


DEV_FULL = Path("/dev/full")   # every write to it fails with ENOSPC, from the kernel


@FAULT_REFUSALS
def test_a_full_disk_is_a_clear_error_and_the_session_resumes_and_replays(baseline):
    """ENOSPC at five places, one per run, each run resumed after it: a frame's image (real
    ENOSPC: its temporary file is a link to /dev/full), a move's event line after the move
    was sent (an injected writer), an observation's event line (injected), results.json
    (injected) and the results' plot (real). Each run ends with one error line naming the
    file, exit 4, the arm stopped; the last resume gives the uninterrupted run's results and
    the whole session replays byte-identically."""
    session = baseline["dir"] / "diskfull"
    cell = str(baseline["cell"])
    obs = baseline["observations"]
    images = session / "images"
    images.mkdir(parents=True)
    for seq in range(60, 600):   # the first frame recorded from seq 60 on meets a full disk
        for suffix in ("jpg", "png"):
            (images / f".{seq:06d}.{suffix}.tmp").symlink_to(DEV_FULL)
    plot = session / "results" / "errors.png"
    faults = [
        (None, "images/0000"),
        ({"action": "enospc", "mode": "inside", "kind": "controller", "match": {"op": "move"}, "nth": 4},
         "events.jsonl: cannot append event"),
        ({"action": "enospc", "mode": "inside", "kind": "observation",
          "match": {"step": obs[-1][0], "label": obs[-1][1]}}, "events.jsonl: cannot append event"),
        ({"fail_write": "results.json"}, "results/results.json: cannot write the results"),
        (None, "results/errors.png: cannot write the results"),
    ]
    for i, (hook, names) in enumerate(faults):
        if i == 4:
            plot.parent.mkdir(exist_ok=True)
            plot.symlink_to(DEV_FULL)
        argv = ["run", "--cell", cell, "--session", str(session), "--quiet"] + (["--resume"] if i else [])
        failed = armcal(*argv, hook=hook)
        assert failed.returncode == 4, failed.stderr
        _one_error_line(failed.stderr, names, "No space left on device")
        assert "the arm was stopped; the session is kept" in failed.stderr
        *_, stop, marker = SessionReader(session).events
        assert (stop["op"], stop["request"]) == ("stop", {"reason": "interrupt"})
        assert marker["kind"] == "interrupted" and marker["payload"]["reason"] == "SessionWriteError"
        if i == 1:  # the resume removed the links left for the frames after the failed one
            assert not list(images.glob(".*.tmp"))
    plot.unlink()  # space again
    final = armcal_here("run", "--cell", cell, "--session", str(session), "--quiet", "--resume")
    assert final.returncode == 0, final.stderr
    _check_resumed_and_replayed(baseline, session, len(faults) + 1)


def _copy(baseline, name: str) -> Path:
    session = baseline["dir"] / name
    shutil.copytree(baseline["session"], session, ignore=shutil.ignore_patterns("replay"))
    return session


def _resume(baseline, session: Path) -> subprocess.CompletedProcess:
    return armcal_here("run", "--cell", str(baseline["cell"]), "--session", str(session), "--quiet", "--resume")


@FAULT_REFUSALS
def test_damaged_session_folders_are_one_line_errors(baseline):
    """events.jsonl as a folder (replay, resume) and images/ as a file (resume)."""
    session = _copy(baseline, "events-folder")
    (session / fmt.EVENTS).unlink()
    (session / fmt.EVENTS).mkdir()
    for done in (armcal_here("replay", str(session), "--quiet"), _resume(baseline, session)):
        assert done.returncode == 4, done.stderr
        _one_error_line(done.stderr, f"{session / fmt.EVENTS}: is a folder")
    session = _copy(baseline, "images-file")
    shutil.rmtree(session / fmt.IMAGES)
    (session / fmt.IMAGES).write_text("not a folder\n")
    done = _resume(baseline, session)
    assert done.returncode == 4, done.stderr
    _one_error_line(done.stderr, f"{session / fmt.IMAGES}: is not a folder")


@FAULT_REFUSALS
def test_resume_refuses_a_session_whose_image_is_missing_or_altered(baseline):
    session = _copy(baseline, "image-missing")
    frame = SessionReader(session).frames()[5]
    image = session / frame["image"]
    kept = image.read_bytes()
    image.unlink()
    results = (session / "results" / "results.json").read_bytes()
    done = _resume(baseline, session)
    assert done.returncode == 4, done.stderr
    _one_error_line(done.stderr, f"{image}: missing or unreadable (frame event seq {frame['seq']})")
    # altered: another frame's bytes under its name
    other = session / SessionReader(session).frames()[6]["image"]
    image.write_bytes(other.read_bytes())
    done = _resume(baseline, session)
    assert done.returncode == 4, done.stderr
    _one_error_line(done.stderr, f"{image}: pixels differ from what was recorded")
    # nothing was recorded by the refused runs, and the session is whole again with its image
    image.write_bytes(kept)
    assert (session / "results" / "results.json").read_bytes() == results
    assert len(SessionReader(session).runs()) == 1
