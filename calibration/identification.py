"""Kinematic parameter identification from measured end points (the paper's Sec. 1.2, made robust).

Measurement model: the tool point of configuration k (the flange origin when the robot has no
tool) is measured in a frame M whose axes are ``R_meas_base`` and whose origin is unknown::

    m_k = R_meas_base @ p_base_tool(kin, q_k) + t_meas_base          (mm)

and, when pose measurements give the tool's orientation too (``R_meas_tool``, (N, 3, 3)),
``R_meas_tool_k = R_meas_base @ R_base_tool(kin, q_k)`` adds the residual
``w * log(R_model_k @ R_meas_tool_k^T)`` (rotation vector, rad, in M), ``w`` the position
noise over the orientation noise (mm per rad): given, or estimated from the residuals.
``kin`` is the MDH vector then the tool's parameters (:mod:`.tool_kinematics`); with
orientations and no tool frame in the robot, a tool frame is added (started from the data).

``R_meas_base = R_start @ Rz(c) @ Ry(b) @ Rx(a)``: ``R_start`` is the given rotation
(identity by default: axes parallel to the base) refined in closed form when the rotation is
estimated; the angles are estimated when ``frame_rotation`` is ``z`` (c only) or ``full``.
``auto`` (default) fits ``none``, ``z`` and ``full`` and keeps the one that predicts points it
was not fitted on best: leave-one-point-out, linearised at each fit (:func:`loo_position_errors`),
a richer frame model replacing a simpler one only when its held-out mean square error is lower
by more than one standard error of the paired difference (:func:`choose_frame_model`). Every
dataset is judged by the same out-of-sample rule, which charges each frame model for the
parameters it adds; no ratio threshold. A chosen rotation over :data:`LARGE_FRAME_ROTATION_DEG`
is reported in ``result.warnings``: external measuring systems rarely have their axes parallel
to the base; the routine's level-aligned board asks for its choice explicitly.

Two residual models carry the same information:
- ``absolute`` (default): r_k = R p_k + t - m_k for every fitted point, t estimated.
- ``displacement`` (the paper): r_k = R (p_k - p_c) - (m_k - m_c), k != c. Every residual
  then carries the centre point's noise, so the residuals are correlated; measured in
  docs/identification.md, the absolute model is as good or better. Positions only.

Solvers:
- ``lm`` (default): Levenberg-Marquardt (scipy.optimize.least_squares, analytic Jacobian,
  x_scale from the parameter units), regularised toward nominal by ``regularisation``:
  - ``prior`` (default): MAP estimate (calibration/prior_fit.py). The prior on the deviations
    from nominal is isotropic in a workspace metric (how much a deviation changes the arm's
    shape around the data's centre at 1x/2x/4x its joint spread and over the whole joint
    range), sized by the tolerances per kind (lengths, joint offsets, twists, tool) plus a
    share of the per-parameter tolerance prior. The stated tolerances are then checked
    against the data by empirical Bayes (:func:`prior_fit.evidence_scales`): a kind the data
    clearly contradict is widened and the fit repeated (``regularisation["widened"]``).
  - ``tolerance``: MAP with an independent Gaussian prior per parameter (the tolerances),
    checked and widened the same way.
  - ``cv``: ridge toward nominal with its strength chosen by exact leave-one-point-out
    cross-validation of the linearised problem (the previous default). On the paper's
    fixed-orientation design CV on the same manifold rewards near-singular directions, and
    the arm can end worse than nominal at other orientations (docs/identification.md).
  - ``none``: plain LM on the determined set.
  With ``prior`` and ``tolerance`` only what no data of this kind can determine (checked on
  generic configurations) is held at nominal; with ``cv`` and ``none`` everything this data
  cannot determine is held.
- ``gn``: the paper's Gauss-Newton with the pseudo-inverse of the stacked Jacobian on every
  parameter, to reproduce the paper (``armcal identify --solver gn``, a cell's
  ``routine: method: gn``). It amplifies noise on near-singular data.

Synopsis::

    res = identify(robot, q_rad, m_mm, IdentifySettings(holdout=0.2, seed=1))
    res.robot                      # identified RobotModel (save with cell_config.save_robot)
    res.std_error                  # (P,) posterior standard errors, nan where held at nominal
    res.std_error_unregularised    # (P,) what the data alone determines (no prior, no ridge)
    res.identifiability.held       # names of parameters the data cannot determine
    res.stats["after"]["holdout"]  # {"max", "mean", "std", "rms", "n"} in mm
    res.warnings                   # what the user must know (frame switched, prior widened)
    res.to_report()                # plain dict for YAML
"""

from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from armcal.cell_config.errors import IdentificationError, InputDataError
from armcal.cell_config.numbers import plain_number

from . import tool_kinematics as tk
from .identifiability import Identifiability, analyse, project_out
from .identify_settings import IdentifySettings, PriorTolerances
from .poses import left_jacobian_inverse, rotation_about, so3_log
from .prior_fit import (
    EVIDENCE_GAIN_MIN,
    evidence_scales,
    posterior_covariance,
    prior_group,
    solve_map,
    workspace_configurations,
    workspace_grams,
    workspace_precision,
    workspace_prior_root,
)
from .robot_model import RobotModel, Tool

log = logging.getLogger(__name__)

MAX_NFEV = 30
"""Levenberg-Marquardt function evaluations per solve (no caller needed another budget)."""
AUTO_FRAME_RATIO = 2.0
"""With the frame model given (``none``, ``z``), a fit whose RMS residual is more than this
many times a free rotation's is reported (try ``full``)."""
AUTO_FRAME_MODELS = ("none", "z", "full")
"""``auto``'s candidates, fewest frame parameters first (0, 1 and 3 angles)."""
NEGLIGIBLE_GAIN_MM2 = 1e-6
"""A held-out mean square gain below (1 um)^2 does not make ``auto`` pick a richer frame model."""
LARGE_FRAME_ROTATION_DEG = 1.0
"""A measurement frame chosen rotated more than this from the given axes is reported."""
WIDEN_WARN_FACTOR = 5.0
"""A kind of tolerance widened more than this by empirical Bayes is reported: a symptom of a
wrong measurement frame or a wrong model (a tool, a compliance), not a finding."""
RESIDUAL_WARN_RATIO = 3.0
"""A fit whose RMS residual per axis exceeds the stated noise this many times is reported."""
WIDEN_MIN_FACTOR = 1.2
"""An evidence-optimal widening smaller than this is not applied (noise in the estimate)."""
_ANGLE_SLOTS = {"none": [], "z": [2], "full": [0, 1, 2]}


_AXES = np.eye(3)
"""Rows x, y, z: the axes the frame angles turn about."""


def frame_rotation_matrix(R_known: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """R_meas_base = R_known @ Rz(c) @ Ry(b) @ Rx(a) for angles (a, b, c) in radians."""
    a, b, c = angles
    return R_known @ rotation_about(_AXES[2], c) @ rotation_about(_AXES[1], b) @ rotation_about(_AXES[0], a)


class _Problem:
    """Residuals and Jacobian for one data set; x = [free kin params, frame angles, t].

    ``R_meas_tool`` (N, 3, 3) adds orientation rows (after every position row), weighed by
    ``w_rot`` mm per rad.
    """

    def __init__(self, robot: RobotModel, q: np.ndarray, m: np.ndarray, centre: int,
                 residual: str, frame_rotation: str, R_known: np.ndarray, free: np.ndarray,
                 R_meas_tool: np.ndarray | None = None, w_rot: float = 1.0):
        self.robot, self.q, self.m, self.centre = robot, q, m, centre
        self.residual_kind = residual
        self.R_known = R_known
        self.x_nom = tk.nominal_vector(robot)
        self.free = np.asarray(free, dtype=int)
        self.angle_slots = _ANGLE_SLOTS[frame_rotation]
        self.n_t = 3 if residual == "absolute" else 0
        self.others = np.array([k for k in range(len(q)) if k != centre], dtype=int)
        self.R_meas_tool = R_meas_tool
        self.w_rot = float(w_rot)

    def with_free(self, free: np.ndarray) -> _Problem:
        """The same data and frame model with another set of free kinematic parameters."""
        other = copy.copy(self)
        other.free = np.asarray(free, dtype=int)
        return other

    @property
    def n_nuisance(self) -> int:
        return len(self.angle_slots) + self.n_t

    @property
    def n_position_rows(self) -> int:
        return 3 * self.n_groups()

    def split(self, x: np.ndarray):
        F, A = len(self.free), len(self.angle_slots)
        kin = self.x_nom.copy()
        kin[self.free] = x[:F]
        angles = np.zeros(3)
        angles[self.angle_slots] = x[F:F + A]
        t = x[F + A:] if self.n_t else np.zeros(3)
        return kin, angles, t

    def model(self, kin: np.ndarray) -> RobotModel:
        return tk.model_from_vector(self.robot, kin)

    def params(self, kin: np.ndarray) -> np.ndarray:
        """(n, 5) MDH parameters of the vector ``kin`` (the tool's part ignored)."""
        return self.model(kin).params

    def _points(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Model points and measured points entering the residual: (n_res, 3) each."""
        if self.residual_kind == "absolute":
            return p, self.m
        c, o = self.centre, self.others
        return p[o] - p[c], self.m[o] - self.m[c]

    def _orientation_error(self, R: np.ndarray, R_tool: np.ndarray) -> np.ndarray:
        """(N, 3) log(R_model R_measured^T), rad, in the measurement frame."""
        assert self.R_meas_tool is not None
        return so3_log(R @ R_tool @ np.swapaxes(self.R_meas_tool, 1, 2))

    def residual(self, x: np.ndarray) -> np.ndarray:
        kin, angles, t = self.split(x)
        R_tool, p = tk.forward(self.robot, kin, self.q)
        R = frame_rotation_matrix(self.R_known, angles)
        v, mv = self._points(p)
        r = (v @ R.T + t - mv).ravel()
        if self.R_meas_tool is None:
            return r
        return np.concatenate([r, self.w_rot * self._orientation_error(R, R_tool).ravel()])

    def jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n_rows, K) w.r.t. every kinematic parameter and (n_rows, n_nuisance) w.r.t. the rest."""
        kin, angles, _ = self.split(x)
        R_tool, p, Jp, Jw = tk.forward_jacobian(self.robot, kin, self.q)
        v, _ = self._points(p)
        if self.residual_kind == "displacement":
            Jp = Jp[self.others] - Jp[self.centre]
        R = frame_rotation_matrix(self.R_known, angles)
        J_kin = np.einsum("ij,njp->nip", R, Jp).reshape(-1, Jp.shape[2])
        a, b, c = angles
        Rz, Ry = rotation_about(_AXES[2], c), rotation_about(_AXES[1], b)
        R_e = Rz @ Ry @ rotation_about(_AXES[0], a)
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
        if self.R_meas_tool is None:
            return J_kin, J_nui
        # d log(Exp(e) E) / d e = J_l^-1(log E); e = R w (kinematics), R_known axis (frame)
        Jinv = left_jacobian_inverse(self._orientation_error(R, R_tool))
        w = self.w_rot
        Jk_rot = w * np.einsum("nij,jk,nkp->nip", Jinv, R, Jw).reshape(-1, Jw.shape[2])
        rot_cols = [w * (Jinv @ (self.R_known @ axes[s])).ravel() for s in self.angle_slots]
        rot_cols += [np.zeros(3 * len(self.q))] * self.n_t
        Jn_rot = np.stack(rot_cols, axis=1) if rot_cols else np.zeros((Jk_rot.shape[0], 0))
        return np.concatenate([J_kin, Jk_rot]), np.concatenate([J_nui, Jn_rot])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        J_kin, J_nui = self.jacobians(x)
        return np.concatenate([J_kin[:, self.free], J_nui], axis=1)

    def initial(self) -> np.ndarray:
        """Nominal free params, zero angles, origin from the mean offset (absolute model)."""
        x = np.concatenate([self.x_nom[self.free], np.zeros(len(self.angle_slots))])
        if self.n_t:
            p = tk.forward(self.robot, self.x_nom, self.q)[1]
            t0 = np.mean(self.m - p @ self.R_known.T, axis=0)
            x = np.concatenate([x, t0])
        return x

    def n_groups(self) -> int:
        return len(self.q) if self.residual_kind == "absolute" else len(self.others)


def parameter_scale(robot: RobotModel, length_scale_mm: float) -> np.ndarray:
    """(K,) mm-equivalent per unit of each parameter (MDH and tool): 1 for mm, L for rad."""
    return np.array([length_scale_mm if tk.is_angle(name) else 1.0
                     for name in tk.parameter_names(robot)])


def error_stats(errors_mm: np.ndarray) -> dict | None:
    """{"max", "mean", "std", "rms", "n"} of per-point error norms (mm); None when empty."""
    e = np.asarray(errors_mm, float)
    if e.size == 0:
        return None
    return {"max": float(e.max()), "mean": float(e.mean()), "std": float(e.std()),
            "rms": float(np.sqrt(np.mean(e**2))), "n": int(e.size)}


def fit_measurement_frame(robot: RobotModel, q: np.ndarray, m: np.ndarray,
                          frame_rotation: str = "full",
                          R_known: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The measurement frame (R_meas_base (3, 3), t_meas_base (3,) mm) for FIXED kinematics.

    Least squares of ``R p_k + t - m_k`` over the points (q (N, n) rad, m (N, 3) mm, the
    robot's tool point): closed form first (Kabsch for ``full``, the best yaw for ``z``), then
    LM. The one "frame fitted" used everywhere a model is scored (the statistics' "before",
    the routine's per-point "before", held-out scoring).
    """
    R0 = np.eye(3) if R_known is None else np.asarray(R_known, float)
    R_start = _closed_form_rotation(robot, q, m, frame_rotation, R0)
    prob = _Problem(robot, q, m, 0, "absolute", frame_rotation, R_start, np.zeros(0, int))
    L = _length_scale(robot, q)
    w = np.concatenate([np.full(len(prob.angle_slots), L), np.ones(3)])
    res = _solve_lm(prob, prob.initial(), w, 0.0, 200)
    _, angles, t = prob.split(res.x)
    return frame_rotation_matrix(R_start, angles), t


def _closed_form_rotation(robot, q, m, frame_rotation, R_known) -> np.ndarray:
    """R_known refined in closed form from the centred point clouds (the LM start)."""
    from scipy.spatial.transform import Rotation

    if frame_rotation in ("none",) or len(q) < 3:
        return R_known
    p = tk.forward(robot, tk.nominal_vector(robot), q)[1] @ R_known.T
    pc, mc = p - p.mean(axis=0), m - m.mean(axis=0)
    if frame_rotation == "full":
        return Rotation.align_vectors(mc, pc)[0].as_matrix() @ R_known
    yaw = np.arctan2(np.sum(pc[:, 0] * mc[:, 1] - pc[:, 1] * mc[:, 0]),
                     np.sum(pc[:, 0] * mc[:, 0] + pc[:, 1] * mc[:, 1]))
    return rotation_about(_AXES[2], yaw) @ R_known


def _length_scale(robot: RobotModel, q: np.ndarray) -> float:
    """RMS distance of the measured points from the base origin, mm (angle -> mm scale)."""
    p = tk.forward(robot, tk.nominal_vector(robot), q)[1]
    return float(np.sqrt(np.mean(np.sum(p**2, axis=1))))


@dataclass
class IdentificationResult:
    """Everything an identification produced; ``to_report()`` gives the YAML report body.

    Vectors are over the fitted parameters (``names``: MDH in ``RobotModel.parameter_index()``
    order, then the tool's), in mm (d, a, tool point) and radians (angles, tool rotation).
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
    nominal_frame: tuple[np.ndarray, np.ndarray] | None = None
    """(R, t) of the measurement frame fitted for the NOMINAL model on the fitted points."""
    warnings: list[str] = field(default_factory=list)
    orientation: dict | None = None
    """With pose measurements: {"weight_mm_per_rad", "noise_deg", "noise": given|estimated}."""

    @property
    def delta(self) -> np.ndarray:
        return self.identified_vector - self.nominal_vector

    def predict_measurements(self, q: np.ndarray) -> np.ndarray:
        """(N, 3) tool points of the identified model in the measurement frame, mm."""
        p = tk.forward(self.robot, tk.nominal_vector(self.robot), q)[1]
        return p @ self.R_meas_base.T + self.t_meas_base

    def predict_rotations(self, q: np.ndarray) -> np.ndarray:
        """(N, 3, 3) tool axes of the identified model in the measurement frame."""
        return self.R_meas_base @ tk.forward(self.robot, tk.nominal_vector(self.robot), q)[0]

    def parameter_table(self) -> list[dict]:
        """One row per parameter in user units (mm, deg)."""
        rows = []
        held = set(self.identifiability.held)
        for k, name in enumerate(self.names):
            angle = tk.is_angle(name)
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
        out = {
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
            "warnings": list(self.warnings),
        }
        if self.orientation is not None:
            out["orientation"] = dict(self.orientation)
        return out


@dataclass
class _Setup:
    """What one fit works on (built by :func:`_setup`): the data, the model and the prior."""

    robot: RobotModel                   # nominal (with a tool frame added for orientations)
    q: np.ndarray
    m: np.ndarray
    R_meas_tool: np.ndarray | None      # all rows (fitted and held out) or None
    centre: int
    fit: np.ndarray
    hold: np.ndarray
    c_fit: int
    residual: str
    frame_rotation: str
    R_known: np.ndarray                 # as given
    R_start: np.ndarray                 # closed-form refined start of the frame rotation
    names: list[str]
    scale: np.ndarray
    L: float
    prior_sd: np.ndarray
    full: _Problem
    settings: IdentifySettings
    generic_cache: dict = field(default_factory=dict)


def identify(robot: RobotModel, q: np.ndarray, m: np.ndarray,
             settings: IdentifySettings | None = None, *, centre: int = 0,
             R_meas_base: np.ndarray | None = None, R_meas_tool: np.ndarray | None = None,
             holdout_index: np.ndarray | None = None) -> IdentificationResult:
    """Identify the MDH (and tool) parameters of ``robot`` from measured tool points.

    Args:
        robot: nominal model (start point, regularisation target, limits kept; its tool, if
            any, is identified too).
        q: (N, n) joint readings, rad. m: (N, 3) measured points, mm, measurement frame.
        settings: how (:class:`~.identify_settings.IdentifySettings`, default its defaults:
            solver, residual, frame model, hold-out draw, regularisation and its tolerances,
            known noise); the module docstring says what each choice does.
        centre: row of the centre configuration (displacement residuals, paper statistics).
        R_meas_base: (3, 3) known rotation of the measurement axes (default identity), on
            top of which ``settings.frame_rotation`` estimates.
        R_meas_tool: (N, 3, 3) measured tool orientations in the measurement frame, or None.
        holdout_index: the rows kept out of the fit (never the centre); default drawn from
            ``settings.holdout`` and ``settings.seed``.

    Raises:
        InputDataError: shapes, non-finite values, fewer equations than unknowns.
        IdentificationError: the solver failed or diverged.
    """
    t_start = time.perf_counter()
    settings = IdentifySettings() if settings is None else settings
    q, m, R_meas_tool = _check_data(robot, q, m, R_meas_tool, centre, settings.residual)
    fit, hold = _split_holdout(len(q), centre, settings.holdout, settings.seed, holdout_index)
    R_known = np.eye(3) if R_meas_base is None else np.asarray(R_meas_base, float)
    if settings.frame_rotation != "auto":
        result = _fit(_setup(robot, q, m, R_meas_tool, centre, fit, hold, settings.frame_rotation,
                             R_known, settings))
        result.warnings += _frame_warnings(result, q, m, R_known)
    else:
        result = _fit_auto_frame(robot, q, m, R_meas_tool, centre, fit, hold, R_known, settings)
    result.warnings += _residual_warnings(result, settings.noise_mm)
    for text in result.warnings:
        log.info("%s", text)
    result.solver["time_s"] = float(time.perf_counter() - t_start)
    return result


def _check_data(robot, q, m, R_meas_tool, centre, residual):
    q = np.asarray(q, float)
    m = np.asarray(m, float)
    if q.ndim != 2 or q.shape[1] != robot.n_joints or m.shape != (len(q), 3):
        raise InputDataError(f"expected q (N, {robot.n_joints}) and m (N, 3), got {q.shape} "
                             f"and {m.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(m))):
        raise InputDataError("joint readings and measured points must be finite numbers")
    if R_meas_tool is not None:
        R_meas_tool = np.asarray(R_meas_tool, float)
        if R_meas_tool.shape != (len(q), 3, 3) or not np.all(np.isfinite(R_meas_tool)):
            raise InputDataError(f"expected measured orientations (N, 3, 3) of finite numbers, "
                                 f"got {R_meas_tool.shape}")
        if residual != "absolute":
            raise InputDataError("orientation measurements need the absolute residual")
    if not 0 <= centre < len(q):
        raise InputDataError(f"centre row {centre} out of range (N = {len(q)})")
    return q, m, R_meas_tool


def _fit_auto_frame(robot, q, m, R_meas_tool, centre, fit, hold, R_known, settings):
    """Fit every frame model of :data:`AUTO_FRAME_MODELS`; keep the one
    :func:`choose_frame_model` picks from their leave-one-point-out errors."""
    fits, loo = {}, {}
    for frame in AUTO_FRAME_MODELS:
        setup = _setup(robot, q, m, R_meas_tool, centre, fit, hold, frame, R_known, settings)
        fits[frame], sol = _fit_with_solution(setup)
        loo[frame] = loo_position_errors(sol, setup.scale[sol.problem.free])
    chosen = choose_frame_model(loo)
    result = fits[chosen]
    result.solver["frame_rotation_requested"] = "auto"
    result.solver["auto_frame"] = {
        "criterion": "leave-one-point-out position error, linearised at each fit; a richer frame "
                     "model only when better by more than one standard error (paired)",
        "held_out_rms_mm": {f: float(np.sqrt(np.mean(e**2))) for f, e in loo.items()},
        "fit_rms_mm": {f: _rms_position_residual(r, q, m) for f, r in fits.items()},
        "chosen": chosen}
    angle = float(np.rad2deg(np.linalg.norm(so3_log(R_known.T @ result.R_meas_base))))
    if angle > LARGE_FRAME_ROTATION_DEG:
        rms = result.solver["auto_frame"]["held_out_rms_mm"]
        c, b, a = np.rad2deg(result.frame_angles[::-1])
        result.warnings.append(
            f"measurement axes are not parallel to the base (rotated {angle:.3g} deg from the given "
            f"axes: about z {c:+.3g}, y {b:+.3g}, x {a:+.3g} deg): frame rotation '{chosen}' chosen by leave-one-out "
            f"error (none {rms['none']:.3g}, z {rms['z']:.3g}, full {rms['full']:.3g} mm); "
            f"give --frame-rotation to decide otherwise")
    return result


def loo_position_errors(sol: _Solution, scale_free: np.ndarray) -> np.ndarray:
    """(G,) leave-one-point-out position errors, mm, linearised at the solution.

    For point g with residual rows r_g, ``e_g = (I - H_gg)^-1 r_g`` where ``H = J (J^T J +
    P)^-1 J^T`` is the hat matrix of the fit's normal equations and P its prior's precision
    (times the noise variance; the ridge's ``(lambda * scale_free)^2`` for ``cv``; zero
    for the unregularised solvers). Exact for a linear model,
    and to first order what refitting without the point gives, at the cost of one Jacobian.
    With orientations the point's orientation rows are left out with it; the error is the
    norm of its 3 position rows. Displacement residuals: the rows of point g minus the centre.
    """
    problem, x = sol.problem, sol.x
    r, J = problem.residual(x), problem.jacobian(x)
    F = len(problem.free)
    N = J.T @ J
    if sol.prior_root is not None and sol.map_sigma is not None:
        N[:F, :F] += sol.map_sigma**2 * (sol.prior_root.T @ sol.prior_root)
    elif sol.lam and np.isfinite(sol.lam):
        N[:F, :F] += np.diag((sol.lam * np.asarray(scale_free, float)) ** 2)
    N_inv = np.linalg.pinv(N, rcond=1e-12, hermitian=True)
    G = problem.n_groups()
    rows = 3 * np.arange(G)[:, None] + np.arange(3)
    if problem.R_meas_tool is not None:
        rows = np.concatenate([rows, problem.n_position_rows + rows], axis=1)
    Jg, rg = J[rows], r[rows]                                   # (G, k, P), (G, k)
    H = np.einsum("gip,pq,gjq->gij", Jg, N_inv, Jg)
    e = np.linalg.solve(np.eye(rows.shape[1]) - H, rg[..., None])[..., 0]
    return np.linalg.norm(e[:, :3], axis=1)


def choose_frame_model(loo_errors_mm: dict[str, np.ndarray]) -> str:
    """The frame model ``auto`` keeps: ``none`` unless a richer one (``z``, then ``full``)
    predicts held-out points better by more than one standard error of the paired difference
    of squared errors (the "one standard error" rule, which charges a model for what it adds)
    and by more than :data:`NEGLIGIBLE_GAIN_MM2` (noiseless data: rounding decides nothing).
    ``loo_errors_mm``: {model: (G,) errors at the same points}."""
    chosen = "none"
    for frame in AUTO_FRAME_MODELS[1:]:
        d = loo_errors_mm[chosen] ** 2 - loo_errors_mm[frame] ** 2
        if len(d) > 1 and d.mean() > max(d.std(ddof=1) / np.sqrt(len(d)), NEGLIGIBLE_GAIN_MM2):
            chosen = frame
    return chosen


def _rms_position_residual(res: IdentificationResult, q, m) -> float:
    f = res.fit_index
    e = res.predict_measurements(q[f]) - m[f]
    return float(np.sqrt(np.mean(e**2)))


def _frame_warnings(res: IdentificationResult, q, m, R_known) -> list[str]:
    """With the axes given (``none``/``z``): say when a free rotation would fit far better."""
    if res.solver["frame_rotation"] == "full" or len(res.fit_index) < 3:
        return []
    f = res.fit_index
    rms = _rms_position_residual(res, q, m)
    R, t = fit_measurement_frame(res.robot, q[f], m[f], "full", R_known)
    p = tk.forward(res.robot, tk.nominal_vector(res.robot), q[f])[1]
    rms_free = float(np.sqrt(np.mean((p @ R.T + t - m[f]) ** 2)))
    if rms > AUTO_FRAME_RATIO * rms_free:
        return [f"the fit leaves {rms:.3g} mm RMS with the measurement axes as given, "
                f"{rms_free:.3g} mm if they may rotate: the axes look rotated "
                f"(try --frame-rotation full)"]
    return []


def _residual_warnings(res: IdentificationResult, noise_mm: float | None) -> list[str]:
    if noise_mm is None:
        return []
    per_axis = float(res.stats["after"]["fit"]["rms"]) / np.sqrt(3) if res.stats["after"]["fit"] \
        else 0.0
    if per_axis > RESIDUAL_WARN_RATIO * noise_mm:
        return [f"the fit leaves {per_axis:.3g} mm RMS per axis, {per_axis / noise_mm:.3g} times "
                f"the stated noise {noise_mm:g} mm: the model (or the measurement frame) does "
                f"not explain these data"]
    return []


def _setup(robot, q, m, R_meas_tool, centre, fit, hold, frame_rotation, R_known,
           settings: IdentifySettings) -> _Setup:
    """The problem on the fitted rows: start frame, tool frame for orientations, scales, prior."""
    c_fit = int(np.flatnonzero(fit == centre)[0]) if centre in fit else 0
    qf, mf = q[fit], m[fit]
    R_start = _closed_form_rotation(robot, qf, mf, frame_rotation, R_known)
    Rf = None if R_meas_tool is None else R_meas_tool[fit]
    if Rf is not None and (robot.tool is None or not robot.tool.is_frame):
        robot = robot.with_tool(_initial_tool_frame(robot, qf, Rf, R_start))
    names = tk.parameter_names(robot)
    L = _length_scale(robot, qf)
    scale = parameter_scale(robot, L)
    prior_sd = settings.prior.sigmas(names)
    full = _Problem(robot, qf, mf, c_fit, settings.residual, frame_rotation, R_start,
                    np.arange(len(names)), Rf, _initial_rotation_weight(settings))
    return _Setup(robot, q, m, R_meas_tool, centre, fit, hold, c_fit, settings.residual,
                  frame_rotation, R_known, R_start, names, scale, L, prior_sd, full, settings)


def _initial_tool_frame(robot, q, R_meas_tool, R_meas_base) -> Tool:
    """A tool frame whose axes best explain the measured orientations (chordal mean)."""
    R_f = tk.forward(robot.with_tool(None), tk.nominal_vector(robot.with_tool(None)), q)[0]
    S = np.sum(np.swapaxes(R_f, 1, 2) @ R_meas_base.T @ R_meas_tool, axis=0)
    U, _, Vt = np.linalg.svd(S)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    position = np.zeros(3) if robot.tool is None else robot.tool.position_mm
    return Tool(position, R)


def _initial_rotation_weight(settings: IdentifySettings) -> float:
    """mm per rad of the orientation rows: noise_mm / rotation noise when both are given,
    else a start (1 mm per 0.1 deg) refined from the residuals."""
    noise = settings.noise_mm if settings.noise_mm is not None else 1.0
    rot = settings.rotation_noise_deg if settings.rotation_noise_deg is not None else 0.1
    return noise / np.deg2rad(rot)


def _fit(s: _Setup) -> IdentificationResult:
    """One identification with the frame model fixed: analyse, solve, errors, statistics."""
    return _fit_with_solution(s)[0]


def _fit_with_solution(s: _Setup) -> tuple[IdentificationResult, _Solution]:
    """:func:`_fit` and the solver's solution it was assembled from."""
    x_init = s.full.initial()
    J_kin, J_nui = s.full.jacobians(x_init)
    ana = analyse(J_kin, J_nui, s.names, s.scale, length_scale_mm=s.L)
    if ana.rank == 0:
        raise IdentificationError("no kinematic parameter is determined by these measurements")
    # Equations, not points, against what data of this kind must determine (generic rank).
    equations = J_kin.shape[0]
    needed = _generic_analysis(s, tk.nominal_vector(s.robot)).rank + s.full.n_nuisance
    if equations < needed:
        per = 6 if s.R_meas_tool is not None else 3
        raise InputDataError(f"{len(s.fit)} fitted points give {equations} equations ({per} "
                             f"per point), fewer than the {needed} unknowns "
                             f"({needed - s.full.n_nuisance} parameters, "
                             f"{s.full.n_nuisance} of the frame)")
    if s.settings.method == "gn":
        sol = _solve_paper_gn(s, x_init, ana)
    elif s.settings.regularisation in ("prior", "tolerance"):
        sol = _solve_with_orientation_weight(s, x_init, _solve_prior)
    else:
        sol = _solve_with_orientation_weight(s, x_init, _solve_ridge)
    result = _assemble(s, sol)
    result.warnings += _widening_warnings(result, s.settings.prior)
    return result, sol


def _widening_warnings(res: IdentificationResult, prior: PriorTolerances) -> list[str]:
    """Name the parameters of every kind whose stated tolerance the data widened more than
    :data:`WIDEN_WARN_FACTOR` times."""
    out = []
    reg = res.regularisation
    for kind, factor in (reg.get("widened") or {}).items():
        if factor <= WIDEN_WARN_FACTOR:
            continue
        ratio = np.abs(res.delta) / prior.sigmas(res.names)
        beyond = [res.names[i] for i in np.argsort(-ratio)
                  if prior_group(res.names[i]) == kind and ratio[i] > 1.0]
        what = (", ".join(f"{n} {ratio[res.names.index(n)]:.3g}x" for n in beyond[:6])
                + (" ..." if len(beyond) > 6 else "")) or "none beyond it alone"
        out.append(f"the {kind} tolerance was widened {factor:.3g}x to fit these data (beyond "
                   f"the stated tolerance: {what}): that is a symptom of a wrong measurement frame "
                   f"or a wrong model (tool, compliance), not a finding; check the frame "
                   f"(--frame-rotation full) and the robot file")
    return out


@dataclass
class _Solution:
    problem: _Problem
    x: np.ndarray
    ana: Identifiability
    iterations: int
    nfev: int
    status: int
    message: str
    converged: bool
    reg_info: dict
    lam: float = 0.0
    map_sigma: float | None = None
    prior_root: np.ndarray | None = None


def _solve_paper_gn(s: _Setup, x_init, ana) -> _Solution:
    x, iterations, ok = _solve_gn(s.full, x_init)
    return _Solution(s.full, x, ana, iterations, iterations, 1 if ok else 0,
                     "Gauss-Newton (pseudo-inverse)" + ("" if ok else
                                                        ": iteration limit, step not settled"),
                     ok, {"kind": "none"})


def _solve_with_orientation_weight(s: _Setup, x_init, solve) -> _Solution:
    """``solve``, re-weighing the orientation rows by the residuals' own sigmas when not given."""
    sol = solve(s, x_init)
    given = s.settings.noise_mm is not None and s.settings.rotation_noise_deg is not None
    if s.R_meas_tool is None or given:
        return sol
    for _ in range(2):
        r = sol.problem.residual(sol.x)
        n_pos = sol.problem.n_position_rows
        sd_pos = float(np.sqrt(np.mean(r[:n_pos] ** 2)))
        sd_rot = float(np.sqrt(np.mean((r[n_pos:] / s.full.w_rot) ** 2)))
        if s.settings.noise_mm is not None:
            sd_pos = s.settings.noise_mm
        if s.settings.rotation_noise_deg is not None:
            sd_rot = np.deg2rad(s.settings.rotation_noise_deg)
        w = max(sd_pos, 1e-9) / max(sd_rot, 1e-12)
        if abs(np.log(w / s.full.w_rot)) < 0.3:         # within 35 %: the fit barely moves
            break
        s.full.w_rot = w
        sol = solve(s, np.concatenate([sol.problem.split(sol.x)[0], sol.x[len(sol.problem.free):]]))
    return sol


def _solve_prior(s: _Setup, x_start) -> _Solution:
    """MAP under the tolerance prior, checked (and widened) by empirical Bayes.

    ``x_start``: [every kinematic parameter, nuisance]. Free set: what data of this kind can
    determine (generic configurations), re-derived at the solution.
    """
    mode = s.settings.regularisation
    K = len(s.names)
    ana_gen = _generic_analysis(s, tk.nominal_vector(s.robot))
    free = np.sort(ana_gen.free)
    qf = s.full.q
    ws_grams = None
    if mode == "prior":
        ws_grams = workspace_grams(
            s.robot, workspace_configurations(s.robot, s.q[s.centre], qf.std(axis=0),
                                              np.random.default_rng(0)),
            point_jacobian=lambda qs: tk.forward_jacobian(s.robot, tk.nominal_vector(s.robot),
                                                          qs)[1:3])
    groups = [prior_group(n) for n in s.names]
    widen = np.ones(K)
    x_kin, x_nui = x_start[:K].copy(), x_start[K:].copy()
    history: list[dict] = []
    nfev = rounds = 0
    used = widen
    for _ in range(3):
        used = widen.copy()                          # the tolerances this solution was fitted with
        sol, free, nfev_i, rounds_i = _map_rounds(s, free, x_kin, x_nui, ws_grams, used)
        nfev, rounds = nfev + nfev_i, rounds + rounds_i
        x_kin, _, _ = sol.problem.split(sol.x)
        x_nui = sol.x[len(free):]
        if not s.settings.widen_prior:
            break
        eb = _evidence_check(s, sol, ws_grams, groups)
        history.append(eb)
        new = widen.copy()
        if eb["log_evidence_gain"] >= EVIDENCE_GAIN_MIN:
            for kind, factor in eb["scales"].items():
                if factor >= WIDEN_MIN_FACTOR:
                    new[[g == kind for g in groups]] = factor
        if np.all(np.abs(np.log(new / widen)) < 0.5):     # settled within a factor 1.6
            break
        widen = new
    info = sol.reg_info
    widened = {g: float(used[groups.index(g)]) for g in sorted(set(groups))
               if used[groups.index(g)] > 1.0}
    sol.reg_info = {"kind": mode, "description": (
                        "MAP, prior isotropic in the workspace metric, sized by the "
                        "tolerances" if mode == "prior" else
                        "MAP, independent Gaussian prior per parameter (the tolerances)"),
                    **s.settings.prior.to_report(),
                    "noise": "given" if s.settings.noise_mm is not None else "estimated",
                    "noise_sigma_mm": float(sol.map_sigma),
                    "sigma_history_mm": info["sigma_history_mm"],
                    "effective_parameters": float(info["effective_parameters"]),
                    "passes": int(info["passes"]),
                    "widened": widened,
                    "evidence_checks": history}
    sol.nfev, sol.iterations = nfev, rounds
    return sol


def _prior_root(s: _Setup, free, ws_grams, scales_free) -> np.ndarray:
    """C (F, F), C^T C the prior precision on ``free`` with tolerances times ``scales_free``."""
    sd = s.prior_sd[free] * scales_free
    if ws_grams is None:
        return np.diag(1.0 / sd)
    return workspace_prior_root(ws_grams, sd, free)


def _round_start(s: _Setup, free, x_kin, x_nui):
    """One round's problem on ``free``, its parameter weights and its start vector."""
    problem = s.full.with_free(free)
    w = np.concatenate([s.scale[free], np.full(len(problem.angle_slots), s.L), np.ones(problem.n_t)])
    return problem, w, np.concatenate([x_kin[free], x_nui])


def _analysis_at(s: _Setup, problem, free, x, status: int, message: str):
    """Refuse a failed solve; else the full kinematic and nuisance vectors at ``x`` and the
    identifiability analysis there."""
    if status < 0:
        raise IdentificationError(f"Levenberg-Marquardt failed: {message}")
    x_kin, _, _ = problem.split(x)
    x_nui = x[len(free):]
    J_kin, J_nui = s.full.jacobians(np.concatenate([x_kin, x_nui]))
    return x_kin, x_nui, analyse(J_kin, J_nui, s.names, s.scale, length_scale_mm=s.L)


def _map_rounds(s: _Setup, free, x_kin, x_nui, ws_grams, widen):
    """MAP on ``free``; re-derive the free set at the solution (a parameter blind at nominal,
    theta6 while a6 = 0, can be determined at the identified geometry); up to 3 rounds."""
    nfev = rounds = 0
    for rounds in range(1, 4):
        problem, w, x = _round_start(s, free, x_kin, x_nui)
        root = _prior_root(s, free, ws_grams, widen[free])
        x, map_sigma, info = solve_map(problem, x, w, root, s.settings.noise_mm,
                                       MAX_NFEV)
        nfev += int(info.get("function_evaluations", 0))
        status, message = int(info["status"]), str(info["message"])
        if not np.all(np.isfinite(x)):
            raise IdentificationError("Levenberg-Marquardt produced non-finite parameters")
        x_kin, x_nui, ana_here = _analysis_at(s, problem, free, x, status, message)
        gen = _generic_analysis(s, x_kin)
        ana = _with_held(ana_here, free, s.names)
        sol = _Solution(problem, x, ana, rounds, nfev, status, message, status > 0, info,
                        0.0, map_sigma, root)
        if set(gen.free.tolist()) == set(free.tolist()) or rounds == 3:
            break
        free = np.sort(gen.free)
    return sol, free, nfev, rounds


def _evidence_check(s: _Setup, sol: _Solution, ws_grams, groups) -> dict:
    """Empirical-Bayes scales of the stated tolerances per kind at the current estimate."""
    problem, x = sol.problem, sol.x
    free = problem.free
    F = len(free)
    r = problem.residual(x)
    J_kin, J_nui = problem.jacobians(x)
    A = J_kin[:, free]
    y = A @ (x[:F] - problem.x_nom[free]) + J_nui @ x[F:] - r
    g_free = [groups[i] for i in free]
    def precision(scales):
        sd = s.prior_sd[free] * scales
        return np.diag(1.0 / sd**2) if ws_grams is None else workspace_precision(ws_grams, sd,
                                                                                 free)

    return evidence_scales(A, y, J_nui, g_free, precision, s.settings.noise_mm)


def _solve_ridge(s: _Setup, x_start) -> _Solution:
    """Ridge toward nominal (``cv``: strength by leave-one-point-out CV; ``none``: plain LM)
    on the determined set, re-analysed at the solution."""
    mode = s.settings.regularisation
    K = len(s.names)
    J_kin, J_nui = s.full.jacobians(s.full.initial())
    ana = analyse(J_kin, J_nui, s.names, s.scale, length_scale_mm=s.L)
    free = np.sort(ana.free)
    x_kin, x_nui = x_start[:K].copy(), x_start[K:].copy()
    nfev = rounds = 0
    lam, info, lam_history = 0.0, {}, []
    for rounds in range(1, 4):
        problem, w, x = _round_start(s, free, x_kin, x_nui)
        x, lam, info, lam_history, iters = _iterate_ridge(problem, x, w, mode == "cv")
        res = _solve_lm(problem, x, w, lam, MAX_NFEV)   # polish at that lambda
        nfev += int(res.nfev) + iters
        if not np.all(np.isfinite(res.x)):
            raise IdentificationError("Levenberg-Marquardt produced non-finite parameters")
        if _ridge_cost(problem, res.x, w[:len(free)], lam) <= \
                _ridge_cost(problem, x, w[:len(free)], lam):
            x = res.x
        status, message = int(res.status), str(res.message)
        x_kin, x_nui, ana_here = _analysis_at(s, problem, free, x, status, message)
        same = set(ana_here.free.tolist()) == set(free.tolist())
        if same:
            ana = ana_here
        if same or rounds == 3:
            break          # (after 3 rounds keep the analysis the last solve used)
        ana, free = ana_here, np.sort(ana_here.free)
    reg: dict = {"kind": "none"}
    if mode == "cv":
        reg = {"kind": "cv", "description": "ridge toward nominal, leave-one-point-out CV",
               "lambda_scaled": plain_number(lam), "lambda_history": [plain_number(v) for v in lam_history],
               **info}
    return _Solution(problem, x, ana, rounds, nfev, status, message, status > 0, reg,
                     lam_history[-1] if lam_history else 0.0)


def _assemble(s: _Setup, sol: _Solution) -> IdentificationResult:
    """Standard errors, before/after statistics and the result object."""
    problem, x = sol.problem, sol.x
    kin, angles, t = problem.split(x)
    identified = problem.model(kin)
    R_final = frame_rotation_matrix(s.R_start, angles)
    qf, mf = s.q[s.fit], s.m[s.fit]
    if s.residual == "displacement":
        t = np.mean(mf - tk.forward(identified, tk.nominal_vector(identified), qf)[1] @ R_final.T,
                    axis=0)
    std_error, std_error_data, sigma = _standard_errors(s, sol)
    R0, t0 = fit_measurement_frame(s.robot, qf, mf, s.frame_rotation, s.R_known)
    stats = {"before": _statistics(s, s.robot, R0, t0),
             "after": _statistics(s, identified, R_final, t)}
    solver = {"method": s.settings.method, "residual": s.residual,
              "frame_rotation": s.frame_rotation, "iterations": int(sol.iterations),
              "function_evaluations": int(sol.nfev), "status": int(sol.status),
              "message": sol.message, "converged": bool(sol.converged),
              "time_s": 0.0, "length_scale_mm": s.L, "rank_tol": 1e-8}
    orientation = None
    if s.R_meas_tool is not None:
        orientation = {"weight_mm_per_rad": float(s.full.w_rot),
                       "noise": "given" if s.settings.rotation_noise_deg is not None
                       else "estimated",
                       "noise_deg": float(np.rad2deg(sigma / s.full.w_rot))}
    from scipy.spatial.transform import Rotation

    c, b, a = Rotation.from_matrix(s.R_known.T @ R_final).as_euler("ZYX")
    return IdentificationResult(
        robot=identified, nominal=s.robot, names=s.names,
        nominal_vector=tk.nominal_vector(s.robot), identified_vector=kin,
        std_error=std_error, identifiability=sol.ana, R_meas_base=R_final,
        t_meas_base=np.asarray(t, float), frame_angles=np.array([a, b, c]), stats=stats,
        solver=solver, fit_index=s.fit, holdout_index=s.hold, residual_sigma_mm=sigma,
        regularisation=sol.reg_info, std_error_unregularised=std_error_data,
        nominal_frame=(R0, t0), orientation=orientation)


def _standard_errors(s: _Setup, sol: _Solution):
    """(std_error, std_error_data, sigma): posterior (prior modes) or ridge-sandwich standard
    errors, what the data alone would give, and the noise sigma (mm)."""
    problem, x = sol.problem, sol.x
    K = len(s.names)
    F = len(problem.free)
    r = problem.residual(x)
    w = np.concatenate([s.scale[problem.free], np.full(len(problem.angle_slots), s.L),
                        np.ones(problem.n_t)])
    J_final = problem.jacobian(x)
    Az = J_final / w
    lam = sol.lam
    pen = np.zeros(Az.shape[1])
    if np.isfinite(lam) and s.settings.method == "lm":
        pen[:F] = lam**2
    AtA = Az.T @ Az
    Minv = np.linalg.pinv(AtA + np.diag(pen)) if np.isfinite(lam) else None
    std_error = np.full(K, np.nan)
    if Minv is not None:
        dof = len(r) - float(np.trace(Minv @ AtA))
        sigma2 = float(r @ r) / max(dof, 1.0)
        cov = sigma2 * Minv @ AtA @ Minv
        std_error[problem.free] = np.sqrt(np.maximum(np.diag(cov)[:F], 0.0)) / s.scale[problem.free]
        sigma = float(np.sqrt(sigma2))
    else:
        sigma = float(np.sqrt(r @ r / max(len(r) - problem.n_nuisance, 1)))
    if sol.map_sigma is not None and sol.prior_root is not None:
        # Posterior covariance: data and prior together, at the consistent noise sigma.
        sigma = float(sol.map_sigma)
        cov = posterior_covariance(J_final, F, sol.prior_root, w, sigma)
        std_error[problem.free] = np.sqrt(np.maximum(np.diag(cov)[:F], 0.0))
    # What the data alone says (no ridge): large where the ridge holds a weak direction.
    std_error_data = np.full(K, np.nan)
    cov0 = sigma**2 * np.linalg.pinv(AtA)
    std_error_data[problem.free] = np.sqrt(np.maximum(np.diag(cov0)[:F], 0.0)) \
        / s.scale[problem.free]
    for name in sol.ana.held:
        std_error[s.names.index(name)] = np.nan
        std_error_data[s.names.index(name)] = np.nan
    return std_error, std_error_data, sigma


def _statistics(s: _Setup, model: RobotModel, R: np.ndarray, t: np.ndarray) -> dict:
    """Position (and orientation) error statistics of ``model`` in frame (R, t), fitted and
    held-out rows, plus the paper's displacement errors."""
    R_tool, p = tk.forward(model, tk.nominal_vector(model), s.q)
    out = {}
    for part, idx in (("fit", s.fit), ("holdout", s.hold)):
        pos = np.linalg.norm(p[idx] @ R.T + t - s.m[idx], axis=1)
        others = idx[idx != s.centre]
        disp = np.linalg.norm((p[others] - p[s.centre]) @ R.T - (s.m[others] - s.m[s.centre]),
                              axis=1)
        out[part] = error_stats(pos)
        out[f"{part}_displacement"] = error_stats(disp)
        if s.R_meas_tool is not None and model.tool is not None and model.tool.is_frame:
            e = so3_log(R @ R_tool[idx] @ np.swapaxes(s.R_meas_tool[idx], 1, 2))
            out[f"{part}_orientation_deg"] = error_stats(np.rad2deg(np.linalg.norm(e, axis=1)))
    return out


def _generic_analysis(s: _Setup, kin: np.ndarray,
                      n: int = 100) -> Identifiability:
    """What data of this kind could determine at all: the analysis on configurations spread
    uniformly in the joint limits (fixed seed), at geometry ``kin`` (cached per geometry)."""
    key = np.asarray(kin, float).tobytes()
    if key not in s.generic_cache:
        s.generic_cache[key] = _generic_analysis_uncached(s, kin, n)
    return s.generic_cache[key]


def _generic_analysis_uncached(s: _Setup, kin: np.ndarray, n: int) -> Identifiability:
    robot = s.robot
    qg = np.random.default_rng(0).uniform(robot.limits[:, 0], robot.limits[:, 1],
                                          (n, robot.n_joints))
    model = tk.model_from_vector(robot, kin)
    # the nominal of the analysis problem is ``kin`` itself (same tool structure)
    R_tool, p = tk.forward(model, tk.nominal_vector(model), qg)
    Rm = None if s.R_meas_tool is None else s.R_start @ R_tool
    prob = _Problem(model, qg, p @ s.R_start.T, 0, s.residual, s.frame_rotation, s.R_start,
                    np.arange(len(s.names)), Rm, s.full.w_rot)
    J_kin, J_nui = prob.jacobians(prob.initial())
    return analyse(J_kin, J_nui, s.names, s.scale, length_scale_mm=s.L)


def _with_held(ana: Identifiability, free: np.ndarray, names: list[str]) -> Identifiability:
    """The data's analysis (rank, condition, combinations) with the prior fit's free/held."""
    out = copy.copy(ana)
    out.free = np.asarray(free, dtype=int)
    out.held = [names[i] for i in range(len(names)) if i not in set(free.tolist())]
    return out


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
                "cv_at_nominal_mm2": float(cv[-1]), "lambda_at_cv_min": plain_number(lams[best])}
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


MIN_FIT_POINTS = 3
"""Points a hold-out split must leave to the fit, the centre among them: the fewest that give a
displacement equation at all. Whether they are enough for the model's unknowns is checked by
the fit itself (fewer equations than unknowns is its own error)."""


def _split_holdout(n: int, centre: int, holdout: float, seed: int,
                   holdout_index: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    if holdout_index is not None:
        hold = np.unique(np.asarray(holdout_index, dtype=int))
        if np.any((hold < 0) | (hold >= n)) or centre in hold:
            raise InputDataError("holdout_index must be valid row indices excluding the centre")
    else:
        others = np.array([k for k in range(n) if k != centre])
        n_hold = int(round(holdout * n))
        if n_hold > len(others) - MIN_FIT_POINTS + 1:
            # the centre is never held out, and the fit needs points besides it
            raise InputDataError(f"holdout fraction {holdout:g} of {n} points holds out {n_hold}, "
                                 f"leaving {n - n_hold} to fit; at most {max(len(others) - MIN_FIT_POINTS + 1, 0)} "
                                 f"can be held out (the centre and {MIN_FIT_POINTS - 1} more are fitted)")
        hold = np.sort(np.random.default_rng(seed).choice(others, n_hold, replace=False)) \
            if n_hold else np.zeros(0, dtype=int)
    fit = np.setdiff1d(np.arange(n), hold)
    return fit, hold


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
