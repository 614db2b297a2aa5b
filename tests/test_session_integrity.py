"""Session integrity under interruption and tampering (docs/reliability.md).

Signal-safe appends, path containment and hash checks of everything a session names, and
tampered manifests and events read as SessionFormatError, never another exception.
"""

from __future__ import annotations

import errno
import json
import os
import signal

import numpy as np
import pytest

from armcal.cell_config.errors import SessionFormatError
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt

CELL = {"name": "t", "camera": {"backend": "simulated"}, "controller": {"backend": "modbus_tcp"}}


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt here, as in a terminal, whatever this process was
    started with (a shell's background job or a CI runner may start it with SIGINT ignored,
    and then Ctrl-C is rightly not an interrupt at all)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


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
def test_ctrl_c_right_after_an_append_keeps_seq_consistent(tmp_path, fsync, ctrl_c_raises):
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


def test_ctrl_c_during_a_frame_append_keeps_seq_consistent(tmp_path, ctrl_c_raises):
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
    from armcal.cell_config.errors import SessionWriteError

    with pytest.raises(SessionWriteError, match="short write"):
        rec.record_event("observation", {"k": 1})
    rec._log = real
    rec.record_event("observation", {"k": 2})
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert not s.torn_tail and [e["seq"] for e in s.events] == [0, 1]
    assert s.events[1]["payload"] == {"k": 2}


# ---------------------------------------------------------------- path containment, hashes

def _session_with_cell(tmp_path):
    """A session of the shipped simulated cell (files embedded) with one frame."""
    from armcal.drivers.cell import read_cell_data

    cell, source = read_cell_data("cells/sim-edv6007.yaml")
    rec = SessionRecorder.create(tmp_path / "s", cell, cell_path=source, fsync="never")
    rec.record_frame({"frame_number": 0, "step": "a/0"}, _image(0))
    rec.close()
    return tmp_path / "s"


def _rewrite_events(path, change):
    epath = path / fmt.EVENTS
    events = [json.loads(line) for line in epath.read_text().splitlines()]
    change(events)
    epath.write_text("".join(json.dumps(e) + "\n" for e in events))


def _rewrite_manifest(path, change):
    mpath = path / fmt.MANIFEST
    manifest = json.loads(mpath.read_text())
    change(manifest)
    mpath.write_text(json.dumps(manifest))


@pytest.mark.parametrize("image", ["../../../outside/x.png", "/tmp/x.png", "images/../../x.png",
                                   "images\\..\\x.png", "C:x.png"])
def test_frame_image_outside_the_session_is_refused(tmp_path, image):
    path = _session_with_cell(tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    import cv2

    cv2.imwrite(str(outside / "x.png"), _image(0))

    def change(events):
        events[-1]["image"] = image

    _rewrite_events(path, change)
    with pytest.raises(SessionFormatError, match="image"):
        SessionReader(path)


def test_frame_image_symlinked_out_of_the_session_is_refused(tmp_path):
    path = _session_with_cell(tmp_path)
    import cv2

    cv2.imwrite(str(tmp_path / "x.png"), _image(0))
    s = SessionReader(path)
    target = path / s.frames()[0]["image"]
    target.unlink()
    target.symlink_to(tmp_path / "x.png")
    with pytest.raises(SessionFormatError, match="outside the session"):
        s.image(s.frames()[0])


def test_cell_naming_a_file_the_session_does_not_embed_is_refused(tmp_path):
    path = _session_with_cell(tmp_path)
    outside = tmp_path / "outside.yaml"
    outside.write_text((tmp_path / "s" / fmt.MANIFEST).read_text()[:0] + "name: x\n")

    def change(manifest):
        del manifest["files"]["robot"]
        manifest["cell"]["robot"] = str(outside)

    _rewrite_manifest(path, change)
    with pytest.raises(SessionFormatError, match="does not embed"):
        SessionReader(path).materialise_cell(tmp_path / "out")
    assert not (tmp_path / "out" / "cell.yaml").exists()


def test_embedded_file_whose_text_differs_from_its_hash_is_refused(tmp_path):
    path = _session_with_cell(tmp_path)

    def change(manifest):
        manifest["files"]["robot"]["text"] += "\n# altered\n"

    _rewrite_manifest(path, change)
    with pytest.raises(SessionFormatError, match="sha256"):
        SessionReader(path).materialise_cell(tmp_path / "out")


def test_embedded_file_names_stay_inside_the_output(tmp_path):
    path = _session_with_cell(tmp_path)

    def change(manifest):
        entry = manifest["files"]["robot"]
        entry["name"] = "../../../../escape.yaml"
        manifest["cell"]["robot"] = entry["name"]

    _rewrite_manifest(path, change)
    cell, source = SessionReader(path).materialise_cell(tmp_path / "out" / "cell")
    assert not (tmp_path / "escape.yaml").exists()
    from pathlib import Path

    assert Path(cell["robot"]).parent == tmp_path / "out" / "cell"


TAMPERED_MANIFESTS = {
    "unknown file key": lambda m: m["files"].update({"nosuch.key": dict(m["files"]["robot"])}),
    "file entry without text": lambda m: m["files"]["robot"].pop("text"),
    "file entry is a list": lambda m: m["files"].update({"robot": [1, 2]}),
    "files is a list": lambda m: m.update({"files": ["robot"]}),
    "cell is a list": lambda m: m.update({"cell": ["robot"]}),
    "section is a list": lambda m: m["cell"].update({"camera": ["model"]}),
    "version is true": lambda m: m.update({"format_version": True}),
    "text is a number": lambda m: m["files"]["robot"].update({"text": 5}),
}


@pytest.mark.parametrize("what", sorted(TAMPERED_MANIFESTS))
def test_tampered_manifest_is_a_session_format_error(tmp_path, what):
    path = _session_with_cell(tmp_path)
    _rewrite_manifest(path, TAMPERED_MANIFESTS[what])
    with pytest.raises(SessionFormatError):
        SessionReader(path).materialise_cell(tmp_path / "out")


TAMPERED_EVENTS = {
    "frame meta a list": lambda e: e[-1].update({"meta": [1]}),
    "frame number a string": lambda e: e[-1]["meta"].update({"frame_number": "7"}),
    "frame image a number": lambda e: e[-1].update({"image": 7}),
    "routine payload a list": lambda e: e.append({"seq": len(e), "kind": "observation", "payload": [1]}),
    "controller reply missing": lambda e: e.append({"seq": len(e), "kind": "controller", "op": "stop",
                                                    "request": {}}),
    "seq a bool": lambda e: e.__setitem__(0, dict(e[0], seq=False)),
}


@pytest.mark.parametrize("what", sorted(TAMPERED_EVENTS))
def test_tampered_events_are_a_session_format_error(tmp_path, what):
    path = _session_with_cell(tmp_path)
    rec = SessionRecorder.resume(path, fsync="never")  # so the tampered line is not the last one
    rec.close()

    def change(events):
        last = events.pop()
        TAMPERED_EVENTS[what](events)
        last["seq"] = len(events)
        events.append(last)

    _rewrite_events(path, change)
    with pytest.raises(SessionFormatError, match="line"):
        SessionReader(path)


# ---------------------------------------------------------------- replay output isolation

@pytest.mark.parametrize("out", [".", "results", "images", "results/sub"])
def test_replay_refuses_an_output_inside_the_session(tmp_path, out, capsys):
    from armcal.tools.replay import main

    path = _session_with_cell(tmp_path)
    (path / "results").mkdir()
    (path / "results" / "results.json").write_text("{}")
    before = sorted(p.name for p in path.rglob("*"))
    assert main([str(path), "--out", str(path / out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "inside the session" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in path.rglob("*")) == before
    assert (path / "results" / "results.json").read_text() == "{}"


def test_replay_refuses_an_output_that_contains_the_session(tmp_path):
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.routine.replay import check_out_dir

    session = tmp_path / "recorded-cell"
    session.mkdir()
    with pytest.raises(InputDataError, match="inside the session"):
        check_out_dir(session, tmp_path)
    check_out_dir(session, session / "replay")         # the default is allowed
    check_out_dir(session, tmp_path / "elsewhere")     # and anywhere outside


def test_malformed_recorded_observation_is_a_session_format_error():
    from armcal.tools.routine.observe import prior_observations

    good = {"step": "a", "label": "0", "q_commanded_deg": [0] * 6, "q_read_deg": [0] * 6, "ok": True,
            "T_board_cam": None, "rms_px": None, "n_corners": 0}
    assert list(prior_observations([{"seq": 3, "kind": "observation", "payload": good}])) == [("a", "0")]
    for bad in ({k: v for k, v in good.items() if k != "step"}, dict(good, step=["a"]),
                dict(good, n_corners="many"), dict(good, rms_px=[1])):
        with pytest.raises(SessionFormatError, match="observation event seq 3"):
            prior_observations([{"seq": 3, "kind": "observation", "payload": bad}])


class _SignalAfterWrite(_SigintAfterWrite):
    def __init__(self, real, signum):
        super().__init__(real)
        self.signum = signum

    def write(self, data):
        n = self.real.write(data)
        if self.armed:
            self.armed = False
            signal.raise_signal(self.signum)
        return n


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_right_after_an_append_keep_seq_consistent(tmp_path, signum):
    """As Ctrl-C (above): under `armcal run`'s handlers the signal takes effect after the
    append, as a KeyboardInterrupt naming it."""
    from armcal.drivers.session.signals import SignalInterrupt, interrupt_on_signals

    # The handlers leave an ignored signal ignored (a run under nohup keeps running when its
    # terminal goes), and the suite itself may have been started under nohup: this test is of
    # a signal that is not ignored.
    previous = signal.signal(signum, signal.SIG_DFL)
    try:
        rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")
        rec._log = _SignalAfterWrite(rec._log, signum)
        with interrupt_on_signals(), pytest.raises(SignalInterrupt, match=signal.Signals(signum).name):
            rec.record_event("observation", {"k": 1})
    finally:
        signal.signal(signum, previous)
    rec.record_event("interrupted", {"reason": signal.Signals(signum).name})
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert [(e["seq"], e["kind"]) for e in s.events] == [(0, "run_start"), (1, "observation"), (2, "interrupted")]


def _disk_full(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_failed_fsync_cuts_the_line_back(tmp_path, monkeypatch):
    """ENOSPC or EIO that surfaces only at fsync: the event is not recorded, its seq is reused."""
    from armcal.cell_config.errors import SessionWriteError
    from armcal.drivers.session import recorder

    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="motion")
    monkeypatch.setattr(recorder.os, "fsync", _disk_full)
    with pytest.raises(SessionWriteError, match=r"events.jsonl: cannot append event seq 1 \(controller\): No space"):
        rec.record_controller("move", {"joints_deg": [0.0] * 6, "speed_deg_s": 1.0}, {"accepted": True})
    monkeypatch.undo()
    rec.record_controller("stop", {"reason": "interrupt"}, {"accepted": True, "result": 0})
    rec.close()
    assert [(e["seq"], e.get("op")) for e in SessionReader(tmp_path / "s").events] == [(0, None), (1, "stop")]


def test_a_frame_whose_event_cannot_be_appended_leaves_no_image(tmp_path):
    from armcal.cell_config.errors import SessionWriteError

    class Full:
        def __init__(self, real):
            self.real = real

        def write(self, data):
            _disk_full()

        def __getattr__(self, name):
            return getattr(self.real, name)

    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")
    real = rec._log
    rec._log = Full(real)
    with pytest.raises(SessionWriteError, match="cannot append event seq 1 \\(frame\\)"):
        rec.record_frame({"frame_number": 0, "step": "a/0"}, _image(0))
    rec._log = real
    assert sorted(p.name for p in (tmp_path / "s" / "images").iterdir()) == []
    rec.close()


def test_real_enospc_on_a_frame_image_is_a_session_write_error(tmp_path):
    """/dev/full answers every write with ENOSPC from the kernel; the frame's temporary image
    file is made a link to it."""
    from armcal.cell_config.errors import SessionWriteError

    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="motion")
    (tmp_path / "s" / "images" / ".000001.png.tmp").symlink_to("/dev/full")
    with pytest.raises(SessionWriteError, match="images/000001.png: cannot write the frame's image: No space left"):
        rec.record_frame({"frame_number": 0, "step": "a/0"}, _image(0))
    rec.record_frame({"frame_number": 1, "step": "a/1"}, _image(1))   # space again: the next frame is seq 1
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert [(e["seq"], e["meta"]["step"]) for e in s.frames()] == [(1, "a/1")]
    assert s.image(s.frames()[0]).sum() == _image(1).sum()
