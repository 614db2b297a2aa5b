"""Numerical inverse kinematics (position and orientation) within the joint limits.

Projected Levenberg-Marquardt (damped least squares) on all targets at once: each iteration is
one vectorised FK + Jacobian over the still-unsolved targets, the step is clipped to the joint
limits, and each target keeps its own damping (lowered after a successful step, raised after a
failed one). Targets still unsolved after ``max_iter`` are retried from a few deterministic
seeds spread over the joint ranges; any target left unsolved raises :class:`KinematicsError`.

Synopsis::

    q = solve_ik(robot, T_base_flange)             # (4, 4) -> (6,) rad, or (N, 4, 4) -> (N, 6)
    q = solve_ik(robot, T, q0=q_seed)              # seed (6,) or (N, 6) rad: picks the branch
    q = solve_ik(robot, T, params=true_params)     # another geometry, same limits

The solution found is the one the iteration reaches from the seed: give a seed near the wanted
branch (elbow up/down, wrist flip) when it matters.
"""

from __future__ import annotations

import numpy as np

from armcal.cell_config.errors import KinematicsError

from .jacobians import joint_jacobian
from .kinematics import fk
from .poses import so3_log
from .robot_model import RobotModel

ORIENTATION_WEIGHT_MM = 500.0
"""mm per rad: how orientation error is weighed against position error in the steps."""


def pose_error(R_target: np.ndarray, p_target: np.ndarray, R: np.ndarray,
               p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (N, 3) mm and base-frame rotation-vector error (N, 3) rad, target - actual."""
    e_p = p_target - p
    e_w = so3_log(R_target @ np.transpose(R, (0, 2, 1)))
    return e_p, e_w


def _iterate(params, limits, R_t, p_t, q, max_iter, tol_mm, tol_rad, links=None):
    """Projected LM from q (M, n); returns q and a converged mask (M,).

    links: the joint readings -> link angles map (a compliant model's
    ``RobotModel.effective_joints``; None: rigid). Its Jacobian is taken as the identity: the
    sag's slope is ~1e-3 of the joint's, which only slows the last step."""
    if links is None:
        def links(x):
            return x
    w = ORIENTATION_WEIGHT_MM
    n = q.shape[1]
    mu = np.full(len(q), 1e-2)
    R, p = fk(params, links(q))
    e_p, e_w = pose_error(R_t, p_t, R, p)
    cost = np.sum(e_p**2, 1) + w**2 * np.sum(e_w**2, 1)
    done = (np.linalg.norm(e_p, axis=1) < tol_mm) & (np.linalg.norm(e_w, axis=1) < tol_rad)
    eye = np.eye(n)
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        J = joint_jacobian(params, links(q[act]))
        J[:, 3:] *= w
        e = np.concatenate([e_p[act], w * e_w[act]], axis=1)
        JtJ = np.transpose(J, (0, 2, 1)) @ J
        A = JtJ + (mu[act, None, None] * (np.trace(JtJ, axis1=1, axis2=2)[:, None, None] / n
                                           + 1e-9)) * eye
        dq = np.linalg.solve(A, np.einsum("nji,nj->ni", J, e)[..., None])[..., 0]
        q_new = np.clip(q[act] + dq, limits[:, 0], limits[:, 1])
        R_n, p_n = fk(params, links(q_new))
        ep_n, ew_n = pose_error(R_t[act], p_t[act], R_n, p_n)
        cost_n = np.sum(ep_n**2, 1) + w**2 * np.sum(ew_n**2, 1)
        better = cost_n < cost[act]
        good = act[better]
        q[good], e_p[good], e_w[good], cost[good] = q_new[better], ep_n[better], ew_n[better], \
            cost_n[better]
        mu[good] = np.maximum(mu[good] / 3.0, 1e-12)
        bad = act[~better]
        mu[bad] *= 4.0
        done = (np.linalg.norm(e_p, axis=1) < tol_mm) & (np.linalg.norm(e_w, axis=1) < tol_rad)
        done |= mu > 1e8                                   # stuck: give up on this seed
        # a target stuck with a large error is not converged even though it stopped
    conv = (np.linalg.norm(e_p, axis=1) < tol_mm) & (np.linalg.norm(e_w, axis=1) < tol_rad)
    return q, conv, np.linalg.norm(e_p, axis=1), np.linalg.norm(e_w, axis=1)


def solve_ik(robot: RobotModel, T_base_flange_target: np.ndarray, q0: np.ndarray | None = None,
             *, params: np.ndarray | None = None, position_tol_mm: float = 1e-6,
             orientation_tol_rad: float = 1e-9, max_iter: int = 100,
             restarts: int = 32, seed: int = 0) -> np.ndarray:
    """Joint readings (rad) that put the flange at each target pose, within the joint limits.

    Args:
        robot: limits (and, unless ``params`` is given, geometry) come from here.
        T_base_flange_target: (4, 4) or (N, 4, 4) target flange poses, mm, in the robot's base
            and flange frames (its fixed ends, if any, are applied; ``params`` replaces only the
            chain between them).
        q0: seed (n,) or (N, n) rad; default ``robot.home``. Clipped into the limits.
        params: (n, 5) geometry to invert instead of ``robot.params``.
        position_tol_mm, orientation_tol_rad: convergence tolerances.
        max_iter: iterations per attempt; restarts: extra seeds tried for unsolved targets.
        seed: seeds the restart generator (results are deterministic).

    Returns:
        (n,) for one target, else (N, n) joint readings in radians.

    Raises:
        KinematicsError: some target is unreachable within the limits (names the targets).
    """
    single = np.asarray(T_base_flange_target).ndim == 2
    q, conv, err_p, err_w = solve_ik_each(robot, T_base_flange_target, q0, params=params,
                                          position_tol_mm=position_tol_mm,
                                          orientation_tol_rad=orientation_tol_rad,
                                          max_iter=max_iter, restarts=restarts, seed=seed)
    if not np.all(conv):
        bad = np.flatnonzero(~conv)
        shown = ", ".join(str(i) for i in bad[:5]) + (" ..." if bad.size > 5 else "")
        raise KinematicsError(
            f"no joint solution within the limits for {bad.size} of {len(conv)} target(s) (index "
            f"{shown}); remaining error {err_p[bad[0]]:.3g} mm, {np.rad2deg(err_w[bad[0]]):.3g} deg")
    return q[0] if single else q


def solve_ik_each(robot: RobotModel, T_base_flange_target: np.ndarray, q0: np.ndarray | None = None,
                  *, params: np.ndarray | None = None, position_tol_mm: float = 1e-6,
                  orientation_tol_rad: float = 1e-9, max_iter: int = 100, restarts: int = 32,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_ik` for many targets that need not all be reachable: no exception.

    Returns:
        q (N, n) rad (the last iterate where not solved), solved (N,) bool, and the remaining
        position (N,) mm and orientation (N,) rad errors.
    """
    T = np.asarray(T_base_flange_target, dtype=float).reshape(-1, 4, 4)
    if not np.all(np.isfinite(T)):
        raise KinematicsError("IK target pose contains NaN or infinite values")
    T = _chain_targets(robot, T)
    params = robot.params if params is None else np.asarray(params, dtype=float)
    limits = robot.limits
    N, n = len(T), robot.n_joints
    q_seed = robot.home if q0 is None else np.asarray(q0, dtype=float)
    q = np.clip(np.broadcast_to(q_seed, (N, n)).astype(float), limits[:, 0], limits[:, 1])
    R_t, p_t = T[:, :3, :3], T[:, :3, 3]
    links = robot.effective_joints if robot.compliance_rad_per_m is not None else None
    q, conv, err_p, err_w = _iterate(params, limits, R_t, p_t, q, max_iter, position_tol_mm,
                                     orientation_tol_rad, links)
    rng = np.random.default_rng(seed)
    for _ in range(restarts):
        todo = np.flatnonzero(~conv)
        if todo.size == 0:
            break
        # Seeds spread over the ranges (wide limits like +-360 deg capped to +-pi).
        lo, hi = np.maximum(limits[:, 0], -np.pi), np.minimum(limits[:, 1], np.pi)
        q_try = rng.uniform(lo, hi, (todo.size, n))
        q_r, conv_r, ep_r, ew_r = _iterate(params, limits, R_t[todo], p_t[todo], q_try, max_iter,
                                           position_tol_mm, orientation_tol_rad, links)
        q[todo[conv_r]] = q_r[conv_r]
        conv[todo[conv_r]] = True
        err_p[todo[conv_r]], err_w[todo[conv_r]] = ep_r[conv_r], ew_r[conv_r]
    return q, conv, err_p, err_w


def _chain_targets(robot: RobotModel, T_base_flange: np.ndarray) -> np.ndarray:
    """(N, 4, 4) flange targets in the base frame -> T_frame0_frame6 targets of the MDH chain."""
    if robot.T_base_frame0 is not None:
        T_base_flange = np.linalg.inv(robot.T_base_frame0) @ T_base_flange
    if robot.T_frame6_flange is not None:
        T_base_flange = T_base_flange @ np.linalg.inv(robot.T_frame6_flange)
    return T_base_flange
