"""A fitted gravity compliance travels with the identified model: file, FK, IK, truth, URDF.

Before, ``routine.joint.compliance: true`` fitted joint 2/3 sag terms and then dropped them:
corrected.yaml, the truth score and `armcal compensate` used the fitted geometry as if the arm
were rigid, which is a model the fit never made (worse than not fitting the terms at all).
"""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.ik import solve_ik
from armcal.calibration.jacobians import params_to_vector
from armcal.calibration.joint.solve import JointPriors, solve_joint
from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, synthetic_views
from armcal.calibration.kinematics import fk, fk_matrix, fk_robot, gravity_levers_m
from armcal.calibration.poses import transform_from_rotvec_deg as pose
from armcal.calibration.robot_model import RobotModel
from armcal.calibration.urdf import robot_to_urdf
from armcal.cell_config import ROOT, load_robot
from armcal.cell_config.errors import ConfigError

SAG_DEG_PER_M = (0.03, 0.02)


@pytest.fixture(scope="module")
def robot():
    return load_robot(ROOT / "robots" / "edv6007.yaml")


def _compliant(robot, deg_per_m=SAG_DEG_PER_M):
    c = np.zeros(robot.n_joints)
    c[[1, 2]] = np.deg2rad(deg_per_m)
    return robot.with_compliance(c)


def test_effective_joints_add_the_sag_of_joints_2_and_3_only(robot):
    rc = _compliant(robot)
    q = np.deg2rad([[0, 30, -20, 0, 40, 0], [10, -20, 30, 5, 5, 5]])
    dq = rc.effective_joints(q) - q
    lever = gravity_levers_m(robot.params, q)
    np.testing.assert_allclose(dq[:, [1, 2]], np.deg2rad(SAG_DEG_PER_M) * lever, rtol=1e-12)
    assert not dq[:, [0, 3, 4, 5]].any()
    assert np.array_equal(robot.effective_joints(q), q)          # a rigid arm: the readings
    # fk_robot applies it: the flange moves by the sag (tenths of a mm at this size)
    shift = np.linalg.norm(fk_robot(rc, q)[1] - fk_robot(robot, q)[1], axis=1)
    assert np.all(shift > 0.05)


def test_the_robot_file_carries_compliance_and_refuses_what_is_not_sag(robot):
    rc = _compliant(robot)
    d = rc.to_dict()
    assert d["compliance"] == {"joint2": 0.03, "joint3": 0.02}
    back = RobotModel.from_dict(d, "corrected.yaml")
    np.testing.assert_allclose(back.compliance_rad_per_m, rc.compliance_rad_per_m)
    assert "compliance" not in robot.to_dict()                   # rigid files stay as they were
    for bad, text in (({"joint2": 11.0}, "compliance.joint2"), ({"joint4": 0.01}, "joint4")):
        with pytest.raises(ConfigError, match=text):
            RobotModel.from_dict({**d, "compliance": bad}, "corrected.yaml")
    with pytest.raises(ValueError, match="joints \\[2, 3\\] only"):
        robot.with_compliance(np.deg2rad([0.01, 0, 0, 0, 0, 0]))


def test_ik_inverts_the_compliant_model(robot):
    rc = _compliant(robot)
    q = np.deg2rad([[0, 30, -20, 0, 40, 0], [10, -20, 30, 5, 5, 5]])
    R, p = fk_robot(rc, q)
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, p
    q_ik = solve_ik(rc, T, q + 0.01)
    np.testing.assert_allclose(fk_robot(rc, q_ik)[1], p, atol=1e-6)
    # the rigid model's answer is off by the sag: compliance changed what IK returns
    assert np.abs(solve_ik(robot, T, q + 0.01) - q_ik).max() > np.deg2rad(0.005)


def test_urdf_says_the_compliance_is_not_in_it(robot):
    assert "gravity compliance" in robot_to_urdf(_compliant(robot))
    assert "compliance" not in robot_to_urdf(robot)


def test_the_identified_model_predicts_what_the_fit_modelled(robot, layout, camera):
    """solve_joint with compliance: the returned robot reproduces the fitted camera poses and
    the TRUE flange at fresh joints; the same geometry used rigid does not."""
    cam = camera
    rng = np.random.default_rng(11)
    truth = SyntheticTruth.default(robot, rng, cam, layout, compliance_deg_per_m=(0.06, 0.04))
    q = design_joints(truth, layout, 40, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, max_corners=200)
    w, h = layout.size_mm
    measured = (w * (1 + truth.geometry[0]), h * (1 + truth.geometry[1]))     # the print's scale known
    res = solve_joint(robot, cam, layout, data, mount_guess=pose([35, 5, -45], [180, 0, 0]),
                      priors=JointPriors.from_measurement(layout, measured, 0.01), compliance=True)
    c = res.robot.compliance_rad_per_m
    assert c is not None
    np.testing.assert_allclose(np.rad2deg(c[[1, 2]]), [0.06, 0.04], atol=0.01)
    # the camera at every fitted view, from the exported model, equals the fit's own chain
    m, x = res.model, res.x
    T_fit = fk_matrix(m.params(x), m.joints(np.r_[x, np.zeros(m.n_total - m.n)]))
    T_exported = fk_matrix(res.robot.params, res.robot.effective_joints(data.q))
    assert np.abs(T_exported[:, :3, 3] - T_fit[:, :3, 3]).max() < 2e-3    # mm (lever on fitted vs nominal arm)
    # TRUE flange at fresh readings: the exported (compliant) model against the rigid use of it
    fresh = design_joints(truth, layout, 60, np.random.default_rng(5))
    p_true = fk(truth.robot.params, truth.link_angles(fresh))[1]

    def aligned(p):
        from armcal.calibration.truth_score import truth_score

        return truth_score(p, p_true)["mean_mm"]

    e_compliant = aligned(fk(res.robot.params, res.robot.effective_joints(fresh))[1])
    e_rigid_use = aligned(fk(res.robot.params, fresh)[1])
    assert e_compliant < 0.02 and e_compliant < 0.5 * e_rigid_use, (e_compliant, e_rigid_use)


def test_the_shoulder_alone_is_fitted_and_carried(robot, layout, camera, joint_model_derivatives_hold):
    """compliance=(2,): one term (joint 2's), its Jacobian column right, recovered from views
    of an arm whose elbow is rigid, and the exported model carries joint 2's sag alone."""
    from armcal.calibration.joint.model import JointModel

    rng = np.random.default_rng(12)
    truth = SyntheticTruth.default(robot, rng, camera, layout, compliance_deg_per_m=(0.05, 0.0))
    q = design_joints(truth, layout, 40, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, max_corners=200)
    w, h = layout.size_mm
    measured = (w * (1 + truth.geometry[0]), h * (1 + truth.geometry[1]))
    res = solve_joint(robot, camera, layout, data, mount_guess=pose([35, 5, -45], [180, 0, 0]),
                      priors=JointPriors.from_measurement(layout, measured, 0.01), compliance=(2,))
    assert [n for n in res.model.names if n.startswith("compliance")] == ["compliance_j2"]
    assert list(res.to_dict()["compliance"]) == ["joint2"]
    c = np.rad2deg(res.robot.compliance_rad_per_m)
    se = res.to_dict()["compliance"]["joint2"]["std_error"]
    assert se < 0.01 and abs(c[1] - 0.05) < 3 * se and c[2] == 0.0, (c, se)
    # the elbow's term alone: its column (the second torque proxy) against finite differences
    small = synthetic_views(truth, layout, q[:6], rng, max_corners=25)
    m = JointModel(robot, np.arange(25), 5, 0.0, layout.square_mm, layout.size_mm, small,
                   truth.T_flange_cam[:3, :3], truth.T_base_board[:3, :3], compliance=(3,))
    assert m.compliance_joints == (2,) and m.tau.shape == (6, 1)
    np.testing.assert_allclose(m.tau[:, 0], gravity_levers_m(robot.params, small.q)[:, 1])
    x = np.zeros(m.n_total)
    x[m.s_mdh] = params_to_vector(truth.robot.params, robot.has_beta)
    x[m.s_mount_t], x[m.s_mount_w] = truth.T_flange_cam[:3, 3], [0.01, -0.02, 0.03]
    x[m.s_board_t], x[m.s_board_w] = truth.T_base_board[:3, 3], [0.02, 0.01, -0.01]
    K = camera.camera_matrix
    x[m.s_intr] = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], -0.03, 0.004, 0.0003, -0.0002, 0.001]
    x[m.s_comp] = np.deg2rad([0.02])
    joint_model_derivatives_hold(m, x, rng)
    with pytest.raises(ValueError, match="joints \\[2, 3\\] only"):
        JointModel(robot, np.arange(25), 5, 0.0, layout.square_mm, layout.size_mm, small,
                   truth.T_flange_cam[:3, :3], truth.T_base_board[:3, :3], compliance=(4,))


# --- the joint readings' step in the predicted error ---------------------------------------


def test_the_reading_step_is_found_in_the_readings():
    from armcal.calibration.joint.solve import joint_reading_step_rad

    rng = np.random.default_rng(0)
    q = rng.uniform(-170, 170, (30, 6))
    for decimals, step in ((2, 0.01), (3, 0.001), (4, 0.0001)):
        assert np.rad2deg(joint_reading_step_rad(np.deg2rad(np.round(q, decimals)))) == pytest.approx(step)
    assert joint_reading_step_rad(np.deg2rad(q)) == 0.0                  # floating-point readings
    # the routine: step 0's views carry commanded (floating-point) joints, the others read ones
    mixed = np.deg2rad(np.r_[q[:10], np.round(q[10:], 3)])
    assert np.rad2deg(joint_reading_step_rad(mixed)) == pytest.approx(0.001)
    assert joint_reading_step_rad(np.deg2rad(np.r_[q[:20], np.round(q[20:], 3)])) == 0.0


def test_the_prediction_holds_the_error_of_readings_in_millidegrees(robot, layout, camera):
    """Readings rounded to 0.001 deg (armcal's Modbus map): the flange error they cause at every
    pose is part of what a check against the arm measures, so the prediction must hold it."""
    from armcal.calibration.joint.model import CornerData
    from armcal.calibration.truth_score import truth_score

    cam = camera
    rng = np.random.default_rng(3)
    truth = SyntheticTruth.default(robot, rng, cam, layout)
    q_link = design_joints(truth, layout, 40, rng)
    data = synthetic_views(truth, layout, q_link, rng, noise_px=0.03, max_corners=200)
    w, h = layout.size_mm
    priors = JointPriors.from_measurement(layout, (w * (1 + truth.geometry[0]), h * (1 + truth.geometry[1])), 0.01)
    mount = pose([35, 5, -45], [180, 0, 0])
    floating = solve_joint(robot, cam, layout, data, mount_guess=mount, priors=priors)
    rounded = CornerData(np.deg2rad(np.round(np.rad2deg(data.q), 3)), data.view, data.ij, data.pixels)
    res = solve_joint(robot, cam, layout, rounded, mount_guess=mount, priors=priors)
    assert floating.predicted["joint_reading_step_deg"] == 0.0
    assert res.predicted["joint_reading_step_deg"] == pytest.approx(0.001)
    # TRUE error of the fit at fresh link angles read in millidegrees
    fresh = design_joints(truth, layout, 200, np.random.default_rng(8))
    p_true = fk(truth.robot.params, fresh)[1]
    read = np.deg2rad(np.round(np.rad2deg(fresh), 3))
    measured = truth_score(fk(res.robot.params, read)[1], p_true)["mean_mm"]
    assert res.predicted["mean_mm"] > 1.5 * floating.predicted["mean_mm"]    # the step is most of it here
    assert 0.67 < measured / res.predicted["mean_mm"] < 1.5, (measured, res.predicted["mean_mm"])
