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
    ap.add_argument("--realistic", action="store_true",
                    help="worlds of the realistic simulator instead (needs drivers/sim/world.py's "
                         "sample and board_corners)")
    ap.add_argument("--cell", default="cells/sim-edv6007.yaml")
    ap.add_argument("--approach", choices=("random", "below"), default="random",
                    help="--realistic: views and fresh poses from random directions per joint, scored "
                         "against the prediction with the arm's scatter (default), or every joint "
                         "arriving from below as the routine moves, scored at the mean position (ISO "
                         "9283 pose accuracy) against the prediction without it")
    a = ap.parse_args()
    if a.realistic:
        realistic(a.worlds, a.cell, a.approach)
        return
    from armcal.calibration.joint.solve import solve_joint
    from armcal.calibration.kinematics import fk
    from armcal.calibration.poses import transform_from_rotvec_deg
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
        res = solve_joint(robot, given, layout, data, mount_guess=transform_from_rotvec_deg([35, 5, -45], [180, 0, 0]),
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




def realistic(worlds: int, cell_name: str, approach: str = "random") -> None:
    """--realistic: the same comparison on the realistic simulator's worlds (docs/simulation.md).

    Each world is the shipped realistic cell with its seed changed and every source drawn from
    a range (print scale 0.05-0.5 %, bows and twist 0.1-0.5 mm, camera focal 0.1-0.5 %,
    principal point 1-3 px, k1 2-5 %, repeatability 0.0005-0.002 deg, backlash 0.002-0.01 deg,
    compliance 0.005-0.03 deg; signs by seed), corners as in benchmarks/joint_accuracy.py (no
    rendering), the print measured with 0.3 mm sigma in even worlds. TRUE error with a free
    flange point, against the prediction that includes the arm's own scatter at fresh poses.
    approach "below": every view and fresh pose approached from below in every joint (the
    routine's ``approach_deg``), the truth the arm's mean position there, against the
    prediction of the model's own error (no arm scatter).
    """
    import copy

    from joint_accuracy import _measured, corners

    from armcal.calibration import pose_design as design
    from armcal.calibration.ik import solve_ik
    from armcal.calibration.joint.solve import JointPriors, solve_joint
    from armcal.calibration.kinematics import fk
    from armcal.calibration.truth_score import sample_joint_box, truth_score_any_flange_point
    from armcal.drivers.cell import parse_cell, read_cell_data
    from armcal.drivers.sim.world import SimulatedWorld

    cell0, source = read_cell_data(cell_name)
    settings = parse_cell(cell0, source).require_routine()
    what = "approached from below, mean position" if approach == "below" else "with arm scatter"
    print(f"| world | print | floor mm | TRUE mm | predicted mean / p95 ({what}) mm | ratio | inside p95 |")
    print("|---|---|---|---|---|---|---|")
    ratios, inside = [], []
    for s in range(worlds):
        r = np.random.default_rng(3000 + s)
        sgn = lambda r=r: float(r.choice([-1.0, 1.0]))                        # noqa: E731
        cell = copy.deepcopy(cell0)
        # the solver is handed the nominal intrinsics file (the truth is it off by camera_error)
        cell["camera"]["model"] = cell["camera"]["simulated_model"]
        sim = cell["simulation"]
        sim["seed"] = 1000 + s
        sim["print"] = {"scale_x_pct": sgn() * r.uniform(0.05, 0.5), "scale_y_pct": sgn() * r.uniform(0.05, 0.5),
                        "bow_x_mm": sgn() * r.uniform(0.1, 0.5), "bow_y_mm": sgn() * r.uniform(0.1, 0.5),
                        "twist_mm": sgn() * r.uniform(0.1, 0.5)}
        sim["camera_error"] = {"fx_pct": sgn() * r.uniform(0.1, 0.5), "fy_pct": sgn() * r.uniform(0.1, 0.5),
                               "cx_px": sgn() * r.uniform(1, 3), "cy_px": sgn() * r.uniform(1, 3),
                               "k1_pct": sgn() * r.uniform(2, 5)}
        sim["arm"] = {"repeatability_deg": r.uniform(0.0005, 0.002), "backlash_deg": r.uniform(0.002, 0.01),
                      "gravity_compliance_deg": {"joint2": r.uniform(0.005, 0.03), "joint3": r.uniform(0.005, 0.03)},
                      "encoder_resolution_deg": 0.0001}
        world = SimulatedWorld.from_cell(parse_cell(cell, source))
        layout = world.layout
        rng = np.random.default_rng(7 + s)
        w, h = layout.size_mm
        aim = np.array([w / 2, h / 2, 0.0])
        Tc = design.centre_pose(aim, 300.0)
        T_bc = design.sphere_camera_poses(Tc, 60, 75.0, "varied", aim_board_mm=aim, seed=s)
        targets = world.T_base_board @ T_bc @ np.linalg.inv(world.T_flange_cam)
        seed_q = solve_ik(world.robot, world.T_base_board @ Tc @ np.linalg.inv(world.T_flange_cam),
                          np.deg2rad([0, 0, 0, 0, -30, 0]))
        q_cmd = solve_ik(world.robot, targets, np.broadcast_to(seed_q, (60, 6)).copy())
        below = approach == "below"
        data = corners(world, layout, q_cmd, rng, approach=1.0 if below else None)
        measured = s % 2 == 0
        priors = (JointPriors.from_measurement(layout, _measured(world.print_shape, layout, rng), 0.3)
                  if measured else JointPriors())
        res = solve_joint(world.robot, world.given_camera, layout, data,
                          mount_guess=settings.mount_guess_T_flange_cam, priors=priors)
        q_fresh = sample_joint_box(q_cmd, np.random.default_rng(23 + s), 200, limits=world.robot.limits)
        fresh = (world.sample(q_fresh, rng=np.random.default_rng(24 + s), approach=1.0, scatter=False) if below
                 else world.sample(q_fresh, rng=np.random.default_rng(24 + s)))
        p_true = fresh.T_base_flange[:, :3, 3]
        R, p = fk(res.robot.params, fresh.q_reported_rad)
        true = truth_score_any_flange_point(p, R, p_true)["mean_mm"]
        R_t, p_t = fk(world.true_params(thermal_fraction=1.0), fresh.q_reported_rad)
        floor = truth_score_any_flange_point(p_t, R_t, p_true)["mean_mm"]
        suffix = "" if below else "_with_arm_scatter"
        pm, pp = res.predicted[f"mean_mm{suffix}"], res.predicted[f"p95_mm{suffix}"]
        ratios.append(pm / true)
        inside.append(true <= pp)
        print(f"| {s} | {'measured' if measured else 'office'} | {floor:.4f} | {true:.4f} | {pm:.4f} / {pp:.4f} | "
              f"{ratios[-1]:.2f} | {'yes' if inside[-1] else 'NO'} |", flush=True)
    print(f"\nmedian predicted/true {np.median(ratios):.2f} (target 0.67-1.5); true inside "
          f"predicted p95 in {np.mean(inside) * 100:.0f} % of {len(inside)} worlds (target >= 90 %)")


if __name__ == "__main__":
    main()
