"""Forward kinematics of the MDH chain, vectorised over configurations.

Frames: ``T_base_flange`` maps points in the flange frame (frame 6, origin at the end point
after d6) to the base frame (frame 0). The end point is the origin of frame 6.

Synopsis::

    R, p = fk(robot.params, q)           # q (N, 6) rad -> R_base_flange (N, 3, 3), p (N, 3) mm
    T = fk_matrix(robot.params, q)       # (N, 4, 4)

There is no Python loop over configurations: each of the six links is one set of array
operations over all N configurations.
"""

from __future__ import annotations

import numpy as np


def link_transforms(params: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation of every link for every configuration.

    Args:
        params: (n, 5) MDH parameters, columns theta offset (rad), d, a (mm), alpha, beta (rad).
        q: (N, n) joint readings in radians.

    Returns:
        R: (N, n, 3, 3) rotation of T_{i-1}_{i}; t: (N, n, 3) its translation in mm.
    """
    params = np.asarray(params, dtype=float)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    theta = q + params[:, 0]
    d, a, alpha, beta = params[:, 1], params[:, 2], params[:, 3], params[:, 4]
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb = np.cos(beta), np.sin(beta)
    # RotZ(theta) RotX(alpha): columns x, y, z of the standard DH rotation.
    x = np.stack([ct, st, np.zeros_like(ct)], axis=-1)
    y = np.stack([-st * ca, ct * ca, np.broadcast_to(sa, ct.shape)], axis=-1)
    z = np.stack([st * sa, -ct * sa, np.broadcast_to(ca, ct.shape)], axis=-1)
    # ... then RotY(beta): x' = cb x - sb z, z' = sb x + cb z.
    xb = cb[:, None] * x - sb[:, None] * z
    zb = sb[:, None] * x + cb[:, None] * z
    R = np.stack([xb, y, zb], axis=-1)
    t = np.stack([a * ct, a * st, np.broadcast_to(d, ct.shape)], axis=-1)
    return R, t


def fk(params: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flange pose in the base frame.

    Args:
        params: (n, 5) MDH parameters (see :mod:`armcal.calibration.robot_model`).
        q: (N, n) or (n,) joint readings, radians.

    Returns:
        R_base_flange (N, 3, 3) and p_base_flange (N, 3) in mm.
    """
    R_links, t_links = link_transforms(params, q)
    R = R_links[:, 0]
    p = t_links[:, 0].copy()
    for i in range(1, R_links.shape[1]):
        p += np.einsum("nij,nj->ni", R, t_links[:, i])
        R = R @ R_links[:, i]
    return R, p


def fk_matrix(params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous T_base_flange for (N, n) joint readings in radians."""
    R, p = fk(params, q)
    T = np.zeros((R.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T
