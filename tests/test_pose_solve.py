"""The joint estimate from flange poses (calibration/joint/pose_*.py) on synthetic truth:
analytic Jacobians against finite differences, recovery of both setups' transforms within
their standard errors, the estimated noise levels, the held-out prediction and its predicted
uncertainty, and a view whose pose is wrong."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armcal.calibration.joint.pose_model import SETUPS, PoseModel, PoseViews
from armcal.calibration.joint.pose_solve import solve_poses
from armcal.calibration.joint.pose_synthetic import PoseTruth, synthetic_pose_views
from armcal.calibration.poses import invert_transform, so3_exp, transform
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.projection import project, project_jacobian
from armcal.cell_config.errors import IdentificationError, InputDataError

CAMERA = CameraModel((1280, 960), [[1000, 0, 640], [0, 1002, 478], [0, 0, 1]],
                     [-0.2, 0.1, 0.001, -0.0005, 0.01])
GX, GY = np.meshgrid(np.arange(11) * 20.0, np.arange(8) * 20.0)
POINTS = np.c_[GX.ravel(), GY.ravel(), np.zeros(GX.size)]


def test_projection_is_opencvs_and_its_jacobian_is_exact():
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-200, 200, (50, 2)), rng.uniform(300, 600, 50)]
    for n in (4, 5):
        intr = np.r_[1000, 1002, 640, 478, [-0.2, 0.1, 0.001, -0.0005, 0.01][:n]]
        ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), CAMERA.camera_matrix, intr[4:])
        np.testing.assert_allclose(project(P, intr), ref.reshape(-1, 2), atol=1e-9)
        uv, dP, dI = project_jacobian(P, intr, skew_px=0.3)
        for k in range(3):
            h = np.zeros(3)
            h[k] = 1e-4
            num = (project(P + h, intr, 0.3) - project(P - h, intr, 0.3)) / 2e-4
            np.testing.assert_allclose(dP[:, :, k], num, rtol=1e-6, atol=1e-7)
        for k in range(len(intr)):
            h = np.zeros(len(intr))
            h[k] = 1e-7 * max(1.0, abs(intr[k]))
            num = (project(P, intr + h, 0.3) - project(P, intr - h, 0.3)) / (2 * h[k])
            np.testing.assert_allclose(dI[:, :, k], num, rtol=1e-5, atol=1e-6)


def _model(setup, seed=1, views=5):
    rng = np.random.default_rng(seed)
    truth = PoseTruth.draw(setup, CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, views, rng)
    m = PoseModel(setup, data, 5, 0.0, (0, 200, 0, 140), truth.T_L[:3, :3], truth.T_R[:3, :3])
    x = np.zeros(m.n_total)
    x[m.s_intr] = [1000, 1002, 640, 478, -0.2, 0.1, 0.001, -0.0005, 0.01]
    x[m.s_L_t], x[m.s_R_t] = truth.T_L[:3, 3], truth.T_R[:3, 3]
    x[m.s_geom] = truth.geometry
    x[m.s_L_w], x[m.s_R_w] = [0.01, -0.02, 0.03], [0.02, 0.01, -0.01]
    x[m.n:] = rng.normal(0, 0.01, m.n_total - m.n)
    return m, x, truth, data


@pytest.mark.parametrize("setup", SETUPS)
def test_pose_model_jacobian_matches_finite_differences(setup):
    m, x, _, data = _model(setup)
    r, Jg, Jl = m.jacobian(x)
    np.testing.assert_allclose(r, m.residuals(x), atol=1e-9)
    for i in range(m.n_total):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        num = (m.residuals(xp) - m.residuals(xm)) / (2 * h)
        if i < m.n:
            ana = Jg[:, :, i]
        else:
            v, c = divmod(i - m.n, 6)
            ana = np.where((data.view == v)[:, None], Jl[:, :, c], 0.0)
        np.testing.assert_allclose(ana, num, rtol=1e-5, atol=1e-5 * max(1.0, np.abs(num).max()),
                                   err_msg=m.names[i] if i < m.n else f"effect {i - m.n}")


def test_new_view_jacobian_is_the_fitted_one_at_zero_effect():
    m, x, _, data = _model("eye-in-hand")
    x[m.n:] = 0.0
    b = data.bounds()
    uv, Jg, Jl = m.jacobian(x, data.T_base_flange[2], data.points[b[2]:b[3]])
    r, Jg_all, Jl_all = m.jacobian(x)
    np.testing.assert_allclose(uv, r[b[2]:b[3]] + data.pixels[b[2]:b[3]], atol=1e-9)
    np.testing.assert_allclose(Jg, Jg_all[b[2]:b[3]], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Jl, Jl_all[b[2]:b[3]], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(m.predict(x, data.T_base_flange[2], data.points[b[2]:b[3]]), uv, atol=1e-9)


def _errors(res, truth):
    names = list(res.transforms)
    true = {names[0]: np.linalg.inv(truth.T_L), names[1]: truth.T_R}
    out = {}
    for name, T_true in true.items():
        T = res.transforms[name]
        out[name] = (T[:3, 3] - T_true[:3, 3],
                     np.rad2deg(Rotation.from_matrix(T_true[:3, :3].T @ T[:3, :3]).as_rotvec()))
    return out


@pytest.mark.parametrize("effects", ["full", "pixel"])
@pytest.mark.parametrize("setup", SETUPS)
def test_solve_recovers_both_transforms_within_their_standard_errors(setup, effects):
    rng = np.random.default_rng(11)
    truth = PoseTruth.draw(setup, CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, 30, rng, pose_noise_mm=0.3, pose_noise_deg=0.03,
                                   pixel_noise_px=0.1)
    res = solve_poses(data, setup, CAMERA.image_size, effects=effects)   # intrinsics from the images
    assert res.dropped_views == []
    for name, (dt, dr) in _errors(res, truth).items():
        se = res.std_errors[name]
        assert np.all(np.abs(dt) < 4 * se["translation_mm"] + 0.02), (name, dt, se)
        assert np.all(np.abs(dr) < 4 * se["rotation_deg"] + 0.002), (name, dr, se)
        # the pixel model leaves what the pixels do not see (the roll about the optical axis
        # against the mount's rotation) less determined than the right model of this world
        assert np.all(se["translation_mm"] < 0.6)
        assert np.all(se["rotation_deg"] < (0.05 if effects == "full" else 0.15))
    assert res.sigma_px == pytest.approx(0.1, rel=0.1)
    if effects == "full":
        # the right model of this world: pose noise 0.3 mm and 0.03 deg per axis at the flange
        assert res.sigma_t_mm == pytest.approx(0.3, rel=0.3)
        assert res.sigma_r_deg == pytest.approx(0.03, rel=0.3)
    else:
        assert res.pixel_variance is not None and res.pixel_variance > 0
    assert res.camera.fx == pytest.approx(1000, rel=2e-3)
    assert res.camera.principal_point == pytest.approx((640, 478), abs=2.0)
    assert res.geometry["scale_x"] == pytest.approx(truth.geometry[0], abs=2e-3)


@pytest.mark.parametrize("effects", ["full", "pixel"])
@pytest.mark.parametrize("setup", SETUPS)
def test_held_out_views_are_predicted_from_their_poses_as_the_solve_expects(setup, effects):
    rng = np.random.default_rng(21)
    truth = PoseTruth.draw(setup, CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, 30, rng)
    held, _ = synthetic_pose_views(truth, POINTS, 12, np.random.default_rng(22))
    res = solve_poses(data, setup, CAMERA.image_size, camera=CAMERA, effects=effects)
    b = held.bounds()
    sq, pred = [], []
    for v in range(held.n_views):
        P, uv = held.points[b[v]:b[v + 1]], held.pixels[b[v]:b[v + 1]]
        sq.append(np.sum((res.predict(held.T_base_flange[v], P) - uv) ** 2, axis=1))
        pred.append(res.predicted_rms_px(held.T_base_flange[v], P) ** 2 * len(P))
    measured = np.sqrt(np.mean(np.concatenate(sq)))
    predicted = np.sqrt(np.sum(pred) / sum(len(s) for s in sq))
    assert 0.67 < predicted / measured < 1.5, (predicted, measured)
    # the robot's pose noise, not the corners, sets the held-out error
    assert measured > 3 * res.rms_px


def test_a_view_with_a_wrong_pose_is_left_out_and_named():
    rng = np.random.default_rng(31)
    truth = PoseTruth.draw("eye-in-hand", CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, 20, rng)
    data.T_base_flange[7, :3, 3] += [15.0, -10.0, 5.0]
    res = solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA)
    assert [v for v, _ in res.dropped_views] == [7]
    assert "mm" in res.dropped_views[0][1]
    assert 7 not in res.view_rows
    dt, _ = _errors(res, truth)["T_flange_cam"]
    assert np.all(np.abs(dt) < 4 * res.std_errors["T_flange_cam"]["translation_mm"] + 0.05)


def test_too_few_views_or_points_are_input_errors():
    rng = np.random.default_rng(41)
    truth = PoseTruth.draw("eye-in-hand", CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, 2, rng)
    with pytest.raises(InputDataError, match="at least 3 views"):
        solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA)
    data, _ = synthetic_pose_views(truth, POINTS, 4, rng)
    keep = np.ones(len(data.view), bool)
    keep[np.flatnonzero(data.view == 1)[3:]] = False
    with pytest.raises(InputDataError, match="view 1 has 3 points"):
        solve_poses(data.subset(keep), "eye-in-hand", CAMERA.image_size, camera=CAMERA)


def test_many_views_that_disagree_with_their_poses_are_refused():
    rng = np.random.default_rng(51)
    truth = PoseTruth.draw("eye-in-hand", CAMERA, rng)
    data, _ = synthetic_pose_views(truth, POINTS, 10, rng)
    for v in (1, 4, 6):
        data.T_base_flange[v, :3, 3] += rng.normal(0, 20, 3)
    with pytest.raises(IdentificationError, match="disagree with their reported flange poses"):
        solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA, max_dropped=0.2)


# --- the predicted held-out RMS with few views (issue 20, "Uncertainty") ---------------------

# a robot whose pose error depends on where it is: per 100 mm of flange travel from the
# workspace's centre, mm and rad at the flange (the arm's smooth part), plus a white part
G_T = 0.75 * np.array([[0.8, -0.3, 0.2], [0.1, 0.6, -0.4], [-0.5, 0.2, 0.7]])
G_W = 0.75 * np.deg2rad(np.array([[0.05, 0.0, -0.03], [0.02, -0.04, 0.0], [0.0, 0.03, 0.05]]))
WHITE_PX2 = 0.3
"""The white part's pixel variance per coordinate: each view's white error is drawn from the
"pixel" model's own covariance ``s2 G_v^-1``, so that part is the estimator's model exactly."""


def _pose_dependent_views(truth: PoseTruth, n_views: int, centre_mm: np.ndarray,
                          rng: np.random.Generator):
    """``n_views`` views whose reported flange poses are the true ones off by the smooth
    error at their flange position plus a white error of known covariance ``s2 G_v^-1``
    (``G_v``: the view's ``J^T J`` per pixel coordinate at the truth)."""
    data, T_true = synthetic_pose_views(truth, POINTS, n_views, rng, pose_noise_mm=0.0, pose_noise_deg=0.0)
    m = PoseModel(truth.setup, data, 5, 0.0, (0, 200, 0, 140), truth.T_L[:3, :3], truth.T_R[:3, :3])
    x = np.zeros(m.n_total)
    x[m.s_intr] = [1000, 1002, 640, 478, -0.2, 0.1, 0.001, -0.0005, 0.01]
    x[m.s_L_t], x[m.s_R_t] = truth.T_L[:3, 3], truth.T_R[:3, 3]
    x[m.s_geom] = truth.geometry
    b = data.bounds()
    reported = []
    for v in range(n_views):
        _, _, Jl = m.jacobian(x, T_true[v], data.points[b[v]:b[v + 1]])
        J2 = Jl.reshape(-1, 6)
        white = rng.multivariate_normal(np.zeros(6), WHITE_PX2 * np.linalg.inv(J2.T @ J2 / len(J2)))
        d = (T_true[v, :3, 3] - centre_mm) / 100.0
        E = np.r_[G_T @ d, G_W @ d] + white
        reported.append(T_true[v] @ invert_transform(transform(so3_exp(E[3:]), E[:3])))
    return PoseViews(np.array(reported), data.view, data.points, data.pixels, data.ids)


def _monte_carlo(n_views: int, trials: int) -> tuple[float, float, float]:
    """Over ``trials`` worlds (fixed seeds): the measured and predicted held-out mean squares
    (px^2, pooled over 10 new views a world and over the worlds) and the predicted one
    without :attr:`PoseResult.prediction_scale` (the plug-in), each over the measured:
    returns (predicted / measured, plug-in / measured, median prediction_scale)."""
    measured = predicted = plug_in = 0.0
    scales = []
    for t in range(trials):
        rng = np.random.default_rng(100 + t)
        truth = PoseTruth.draw("eye-in-hand", CAMERA, rng)
        _, T_centre = synthetic_pose_views(truth, POINTS, 20, np.random.default_rng(7))
        centre = T_centre[:, :3, 3].mean(axis=0)
        data = _pose_dependent_views(truth, n_views, centre, rng)
        held = _pose_dependent_views(truth, 10, centre, np.random.default_rng(900 + t))
        res = solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA)
        scales.append(res.prediction_scale)
        b = held.bounds()
        for v in range(held.n_views):
            P, uv = held.points[b[v]:b[v + 1]], held.pixels[b[v]:b[v + 1]]
            T = held.T_base_flange[v]
            measured += float(np.sum((res.predict(T, P) - uv) ** 2))
            predicted += res.predicted_rms_px(T, P) ** 2 * len(P)
            scale, res.prediction_scale = res.prediction_scale, 1.0
            plug_in += res.predicted_rms_px(T, P) ** 2 * len(P)
            res.prediction_scale = scale
    return predicted / measured, plug_in / measured, float(np.median(scales))


def test_the_predicted_held_out_rms_is_right_on_average_with_few_views_and_many():
    """Monte Carlo of the predicted against the measured held-out RMS, a robot whose errors
    depend on its pose. With 7 views the plug-in prediction (the covariances estimated from
    the views taken as known) is optimistic: the fitted transforms absorb more of a
    pose-dependent error in-sample than the independent-effects model allows for. The
    fitted views' own leave-one-out (``prediction_scale``) puts it right; with 20 views it
    changes little. Tolerances: each figure is a ratio of mean squares pooled over 120 (7
    views, 12 worlds) or 30 (20 views, 3 worlds) new views; the measured mean square's Monte
    Carlo standard error over the worlds is about 0.14 of it at 7 views (0.07 in RMS), so
    0.8-1.25 in RMS is 1.7 or more standard errors either side of the 0.92 measured, and the
    plug-in's 0.64 is 2.3 of them below 0.8. (With 24 and 8 worlds of 7 and 30 views, 28 CPU
    s: 0.970 against the plug-in's 0.698, and 0.932 against 0.904.)"""
    # seeds 100-111, 7 views: 0.922 in RMS, the plug-in 0.641, median scale 1.73
    ratio, plug_in, scale = _monte_carlo(7, 12)
    assert 0.8 < np.sqrt(ratio) < 1.25, (ratio, plug_in, scale)
    assert np.sqrt(plug_in) < 0.8, plug_in
    assert scale > 1.3
    # seeds 100-102, 20 views: 1.019, the plug-in 0.989, median scale 1.056
    ratio, plug_in, scale = _monte_carlo(20, 3)
    assert 0.8 < np.sqrt(ratio) < 1.25, (ratio, plug_in, scale)
    assert 0.8 < np.sqrt(plug_in) < 1.25, plug_in
    assert scale < 1.3
