"""Kinematic parameter identification from measured end points (the paper's Sec. 1.2, made robust).

Measurement model: the end point (flange origin) of configuration k is measured in a frame M
whose axes are ``R_meas_base`` and whose origin is unknown::

    m_k = R_meas_base @ p_base(params, q_k) + t_meas_base          (mm)

``R_meas_base = R_known @ Rz(c) @ Ry(b) @ Rx(a)``: ``R_known`` is given (identity by default:
axes parallel to the base), the small angles are estimated when ``frame_rotation`` is ``z``
(c only) or ``full`` (a, b, c).

Two residual models carry the same information:
- ``absolute`` (default): r_k = R p_k + t - m_k for every fitted point, t estimated.
- ``displacement`` (the paper): r_k = R (p_k - p_c) - (m_k - m_c), k != c. Every residual
  then carries the centre point's noise, so the residuals are correlated; measured in
  docs/identification.md, the absolute model is as good or better.

Solvers:
- ``lm`` (default): Levenberg-Marquardt (scipy.optimize.least_squares, analytic Jacobian,
  x_scale from the parameter units), regularised toward nominal by ``regularisation``:
  - ``prior`` (default): MAP estimate (calibration/prior_fit.py). The prior on the deviations
    from nominal is isotropic in a workspace metric (how much a deviation changes the arm's
    shape around the data's centre at 1x/2x/4x its joint spread and over the whole joint
    range), sized by the tolerances ``prior_length_mm`` / ``prior_angle_deg`` (plus a share
    of the per-parameter tolerance prior). Among the deviations the data allow it takes the
    one that changes the arm least where it was not measured; the noise sigma it is weighed
    against is given (``noise_mm``) or estimated from the residuals to consistency.
  - ``tolerance``: MAP with an independent Gaussian prior per parameter (the tolerances).
  - ``cv``: ridge toward nominal with its strength chosen by exact leave-one-point-out
    cross-validation of the linearised problem (the previous default). On the paper's
    fixed-orientation design CV on the same manifold rewards near-singular directions, and
    the arm can end worse than nominal at other orientations (docs/identification.md).
  - ``none``: plain LM on the determined set.
  With ``prior`` and ``tolerance`` only what no data of this kind can determine (checked on
  generic configurations) is held at nominal; with ``cv`` and ``none`` everything this data
  cannot determine is held.
- ``gn``: the paper's Gauss-Newton with the pseudo-inverse of the stacked Jacobian on every
  parameter, kept for comparison. It amplifies noise on near-singular data.

Synopsis::

    res = identify(robot, q_rad, m_mm, holdout=0.2, seed=1)
    res.robot                      # identified RobotModel (save with cell_config.save_robot)
    res.std_error                  # (P,) posterior standard errors, nan where held at nominal
    res.std_error_unregularised    # (P,) what the data alone determines (no prior, no ridge)
    res.identifiability.held       # names of parameters the data cannot determine
    res.stats["after"]["holdout"]  # {"max", "mean", "std", "rms", "n"} in mm
    res.to_report()                # plain dict for YAML
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from armcal.cell_config.errors import IdentificationError, InputDataError
from .identifiability import Identifiability, analyse, project_out
from .prior_fit import (posterior_covariance, prior_sigmas, solve_map, workspace_configurations,
                        workspace_grams, workspace_prior_root)
from .jacobians import params_to_vector, position_jacobian_params, vector_to_params
from .kinematics import fk
from .robot_model import ANGLE_KINDS, RobotModel

METHODS = ("lm", "gn")
REGULARISATIONS = ("prior", "tolerance", "cv", "none")
DEFAULT_PRIOR_LENGTH_MM = 1.0
"""Default prior sigma of a length deviation (d, a) from nominal, mm."""
DEFAULT_PRIOR_ANGLE_DEG = 0.1
"""Default prior sigma of an angle deviation (theta, alpha, beta) from nominal, deg."""
RESIDUALS = ("absolute", "displacement")
FRAME_ROTATIONS = ("none", "z", "full")
_ANGLE_SLOTS = {"none": [], "z": [2], "full": [0, 1, 2]}


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def frame_rotation_matrix(R_known: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """R_meas_base = R_known @ Rz(c) @ Ry(b) @ Rx(a) for angles (a, b, c) in radians."""
    a, b, c = angles
    return R_known @ _rot(2, c) @ _rot(1, b) @ _rot(0, a)


class _Problem:
    """Residuals and Jacobian for one data set; x = [free kin params, frame angles, t]."""

    def __init__(self, robot: RobotModel, q: np.ndarray, m: np.ndarray, centre: int,
                 residual: str, frame_rotation: str, R_known: np.ndarray, free: np.ndarray):
        self.robot, self.q, self.m, self.centre = robot, q, m, centre
        self.residual_kind = residual
        self.R_known = R_known
        self.x_nom = params_to_vector(robot.params, robot.has_beta)
        self.free = np.asarray(free, dtype=int)
        self.angle_slots = _ANGLE_SLOTS[frame_rotation]
        self.n_t = 3 if residual == "absolute" else 0
        self.others = np.array([k for k in range(len(q)) if k != centre], dtype=int)

    def with_free(self, free: np.ndarray) -> "_Problem":
        """The same data and frame model with another set of free kinematic parameters."""
        other = copy.copy(self)
        other.free = np.asarray(free, dtype=int)
        return other

    @property
    def n_nuisance(self) -> int:
        return len(self.angle_slots) + self.n_t

    def split(self, x: np.ndarray):
        F, A = len(self.free), len(self.angle_slots)
        kin = self.x_nom.copy()
        kin[self.free] = x[:F]
        angles = np.zeros(3)
        angles[self.angle_slots] = x[F:F + A]
        t = x[F + A:] if self.n_t else np.zeros(3)
        return kin, angles, t

    def params(self, kin: np.ndarray) -> np.ndarray:
        return vector_to_params(kin, self.robot.params, self.robot.has_beta)

    def _points(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Model points and measured points entering the residual: (n_res, 3) each."""
        if self.residual_kind == "absolute":
            return p, self.m
        c, o = self.centre, self.others
        return p[o] - p[c], self.m[o] - self.m[c]

    def residual(self, x: np.ndarray) -> np.ndarray:
        kin, angles, t = self.split(x)
        _, p = fk(self.params(kin), self.q)
        R = frame_rotation_matrix(self.R_known, angles)
        v, mv = self._points(p)
        return (v @ R.T + t - mv).ravel()

    def jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n_res*3, P) w.r.t. every kinematic parameter and (n_res*3, K) w.r.t. the nuisance."""
        kin, angles, _ = self.split(x)
        params = self.params(kin)
        _, p = fk(params, self.q)
        Jp = position_jacobian_params(params, self.q, self.robot.has_beta)
        v, _ = self._points(p)
        if self.residual_kind == "displacement":
            Jp = Jp[self.others] - Jp[self.centre]
        R = frame_rotation_matrix(self.R_known, angles)
        J_kin = np.einsum("ij,njp->nip", R, Jp).reshape(-1, Jp.shape[2])
        a, b, c = angles
        Rz, Ry = _rot(2, c), _rot(1, b)
        R_e = Rz @ Ry @ _rot(0, a)
        ve = v @ R_e.T
        axes = {0: Rz @ Ry @ np.array([1.0, 0, 0]), 1: Rz @ np.array([0, 1.0, 0]),
                2: np.array([0, 0, 1.0])}
        cols = [(np.cross(axes[s], ve) @ self.R_known.T).ravel() for s in self.angle_slots]
        if self.n_t:
            for i in range(3):
                e = np.zeros((len(v), 3))
                e[:, i] = 1.0
                cols.append(e.ravel())
        J_nui = np.stack(cols, axis=1) if cols else np.zeros((J_kin.shape[0], 0))
        return J_kin, J_nui

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        J_kin, J_nui = self.jacobians(x)
        return np.concatenate([J_kin[:, self.free], J_nui], axis=1)

    def initial(self) -> np.ndarray:
        """Nominal free params, zero angles, origin from the mean offset (absolute model)."""
        x = np.concatenate([self.x_nom[self.free], np.zeros(len(self.angle_slots))])
        if self.n_t:
            _, p = fk(self.robot.params, self.q)
            t0 = np.mean(self.m - p @ self.R_known.T, axis=0)
            x = np.concatenate([x, t0])
        return x

    def n_groups(self) -> int:
        return len(self.q) if self.residual_kind == "absolute" else len(self.others)


def parameter_scale(robot: RobotModel, length_scale_mm: float) -> np.ndarray:
    """(P,) mm-equivalent per unit of each existing parameter: 1 for mm, L for rad."""
    return np.array([length_scale_mm if name.rstrip("0123456789") in ANGLE_KINDS else 1.0
                     for name in robot.parameter_names()])


def error_stats(errors_mm: np.ndarray) -> dict | None:
    """{"max", "mean", "std", "rms", "n"} of per-point error norms (mm); None when empty."""
    e = np.asarray(errors_mm, float)
    if e.size == 0:
        return None
    return {"max": float(e.max()), "mean": float(e.mean()), "std": float(e.std()),
            "rms": float(np.sqrt(np.mean(e**2))), "n": int(e.size)}


@dataclass
class IdentificationResult:
    """Everything an identification produced; ``to_report()`` gives the YAML report body.

    Vectors are over the existing parameters in ``RobotModel.parameter_index()`` order, in
    mm (d, a) and radians (theta, alpha, beta).
    """

    robot: RobotModel
    nominal: RobotModel
    names: list[str]
    nominal_vector: np.ndarray
    identified_vector: np.ndarray
    std_error: np.ndarray
    identifiability: Identifiability
    R_meas_base: np.ndarray
    t_meas_base: np.ndarray
    frame_angles: np.ndarray
    stats: dict
    solver: dict
    fit_index: np.ndarray
    holdout_index: np.ndarray
    residual_sigma_mm: float
    regularisation: dict = field(default_factory=dict)
    std_error_unregularised: np.ndarray | None = None
    """(P,) standard errors the data alone would give (no ridge); nan where held."""

    @property
    def delta(self) -> np.ndarray:
        return self.identified_vector - self.nominal_vector

    def predict_measurements(self, q: np.ndarray) -> np.ndarray:
        """(N, 3) end points of the identified model in the measurement frame, mm."""
        _, p = fk(self.robot.params, q)
        return p @ self.R_meas_base.T + self.t_meas_base

    def parameter_table(self) -> list[dict]:
        """One row per parameter in user units (mm, deg)."""
        rows = []
        held = set(self.identifiability.held)
        for k, name in enumerate(self.names):
            angle = name.rstrip("0123456789") in ANGLE_KINDS
            f = np.rad2deg if angle else (lambda v: v)
            se = self.std_error[k]
            se0 = np.nan if self.std_error_unregularised is None else \
                self.std_error_unregularised[k]
            rows.append({
                "name": name, "unit": "deg" if angle else "mm",
                "nominal": float(f(self.nominal_vector[k])),
                "identified": float(f(self.identified_vector[k])),
                "delta": float(f(self.delta[k])),
                "std_error": None if not np.isfinite(se) else float(f(se)),
                "std_error_unregularised": None if not np.isfinite(se0) else float(f(se0)),
                "status": "held_at_nominal" if name in held else "identified",
            })
        return rows

    def to_report(self) -> dict:
        return {
            "parameters": self.parameter_table(),
            "identifiability": self.identifiability.to_dict(),
            "measurement_frame": {
                "R_meas_base": [[float(v) for v in row] for row in self.R_meas_base],
                "t_meas_base_mm": [float(v) for v in self.t_meas_base],
                "estimated_angles_deg": [float(v) for v in np.rad2deg(self.frame_angles)],
            },
            "solver": self.solver,
            "regularisation": self.regularisation,
            "residual_sigma_mm": float(self.residual_sigma_mm),
            "statistics_mm": self.stats,
            "points": {"fitted": int(self.fit_index.size), "held_out": int(self.holdout_index.size)},
        }


def _loo_cv(A_perp: np.ndarray, Q_n: np.ndarray, y: np.ndarray, lams: np.ndarray) -> np.ndarray:
    """Leave-one-point-out squared prediction errors (n_lams, n_points) of the linear ridge fit.

    The fit is y ~ A u + J_N x_N with penalty lam^2 |u|^2; its hat matrix is
    P_N + U diag(s^2 / (s^2 + lam^2)) U^T with U, s from the SVD of the nuisance-projected A.
    Leaving out point k (3 rows) changes its residual to (I - H_kk)^-1 e_k exactly.
    """
    m = A_perp.shape[0]
    g = m // 3
    U, s, _ = np.linalg.svd(A_perp, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size else np.zeros(0, bool)
    U, s = U[:, keep], s[keep]
    Ug = U.reshape(g, 3, -1)
    Qg = Q_n.reshape(g, 3, -1)
    PN_kk = np.einsum("gik,gjk->gij", Qg, Qg)
    PN_y = Q_n @ (Q_n.T @ y)
    beta = U.T @ y
    out = np.empty((len(lams), g))
    eye = np.eye(3)
    for i, lam in enumerate(lams):
        f = np.zeros_like(s) if np.isinf(lam) else s**2 / (s**2 + lam**2)
        e = y - PN_y - U @ (f * beta)
        H_kk = PN_kk + np.einsum("gik,k,gjk->gij", Ug, f, Ug)
        M = eye - H_kk
        if np.min(np.abs(np.linalg.det(M))) < 1e-12:     # a point that alone fixes a direction
            out[i] = np.inf
            continue
        e_cv = np.linalg.solve(M, e.reshape(g, 3, 1))
        out[i] = np.sum(e_cv[..., 0] ** 2, axis=1)
    return out


def _ridge_step(problem: _Problem, x: np.ndarray, w_free: np.ndarray, regularise: bool,
                lam_fixed: float | None = None) -> tuple[np.ndarray, float, dict]:
    """One Gauss-Newton step of the ridge problem, with lambda chosen by LOO-CV at x.

    Linearised at x: r ~ A u + J_N x_N - y with u the scaled deviation from nominal. The ridge
    solution is u = V diag(s / (s^2 + lam^2)) U^T y (SVD of the nuisance-projected A), x_N by
    least squares on the rest. Returns the new x, the lambda used and CV figures.
    """
    F = len(problem.free)
    r = problem.residual(x)
    J_kin, J_nui = problem.jacobians(x)
    A = J_kin[:, problem.free] / w_free
    u_c = (x[:F] - problem.x_nom[problem.free]) * w_free
    y = A @ u_c + J_nui @ x[F:] - r
    Q_n = np.linalg.qr(J_nui)[0] if J_nui.shape[1] else np.zeros((len(r), 0))
    A_perp = project_out(A, J_nui)
    U, s, Vt = np.linalg.svd(A_perp, full_matrices=False)
    info: dict = {}
    if lam_fixed is not None:
        lam = lam_fixed
    elif not regularise or s.size == 0:
        lam = 0.0
    else:
        grid = np.logspace(np.log10(max(s[-1], s[0] * 1e-12)) - 3, np.log10(s[0]) + 1, 40)
        lams = np.concatenate([[0.0], grid, [np.inf]])
        per_point = _loo_cv(A_perp, Q_n, y, lams)
        cv = per_point.sum(axis=1)
        best = int(np.argmin(cv))
        # One-standard-error rule: the strongest regularisation whose CV error is within one
        # standard error of the minimum. The CV curve is flat along weakly determined
        # directions; this picks the end of the flat part nearest nominal, and is stable.
        se = float(np.std(per_point[best]) * np.sqrt(per_point.shape[1]))
        chosen = int(np.max(np.flatnonzero(cv <= cv[best] + se)))
        lam = float(lams[chosen])
        info = {"cv_chosen_mm2": float(cv[chosen]), "cv_min_mm2": float(cv[best]),
                "cv_min_std_error_mm2": se, "cv_at_zero_mm2": float(cv[0]),
                "cv_at_nominal_mm2": float(cv[-1]), "lambda_at_cv_min": _num(lams[best])}
    if np.isinf(lam):
        u = np.zeros(F)
    else:
        keep = s > s[0] * 1e-15 if s.size else np.zeros(0, bool)
        sk = s[keep]
        u = Vt[keep].T @ (sk / (sk**2 + lam**2) * (U[:, keep].T @ y))
    x_new = x.copy()
    x_new[:F] = problem.x_nom[problem.free] + u / w_free
    if J_nui.shape[1]:
        x_new[F:] = np.linalg.lstsq(J_nui, y - A @ u, rcond=None)[0]
    return x_new, lam, info


def _ridge_cost(problem: _Problem, x: np.ndarray, w_free: np.ndarray, lam: float) -> float:
    F = len(problem.free)
    r = problem.residual(x)
    pen = 0.0 if lam == 0 or np.isinf(lam) else lam**2 * float(
        np.sum(((x[:F] - problem.x_nom[problem.free]) * w_free) ** 2))
    return float(r @ r) + pen


def _solve_lm(problem: _Problem, x0: np.ndarray, w: np.ndarray, lam: float, max_nfev: int):
    F = len(problem.free)
    x_nom_free = problem.x_nom[problem.free]
    w_free = w[:F]
    if np.isinf(lam):
        # Nominal kinematics: only the nuisance parameters move.
        res = _solve_lm(problem.with_free(np.zeros(0, dtype=int)), x0[F:], w[F:], 0.0, max_nfev)
        res.x = np.concatenate([x_nom_free, res.x])
        return res

    def fun(x):
        r = problem.residual(x)
        if lam > 0:
            r = np.concatenate([r, lam * w_free * (x[:F] - x_nom_free)])
        return r

    def jac(x):
        J = problem.jacobian(x)
        if lam > 0:
            reg = np.zeros((F, J.shape[1]))
            reg[np.arange(F), np.arange(F)] = lam * w_free
            J = np.concatenate([J, reg], axis=0)
        return J

    method = "lm" if len(fun(x0)) >= len(x0) else "trf"
    return scipy.optimize.least_squares(fun, x0, jac=jac, method=method, x_scale=1.0 / w,
                                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)


def _solve_gn(problem: _Problem, x0: np.ndarray, max_iter: int = 50):
    """The paper's Gauss-Newton: x <- x - pinv(J) r, every parameter free."""
    x = x0.copy()
    cost0 = float(np.sum(problem.residual(x) ** 2))
    it = 0
    for it in range(1, max_iter + 1):
        r = problem.residual(x)
        J = problem.jacobian(x)
        # MATLAB's default pinv tolerance (max(m, n) * eps * sigma_max), as the paper would use
        dx = -np.linalg.pinv(J, rcond=max(J.shape) * np.finfo(float).eps) @ r
        x = x + dx
        cost = float(np.sum(problem.residual(x) ** 2))
        if not np.isfinite(cost) or cost > 1e6 * max(cost0, 1e-12) + 1e6:
            raise IdentificationError(f"Gauss-Newton diverged at iteration {it} "
                                      f"(sum of squares {cost:.3g} mm^2)")
        if np.max(np.abs(dx)) < 1e-12:
            return x, it, True
    return x, it, False


def _split_holdout(n: int, centre: int, holdout: float, seed: int,
                   holdout_index: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    if holdout_index is not None:
        hold = np.unique(np.asarray(holdout_index, dtype=int))
        if np.any((hold < 0) | (hold >= n)) or centre in hold:
            raise InputDataError("holdout_index must be valid row indices excluding the centre")
    else:
        if not 0.0 <= holdout < 1.0:
            raise InputDataError(f"holdout fraction must be in [0, 1), got {holdout}")
        others = np.array([k for k in range(n) if k != centre])
        n_hold = int(round(holdout * n))
        hold = np.sort(np.random.default_rng(seed).choice(others, n_hold, replace=False)) \
            if n_hold else np.zeros(0, dtype=int)
    fit = np.setdiff1d(np.arange(n), hold)
    return fit, hold


def _frame_only(robot, params, q, m, centre, frame_rotation, R_known):
    """Best measurement frame (angles, t) for fixed kinematics, by least squares."""
    model = robot.with_params(params)
    prob = _Problem(model, q, m, centre, "absolute", frame_rotation, R_known, np.zeros(0, int))
    x0 = prob.initial()
    L = float(np.sqrt(np.mean(np.sum(fk(params, q)[1] ** 2, axis=1))))
    w = np.concatenate([np.full(len(prob.angle_slots), L), np.ones(3)])
    res = _solve_lm(prob, x0, w, 0.0, 200)
    _, angles, t = prob.split(res.x)
    return frame_rotation_matrix(R_known, angles), t


def _errors(params, q, m, R, t, centre, idx):
    """Per-point position errors (frame fitted) and the paper's displacement errors."""
    _, p = fk(params, q)
    pos = np.linalg.norm(p[idx] @ R.T + t - m[idx], axis=1)
    others = idx[idx != centre]
    disp = np.linalg.norm((p[others] - p[centre]) @ R.T - (m[others] - m[centre]), axis=1)
    return pos, disp


def identify(robot: RobotModel, q: np.ndarray, m: np.ndarray, *, centre: int = 0,
             method: str = "lm", residual: str = "absolute", frame_rotation: str = "none",
             R_meas_base: np.ndarray | None = None, holdout: float = 0.0, seed: int = 0,
             holdout_index: np.ndarray | None = None, regularise: bool = True,
             max_nfev: int = 30, regularisation: str = "prior",
             prior_length_mm: float = DEFAULT_PRIOR_LENGTH_MM,
             prior_angle_deg: float = DEFAULT_PRIOR_ANGLE_DEG,
             noise_mm: float | None = None) -> IdentificationResult:
    """Identify the MDH parameters of ``robot`` from measured end points.

    Args:
        robot: nominal model (start point, regularisation target, limits kept).
        q: (N, n) joint readings, rad. m: (N, 3) measured end points, mm, measurement frame.
        centre: row of the centre configuration (displacement residuals, paper statistics).
        method: ``lm`` (default, robust) or ``gn`` (the paper's Gauss-Newton).
        residual: ``absolute`` (default, unknown frame origin) or ``displacement``.
        frame_rotation: ``none``, ``z`` or ``full``: what of the measurement axes to estimate
            on top of ``R_meas_base`` (known rotation, default identity).
        holdout: fraction of rows (never the centre) kept out of the fit for validation, drawn
            with ``seed``; or give ``holdout_index`` explicitly.
        regularisation: ``lm`` only. ``prior`` (default): MAP with a Gaussian prior on every
            parameter's deviation from nominal (``prior_length_mm`` for d and a,
            ``prior_angle_deg`` for theta, alpha, beta: the size of the errors you expect on
            this arm), weighed against the noise sigma (``noise_mm`` if known, else estimated
            from the residuals to consistency). ``cv``: the ridge toward nominal with its
            strength chosen by leave-one-point-out cross-validation. ``none``: plain LM on
            the determined set.
        regularise: ``False`` is the older spelling of ``regularisation="none"``.

    Raises:
        InputDataError: shapes, non-finite values, fewer fitted points than determinable
            parameters. IdentificationError: the solver failed or diverged.
    """
    t_start = time.perf_counter()
    if not regularise:
        regularisation = "none"
    if regularisation not in REGULARISATIONS:
        raise InputDataError(f"regularisation must be one of {', '.join(REGULARISATIONS)}, "
                             f"got {regularisation!r}")
    if not (np.isfinite(prior_length_mm) and prior_length_mm > 0 and np.isfinite(prior_angle_deg)
            and prior_angle_deg > 0):
        raise InputDataError(f"prior sigmas must be positive numbers, got {prior_length_mm} mm "
                             f"and {prior_angle_deg} deg")
    if noise_mm is not None and not (np.isfinite(noise_mm) and noise_mm > 0):
        raise InputDataError(f"noise_mm must be a positive number, got {noise_mm}")
    if method not in METHODS:
        raise InputDataError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if residual not in RESIDUALS:
        raise InputDataError(f"residual must be one of {', '.join(RESIDUALS)}, got {residual!r}")
    if frame_rotation not in FRAME_ROTATIONS:
        raise InputDataError(f"frame_rotation must be one of {', '.join(FRAME_ROTATIONS)}, "
                             f"got {frame_rotation!r}")
    q = np.asarray(q, float)
    m = np.asarray(m, float)
    if q.ndim != 2 or q.shape[1] != robot.n_joints or m.shape != (len(q), 3):
        raise InputDataError(f"expected q (N, {robot.n_joints}) and m (N, 3), got {q.shape} "
                             f"and {m.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(m))):
        raise InputDataError("joint readings and measured points must be finite numbers")
    N = len(q)
    if not 0 <= centre < N:
        raise InputDataError(f"centre row {centre} out of range (N = {N})")
    R_known = np.eye(3) if R_meas_base is None else np.asarray(R_meas_base, float)
    fit, hold = _split_holdout(N, centre, holdout, seed, holdout_index)
    c_fit = int(np.flatnonzero(fit == centre)[0])
    qf, mf = q[fit], m[fit]

    names = robot.parameter_names()
    P = len(names)
    L = float(np.sqrt(np.mean(np.sum(fk(robot.params, qf)[1] ** 2, axis=1))))
    scale = parameter_scale(robot, L)
    prior_sd = prior_sigmas(names, prior_length_mm, np.deg2rad(prior_angle_deg))

    full = _Problem(robot, qf, mf, c_fit, residual, frame_rotation, R_known, np.arange(P))
    x_init = full.initial()
    J_kin, J_nui = full.jacobians(x_init)
    ana = analyse(J_kin, J_nui, names, scale, length_scale_mm=L)
    if ana.rank == 0:
        raise IdentificationError("no kinematic parameter is determined by these measurements")
    if len(fit) < ana.rank:
        raise InputDataError(f"{len(fit)} fitted points, fewer than the {ana.rank} parameters "
                             f"they would have to determine")
    if full.n_groups() * 3 < ana.rank + full.n_nuisance:
        raise InputDataError(f"{len(fit)} fitted points give fewer equations than unknowns")

    reg_info: dict = {"kind": "none"}
    mode = regularisation
    lam_history: list[float] = []
    map_sigma = None
    lm_converged = False
    if method == "gn":
        x, iterations, gn_converged = _solve_gn(full, x_init)
        problem, nfev = full, iterations
        status = 1 if gn_converged else 0
        message = "Gauss-Newton (pseudo-inverse)" + ("" if gn_converged else
                                                     ": iteration limit, step not settled")
    else:
        # Solve on the determined set, then re-analyse at the solution: a parameter that is
        # blind at nominal (theta6 while a6 = 0) can be determined at the identified geometry.
        prior_mode = mode in ("prior", "tolerance")
        if prior_mode:
            # With a prior, only what no data of this kind can see is held (checked on generic
            # configurations); what this data leaves weak or blind is left to the prior.
            ana_gen = _generic_analysis(robot, robot.params, residual, frame_rotation, R_known,
                                        names, scale, L)
            free = np.sort(ana_gen.free)
            ws_grams = workspace_grams(robot, workspace_configurations(
                robot, q[centre], qf.std(axis=0), np.random.default_rng(0)))
        else:
            free = np.sort(ana.free)
        x_kin, x_nui = full.x_nom.copy(), x_init[P:]
        nfev, rounds = 0, 0
        for rounds in range(1, 4):
            problem = full.with_free(free)
            w = np.concatenate([scale[free], np.full(len(problem.angle_slots), L),
                                np.ones(problem.n_t)])
            x = np.concatenate([x_kin[free], x_nui])
            if prior_mode:
                prior_root = (workspace_prior_root(ws_grams, prior_sd[free], free)
                              if mode == "prior" else np.diag(1.0 / prior_sd[free]))
                x, map_sigma, info = solve_map(problem, x, w, prior_root, noise_mm, max_nfev)
                nfev += int(info.get("function_evaluations", 0))
                status, message = int(info["status"]), str(info["message"])
                if not np.all(np.isfinite(x)):
                    raise IdentificationError("Levenberg-Marquardt produced non-finite "
                                              "parameters")
            else:
                x, lam, info, lam_history, iters = _iterate_ridge(problem, x, w, mode == "cv")
                res = _solve_lm(problem, x, w, lam, max_nfev)      # polish at the chosen lambda
                nfev += int(res.nfev) + iters
                if not np.all(np.isfinite(res.x)):
                    raise IdentificationError("Levenberg-Marquardt produced non-finite "
                                              "parameters")
                if _ridge_cost(problem, res.x, w[:len(free)], lam) <= \
                        _ridge_cost(problem, x, w[:len(free)], lam):
                    x = res.x
                status, message = int(res.status), str(res.message)
            lm_converged = status > 0
            if status < 0:
                raise IdentificationError(f"Levenberg-Marquardt failed: {message}")
            x_kin, _, _ = problem.split(x)
            x_nui = x[len(free):]
            J_kin, J_nui = full.jacobians(np.concatenate([x_kin, x_nui]))
            ana_here = analyse(J_kin, J_nui, names, scale, length_scale_mm=L)
            if prior_mode:
                gen = _generic_analysis(robot, problem.params(x_kin), residual, frame_rotation,
                                        R_known, names, scale, L)
                same = set(gen.free.tolist()) == set(free.tolist())
                ana = _with_held(ana_here, free, names)
                if same or rounds == 3:
                    break
                free = np.sort(gen.free)
                continue
            same = set(ana_here.free.tolist()) == set(free.tolist())
            if same:
                ana = ana_here
            if same or rounds == 3:
                break          # (after 3 rounds keep the analysis the last solve used)
            ana, free = ana_here, np.sort(ana_here.free)
        iterations = rounds
        if mode == "cv":
            reg_info = {"kind": "cv", "description": "ridge toward nominal, leave-one-point-out "
                        "CV", "lambda_scaled": _num(lam),
                        "lambda_history": [_num(v) for v in lam_history], **info}
        elif prior_mode:
            reg_info = {"kind": mode, "description": (
                            "MAP, prior isotropic in the workspace metric, sized by the "
                            "tolerances" if mode == "prior" else
                            "MAP, independent Gaussian prior per parameter (the tolerances)"),
                        "prior_length_mm": float(prior_length_mm),
                        "prior_angle_deg": float(prior_angle_deg),
                        "noise": "given" if noise_mm is not None else "estimated",
                        "noise_sigma_mm": float(map_sigma),
                        "sigma_history_mm": info["sigma_history_mm"],
                        "effective_parameters": float(info["effective_parameters"]),
                        "passes": int(info["passes"])}

    kin, angles, t = problem.split(x)
    params = problem.params(kin)
    identified = robot.with_params(params)
    R_final = frame_rotation_matrix(R_known, angles)
    if residual == "displacement":
        t = np.mean(mf - fk(params, qf)[1] @ R_final.T, axis=0)

    # standard errors from the residual covariance (ridge-aware sandwich form)
    r = problem.residual(x)
    Jz_w = np.concatenate([scale[problem.free], np.full(len(problem.angle_slots), L),
                           np.ones(problem.n_t)])
    J_final = problem.jacobian(x)
    Az = J_final / Jz_w
    lam_final = lam_history[-1] if lam_history else 0.0
    pen = np.zeros(Az.shape[1])
    if np.isfinite(lam_final) and method == "lm":
        pen[:len(problem.free)] = lam_final**2
    AtA = Az.T @ Az
    Minv = np.linalg.pinv(AtA + np.diag(pen)) if np.isfinite(lam_final) else None
    std_error = np.full(P, np.nan)
    if Minv is not None:
        dof = len(r) - float(np.trace(Minv @ AtA))
        sigma2 = float(r @ r) / max(dof, 1.0)
        cov = sigma2 * Minv @ AtA @ Minv
        se = np.sqrt(np.maximum(np.diag(cov)[:len(problem.free)], 0.0)) / scale[problem.free]
        std_error[problem.free] = se
        sigma = float(np.sqrt(sigma2))
    else:
        sigma = float(np.sqrt(r @ r / max(len(r) - problem.n_nuisance, 1)))
    if method == "lm" and mode in ("prior", "tolerance"):
        # Posterior covariance: data and prior together, at the consistent noise sigma.
        sigma = float(map_sigma)
        cov = posterior_covariance(J_final, len(problem.free), prior_root, Jz_w, sigma)
        std_error[problem.free] = np.sqrt(np.maximum(np.diag(cov)[:len(problem.free)], 0.0))
    # What the data alone says (no ridge): large where the ridge holds a weak direction.
    std_error_data = np.full(P, np.nan)
    cov0 = sigma**2 * np.linalg.pinv(AtA)
    std_error_data[problem.free] = np.sqrt(np.maximum(np.diag(cov0)[:len(problem.free)], 0.0)) \
        / scale[problem.free]
    for name in ana.held:
        std_error[names.index(name)] = np.nan
        std_error_data[names.index(name)] = np.nan

    # before / after statistics (frame fitted on the fitted points for both)
    R0, t0 = _frame_only(robot, robot.params, qf, mf, c_fit, frame_rotation, R_known)
    stats = {}
    for label, prm, Rx, tx in (("before", robot.params, R0, t0), ("after", params, R_final, t)):
        pos_f, disp_f = _errors(prm, q, m, Rx, tx, centre, fit)
        pos_h, disp_h = _errors(prm, q, m, Rx, tx, centre, hold)
        stats[label] = {"fit": error_stats(pos_f), "holdout": error_stats(pos_h),
                        "fit_displacement": error_stats(disp_f),
                        "holdout_displacement": error_stats(disp_h)}

    solver = {"method": method, "residual": residual, "frame_rotation": frame_rotation,
              "iterations": int(iterations), "function_evaluations": int(nfev),
              "status": int(status), "message": message,
              "converged": bool(status > 0 if method == "gn" else lm_converged),
              "time_s": float(time.perf_counter() - t_start), "length_scale_mm": L,
              "rank_tol": 1e-8}
    return IdentificationResult(
        robot=identified, nominal=robot, names=names,
        nominal_vector=params_to_vector(robot.params, robot.has_beta),
        identified_vector=kin, std_error=std_error, identifiability=ana,
        R_meas_base=R_final, t_meas_base=np.asarray(t, float), frame_angles=angles,
        stats=stats, solver=solver, fit_index=fit, holdout_index=hold, residual_sigma_mm=sigma,
        regularisation=reg_info, std_error_unregularised=std_error_data)


def _generic_analysis(robot, params, residual, frame_rotation, R_known, names, scale, L,
                      n: int = 100) -> Identifiability:
    """What data of this kind could determine at all: the analysis on configurations spread
    uniformly in the joint limits (fixed seed), at geometry ``params``."""
    qg = np.random.default_rng(0).uniform(robot.limits[:, 0], robot.limits[:, 1],
                                          (n, robot.n_joints))
    model = robot.with_params(params)
    prob = _Problem(model, qg, fk(params, qg)[1], 0, residual, frame_rotation, R_known,
                    np.arange(len(names)))
    J_kin, J_nui = prob.jacobians(prob.initial())
    return analyse(J_kin, J_nui, names, scale, length_scale_mm=L)


def _with_held(ana: Identifiability, free: np.ndarray, names: list[str]) -> Identifiability:
    """The data's analysis (rank, condition, combinations) with the prior fit's free/held."""
    out = copy.copy(ana)
    out.free = np.asarray(free, dtype=int)
    out.held = [names[i] for i in range(len(names)) if i not in set(free.tolist())]
    return out


def _iterate_ridge(problem: _Problem, x: np.ndarray, w: np.ndarray, regularise: bool,
                   max_iter: int = 30, max_passes: int = 3):
    """Ridge Gauss-Newton to convergence at a CV-chosen lambda; re-choose lambda at the solution.

    Lambda is chosen at the start point (nominal), held fixed while iterating (so the
    iteration converges), then re-chosen at the solution; passes stop when it settles.
    """
    w_free = w[:len(problem.free)]
    lam_history: list[float] = []
    info: dict = {}
    iters = 0
    for _ in range(max_passes):
        x_new, lam, step_info = _ridge_step(problem, x, w_free, regularise)
        info = step_info or info
        if lam_history and _settled(lam_history[-1], lam):
            lam = lam_history[-1]
            break
        lam_history.append(lam)
        for _ in range(max_iter):
            iters += 1
            cost_old = _ridge_cost(problem, x, w_free, lam)
            step = x_new - x
            for _ in range(12):                              # step halving if the cost rises
                if _ridge_cost(problem, x + step, w_free, lam) <= cost_old * (1 + 1e-12):
                    break
                step = step / 2
            x = x + step
            if np.max(np.abs(step * w)) < 1e-10:
                break
            x_new, _, _ = _ridge_step(problem, x, w_free, regularise, lam_fixed=lam)
        if not regularise:
            break
    return x, lam, info, lam_history, iters


def _settled(previous: float, current: float) -> bool:
    if previous == current:
        return True
    if previous == 0 or current == 0 or np.isinf(previous) or np.isinf(current):
        return False
    return abs(np.log(current / previous)) < 0.5


def _num(v: float) -> float | str:
    return "inf" if np.isinf(v) else float(v)
