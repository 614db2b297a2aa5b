"""Speed of the joint estimate (`armcal solve`'s solver) on synthetic corners, no rendering.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/solve_speed.py [--views 150] [--corners 1500]

The simulated cell's geometry (docs/solve.md): true arm = nominal + N(0, 0.8 mm / 0.1 deg),
print scaled +0.15 % / -0.04 % with 0.35 / -0.2 mm bows and a 0.12 mm twist, the given camera
model off by fx, fy +0.3 %, cx +1.5 px, k1 -0.035 -> -0.033; corner noise 0.03 px, joint noise
0.001 deg, 0.2 % outliers of up to 8 px. Views on a 75 mm sphere 300 mm from the board,
tilted up to 25 deg and rolled up to 40 deg; each keeps its corners nearest the image centre.
Prints the CPU time of solve_joint (one process; pin one BLAS thread for one core) and the
figures it recovers.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=150)
    ap.add_argument("--corners", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()

    from armcal.calibration.joint.solve import solve_joint
    from armcal.calibration.joint.synthetic import (
        SyntheticTruth,
        design_joints,
        earlier_calibration,
        pose,
        synthetic_views,
    )
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import ROOT, load_robot, load_yaml

    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default")
    cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    rng = np.random.default_rng(a.seed)
    truth = SyntheticTruth.default(robot, rng, cam, layout)
    q = design_joints(truth, layout, a.views, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, joint_noise_deg=0.001,
                           outlier_fraction=0.002, max_corners=a.corners)
    given = earlier_calibration(cam)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    if a.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
    res = solve_joint(robot, given, layout, data, mount_guess=pose([35, 5, -45], [180, 0, 0]))
    cpu, wall = time.process_time() - t_cpu, time.perf_counter() - t_wall
    if a.profile:
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    print(f"views {data.n_views}, corners {len(data.view)} "
          f"({len(data.view) / data.n_views:.0f} per view), unknowns {res.model.n_total}")
    print(f"solve_joint: CPU {cpu:.2f} s, wall {wall:.2f} s "
          f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.1f})")
    iters = [p["iterations"] for p in res.solver["passes"]]
    print(f"passes {len(iters)}, iterations {iters}")
    print(f"RMS {res.rms_px:.4f} px, sigma {res.sigma_px:.4f} px, joint noise "
          f"{res.sigma_joint_deg:.5f} deg, outliers rejected {int((~res.inliers).sum())}")
    print(f"fx error {res.value('fx') - cam.camera_matrix[0, 0]:+.4f} px, "
          f"mount error {np.round(res.T_flange_cam[:3, 3] - truth.T_flange_cam[:3, 3], 3)} mm")


if __name__ == "__main__":
    main()
