"""Pose algebra: rotations and rigid transforms, the one home of every formula armcal uses.

Conventions (the whole project's):

- A rotation vector ``rotvec`` is axis times angle, radians unless the name says ``deg``.
- ``T_a_b`` (4, 4) maps points from frame b to frame a: ``p_a = T_a_b @ [p_b, 1]``;
  translations are mm.
- A camera frame has +z along the optical axis, +x to the image's right, +y down the image
  (OpenCV).
- Every function broadcasts over leading axes: ``(..., 3)`` in, ``(..., 3, 3)`` out.

Synopsis::

    R = so3_exp(rotvec)                     # (..., 3, 3); so3_log(R) inverts it
    R = rotation_from_rotvec_deg([0, 0, 90])
    T = transform(R, t_mm)                  # (..., 4, 4); invert_transform(T) is its inverse
    T_board_cam = look_at(eye_board_mm, target_board_mm, up=(0, -1, 0))

Small angles use series expansions where the closed forms lose precision (see each function);
the Jacobians are checked against finite differences in tests/test_poses.py.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from armcal.cell_config.errors import InputDataError

_EXP_SERIES_RAD = 1e-8
"""Below this angle so3_exp uses its Taylor series (the closed form divides by the angle)."""
_JACOBIAN_SERIES_RAD = 1e-6
"""Below this angle the SO(3) Jacobians use their series (their closed forms cancel)."""
_JACOBIAN_INVERSE_SERIES_RAD = 1e-4
"""Below this angle left_jacobian_inverse uses its series (1/th^2 - cot terms cancel)."""


def skew(v: ArrayLike) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``skew(a) @ b == np.cross(a, b)``."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _quadratic_in_skew(rotvec: ArrayLike, series_below_rad: float, a, b) -> np.ndarray:
    """(..., 3, 3) ``I + a K + b K^2`` with K = skew(rotvec): the form of every function of a
    rotation vector here. ``a`` and ``b`` map (angle th, th made safe to divide by, where th
    is below ``series_below_rad``) to the coefficients, each (..., 1, 1)."""
    rv = np.asarray(rotvec, float)
    th = np.linalg.norm(rv, axis=-1)[..., None, None]
    K = skew(rv)
    small = th < series_below_rad
    safe = np.where(small, 1.0, th)
    return np.eye(3) + a(th, safe, small) * K + b(th, safe, small) * (K @ K)


def so3_exp(rotvec: ArrayLike) -> np.ndarray:
    """(..., 3) rotation vectors (rad) -> (..., 3, 3) rotation matrices (Rodrigues)."""
    return _quadratic_in_skew(
        rotvec, _EXP_SERIES_RAD,
        lambda th, t, small: np.where(small, 1.0 - th**2 / 6, np.sin(t) / t),
        lambda th, t, small: np.where(small, 0.5 - th**2 / 24, (1 - np.cos(t)) / t**2))


def so3_log(R: ArrayLike) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors (rad), angle in [0, pi]."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-1])


def left_jacobian(rotvec: ArrayLike) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) J_l: ``Exp(phi + d) = Exp(J_l(phi) d) Exp(phi)`` to first order
    (the base-frame angular velocity of ``Exp(phi)`` per unit of ``phi``)."""
    return _quadratic_in_skew(
        rotvec, _JACOBIAN_SERIES_RAD,
        lambda th, t, small: np.where(small, 0.5 - th**2 / 24, (1 - np.cos(t)) / t**2),
        lambda th, t, small: np.where(small, 1.0 / 6 - th**2 / 120, (t - np.sin(t)) / t**3))


def right_jacobian(rotvec: ArrayLike) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) J_r: ``Exp(phi + d) = Exp(phi) Exp(J_r(phi) d)`` to first order
    (the body-frame angular velocity); ``J_r(phi) = J_l(-phi)``."""
    return left_jacobian(-np.asarray(rotvec, float))


def left_jacobian_inverse(rotvec: ArrayLike) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) J_l^-1: ``log(Exp(e) Exp(phi)) = phi + J_l^-1(phi) e + O(e^2)``."""
    return _quadratic_in_skew(
        rotvec, _JACOBIAN_INVERSE_SERIES_RAD,
        lambda th, t, small: -0.5,
        lambda th, t, small: np.where(small, 1.0 / 12 + th**2 / 720,
                                      1 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t))))


def rotation_about(axis: ArrayLike, angle_rad: ArrayLike) -> np.ndarray:
    """(3, 3), or (N, 3, 3) for (N,) angles: the rotation by ``angle_rad`` about ``axis`` (3,),
    any non-zero length (right hand: a positive angle turns x towards y about +z)."""
    a = np.asarray(axis, float)
    norm = float(np.linalg.norm(a))
    if not norm > 0:
        raise InputDataError(f"rotation axis must be a non-zero 3-vector, got {a.tolist()}")
    return so3_exp(np.multiply.outer(np.asarray(angle_rad, float), a / norm))


def rotation_from_rotvec_deg(rotvec_deg: ArrayLike) -> np.ndarray:
    """(..., 3) rotation vectors in degrees (what armcal's files hold) -> (..., 3, 3)."""
    return so3_exp(np.deg2rad(np.asarray(rotvec_deg, float)))


def rotvec_deg_from_rotation(R: ArrayLike) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) rotation vectors in degrees, angle in [0, 180]."""
    return np.rad2deg(so3_log(R))


def transform(R: ArrayLike, t_mm: ArrayLike) -> np.ndarray:
    """(..., 4, 4) rigid transforms from rotations (..., 3, 3) and translations (..., 3) mm
    (broadcast against each other)."""
    R = np.asarray(R, float)
    t = np.asarray(t_mm, float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, t, 1.0
    return T


def transform_from_rotvec_deg(t_mm: ArrayLike, rotvec_deg: ArrayLike) -> np.ndarray:
    """(..., 4, 4) from translations (..., 3) mm and rotation vectors (..., 3) deg: how cells
    and robot files write a pose."""
    return transform(rotation_from_rotvec_deg(rotvec_deg), t_mm)


def invert_transform(T: ArrayLike) -> np.ndarray:
    """(..., 4, 4) inverses of rigid transforms: ``T_b_a`` from ``T_a_b`` (R^T, -R^T t)."""
    T = np.asarray(T, float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return transform(Rt, -(Rt @ T[..., :3, 3, None])[..., 0])


def camera_facing(R_frame_cam: ArrayLike, target_mm: ArrayLike, distance_mm: ArrayLike) -> np.ndarray:
    """(..., 4, 4) T_frame_cam of cameras turned by ``R_frame_cam`` (..., 3, 3) and placed
    ``distance_mm`` (...) back along their optical axis from ``target_mm`` (..., 3), so the
    target is on the optical axis: the orientation is given, where :func:`look_at` derives it."""
    R = np.asarray(R_frame_cam, float)
    eye = np.asarray(target_mm, float) - np.asarray(distance_mm, float)[..., None] * R[..., :, 2]
    return transform(R, eye)


def look_at(eye_mm: ArrayLike, target_mm: ArrayLike, up: ArrayLike = (0.0, -1.0, 0.0)) -> np.ndarray:
    """(..., 4, 4) T_frame_cam of cameras at ``eye_mm`` (..., 3) looking at ``target_mm``
    (..., 3), both in one frame (mm), broadcast against each other and ``up``.

    The optical axis (+z) points from the eye to the target; the roll about it puts the image's
    up (the camera's -y) as close as possible to ``up`` (..., 3), a direction in that frame.
    The default, the frame's -y, shows a board upright (its row 0 at the top of the image).
    A camera x axis wanted along ``h`` is ``up = np.cross(h, target_mm - eye_mm)``.

    Raises:
        InputDataError: an eye at its target, or ``up`` along the viewing direction.
    """
    eye = np.asarray(eye_mm, float)
    z = np.asarray(target_mm, float) - eye
    z_norm = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(z_norm < 1e-12):
        raise InputDataError("look_at: the eye is at the target")
    z = z / z_norm
    down = -np.asarray(up, float)
    y = down - z * np.sum(down * z, axis=-1, keepdims=True)
    y_norm = np.linalg.norm(y, axis=-1, keepdims=True)
    if np.any(y_norm < 1e-9 * np.linalg.norm(down, axis=-1, keepdims=True)) or not np.all(y_norm > 0):
        raise InputDataError("look_at: the up direction is parallel to the viewing direction")
    y = y / y_norm
    x = np.cross(y, z)
    return transform(np.stack([x, y, z], axis=-1), np.broadcast_to(eye, x.shape))
