"""Session integrity under interruption and tampering (issue 11, causes 1-5).

Signal-safe appends, path containment and hash checks of everything a session names, and
tampered manifests and events read as SessionFormatError, never another exception.
"""

from __future__ import annotations

import copy
import hashlib
import json
import signal

import numpy as np
import pytest

from armcal.cell_config.errors import SessionFormatError
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt

CELL = {"name": "t", "camera": {"backend": "simulated"}, "controller": {"backend": "modbus_tcp"}}


def _image(seed: int, shape=(24, 32)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=shape, dtype=np.uint8)


class _SigintAfterWrite:
    """The event log's file object, sending SIGINT to this process right after a write lands:
    the worst instant, between the line reaching the file and the recorder's bookkeeping."""

    def __init__(self, real):
        self.real = real
        self.armed = True

    def write(self, data):
        n = self.real.write(data)
        if self.armed:
            self.armed = False
            signal.raise_signal(signal.SIGINT)
        return n

    def __getattr__(self, name):
        return getattr(self.real, name)


@pytest.mark.parametrize("fsync", ["never", "motion"])
def test_ctrl_c_right_after_an_append_keeps_seq_consistent(tmp_path, fsync):
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync=fsync)
    rec.record_event("observation", {"k": 0})
    rec._log = _SigintAfterWrite(rec._log)
    with pytest.raises(KeyboardInterrupt):
        rec.record_event("observation", {"k": 1})
    # what the interrupt handler of `armcal run` does next
    rec.record_controller("stop", {"reason": "interrupt"}, {"accepted": True, "result": 0})
    rec.record_event("interrupted", {"reason": "KeyboardInterrupt"})
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert [e["seq"] for e in s.events] == list(range(5))
    assert [e["kind"] for e in s.events] == ["run_start", "observation", "observation", "controller",
                                             "interrupted"]
    resumed = SessionRecorder.resume(tmp_path / "s", fsync="never")
    assert resumed.next_seq == 6
    resumed.close()


def test_ctrl_c_during_a_frame_append_keeps_seq_consistent(tmp_path):
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")
    rec._log = _SigintAfterWrite(rec._log)
    with pytest.raises(KeyboardInterrupt):
        rec.record_frame({"frame_number": 0, "step": "a/0"}, _image(0))
    rec.record_frame({"frame_number": 1, "step": "a/1"}, _image(1))
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert [e["meta"]["step"] for e in s.frames()] == ["a/0", "a/1"]
    assert [s.image(e).sum() for e in s.frames()] == [_image(0).sum(), _image(1).sum()]


def test_failed_append_leaves_no_half_line(tmp_path):
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")

    class Full:
        def __init__(self, real):
            self.real = real

        def write(self, data):
            return self.real.write(data[: len(data) // 2])  # disk full half way

        def __getattr__(self, name):
            return getattr(self.real, name)

    real = rec._log
    rec._log = Full(real)
    from armcal.cell_config.errors import DriverError

    with pytest.raises(DriverError, match="short write"):
        rec.record_event("observation", {"k": 1})
    rec._log = real
    rec.record_event("observation", {"k": 2})
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert not s.torn_tail and [e["seq"] for e in s.events] == [0, 1]
    assert s.events[1]["payload"] == {"k": 2}
