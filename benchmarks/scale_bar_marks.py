"""A loose scale bar's marks: how fast and how exactly they are found, and what drawing the bar costs.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/scale_bar_marks.py [--views 12] [--seed 21]

On the shipped `sim-edv6007-scale-bar.yaml` world: views looking at points near the board's
middle from 300 mm, tilted up to 25 deg (as the sphere's), each rendered with the bar (1080p,
blur 0.6 px, vignetting, noise 2 grey levels, JPEG 90). Prints, per view and in all:

- the wall time of `detect_marks` on the frame (ArUco detection, the crosses' refinement),
  and of the board's `measure_pose` on it, for scale;
- each mark's error against the exact projection of its TRUE point (px);
- the render time of the scene with the bar and without it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    from armcal.calibration.vision.marks import detect_marks
    from armcal.calibration.vision.pose import measure_pose
    from armcal.drivers.sim.render import orbit_view, render_scene, sensor_image
    from armcal.drivers.sim.world import SimulatedWorld

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--seed", type=int, default=21)
    args = ap.parse_args(argv)
    world = SimulatedWorld.from_cell_file(ROOT / "cell_config" / "cells" / "sim-edv6007-scale-bar.yaml")
    cam, layout, bar = world.render_camera, world.layout, world.scale_bar
    geometry = bar.mark
    rng = np.random.default_rng(args.seed)
    W, H = layout.size_mm
    print(f"# scale bar marks on sim-edv6007-scale-bar.yaml, {args.views} views, seed {args.seed}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("| view | render with the bar s | without s | detect_marks s | measure_pose s | marks found | error px |")
    print("|---|---|---|---|---|---|---|")
    errors, t_marks, t_pose, t_with, t_without = [], [], [], [], []
    render_scene(layout, cam, orbit_view((W / 2, H / 2, 0), 300.0), print_shape=world.print_shape)  # tables
    for k in range(args.views):
        T = orbit_view((W / 2 + rng.uniform(-75, 75), H / 2 + rng.uniform(-75, 75), 0.0), 300.0,
                       rng.uniform(0, 25), rng.uniform(0, 360), rng.uniform(-30, 30))
        t0 = time.perf_counter()
        scene = render_scene(layout, cam, T, blur_px=0.6, vignetting=0.15, print_shape=world.print_shape, bar=bar)
        t1 = time.perf_counter()
        render_scene(layout, cam, T, blur_px=0.6, vignetting=0.15, print_shape=world.print_shape)
        t2 = time.perf_counter()
        img = sensor_image(scene, noise_sigma=2.0, rng=np.random.default_rng(k))
        img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_GRAYSCALE)
        t3 = time.perf_counter()
        found = detect_marks(img, bar.ids, geometry)
        t4 = time.perf_counter()
        measure_pose(img, layout, cam)
        t5 = time.perf_counter()
        Tc = np.linalg.inv(T)
        uv, _ = cv2.projectPoints(bar.mark_points_board(), cv2.Rodrigues(Tc[:3, :3])[0], Tc[:3, 3],
                                  cam.camera_matrix, cam.dist_coeffs)
        truth = uv.reshape(-1, 2)
        e = [float(np.linalg.norm(found[i] - truth[m])) for m, i in enumerate(bar.ids) if i in found]
        errors += e
        t_with.append(t1 - t0)
        t_without.append(t2 - t1)
        t_marks.append(t4 - t3)
        t_pose.append(t5 - t4)
        print(f"| {k} | {t1 - t0:.3f} | {t2 - t1:.3f} | {t4 - t3:.3f} | {t5 - t4:.3f} | {len(found)} of 2 | "
              f"{', '.join(f'{v:.4f}' for v in e)} |")
    print(f"\nmarks found: {len(errors)} of {2 * args.views}; error RMS {np.sqrt(np.mean(np.square(errors))):.4f} px, "
          f"max {max(errors):.4f} px")
    print(f"median wall s: detect_marks {np.median(t_marks):.3f}, measure_pose {np.median(t_pose):.3f}, "
          f"render with the bar {np.median(t_with):.3f}, without {np.median(t_without):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
