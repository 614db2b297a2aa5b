"""The joint estimate from pixels: Jacobians, gauge, recovery of known parameters."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.jacobians import params_to_vector
from armcal.calibration.joint.model import JointModel
from armcal.calibration.joint.solve import JointPriors, gauge_free, solve_joint
from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, earlier_calibration, synthetic_views
from armcal.calibration.kinematics import fk, fk_matrix
from armcal.calibration.poses import transform_from_rotvec_deg
from armcal.calibration.vision.camera_model import CameraModel


def _given_camera(cam):
    """The camera model as an earlier casual calibration leaves it (k1 -0.035 -> -0.033)."""
    return earlier_calibration(cam)


def _aligned_errors(p_model, p_true):
    """Per-point |p_model - p_true| after the best rigid alignment (Kabsch)."""
    from scipy.spatial.transform import Rotation

    a, b = p_model - p_model.mean(0), p_true - p_true.mean(0)
    R = Rotation.align_vectors(b, a)[0].as_matrix()
    return np.linalg.norm(a @ R.T - b, axis=1)


def test_every_jacobian_block_matches_finite_differences(edv6007, layout, camera, joint_model_derivatives_hold):
    rng = np.random.default_rng(1)
    truth = SyntheticTruth.default(edv6007, rng, camera, layout, compliance_deg_per_m=(0.02, 0.01))
    q = design_joints(truth, layout, 6, rng)
    data = synthetic_views(truth, layout, q, rng, max_corners=25)
    m = JointModel(edv6007, np.arange(25), 5, 0.0, layout.square_mm, layout.size_mm, data,
                   truth.T_flange_cam[:3, :3], truth.T_base_board[:3, :3], compliance=True,
                   view_noise=True)
    x = np.zeros(m.n_total)
    x[m.s_mdh] = params_to_vector(truth.robot.params, edv6007.has_beta)
    x[m.s_mount_t] = truth.T_flange_cam[:3, 3]
    x[m.s_mount_w] = [0.01, -0.02, 0.03]             # away from the reference: J_r matters
    x[m.s_board_t] = truth.T_base_board[:3, 3]
    x[m.s_board_w] = [0.02, 0.01, -0.01]
    K = camera.camera_matrix
    x[m.s_intr] = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], -0.03, 0.004, 0.0003, -0.0002, 0.001]
    x[m.s_geom] = [0.002, -0.001, 0.4, -0.3, 0.2]
    x[m.s_comp] = np.deg2rad([0.02, -0.01])
    x[m.n:] = 1e-4 * rng.normal(size=m.n_total - m.n)
    joint_model_derivatives_hold(m, x, rng)


def test_gauge_holds_the_base_and_flange_conventions(edv6007):
    free, held = gauge_free(edv6007)
    # base rigid motion = board pose; last link's offsets = camera mount; d2 || d3
    assert set(held) == {"theta1", "d1", "theta6", "d6", "a6", "alpha6", "d3"}
    assert len(free) == len(edv6007.parameter_names()) - 7


@pytest.fixture(scope="module")
def solved(request):
    """One world, the camera model off, solved from pixels with and without a measured print."""
    from armcal.calibration.vision.board import board_from_dict
    from armcal.cell_config import ROOT, load_robot, load_yaml

    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default")
    cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    rng = np.random.default_rng(7)
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=(0.0015, -0.0004, 0.35, -0.2, 0.12))
    q = design_joints(truth, layout, 50, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, joint_noise_deg=0.001,
                           outlier_fraction=0.003, outlier_px=10.0, max_corners=400)
    given = _given_camera(cam)
    mount = transform_from_rotvec_deg([35, 5, -45], [180, 0, 0])
    w, h = layout.size_mm
    measured = (w * (1 + truth.geometry[0]) + 0.1, h * (1 + truth.geometry[1]) - 0.1)
    res_measured = solve_joint(robot, given, layout, data, mount_guess=mount,
                               priors=JointPriors.from_measurement(layout, measured, 0.2))
    res_office = solve_joint(robot, given, layout, data, mount_guess=mount)
    fresh = design_joints(truth, layout, 80, np.random.default_rng(99))
    return robot, cam, layout, truth, data, res_measured, res_office, fresh


def test_solve_recovers_the_camera_print_and_arm(solved):
    robot, cam, layout, truth, data, res, _, fresh = solved
    K = cam.camera_matrix
    # intrinsics: the 0.3 % focal error, 1.5 px and the k1 error are gone
    assert abs(res.value("fx") - K[0, 0]) < 0.1
    assert abs(res.value("fy") - K[1, 1]) < 0.1
    assert abs(res.value("cx") - K[0, 2]) < 0.1
    assert abs(res.value("cy") - K[1, 2]) < 0.1
    assert abs(res.value("k1") - cam.dist_coeffs[0]) < 5e-4
    # the print: shape well inside 0.05 mm, scale to the measurement's precision
    for name, true in zip(("bow_x_mm", "bow_y_mm", "twist_mm"), truth.geometry[2:], strict=True):
        assert abs(res.value(name) - true) < 0.05, name
        assert abs(res.value(name) - true) < 4 * res.sigma(name) + 0.01, name
    for name, true in zip(("scale_x", "scale_y"), truth.geometry[:2], strict=True):
        assert abs(res.value(name) - true) < 3e-4, name
    # outliers found, residuals at the noise level
    assert 0.025 < res.sigma_px < 0.04
    assert (~res.inliers).sum() >= 0.5 * 0.003 * len(data.view)
    assert not res.problems
    # the camera in the base frame at every view, against the truth (gauge-free: relative poses)
    T_est = fk_matrix(res.robot.params, data.q) @ res.T_flange_cam
    T_true = fk_matrix(truth.robot.params, data.q) @ truth.T_flange_cam
    assert np.mean(_aligned_errors(T_est[:, :3, 3], T_true[:, :3, 3])) < 0.05
    # TRUE flange error on fresh configurations: far better than nominal
    _, pt = fk(truth.robot.params, fresh)
    e_nom = _aligned_errors(fk(robot.params, fresh)[1], pt).mean()
    e_fit = _aligned_errors(fk(res.robot.params, fresh)[1], pt).mean()
    assert e_fit < 0.05 and e_fit < 0.15 * e_nom, (e_fit, e_nom)


def test_unmeasured_print_is_weighed_against_the_arm_and_reported(solved):
    _, _, _, truth, _, res_measured, res_office, fresh = solved
    # without a measurement the scale is the priors' compromise: its uncertainty dominates
    assert res_office.sigma("scale_x") > 3 * res_measured.sigma("scale_x")
    assert res_office.scale_budget["share_of_mean_square_error"] > 0.5
    assert res_measured.scale_budget["share_of_mean_square_error"] < \
        res_office.scale_budget["share_of_mean_square_error"]
    assert res_office.predicted["mean_mm"] > res_measured.predicted["mean_mm"]
    # x-y difference of the scale is seen by the images either way
    dx = res_office.value("scale_x") - res_office.value("scale_y")
    assert abs(dx - (truth.geometry[0] - truth.geometry[1])) < 2e-4
    # the true error lies within the predicted p95 for both
    _, pt = fk(truth.robot.params, fresh)
    for res in (res_measured, res_office):
        errors = _aligned_errors(fk(res.robot.params, fresh)[1], pt)
        assert errors.mean() < res.predicted["p95_mm"] * 1.5, (errors.mean(), res.predicted)
        # the p95 over poses: above the mean, its bound over draws above it, the truth's under it
        pr = res.predicted
        assert pr["mean_mm"] < pr["pose_p95_mm"] < pr["pose_p95_upper_mm"], pr
        assert np.percentile(errors, 95) < pr["pose_p95_upper_mm"] * 1.5, (np.percentile(errors, 95), pr)


def test_contradicting_views_are_named(solved):
    robot, cam, layout, truth, data, res, _, _ = solved
    # view 3 taken with the arm bumped by 0.05 deg on joint 2: its corners disagree
    rng = np.random.default_rng(5)
    bumped = data.q.copy()
    bumped[3, 1] += np.deg2rad(0.05)
    bad = synthetic_views(truth, layout, data.q, rng, noise_px=0.03, max_corners=400)
    bad.q = bumped
    res_bad = solve_joint(robot, _given_camera(cam), layout, bad, mount_guess=res.T_flange_cam,
                          priors=JointPriors(joint_noise_deg=0.0005), corner_noise_px=0.05)
    text = " ".join(res_bad.problems)
    assert "view 3 " in text, res_bad.problems
    assert "view 4 " not in text and "view 2 " not in text


def test_the_prediction_is_for_the_region_asked_for(solved):
    """predicted_error at given joints: the fitted views' own joints give the default figures;
    a region's configurations are drawn from its joint box, within the limits, the same on
    every call; the TRUE error there is inside what is predicted there."""
    from armcal.calibration.joint.solve import predicted_error, region_configurations

    robot, _, _, truth, data, res, _, _ = solved
    m, cov = res.model, res.covariance
    x = np.r_[res.x, np.zeros(m.n_total - m.n)]
    # this fit has no compliance, so its link angles are the joints q_eval takes (as read)
    assert not m.compliance
    at_views = predicted_error(m, x, cov, q_eval=m.joints(x))
    default = predicted_error(m, x, cov)
    assert at_views["mean_mm"] == pytest.approx(default["mean_mm"], rel=1e-9)
    assert default["region"] == "the fitted views' joints"
    q = region_configurations(robot, data.q)
    assert q.shape == (200, 6) and np.array_equal(q, region_configurations(robot, data.q))
    lo, hi = data.q.min(axis=0), data.q.max(axis=0)
    assert np.all((q >= lo - 1e-12) & (q <= hi + 1e-12))
    there = predicted_error(m, x, cov, q_eval=q)
    assert there["configurations"] == 200 and there["region"].startswith("drawn uniformly")
    errors = _aligned_errors(fk(res.robot.params, q)[1], fk(truth.robot.params, q)[1])
    assert errors.mean() < there["p95_mm"] * 1.5, (errors.mean(), there)
