"""calibration/poses.py: the one home of the pose algebra, against scipy, finite differences
and the contracts its callers rely on."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armcal.calibration import poses
from armcal.cell_config.errors import InputDataError

RNG_SEED = 7


def _rotvecs(n: int = 20) -> np.ndarray:
    """(n, 3) rotation vectors from tiny (the series) to nearly pi."""
    rng = np.random.default_rng(RNG_SEED)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * np.geomspace(1e-10, 3.0, n)[:, None]


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(RNG_SEED)
    a, b = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose(poses.skew(a) @ b[..., None], np.cross(a, b)[..., None], atol=1e-15)


def test_exp_and_log_agree_with_scipy_and_invert_each_other():
    rv = _rotvecs()
    R = poses.so3_exp(rv)
    assert R.shape == (len(rv), 3, 3)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(poses.so3_log(R), rv, atol=1e-14)
    np.testing.assert_allclose(poses.so3_exp(rv[3]), R[3], atol=0)      # one vector: (3, 3)
    np.testing.assert_allclose(poses.rotation_from_rotvec_deg(np.rad2deg(rv)), R, atol=1e-15)
    np.testing.assert_allclose(poses.rotvec_deg_from_rotation(R), np.rad2deg(rv), atol=1e-12)


@pytest.mark.parametrize("side", ["left", "right"])
def test_so3_jacobians_match_finite_differences(side):
    h = 1e-7
    for phi in _rotvecs(12)[2:]:               # from 1e-8 rad: the series and the closed form
        J = poses.left_jacobian(phi) if side == "left" else poses.right_jacobian(phi)
        R = poses.so3_exp(phi)
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            dR = poses.so3_exp(phi + d) @ R.T if side == "left" else R.T @ poses.so3_exp(phi + d)
            np.testing.assert_allclose(poses.so3_log(dR) / h, J[:, k], atol=2e-7)


def test_left_jacobian_inverse_inverts_it():
    for phi in _rotvecs(15):
        np.testing.assert_allclose(poses.left_jacobian_inverse(phi) @ poses.left_jacobian(phi),
                                   np.eye(3), atol=1e-10)


def test_rotation_about_turns_x_towards_y_about_z_and_takes_many_angles():
    np.testing.assert_allclose(poses.rotation_about((0, 0, 2.0), np.pi / 2) @ [1.0, 0, 0],
                               [0, 1.0, 0], atol=1e-15)
    angles = np.array([0.1, -0.4, 2.0])
    R = poses.rotation_about((1.0, 1.0, 0.0), angles)
    assert R.shape == (3, 3, 3)
    np.testing.assert_allclose(R, Rotation.from_rotvec(np.outer(angles, [1, 1, 0]) / np.sqrt(2)).as_matrix(),
                               atol=1e-15)
    with pytest.raises(InputDataError, match="non-zero"):
        poses.rotation_about((0.0, 0.0, 0.0), 1.0)


def test_transform_inverse_and_rotvec_degrees():
    rng = np.random.default_rng(RNG_SEED)
    t = rng.normal(0, 300, (4, 3))
    T = poses.transform_from_rotvec_deg(t, rng.uniform(-170, 170, (4, 3)))
    assert T.shape == (4, 4, 4)
    np.testing.assert_array_equal(T[:, 3], np.tile([0, 0, 0, 1.0], (4, 1)))
    np.testing.assert_allclose(T @ poses.invert_transform(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(poses.invert_transform(T[0]), np.linalg.inv(T[0]), atol=1e-12)
    one = poses.transform(np.eye(3), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(one @ [0, 0, 0, 1.0], [1.0, 2.0, 3.0, 1.0])


def test_look_at_aims_the_optical_axis_and_keeps_the_image_upright():
    eye = np.array([[90.0, -60.0, -260.0], [0.0, 0.0, -300.0], [400.0, 10.0, -100.0]])
    target = np.array([100.0, 50.0, 0.0])
    T = poses.look_at(eye, target)
    assert T.shape == (3, 4, 4)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_array_equal(T[:, :3, 3], eye)
    to_target = (target - eye) / np.linalg.norm(target - eye, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, :, 2], to_target, atol=1e-14)
    # image up (-y) as close to the board's -y as the viewing direction allows: no other roll
    # brings -y nearer, and the camera x axis has no component along the board's y
    np.testing.assert_allclose(R[:, 1, 0], 0.0, atol=1e-14)
    assert np.all(-R[:, 1, 1] < 0)                          # -y_cam points along board -y
    np.testing.assert_allclose(poses.look_at(eye[0], target), T[0], atol=0)


def test_look_at_with_an_x_axis_wanted_along_a_hint():
    """How pose_design keeps a camera x axis near a hint: up = hint x viewing direction."""
    rng = np.random.default_rng(RNG_SEED)
    eye = rng.normal(0, 50, (6, 3)) + [0, 0, -300.0]
    target = np.array([10.0, -5.0, 0.0])
    hint = np.array([0.6, 0.8, 0.0])
    R = poses.look_at(eye, target, up=np.cross(hint, target - eye))[:, :3, :3]
    z = R[:, :, 2]
    x_wanted = hint - (z @ hint)[:, None] * z
    np.testing.assert_allclose(R[:, :, 0], x_wanted / np.linalg.norm(x_wanted, axis=1, keepdims=True), atol=1e-14)


def test_look_at_refuses_what_has_no_orientation():
    with pytest.raises(InputDataError, match="eye is at the target"):
        poses.look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(InputDataError, match="parallel to the viewing direction"):
        poses.look_at([0.0, 0.0, 0.0], [0.0, 100.0, 0.0])          # looking along -up


def test_camera_facing_puts_the_target_on_the_optical_axis():
    R = poses.rotation_from_rotvec_deg([[10.0, -20.0, 30.0], [0.0, 0.0, 0.0]])
    T = poses.camera_facing(R, [5.0, 6.0, 7.0], np.array([300.0, 120.0]))
    for Ti, d in zip(T, (300.0, 120.0), strict=True):
        in_cam = poses.invert_transform(Ti) @ [5.0, 6.0, 7.0, 1.0]
        np.testing.assert_allclose(in_cam[:3], [0.0, 0.0, d], atol=1e-12)
