"""Honest uncertainty: the joint estimate's predicted position error against the TRUE error.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/joint_uncertainty.py [--worlds 20]

Each world (seeded) draws every error source at random: the arm (N(0, 0.8 mm) on every d and
a, N(0, 0.1 deg) on every angle, except the last link's offsets, which define the flange), the
print (scale 0.05-0.5 % per axis with random sign, bows 0.1-0.5 mm, twist 0.05-0.2 mm), the
camera model handed to the solver (focal 0.1-0.5 %, principal point 1-3 px, k1 +-2-5 %),
corner noise 0.02-0.05 px, servo repeatability 0.0005-0.002 deg, 0.2 % outlier corners;
half the worlds have a measured print (sigma 0.3 mm), half an unmeasured one. 60 views on a
75 mm sphere at 300 mm, tilted up to 25 deg, rolled up to 40 deg, 600 corners each (synthetic
corners through OpenCV's projectPoints, no rendering). TRUE error: mean flange position error
of the estimate against the true arm on 200 fresh configurations of the same kind of design,
after the best rigid alignment (the base frame is a gauge). Printed per world and summarised:
median predicted/true ratio (target 0.67-1.5), share of worlds whose true error lies inside
the predicted p95 (target >= 90 %).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def aligned_mean_error(p_model, p_true) -> float:
    from scipy.spatial.transform import Rotation

    a, b = p_model - p_model.mean(0), p_true - p_true.mean(0)
    R = Rotation.align_vectors(b, a)[0].as_matrix()
    return float(np.linalg.norm(a @ R.T - b, axis=1).mean())


def world(seed: int, robot, layout, cam):
    from armcal.calibration.joint.solve import JointPriors
    from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, synthetic_views
    from armcal.calibration.vision.camera_model import CameraModel

    rng = np.random.default_rng(1000 + seed)
    sign = lambda: rng.choice([-1.0, 1.0])                               # noqa: E731
    geometry = (sign() * rng.uniform(5e-4, 5e-3), sign() * rng.uniform(5e-4, 5e-3),
                sign() * rng.uniform(0.1, 0.5), sign() * rng.uniform(0.1, 0.5),
                sign() * rng.uniform(0.05, 0.2))
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=geometry)
    noise_px = rng.uniform(0.02, 0.05)
    joint_noise = rng.uniform(0.0005, 0.002)
    q = design_joints(truth, layout, 60, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=noise_px, joint_noise_deg=joint_noise,
                           outlier_fraction=0.002, max_corners=600)
    K = cam.camera_matrix.copy()
    K[0, 0] *= 1 + sign() * rng.uniform(0.001, 0.005)
    K[1, 1] = K[0, 0] * (1 + rng.normal(0, 2e-4))
    K[0, 2] += sign() * rng.uniform(1, 3)
    K[1, 2] += sign() * rng.uniform(1, 3)
    D = cam.dist_coeffs.copy()
    D[0] *= 1 + sign() * rng.uniform(0.02, 0.05)
    given = CameraModel(cam.image_size, K, D, "given")
    measured = seed % 2 == 0
    if measured:
        w, h = layout.size_mm
        m = (w * (1 + geometry[0]) + rng.normal(0, 0.3), h * (1 + geometry[1]) + rng.normal(0, 0.3))
        priors = JointPriors.from_measurement(layout, m, 0.3)
    else:
        priors = JointPriors()
    fresh = design_joints(truth, layout, 200, np.random.default_rng(5000 + seed))
    return truth, data, given, priors, fresh, measured, noise_px, joint_noise


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", type=int, default=20)
    a = ap.parse_args()
    from armcal.calibration.joint.solve import solve_joint
    from armcal.calibration.joint.synthetic import pose
    from armcal.calibration.kinematics import fk
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import ROOT, load_robot, load_yaml

    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default")
    cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    print("| world | print | noise px | joint deg | nominal mm | TRUE mm | predicted mean mm | "
          "predicted p95 mm | ratio | inside p95 | scale share | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios, inside = [], []
    for s in range(a.worlds):
        truth, data, given, priors, fresh, measured, npx, nq = world(s, robot, layout, cam)
        t = time.process_time()
        res = solve_joint(robot, given, layout, data, mount_guess=pose([35, 5, -45], [180, 0, 0]),
                          priors=priors)
        cpu = time.process_time() - t
        _, pt = fk(truth.robot.params, fresh)
        true = aligned_mean_error(fk(res.robot.params, fresh)[1], pt)
        nominal = aligned_mean_error(fk(robot.params, fresh)[1], pt)
        pred = res.predicted
        ratios.append(pred["mean_mm"] / true)
        inside.append(true <= pred["p95_mm"])
        print(f"| {s} | {'measured' if measured else 'office'} | {npx:.3f} | {nq:.4f} | "
              f"{nominal:.4f} | {true:.4f} | {pred['mean_mm']:.4f} | {pred['p95_mm']:.4f} | "
              f"{ratios[-1]:.2f} | {'yes' if inside[-1] else 'NO'} | "
              f"{res.scale_budget['share_of_mean_square_error'] * 100:.0f} % | {cpu:.1f} |",
              flush=True)
    print(f"\nmedian predicted/true {np.median(ratios):.2f} (target 0.67-1.5); true inside "
          f"predicted p95 in {np.mean(inside) * 100:.0f} % of {len(inside)} worlds (target >= 90 %)")


if __name__ == "__main__":
    main()
