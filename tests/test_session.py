"""Session recording: layout, crash safety (cut mid-line, mid-image), versioning, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from armcal.cell_config.errors import ControllerFault, SessionFormatError
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt

CELL = {"name": "t", "camera": {"backend": "simulated"}, "controller": {"backend": "modbus_tcp"}}


def _image(seed: int, shape=(48, 64)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=shape, dtype=np.uint8)


def _record_some(path, n=3, fsync="never"):
    rec = SessionRecorder.create(path, CELL, cell_path="cells/t.yaml", fsync=fsync)
    for i in range(n):
        rec.record_controller("move", {"q_deg": [i, 0.1 * i, 0, 0, 0, 0], "speed_deg_s": 10.0},
                              {"accepted": True})
        rec.record_frame({"frame_number": i, "step": f"pose/{i}"}, _image(i))
        rec.record_event("pose_done", {"pose": i})
    return rec


def test_layout_manifest_and_events(tmp_path):
    rec = _record_some(tmp_path / "s")
    rec.record_controller("read_joints", {}, error=ControllerFault("arm fault 7", code=7))
    rec.close()
    rec.close()  # idempotent
    s = SessionReader(tmp_path / "s")
    assert s.manifest["format"] == "armcal-session" and s.format_version == fmt.FORMAT_VERSION
    assert s.cell == CELL and s.manifest["cell_path"] == "cells/t.yaml"
    assert {"numpy", "opencv-python-headless", "python"} <= set(s.manifest["libraries"])
    assert [e["seq"] for e in s.events] == list(range(len(s.events)))
    assert [e["kind"] for e in s.events[:4]] == ["run_start", "controller", "frame", "pose_done"]
    assert s.events[1]["request"]["q_deg"] == [0, 0.0, 0, 0, 0, 0]
    frames = s.frames()
    assert len(frames) == 3
    for i, e in enumerate(frames):
        assert (tmp_path / "s" / e["image"]).is_file()
        assert np.array_equal(s.image(e), _image(i))
        assert e["meta"]["step"] == f"pose/{i}"
    err = s.controller_events()[-1]["reply"]["error"]
    assert err == {"type": "ControllerFault", "message": "arm fault 7", "code": 7}
    assert not s.torn_tail


def test_events_are_written_in_one_pass_as_jsonable_would_turn_them(tmp_path):
    # numpy arrays and scalars, tuples and int keys: the line is the text of the two-pass
    # dumps(jsonable(.)) the recorder used before, and reads back as jsonable's value
    payload = {"T": np.arange(6, dtype=float).reshape(2, 3) / 7, "f32": np.float32(0.1), "i": np.int64(3),
               "ok": np.bool_(True), "t": (1, 2.5), 4: "int key", "pixels": np.random.default_rng(0).random((50, 2))}
    assert fmt.dumps(payload) == fmt.dumps(fmt.jsonable(payload))
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")
    seq = rec.record_event("observation", payload)
    with pytest.raises(TypeError, match="object is not JSON-serialisable"):
        rec.record_event("observation", {"bad": object()})
    rec.record_controller("move", {"q_deg": np.zeros(6)}, {"accepted": np.bool_(True), "seq": np.uint16(9)})
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert [e["seq"] for e in s.events] == list(range(len(s.events)))          # nothing torn or skipped
    assert s.events[seq]["payload"] == fmt.jsonable(payload)
    assert s.controller_events()[-1]["reply"] == {"accepted": True, "seq": 9}


def test_reserved_kinds_refused(tmp_path):
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="never")
    with pytest.raises(ValueError, match="reserved"):
        rec.record_event("frame", {})
    rec.close()


def test_create_refuses_existing_session(tmp_path):
    _record_some(tmp_path / "s").close()
    with pytest.raises(SessionFormatError, match="already holds a session"):
        SessionRecorder.create(tmp_path / "s", CELL)


def test_unknown_format_version_refused(tmp_path):
    _record_some(tmp_path / "s").close()
    mpath = tmp_path / "s" / fmt.MANIFEST
    manifest = json.loads(mpath.read_text())
    manifest["format_version"] = 99
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(SessionFormatError, match="format_version: 99 is not supported"):
        SessionReader(tmp_path / "s")
    with pytest.raises(SessionFormatError):
        SessionRecorder.resume(tmp_path / "s")


def test_missing_manifest_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SessionFormatError, match="manifest.json: missing"):
        SessionReader(tmp_path / "empty")


@pytest.mark.parametrize("cut", [1, 17, -1])
def test_cut_mid_line_reads_up_to_last_complete_event(tmp_path, cut):
    _record_some(tmp_path / "s").close()
    epath = tmp_path / "s" / fmt.EVENTS
    data = epath.read_bytes()
    lines = data.split(b"\n")[:-1]
    keep = b"\n".join(lines[:-1]) + b"\n"
    torn = lines[-1][:cut] if cut > 0 else lines[-1]  # -1: whole line but no newline
    epath.write_bytes(keep + torn)
    s = SessionReader(tmp_path / "s")
    assert s.torn_tail
    assert len(s.events) == len(lines) - 1


def test_garbage_in_the_middle_is_an_error(tmp_path):
    _record_some(tmp_path / "s").close()
    epath = tmp_path / "s" / fmt.EVENTS
    lines = epath.read_bytes().split(b"\n")
    lines[2] = b"{not json"
    epath.write_bytes(b"\n".join(lines))
    with pytest.raises(SessionFormatError, match="line 3: not a JSON event"):
        SessionReader(tmp_path / "s")


def test_altered_image_detected(tmp_path):
    import cv2

    _record_some(tmp_path / "s").close()
    s = SessionReader(tmp_path / "s")
    e = s.frames()[1]
    cv2.imwrite(str(tmp_path / "s" / e["image"]), _image(99))
    with pytest.raises(SessionFormatError, match="pixels differ"):
        s.image(e)


def test_resume_continues_numbering_after_a_torn_tail(tmp_path):
    _record_some(tmp_path / "s", n=2).close()
    epath = tmp_path / "s" / fmt.EVENTS
    with open(epath, "ab") as f:
        f.write(b'{"seq": 7, "kind": "contr')  # killed mid-write
    (tmp_path / "s" / fmt.IMAGES / ".000009.png.tmp").write_bytes(b"\x89PNG partial")
    n_before = len(SessionReader(tmp_path / "s").events)
    rec = SessionRecorder.resume(tmp_path / "s", fsync="never")
    assert rec.next_frame_number == 2 and rec.run == 1
    rec.record_frame({"frame_number": rec.next_frame_number}, _image(5))
    rec.close()
    s = SessionReader(tmp_path / "s")
    assert not s.torn_tail
    assert len(s.events) == n_before + 2
    assert [r["resumed"] for r in s.runs()] == [False, True]
    assert s.frames()[-1]["meta"]["frame_number"] == 2
    assert not list((tmp_path / "s" / fmt.IMAGES).glob(".*.tmp"))


_KILL_SCRIPT = textwrap.dedent("""
    import sys, numpy as np
    from armcal.drivers.session import SessionRecorder
    rec = SessionRecorder.create(sys.argv[1], {"name": "k"}, fsync="motion")
    img = np.random.default_rng(0).integers(0, 256, size=(240, 320), dtype=np.uint8)
    i = 0
    print("ready", flush=True)
    while i < 100000:  # bounded; the parent kills us long before
        rec.record_controller("move", {"q_deg": [i, 0, 0, 0, 0, 0]}, {"ok": True})
        rec.record_frame({"frame_number": i}, img)
        i += 1
""")


def test_kill_9_leaves_a_readable_session(tmp_path):
    path = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(path)], stdout=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"ready"
    # wait until a few events exist, then kill without warning
    epath = path / fmt.EVENTS
    for _ in range(2000):
        if epath.exists() and epath.stat().st_size > 2000:
            break
        proc.poll()
        os.sched_yield()
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    s = SessionReader(path)
    assert len(s.frames()) >= 2
    for e in s.frames():
        assert s.image(e).shape == (240, 320)
    rec = SessionRecorder.resume(path, fsync="never")
    rec.close()
    assert not SessionReader(path).torn_tail


def test_cell_files_embedded_and_materialised(tmp_path):
    from armcal.drivers.cell import read_cell_data

    cell, source = read_cell_data("cells/sim-edv6007-ideal.yaml")     # names a camera.model
    SessionRecorder.create(tmp_path / "s", cell, cell_path=source, fsync="never").close()
    s = SessionReader(tmp_path / "s")
    files = s.manifest["files"]
    assert {"robot", "board", "camera.model", "controller.map"} <= set(files)
    new_cell, new_source = s.materialise_cell(tmp_path / "replay")
    from armcal.cell_config import load_yaml

    for key, entry in files.items():
        section, _, sub = key.partition(".")
        path = new_cell[section][sub] if sub else new_cell[section]
        assert path.startswith(str(tmp_path / "replay"))
        assert load_yaml(path) == load_yaml(entry["path"])
    assert load_yaml(new_source)["camera"]["backend"] == "simulated"


def test_jpeg_frames_are_stored_as_delivered_and_read_back_exactly(tmp_path):
    """An MJPG camera's bytes are stored as they came (images/<seq>.jpg, no PNG encoding) when
    they decode to exactly the frame's pixels; bytes that do not are refused in favour of a PNG."""
    import cv2

    img = cv2.GaussianBlur(_image(3, (96, 128)), (0, 0), 2.0)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    jpeg = buf.tobytes()
    decoded = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    assert not np.array_equal(decoded, img)                      # lossy: the pixels are the decoding
    rec = SessionRecorder.create(tmp_path / "s", CELL, fsync="always")
    rec.record_frame({"frame_number": 0, "step": "a/0"}, decoded, jpeg=jpeg)
    rec.record_frame({"frame_number": 1, "step": "a/1"}, decoded, jpeg=jpeg)
    rec.close()
    reader = SessionReader(tmp_path / "s")
    for event in reader.frames():
        assert event["image"].endswith(".jpg")
        assert (tmp_path / "s" / event["image"]).read_bytes() == jpeg
        assert np.array_equal(reader.image(event), decoded)
    # a camera whose bytes are not its pixels' (checked on the first JPEG frame): PNGs
    rec = SessionRecorder.create(tmp_path / "t", CELL, fsync="never")
    rec.record_frame({"frame_number": 0, "step": "a/0"}, img, jpeg=jpeg)
    rec.close()
    reader = SessionReader(tmp_path / "t")
    (event,) = reader.frames()
    assert event["image"].endswith(".png") and np.array_equal(reader.image(event), img)
