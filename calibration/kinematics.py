"""Forward kinematics of the MDH chain, vectorised over configurations.

Frames: ``T_base_flange`` maps points in the flange frame (frame 6, origin at the end point
after d6) to the base frame (frame 0). The end point is the origin of frame 6.

Synopsis::

    R, p = fk(robot.params, q)           # q (N, 6) rad -> R_base_flange (N, 3, 3), p (N, 3) mm
    T = fk_matrix(robot.params, q)       # (N, 4, 4)
    frames = chain_frames(robot.params, q)   # every intermediate frame, for Jacobians
    R, p = fk_robot(robot, q)            # with the robot's fixed base and flange transforms

:func:`fk`, :func:`fk_matrix` and :func:`chain_frames` take a parameter array: they give the
chain from MDH frame 0 to frame 6. :func:`fk_robot` takes the model and applies its optional
fixed ends (``T_base_frame0``, ``T_frame6_flange``; docs/robot-format.md), so its result is
T_base_flange in the robot file's base and flange frames.

There is no Python loop over configurations. :func:`fk` composes the rotations element-wise on
(N,) arrays (nine arrays per rotation, one per entry), in cache-sized chunks: that is several
times faster than batched 3x3 matrix products for the small matrices here.
"""

from __future__ import annotations

import numpy as np

_CHUNK = 8192
"""Configurations per chunk in :func:`fk` (keeps the working set in cache)."""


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


def _fixed_rotations(params: np.ndarray) -> np.ndarray:
    """(n, 3, 3) RotX(alpha_i) RotY(beta_i): the part of each link rotation that q does not move."""
    alpha, beta = params[:, 3], params[:, 4]
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    C = np.zeros((len(params), 3, 3))
    C[:, 0, 0], C[:, 0, 2] = cb, sb
    C[:, 1, 0], C[:, 1, 1], C[:, 1, 2] = sa * sb, ca, -sa * cb
    C[:, 2, 0], C[:, 2, 1], C[:, 2, 2] = -ca * sb, sa, ca * cb
    return C


def _fk_chunk(params: np.ndarray, C: np.ndarray, q: np.ndarray, R_out: np.ndarray,
              p_out: np.ndarray) -> None:
    """FK of one chunk, written into R_out (M, 3, 3) and p_out (M, 3).

    The rotation is kept as nine (M,) arrays r[row][col]. Link i multiplies by RotZ(theta_i)
    (mixing columns 0 and 1), adds a_i * (new column 0) + d_i * column 2 to the position, then
    multiplies by the constant C_i = RotX(alpha_i) RotY(beta_i).
    """
    theta = q.T + params[:, :1]          # (n, M), contiguous per joint
    ct, st = np.cos(theta), np.sin(theta)
    zero = np.zeros(q.shape[0])
    # Link 1 starts from the identity: RotZ(theta_1) directly.
    n0, n1, n2 = [ct[0], st[0], zero], [-st[0], ct[0], zero], None
    p = [params[0, 2] * n0[0], params[0, 2] * n0[1], zero + params[0, 1]]
    r = _times_fixed(n0, n1, n2, C[0])
    for i in range(1, params.shape[0]):
        c, s = ct[i], st[i]
        d, a = params[i, 1], params[i, 2]
        n0 = [r[k][0] * c + r[k][1] * s for k in range(3)]
        n1 = [r[k][1] * c - r[k][0] * s for k in range(3)]
        n2 = [r[k][2] for k in range(3)]
        for k in range(3):
            p[k] = p[k] + (a * n0[k] + d * n2[k])
        r = _times_fixed(n0, n1, n2, C[i])
    for k in range(3):
        p_out[:, k] = p[k]
        for j in range(3):
            R_out[:, k, j] = r[k][j]


def _times_fixed(n0: list, n1: list, n2: list | None, Ci: np.ndarray) -> list:
    """Rows of [n0 n1 n2] @ Ci for the columns n0, n1, n2 (lists of 3 (M,) arrays; n2 None = e_z).

    Ci[0, 1] is structurally zero for RotX(alpha) RotY(beta), so that term is skipped.
    """
    out = []
    for k in range(3):
        if n2 is None:
            z = (0.0, 0.0, 1.0)[k]
            row = [n0[k] * Ci[0, 0] + n1[k] * Ci[1, 0] + z * Ci[2, 0],
                   n1[k] * Ci[1, 1] + z * Ci[2, 1],
                   n0[k] * Ci[0, 2] + n1[k] * Ci[1, 2] + z * Ci[2, 2]]
        else:
            row = [n0[k] * Ci[0, 0] + n1[k] * Ci[1, 0] + n2[k] * Ci[2, 0],
                   n1[k] * Ci[1, 1] + n2[k] * Ci[2, 1],
                   n0[k] * Ci[0, 2] + n1[k] * Ci[1, 2] + n2[k] * Ci[2, 2]]
        out.append(row)
    return out


def fk(params: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flange pose in the base frame.

    Args:
        params: (n, 5) MDH parameters (see :mod:`armcal.calibration.robot_model`).
        q: (N, n) or (n,) joint readings, radians.

    Returns:
        R_base_flange (N, 3, 3) and p_base_flange (N, 3) in mm.
    """
    params = np.asarray(params, dtype=float)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[-1] != params.shape[0]:
        raise ValueError(f"q has {q.shape[-1]} joints, the model {params.shape[0]}")
    n = q.shape[0]
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    C = _fixed_rotations(params)
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        _fk_chunk(params, C, q[start:stop], R[start:stop], p[start:stop])
    return R, p


def apply_fixed_ends(R: np.ndarray, p: np.ndarray, T_base_frame0: np.ndarray | None,
                     T_frame6_flange: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """R_frame0_frame6 (N, 3, 3), p (N, 3) mm -> R_base_flange, p_base_flange (None: identity)."""
    if T_frame6_flange is not None:
        p = p + R @ T_frame6_flange[:3, 3]
        R = R @ T_frame6_flange[:3, :3]
    if T_base_frame0 is not None:
        p = p @ T_base_frame0[:3, :3].T + T_base_frame0[:3, 3]
        R = T_base_frame0[:3, :3] @ R
    return R, p


def fk_robot(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flange pose of a :class:`~armcal.calibration.robot_model.RobotModel`, its fixed ends
    and its gravity compliance applied: q (N, 6) or (6,) joint readings, rad ->
    R_base_flange (N, 3, 3), p_base_flange (N, 3) mm."""
    R, p = fk(robot.params, robot.effective_joints(q))
    return apply_fixed_ends(R, p, robot.T_base_frame0, robot.T_frame6_flange)


def fk_matrix(params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous T_base_flange for (N, n) joint readings in radians."""
    R, p = fk(params, q)
    T = np.zeros((R.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def chain_frames(params: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of the chain in the base frame: R_base_i (N, n+1, 3, 3), o_base_i (N, n+1, 3).

    Index 0 is the base itself (identity, origin 0), index n the flange; the last entries equal
    :func:`fk`'s result.
    """
    R_links, t_links = link_transforms(params, q)
    N, n = R_links.shape[:2]
    R = np.empty((N, n + 1, 3, 3))
    o = np.empty((N, n + 1, 3))
    R[:, 0] = np.eye(3)
    o[:, 0] = 0.0
    for i in range(n):
        o[:, i + 1] = o[:, i] + np.einsum("nij,nj->ni", R[:, i], t_links[:, i])
        R[:, i + 1] = R[:, i] @ R_links[:, i]
    return R, o


COMPLIANCE_JOINTS = (1, 2)
"""0-based joints that may carry a gravity compliance term (the shoulder and the elbow)."""
WRIST_FRAME = 4
"""Index of the chain frame taken as the wrist centre for the gravity lever."""


def compliant_joints(compliance: bool | tuple[int, ...] | list[int] | None) -> tuple[int, ...]:
    """The 0-based joints whose gravity compliance a model estimates, in
    :data:`COMPLIANCE_JOINTS` order.

    compliance: False or None (none), True (every joint of :data:`COMPLIANCE_JOINTS`: 2 and
    3), or 1-based joint numbers among them (``(2,)``: the shoulder alone). Raises
    ValueError for another joint.
    """
    if compliance is None or compliance is False:
        return ()
    if compliance is True:
        return COMPLIANCE_JOINTS
    wanted = {int(j) - 1 for j in compliance}
    if not wanted <= set(COMPLIANCE_JOINTS):
        raise ValueError(f"gravity compliance is modelled on joints "
                         f"{[j + 1 for j in COMPLIANCE_JOINTS]} only, got {sorted(j + 1 for j in wanted)}")
    return tuple(j for j in COMPLIANCE_JOINTS if j in wanted)


def gravity_levers_m(params: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 2) gravity lever of joints 2 and 3 (:data:`COMPLIANCE_JOINTS`), metres.

    The horizontal lever of the wrist centre about each joint's axis (frame 0's z up), signed
    like the torque a unit weight at the wrist centre exerts about the axis: the proxy of the
    gravity torque that a joint's compliance turns into a deflection ``dq_j = c_j * lever_j``
    (c_j in rad per m). params: (n, 5) MDH; q: (N, n) or (n,) rad.
    """
    R, o = chain_frames(params, np.atleast_2d(q))
    g = np.array([0.0, 0.0, -1.0])
    out = []
    for j in COMPLIANCE_JOINTS:
        z = R[:, j, :, 2]
        arm = o[:, WRIST_FRAME] - o[:, j]
        out.append(np.einsum("vi,vi->v", z, np.cross(arm, g)) / 1000.0)
    return np.stack(out, axis=1)
