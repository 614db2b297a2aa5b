"""Analytic Jacobians of the flange pose w.r.t. the MDH parameters and the joint angles.

Each MDH parameter moves the flange like a joint: theta_i is a rotation about z_{i-1}, d_i a
translation along it, a_i a translation along the x axis after RotZ(theta_i), alpha_i a rotation
about that axis through the origin of frame i, beta_i a rotation about y_i through that origin.
So every column is ``axis`` (prismatic) or ``axis x (p - origin)`` (revolute), with the
axes and origins of :func:`armcal.calibration.kinematics.chain_frames`.

Orientation derivatives are angular velocities in the base frame: ``w`` such that
``dR_base_flange = [w]x R_base_flange`` (radians per unit of the parameter).

Synopsis::

    J = position_jacobian_params(robot.params, q, robot.has_beta)   # (N, 3, P) mm per (mm|rad)
    Jp, Jw = pose_jacobian_params(robot.params, q, robot.has_beta)  # (N, 3, P) each
    Jq = joint_jacobian(robot.params, q)                            # (N, 6, 6): rows v (mm/rad), w

Columns follow ``RobotModel.parameter_index()`` order: joint by joint, theta, d, a, alpha,
then beta where ``has_beta``.
"""

from __future__ import annotations

import numpy as np

from .kinematics import chain_frames
from .robot_model import PARAM_KINDS, RobotModel


def existing_mask(has_beta: np.ndarray) -> np.ndarray:
    """(n, 5) bool: which entries of ``params`` are parameters (beta only where it exists)."""
    has_beta = np.asarray(has_beta, dtype=bool)
    mask = np.ones((len(has_beta), len(PARAM_KINDS)), dtype=bool)
    mask[:, 4] = has_beta
    return mask


def params_to_vector(params: np.ndarray, has_beta: np.ndarray) -> np.ndarray:
    """(n, 5) params -> (P,) vector of the existing parameters, parameter_index() order."""
    return np.asarray(params, dtype=float)[existing_mask(has_beta)]


def vector_to_params(vector: np.ndarray, template: np.ndarray, has_beta: np.ndarray) -> np.ndarray:
    """(P,) vector of existing parameters -> (n, 5) params (non-existing betas from template)."""
    out = np.array(template, dtype=float, copy=True)
    out[existing_mask(has_beta)] = vector
    return out


def apply_parameter_vector(robot: RobotModel, vector: np.ndarray,
                           name: str | None = None) -> RobotModel:
    """A copy of ``robot`` whose existing parameters (parameter_index() order) are ``vector``.

    Units as in ``params``: mm for d and a, radians for theta, alpha and beta.
    """
    vector = np.asarray(vector, dtype=float)
    expected = int(existing_mask(robot.has_beta).sum())
    if vector.shape != (expected,):
        raise ValueError(f"expected a vector of {expected} parameters, got shape {vector.shape}")
    return robot.with_params(vector_to_params(vector, robot.params, robot.has_beta), name)


def _all_columns(params: np.ndarray, q: np.ndarray):
    """Position and angular columns for all 5 kinds of every joint: (N, n, 5, 3) each."""
    params = np.asarray(params, dtype=float)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    R, o = chain_frames(params, q)
    n = params.shape[0]
    p_end = o[:, n]
    z_prev = R[:, :n, :, 2]                        # axis of joint i: z of frame i-1
    o_prev = o[:, :n]
    theta = q + params[:, 0]
    ct, st = np.cos(theta)[..., None], np.sin(theta)[..., None]
    # x axis after RotZ(theta_i): cos * x_{i-1} + sin * y_{i-1}
    x_mid = ct * R[:, :n, :, 0] + st * R[:, :n, :, 1]
    y_i = R[:, 1:, :, 1]                           # beta rotates about y_i (RotY keeps y)
    o_i = o[:, 1:]
    lever_prev = p_end[:, None, :] - o_prev
    lever_i = p_end[:, None, :] - o_i
    zeros = np.zeros_like(z_prev)
    lin = np.stack([np.cross(z_prev, lever_prev), z_prev, x_mid,
                    np.cross(x_mid, lever_i), np.cross(y_i, lever_i)], axis=2)
    ang = np.stack([z_prev, zeros, zeros, x_mid, y_i], axis=2)
    return lin, ang


def pose_jacobian_params(params: np.ndarray, q: np.ndarray,
                         has_beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of the flange position and orientation w.r.t. the existing parameters.

    Args:
        params: (n, 5) MDH parameters (rad, mm). q: (N, n) joint readings (rad).
        has_beta: (n,) which joints carry beta.

    Returns:
        Jp (N, 3, P): mm per mm (d, a) or mm per rad (theta, alpha, beta);
        Jw (N, 3, P): base-frame angular velocity, rad per unit of the parameter.
    """
    lin, ang = _all_columns(params, q)
    mask = existing_mask(has_beta)
    N = lin.shape[0]
    Jp = lin[:, mask].reshape(N, -1, 3).transpose(0, 2, 1)
    Jw = ang[:, mask].reshape(N, -1, 3).transpose(0, 2, 1)
    return np.ascontiguousarray(Jp), np.ascontiguousarray(Jw)


def position_jacobian_params(params: np.ndarray, q: np.ndarray, has_beta: np.ndarray) -> np.ndarray:
    """(N, 3, P) derivative of the flange position (mm) w.r.t. each existing parameter."""
    return pose_jacobian_params(params, q, has_beta)[0]


def joint_jacobian(params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 6, 6) geometric Jacobian w.r.t. the joint readings, in the base frame.

    Rows 0-2: flange linear velocity (mm/rad); rows 3-5: angular velocity (rad/rad).
    Column j is joint j+1 (same as its theta offset).
    """
    lin, ang = _all_columns(params, q)
    return np.concatenate([lin[:, :, 0].transpose(0, 2, 1), ang[:, :, 0].transpose(0, 2, 1)],
                          axis=1)
