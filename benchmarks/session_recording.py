"""Cost of session recording and replay reading: what a recorded run pays per event.

Prints, for a 1920x1080 uint8 frame (a rendered board view, gray and as 3-channel BGR):
record_frame (PNG encode + pixel hash + atomic write + fsync + event), the frame's PNG
size, SessionReader.image (PNG decode + hash check); and record_controller latency for a
status poll (flushed) and a move (fsync'ed). Runs in a temporary directory on the file
system of TMPDIR (fsync cost depends on it: tmpfs makes it nearly free).

    .venv/bin/python benchmarks/session_recording.py
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def board_like_image() -> np.ndarray:
    """A 1080p view of the default board from the renderer (falls back to a checker)."""
    try:
        from armcal.calibration.vision.board import board_from_dict
        from armcal.calibration.vision.camera_model import CameraModel
        from armcal.cell_config import ROOT, load_yaml
        from armcal.drivers.sim.render import look_at, render_view

        layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"))
        cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"))
        c = np.array([570.0, 370.0, 0.0])
        return render_view(layout, cam, look_at(c - [0, 0, 300], c), blur_px=0.6, noise_sigma=2.0,
                           vignetting=0.15, rng=np.random.default_rng(0))
    except Exception as exc:  # pragma: no cover - renderer unavailable
        print(f"(renderer unavailable: {exc}; using a plain checkerboard)")
        y, x = np.mgrid[0:1080, 0:1920]
        return (((x // 40 + y // 40) % 2) * 190 + 30).astype(np.uint8)


def timed(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def summary(name: str, seconds: list[float]) -> None:
    ms = [s * 1000 for s in seconds]
    print(f"{name:<44} median {statistics.median(ms):8.2f} ms   max {max(ms):8.2f} ms   (n={len(ms)})")


def main() -> None:
    from armcal.drivers.session import SessionReader, SessionRecorder

    gray = board_like_image()
    bgr = np.repeat(gray[:, :, None], 3, axis=2)
    n = 15
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s"
        rec = SessionRecorder.create(path, {"name": "bench"}, fsync="motion")
        meta = {"frame_number": 0, "step": "bench"}
        summary("record_frame 1920x1080 gray", timed(lambda: rec.record_frame(meta, gray), n))
        summary("record_frame 1920x1080 BGR", timed(lambda: rec.record_frame(meta, bgr), n))
        status = {"ready": True, "moving": False, "in_position": True, "fault": False, "fault_code": 0,
                  "estop": False, "remote_mode": True}
        summary("record_controller status (flush)", timed(lambda: rec.record_controller("status", {}, status), 200))
        move = {"joints_deg": [1.5, -20.25, 30.0, 0.0, 45.0, 0.0], "speed_deg_s": 30.0}
        summary("record_controller move (fsync)", timed(
            lambda: rec.record_controller("move", move, {"accepted": True, "result": 0, "seq": 1}), 50))
        rec.close()
        reader = SessionReader(path)
        frames = reader.frames()
        sizes = [os.path.getsize(path / e["image"]) for e in frames]
        print(f"PNG size gray {sizes[0] / 1e6:.2f} MB, BGR {sizes[n] / 1e6:.2f} MB")
        summary("SessionReader.image 1080p gray", timed(lambda: reader.image(frames[0]), n))
        t = time.perf_counter()
        SessionReader(path)
        print(f"SessionReader open ({len(reader.events)} events)        {1000 * (time.perf_counter() - t):8.2f} ms")
    print(f"conditions: TMPDIR={tempfile.gettempdir()}, numpy {np.__version__}, "
          f"cv2 {__import__('cv2').__version__}, {os.cpu_count()} cpus (shared)")


if __name__ == "__main__":
    main()
