"""The pose-error field of the flange-pose estimate (calibration/joint/pose_field.py) on
synthetic truth: a robot whose reported poses are off by a smooth function of where the arm
is, and one whose errors are new in every view."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.joint.pose_field import fit_pose_error_field, pose_distances
from armcal.calibration.joint.pose_model import PoseViews
from armcal.calibration.joint.pose_solve import solve_poses
from armcal.calibration.joint.pose_synthetic import PoseTruth, synthetic_pose_views
from armcal.calibration.poses import invert_transform, so3_exp, transform
from armcal.calibration.vision.camera_model import CameraModel

CAMERA = CameraModel((1280, 960), [[1000, 0, 640], [0, 1002, 478], [0, 0, 1]],
                     [-0.2, 0.1, 0.001, -0.0005, 0.01])
GX, GY = np.meshgrid(np.arange(11) * 20.0, np.arange(8) * 20.0)
POINTS = np.c_[GX.ravel(), GY.ravel(), np.zeros(GX.size)]
# the smooth error: per 100 mm of flange travel from the centre, mm and rad at the flange
G_T = np.array([[0.8, -0.3, 0.2], [0.1, 0.6, -0.4], [-0.5, 0.2, 0.7]])
G_W = np.deg2rad(np.array([[0.05, 0.0, -0.03], [0.02, -0.04, 0.0], [0.0, 0.03, 0.05]]))


def _smooth_error(t_mm: np.ndarray, centre_mm: np.ndarray) -> np.ndarray:
    """(6,) nu mm, w rad: a pose error that is a smooth (here linear) function of the flange
    position, as a mis-calibrated arm's is over a small workspace."""
    d = (t_mm - centre_mm) / 100.0
    return np.r_[G_T @ d, G_W @ d]


def _with_pose_errors(data: PoseViews, T_true: np.ndarray, centre_mm: np.ndarray,
                      rng: np.random.Generator, white_mm: float, white_deg: float) -> PoseViews:
    """The views with their reported poses replaced by the true ones off by the smooth error
    plus a white one (true = reported E, as in the model)."""
    reported = []
    for T in T_true:
        E = _smooth_error(T[:3, 3], centre_mm) + np.r_[rng.normal(0, white_mm, 3),
                                                       np.deg2rad(rng.normal(0, white_deg, 3))]
        reported.append(T @ invert_transform(transform(so3_exp(E[3:]), E[:3])))
    return PoseViews(np.array(reported), data.view, data.points, data.pixels, data.ids)


def _held_out_rms(res, held: PoseViews) -> tuple[float, float]:
    b = held.bounds()
    sq, pred = [], 0.0
    for v in range(held.n_views):
        P, uv = held.points[b[v]:b[v + 1]], held.pixels[b[v]:b[v + 1]]
        sq.append(np.sum((res.predict(held.T_base_flange[v], P) - uv) ** 2, axis=1))
        pred += res.predicted_rms_px(held.T_base_flange[v], P) ** 2 * len(P)
    n = sum(len(s) for s in sq)
    return float(np.sqrt(np.sum(np.concatenate(sq)) / n)), float(np.sqrt(pred / n))


def _world(setup: str, seed: int, white_mm: float, white_deg: float, smooth: bool):
    rng = np.random.default_rng(seed)
    truth = PoseTruth.draw(setup, CAMERA, rng)
    kw = dict(pose_noise_mm=0.0 if smooth else white_mm, pose_noise_deg=0.0 if smooth else white_deg)
    data, T_true = synthetic_pose_views(truth, POINTS, 30, rng, **kw)
    held, T_held = synthetic_pose_views(truth, POINTS, 12, np.random.default_rng(seed + 1), **kw)
    if smooth:
        centre = T_true[:, :3, 3].mean(axis=0)
        data = _with_pose_errors(data, T_true, centre, rng, white_mm, white_deg)
        held = _with_pose_errors(held, T_held, centre, np.random.default_rng(seed + 2), white_mm, white_deg)
    return data, held


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_a_smooth_pose_error_is_learnt_and_predicts_new_views_better(setup):
    data, held = _world(setup, 61, white_mm=0.05, white_deg=0.005, smooth=True)
    with_field = solve_poses(data, setup, CAMERA.image_size, camera=CAMERA)
    without = solve_poses(data, setup, CAMERA.image_size, camera=CAMERA, pose_field=False)
    assert with_field.field is not None and without.field is None
    assert with_field.field.cv_px < 0.5 * with_field.field.cv_zero_px
    # the transforms are the fit's: the field only adds the expected pose error of a new view
    for name, T in without.transforms.items():
        np.testing.assert_allclose(with_field.transforms[name], T, atol=1e-9)
    measured, predicted = _held_out_rms(with_field, held)
    measured_zero, _ = _held_out_rms(without, held)
    # seeds 61: 1.58 against 5.66 px eye-in-hand, 1.06 against 2.25 eye-to-hand
    assert measured < 0.6 * measured_zero, (measured, measured_zero)
    assert 0.67 < predicted / measured < 1.5, (predicted, measured)
    assert with_field.to_dict()["pose_error_field"]["views"] == data.n_views


def test_errors_new_in_every_view_leave_the_prediction_as_it_was():
    data, held = _world("eye-in-hand", 71, white_mm=0.3, white_deg=0.03, smooth=False)
    with_field = solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA)
    without = solve_poses(data, "eye-in-hand", CAMERA.image_size, camera=CAMERA, pose_field=False)
    measured, predicted = _held_out_rms(with_field, held)
    measured_zero, _ = _held_out_rms(without, held)
    # with nothing to learn, the field is refused or so weak that it changes little (seed 71:
    # kept, 1.105 against 1.102 px)
    assert measured < 1.05 * measured_zero, (measured, measured_zero)
    assert 0.67 < predicted / measured < 1.5, (predicted, measured)


def test_the_field_interpolates_a_known_smooth_error_and_knows_where_it_is_unsure():
    rng = np.random.default_rng(81)
    V = 40
    T = np.array([transform(so3_exp(rng.normal(0, 0.3, 3)), rng.uniform(-300, 300, 3)) for _ in range(V)])
    E = np.array([_smooth_error(t, np.zeros(3)) for t in T[:, :3, 3]])
    J = [np.tile(np.eye(6), (4, 1)) for _ in range(V)]        # every component seen alike
    field = fit_pose_error_field(T, E, J)
    assert field is not None
    T_new = transform(so3_exp([0.1, -0.2, 0.05]), [50.0, -80.0, 120.0])
    np.testing.assert_allclose(field.mean(T_new), _smooth_error(T_new[:3, 3], np.zeros(3)), atol=0.15 * np.abs(E).max())
    far = transform(np.eye(3), [1e5, 0.0, 0.0])
    assert field.variance_ratio(far) == pytest.approx(1.0, abs=1e-6)
    assert field.variance_ratio(T_new) < 0.5
    # too few views to cross-validate: no field
    assert fit_pose_error_field(T[:5], E[:5], J[:5]) is None


def test_pose_distances_are_positions_and_rotation_angles():
    A = transform(np.eye(3), [0.0, 0.0, 0.0])[None]
    B = transform(so3_exp([0.0, 0.0, 0.3]), [3.0, 4.0, 0.0])[None]
    t2, r2 = pose_distances(A, B)
    assert t2[0, 0] == pytest.approx(25.0)
    assert r2[0, 0] == pytest.approx(0.09)
