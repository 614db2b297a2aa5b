"""`armcal camera check`: the sharpness figure against the simulated blur, and the check's speed.

    .venv/bin/python benchmarks/camera_check.py [--seeds N] [--frames N]

1. Sharpness: the sim cell's camera at its start pose (about 300 mm from the board, the
   routine's working distance) rendered with Gaussian blur sigma 0.3 ... 3 px (noise 2 grey
   levels, vignetting 0.15), each with N noise seeds. Printed per blur: the edge width
   (interquartile mean of the 10-90 % widths, px), its spread over the seeds (standard
   deviation: the repeatability, i.e. the smallest change of focus the figure resolves) and
   the step to the next blur.
2. Speed of one check (detect + decode + PnP + sharpness + exposure + noise + verdict) per
   1920x1080 frame, CPU time of this thread, one OpenCV and one BLAS thread; and the frame
   rate of `--watch` on the simulated camera end to end (rendering included: that part is
   the simulated camera's, not the check's).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from armcal.calibration.vision.setup_check import check_frame  # noqa: E402
from armcal.drivers.cell import load_cell  # noqa: E402
from armcal.drivers.sim.render import render_view  # noqa: E402
from armcal.drivers.sim.world import SimulatedWorld  # noqa: E402

BLURS = (0.3, 0.45, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="noise seeds per blur (default 4)")
    ap.add_argument("--frames", type=int, default=20, help="frames timed for the speed (default 20)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    cell = load_cell("cells/sim-edv6007-ideal.yaml")   # its camera model fits the images
    world = SimulatedWorld.from_cell(cell)
    model = cell.require_camera().model
    layout = world.layout
    T = world.T_board_cam()
    print("Camera check benchmark: sim cell camera at its start pose "
          f"({-T[2, 3]:.0f} mm from the board), 1920x1080, noise 2, vignetting 0.15")
    print(f"  load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; opencv {cv2.__version__}")
    print(f"\n  {'blur sigma px':>13} {'edge width px':>14} {'sd over seeds':>14} {'step':>6}")
    means = []
    for blur in BLURS:
        w = [check_frame(render_view(layout, model, T, blur_px=blur, noise_sigma=2.0, vignetting=0.15,
                                     rng=np.random.default_rng(s)), layout, model)[0].edge_width_px
             for s in range(args.seeds)]
        means.append((np.mean(w), np.std(w)))
    for k, (blur, (m, sd)) in enumerate(zip(BLURS, means, strict=True)):
        step = means[k + 1][0] - m if k + 1 < len(means) else float("nan")
        print(f"  {blur:13.2f} {m:14.3f} {sd:14.3f} {step:6.2f}")
    monotonic = all(b[0] > a[0] for a, b in zip(means, means[1:], strict=False))
    print(f"  monotonic over {BLURS[0]}-{BLURS[-1]} px: {monotonic}; "
          f"largest sd over seeds {max(sd for _, sd in means):.3f} px")

    img = render_view(layout, model, T, blur_px=0.6, noise_sigma=2.0, vignetting=0.15,
                      rng=np.random.default_rng(0))
    check_frame(img, layout, model)                      # warm-up
    cpu, wall = [], []
    for _ in range(args.frames):
        c0, w0 = time.thread_time(), time.perf_counter()
        c, _ = check_frame(img, layout, model)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    print(f"\n  one check: {1e3 * np.median(cpu):.1f} ms CPU median ({1e3 * np.min(cpu):.1f} min), "
          f"{1e3 * np.median(wall):.1f} ms wall; {c.corners_decoded} corners; "
          f"{1 / np.median(cpu):.0f} checks/s on one core")

    from armcal.tools.routine.camera_check import open_check_camera, watch

    with open_check_camera(cell) as cam:
        n = min(args.frames, 10)
        t0 = time.perf_counter()
        watch(cam, layout, model, frames=n, out=lambda line: None)
        dt = time.perf_counter() - t0
    print(f"  --watch on the simulated camera, rendering included: {n / dt:.1f} frames/s "
          f"({1e3 * dt / n:.0f} ms per frame)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
