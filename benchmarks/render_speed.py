"""Renderer speed at 1920x1080 on one core, and the board generation time.

    .venv/bin/python benchmarks/render_speed.py

Renders the default board through the shipped sim camera at 200-500 mm with the cell's image
effects (blur 0.6 px, noise 2, vignetting 0.15) and without, supersample 4, and with the
realistic cell's print (scaled, bowed, twisted, wavy: sim-edv6007.yaml) plus its MJPG round
trip at quality 90. Reports the best and median of several frames in wall time and process
CPU time (CPU time is the figure to compare on a shared machine; wall time shows the gain of
the band threads on a quiet multi-core machine). The first frame of a camera also builds its
ray table, timed separately.

    .venv/bin/python benchmarks/render_speed.py [--threads 1] [--baseline COMMIT]

--threads 1 renders the bands serially; --baseline also times the renderer (drivers/sim/render.py,
calibration/vision/render.py before issue 19) as
it was at COMMIT (``git show``, loaded as a module, same process and conditions; the
"realistic" row is then skipped for it, as old renderers know no bent print), interleaved
frame by frame with the current one so both see the same machine load.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import platform  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from armcal.calibration.vision.board import BoardSpec, build_layout  # noqa: E402
from armcal.calibration.vision.camera_model import CameraModel  # noqa: E402
from armcal.cell_config import ROOT, load_yaml  # noqa: E402
from armcal.drivers.sim import render  # noqa: E402

FRAMES = 7


def main() -> None:
    import argparse

    from armcal.calibration.vision.print_shape import PrintShape
    from armcal.drivers.camera.simulated import jpeg_round_trip

    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=0, help="1: no band threads (default: the machine's)")
    p.add_argument("--baseline", help="also time render.py as of this git commit")
    args = p.parse_args()
    if args.threads == 1:
        render._workers = lambda: 1
    baseline = _load_baseline(args.baseline) if args.baseline else None
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    layout = build_layout(BoardSpec.from_dict(load_yaml(ROOT / "boards/default.yaml"), "default.yaml"))
    t_layout = time.perf_counter() - t0
    camera = CameraModel.from_dict(load_yaml(ROOT / "cameras/sim-1080p-120.yaml"), "sim-1080p-120.yaml")
    t0 = time.process_time()
    render.pixel_corner_rays(camera)
    t_rays = time.process_time() - t0
    print(f"conditions: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}, opencv {cv2.__version__} (1 thread), load {os.getloadavg()[0]:.1f}")
    print(f"default board layout + proof: {t_layout * 1e3:.0f} ms; ray table per camera: {t_rays:.2f} s CPU")
    print(f"band threads: {render._workers()}, "
          f"cpus {os.cpu_count()}")
    print(f"{'distance':>9} {'effects':>9} {'wall best':>10} {'wall med':>9} {'cpu best':>9} {'cpu med':>8}  mixed px")
    shape = PrintShape(layout.size_mm, 0.0025, -0.0015, 0.3, -0.2, 0.25, 0.03, 250.0, (0.4, 1.3))
    rng = np.random.default_rng(0)
    centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0.0])
    for distance in (200, 300, 400, 500):
        T = render.look_at(centre + [30.0, -20.0, -distance], centre)
        for effects in ("no", "yes", "realistic"):
            opts = dict(blur_px=0.6, noise_sigma=2.0, vignetting=0.15, rng=rng) if effects != "no" else {}
            if effects == "realistic":
                opts["print_shape"] = shape
            wall, cpu, base_cpu = [], [], []
            for _ in range(FRAMES):
                w0, c0 = time.perf_counter(), time.process_time()
                img = render.render_view(layout, camera, T, **opts)
                if effects == "realistic":
                    jpeg_round_trip(img, 90)
                wall.append(time.perf_counter() - w0)
                cpu.append(time.process_time() - c0)
                if baseline is not None and effects != "realistic":
                    c0 = time.process_time()
                    baseline.render_view(layout, camera, T, **opts)
                    base_cpu.append(time.process_time() - c0)
            X, Y = render._board_points(render._camera_tables(camera), T)
            lv = render._levels(layout, X, Y, True)
            mixed = int(((lv[:-1, :-1] != lv[:-1, 1:]) | (lv[:-1, :-1] != lv[1:, :-1])
                         | (lv[:-1, :-1] != lv[1:, 1:])).sum())
            print(f"{distance:>7} mm {effects:>9} {min(wall) * 1e3:>8.0f} ms "
                  f"{np.median(wall) * 1e3:>6.0f} ms {min(cpu) * 1e3:>6.0f} ms {np.median(cpu) * 1e3:>5.0f} ms"
                  f"  {mixed}" + (f"   baseline cpu best {min(base_cpu) * 1e3:.0f} ms, median "
                                  f"{np.median(base_cpu) * 1e3:.0f} ms" if base_cpu else ""))


def _load_baseline(commit: str):
    """render.py as of ``commit``, imported as a stand-alone module (relative imports made absolute)."""
    import importlib.util
    import subprocess
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for where in ("drivers/sim/render.py", "calibration/vision/render.py"):   # its home since, and before
        shown = subprocess.run(["git", "-C", str(root), "show", f"{commit}:{where}"], capture_output=True, text=True)
        if shown.returncode == 0:
            break
    shown.check_returncode()
    text = shown.stdout
    text = text.replace("from ...calibration", "from armcal.calibration")
    text = text.replace("from .board", "from armcal.calibration.vision.board")
    text = text.replace("from .camera_model", "from armcal.calibration.vision.camera_model")
    text = text.replace("from ..parallel", "from armcal.calibration.parallel")
    path = Path(tempfile.mkdtemp()) / "render_baseline.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("render_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


if __name__ == "__main__":
    main()
