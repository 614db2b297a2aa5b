"""TRUE accuracy of the joint estimate on the realistic simulated world, source by source.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/joint_accuracy.py [--cell cells/sim-edv6007.yaml]

Needs the realistic simulator (drivers/sim/world.py's ``SimulatedWorld.sample`` and
``board_corners``, calibration/truth_score.py, docs/simulation.md). Corner level, no rendering:
the views are planned as the routine plans its sphere (a varied 94-view sphere of 75 mm at 300
mm, nominal IK of the planned camera poses), the simulated controller's ``sample`` gives the
link-side truth (repeatability, backlash, gravity compliance, encoder, warm arm) and the
reported joints for each, the true print's corners are projected through the TRUE camera
(``render_camera``) with 0.03 px of corner noise; the solver gets the cell's (off) camera
model, the nominal arm and the reported joints. So the image-level sources (JPEG, exposure,
blur: what the detector sees) are not in these figures; the routine's run is (docs/solve.md).

"floor": the TRUE geometry itself scored the same way from the reported joints: what no
calibration of the geometry removes (the arm's scatter at each fresh pose, the compliance and
encoder effects it does not model).

Ablation: the world with no source but the arm's geometry ("ideal"), each source alone, and
all together; the joint estimate with an unmeasured print and with the print measured
(sigma 0.3 mm). TRUE error: simulated_truth's definition (200 fresh configurations uniform in
the joint box of the fitted views, the flange position from the reported joints against the
true flange, best rigid alignment), with a point fixed in the flange free as well (the last
link's fixed part and the camera mount are one transform no camera data splits).
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

SOURCES = ("print", "camera_error", "arm.repeatability_deg", "arm.backlash_deg",
           "arm.gravity_compliance_deg", "arm.encoder_resolution_deg", "arm.thermal",
           "joint_noise_deg")


def strip(cell: dict, keep: set[str]) -> dict:
    """The cell with every error source not in ``keep`` removed (geometry always stays)."""
    c = copy.deepcopy(cell)
    sim = c["simulation"]
    for key in ("print", "camera_error", "joint_noise_deg"):
        if key not in keep:
            sim.pop(key, None)
    arm = sim.get("arm", {})
    for key in list(arm):
        if f"arm.{key}" not in keep:
            arm.pop(key)
    return c


def corners(world, layout, q_cmd, rng, noise_px=0.03, approach=None):
    """Corner pixels of the views at ``q_cmd`` through the TRUE camera; ``approach`` as
    SimulatedWorld.sample's (None: every joint from a random direction, 1.0: all from below as
    the routine's measurement moves)."""
    from armcal.calibration.joint.model import CornerData

    s = world.sample(q_cmd, rng=rng, approach=approach)
    ids, P = world.board_corners()
    cam = world.render_camera
    i, j = layout.inner_corner_ij(ids)
    views, ij, px = [], [], []
    w, h = cam.image_size
    for v, T in enumerate(s.T_board_cam):
        Tc = np.linalg.inv(T)
        Pc = P @ Tc[:3, :3].T + Tc[:3, 3]
        ok = (Pc[:, 2] > 50) & (np.hypot(Pc[:, 0], Pc[:, 1]) / np.maximum(Pc[:, 2], 1e-9) < 2.2)
        uv = cam.project(T, P[ok])
        inside = (uv[:, 0] >= 5) & (uv[:, 0] <= w - 6) & (uv[:, 1] >= 5) & (uv[:, 1] <= h - 6)
        sel = np.flatnonzero(ok)[inside]
        views.append(np.full(len(sel), v))
        ij.append(np.stack([i[sel], j[sel]], axis=1))
        px.append(uv[inside] + noise_px * rng.normal(size=(len(sel), 2)))
    return CornerData(s.q_reported_rad, np.concatenate(views), np.concatenate(ij),
                      np.concatenate(px))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cell", default="cells/sim-edv6007.yaml")
    ap.add_argument("--views", type=int, default=94)
    ap.add_argument("--only", nargs="*", help="run only these worlds (ideal, all, a source name)")
    ap.add_argument("--compliance", action="store_true",
                    help="also the measured-print estimate with the joint 2/3 compliance terms")
    a = ap.parse_args()
    from armcal.calibration import pose_design as design
    from armcal.calibration.ik import solve_ik
    from armcal.calibration.joint.solve import JointPriors, solve_joint
    from armcal.calibration.kinematics import fk
    from armcal.calibration.truth_score import sample_joint_box, truth_score, truth_score_any_flange_point
    from armcal.drivers.cell import parse_cell, read_cell_data
    from armcal.drivers.sim.world import SimulatedWorld

    cell0, source = read_cell_data(a.cell)
    settings = parse_cell(cell0, source).require_routine()
    configs = [("ideal", set())] + [(k, {k}) for k in SOURCES] + [("all", set(SOURCES))]
    print("| world | print | nominal mm | floor mm | joint mm | joint, any flange point mm | predicted mean / "
          "p95 mm | with arm scatter mm | RMS px | fx err px | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, keep in configs:
        if a.only and name not in a.only:
            continue
        cell = strip(cell0, keep)
        world = SimulatedWorld.from_cell(parse_cell(cell, source))
        layout = world.layout
        rng = np.random.default_rng(7)
        w, h = layout.size_mm
        aim = np.array([w / 2, h / 2, 0.0])
        Tc = design.centre_pose(aim, 300.0)
        T_bc = design.sphere_camera_poses(Tc, a.views, 75.0, "varied", aim_board_mm=aim, seed=3)
        targets = world.T_base_board @ T_bc @ np.linalg.inv(world.T_flange_cam)
        seed_q = solve_ik(world.robot, world.T_base_board @ Tc @ np.linalg.inv(world.T_flange_cam),
                          np.deg2rad([0, 0, 0, 0, -30, 0]))
        q_cmd = solve_ik(world.robot, targets, np.broadcast_to(seed_q, (a.views, 6)).copy())
        data = corners(world, layout, q_cmd, rng)
        q_fresh = sample_joint_box(q_cmd, np.random.default_rng(23), 200, limits=world.robot.limits)
        fresh = world.sample(q_fresh, rng=np.random.default_rng(24))
        p_true = fresh.T_base_flange[:, :3, 3]
        R_n, p_n = fk(world.robot.params, fresh.q_reported_rad)
        nominal = truth_score_any_flange_point(p_n, R_n, p_true)["mean_mm"]
        # the floor: the TRUE geometry from the reported joints (what no calibration removes:
        # the arm's scatter at each fresh pose, unmodelled compliance, encoder, warm-up)
        R_t, p_t = fk(world.true_params(thermal_fraction=1.0), fresh.q_reported_rad)
        floor = truth_score_any_flange_point(p_t, R_t, p_true)["mean_mm"]
        shape = world.print_shape
        measured = JointPriors.from_measurement(layout, _measured(shape, layout, rng), 0.3)
        variants = [("office", JointPriors(), False), ("measured", measured, False)]
        if a.compliance:
            variants.append(("measured + compliance", measured, True))
        for label, priors, compliance in variants:
            t = time.process_time()
            res = solve_joint(world.robot, world.given_camera or world.render_camera, layout, data,
                              mount_guess=settings.mount_guess_T_flange_cam, priors=priors,
                              compliance=compliance)
            cpu = time.process_time() - t
            R, p = fk(res.robot.params, res.robot.effective_joints(fresh.q_reported_rad))
            flange = truth_score(p, p_true)["mean_mm"]
            anyp = truth_score_any_flange_point(p, R, p_true)["mean_mm"]
            fx_err = res.value("fx") - world.render_camera.fx
            print(f"| {name} | {label} | {nominal:.4f} | {floor:.4f} | {flange:.4f} | {anyp:.4f} | "
                  f"{res.predicted['mean_mm']:.4f} / {res.predicted['p95_mm']:.4f} | "
                  f"{res.predicted.get('mean_mm_with_arm_scatter', float('nan')):.4f} / "
                  f"{res.predicted.get('p95_mm_with_arm_scatter', float('nan')):.4f} | "
                  f"{res.rms_px:.4f} | {fx_err:+.3f} | {cpu:.1f} |", flush=True)


def _measured(shape, layout, rng):
    """The squares area as a steel rule (0.3 mm sigma) reads it on the true print."""
    w, h = layout.size_mm
    sx = sy = 0.0
    if shape is not None:
        s = shape.summary()
        sx, sy = s.get("scale_x_pct", 0.0) / 100, s.get("scale_y_pct", 0.0) / 100
    return (w * (1 + sx) + rng.normal(0, 0.3), h * (1 + sy) + rng.normal(0, 0.3))


if __name__ == "__main__":
    main()
