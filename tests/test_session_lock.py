"""One writer per session (docs/reliability.md, issue 23): the session's lock, taken by real
processes. A child process holds a session at a chosen instant (it waits on its stdin there)
while this process tries to write the same session.

The whole-run case (a second ``armcal run --resume`` while the first records) is in
tests/test_fault_injection.py, on the shortened cell.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from armcal.cell_config.errors import SessionError, SessionFormatError, SessionLockedError
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt
from armcal.drivers.session.lock import SessionLock

# The child: create a session, pausing inside create right before the manifest is written
# (where a check-then-write create would let a second create in) and again once it records.
HOLDER = r'''
import sys
from pathlib import Path
import armcal.drivers.session.recorder as recorder

real_write = recorder.write_atomic

def paused_write(path, data, **kw):
    if Path(path).name == "manifest.json":
        print("BEFORE-MANIFEST", flush=True)
        sys.stdin.readline()
    return real_write(path, data, **kw)

recorder.write_atomic = paused_write
rec = recorder.SessionRecorder.create(sys.argv[1], {"name": "holder"}, fsync="never")
rec.record_event("step", {"n": 1})
print("RECORDING", flush=True)
sys.stdin.readline()
rec.record_event("step", {"n": 2})
rec.close()
print("DONE", flush=True)
'''


def _holder(session: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", HOLDER, str(session)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _expect(child: subprocess.Popen, line: str) -> None:
    assert child.stdout is not None
    got = child.stdout.readline().strip()
    assert got == line, (got, child.stderr.read() if got == "" and child.stderr else "")


def _go_on(child: subprocess.Popen) -> None:
    assert child.stdin is not None
    child.stdin.write("\n")
    child.stdin.flush()


def test_a_concurrent_create_and_resume_are_refused_naming_the_holders_pid(tmp_path):
    session = tmp_path / "s"
    child = _holder(session)
    try:
        _expect(child, "BEFORE-MANIFEST")     # the child checked the folder, and holds it
        with pytest.raises(SessionLockedError, match=f"another armcal run \\(pid {child.pid}\\) is recording"):
            SessionRecorder.create(session, {"name": "intruder"}, fsync="never")
        assert not (session / fmt.MANIFEST).exists()     # the refused create wrote nothing
        _go_on(child)
        _expect(child, "RECORDING")
        with pytest.raises(SessionLockedError, match=f"pid {child.pid}"):
            SessionRecorder.resume(session, fsync="never")
        with pytest.raises(SessionLockedError, match=f"pid {child.pid}"):
            SessionRecorder.create(session, {"name": "intruder"}, fsync="never")
        _go_on(child)
        _expect(child, "DONE")
        assert child.wait(timeout=60) == 0
    finally:
        child.kill()
        child.wait()
    # the holder's session is whole, its own; after it ended the session is free again
    s = SessionReader(session)
    assert s.cell == {"name": "holder"}
    assert [e["kind"] for e in s.events] == ["run_start", "step", "step"]
    with pytest.raises(SessionFormatError, match="already holds a session"):
        SessionRecorder.create(session, {"name": "intruder"}, fsync="never")
    rec = SessionRecorder.resume(session, fsync="never")
    rec.record_event("step", {"n": 3})
    rec.close()
    assert [e["seq"] for e in SessionReader(session).events] == [0, 1, 2, 3, 4]


def test_a_killed_holder_leaves_no_lock_behind(tmp_path):
    session = tmp_path / "s"
    child = _holder(session)
    try:
        _expect(child, "BEFORE-MANIFEST")
        _go_on(child)
        _expect(child, "RECORDING")
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=60) == -signal.SIGKILL
    finally:
        child.kill()
        child.wait()
    assert (session / fmt.LOCK).read_text().strip() == str(child.pid)   # the stale file stays...
    rec = SessionRecorder.resume(session, fsync="never")                # ...and blocks nothing
    assert (session / fmt.LOCK).read_text().strip() == str(os.getpid())
    rec.close()


def test_the_recorder_holds_the_lock_until_it_is_closed(tmp_path):
    rec = SessionRecorder.create(tmp_path / "s", {}, fsync="never")
    with pytest.raises(SessionLockedError):      # another open file description: refused
        SessionLock.acquire(tmp_path / "s")
    rec.close()
    SessionLock.acquire(tmp_path / "s").release()


def test_a_lock_file_that_cannot_be_opened_is_a_clear_error(tmp_path):
    session = tmp_path / "s"
    SessionRecorder.create(session, {}, fsync="never").close()
    (session / fmt.LOCK).unlink()
    (session / fmt.LOCK).mkdir()
    with pytest.raises(SessionError, match="session.lock: cannot open the session's lock file"):
        SessionRecorder.resume(session, fsync="never")
