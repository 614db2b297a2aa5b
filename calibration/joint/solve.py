"""The joint estimate: arm, mount, board pose, print and camera from every decoded corner.

Synopsis::

    res = solve_joint(robot, camera, layout, data)           # data: model.CornerData
    res.robot, res.camera, res.T_flange_cam, res.T_base_board
    res.std_error                  # (n,) standard errors of res.x (mm, rad, px)
    res.predicted                  # predicted flange position error (the views', or region_q's box)
    res.to_dict()                  # plain numbers in mm and deg

What it minimises (whitened by the corner noise sigma_px and the joint noise sigma_q)::

    sum_k rho(|r_k|^2 / sigma_px^2) + |C (x - x_prior)|^2 + sum_v |dq_v|^2 / sigma_q^2

- r_k: pixel residual of corner k (:mod:`.model`), rho soft-L1 with its knee at
  ``F_SCALE`` sigmas (robust pass), then plain squares on the corners kept after outlier
  rejection (final pass and covariance).
- C: priors. MDH: the identification's prior (calibration/prior_fit.py, isotropic in the
  workspace metric, sized by the tolerances). Intrinsics: loose, around the given model.
  Board scale: the user's measurement of the print or an office print's spread. Shape,
  compliance: loose. Mount and board pose: flat.
- dq_v: per-view joint offsets (repeatability, backlash): they move all corners of a view
  together, so leaving them out would treat 1500 corners as 1500 independent measurements
  of one arm pose and make the standard errors far too small.
- sigma_px and sigma_q are estimated from the data to consistency (two variance components).

Gauge: pixels see the camera relative to the board. A rigid motion of the base is the same
as moving the board (theta1 and d1 go with T_base_board), and the last link's offsets are the
same as moving the camera on the flange (theta6, d6, a6, alpha6 go with T_flange_cam); those
are held at nominal, which defines the base and flange frames. Eye-to-hand (``setup=
"eye-to-hand"``: camera fixed, board on the flange) has the same two nuisance motions with
the roles swapped (the base's goes with T_base_cam, the last link's with T_flange_board), so
the same parameters are held (:func:`gauge_free`; docs/solve.md, "Eye-to-hand"). d2 and d3 act along parallel
axes; one is held. The overall scale (arm lengths, mount, board pose and print together) is
seen by no image: the priors on the arm's lengths and on the print's scale decide it, each
weighed by its stated uncertainty, and :attr:`JointResult.error_budget` says how much of the
predicted error it is, and how much the camera, the corner noise and the arm's scatter are
(:mod:`.budget`).

The optimiser is a trust-region Gauss-Newton with the rules of scipy's ``trust-exact`` on the
exact gradient and the Gauss-Newton Hessian of that objective, assembled per view
(:meth:`JointModel.normal_equations`), each step solved by eliminating the per-view offsets
(:func:`.trust_region.block_solve`: 6 x 6 per view and one small global system, where
``trust-exact`` factors the full 900-wide matrix). It never forms the Jacobian: least_squares' trust-region
solvers need an SVD or LSMR passes over the dense 2N x n Jacobian (3 s per iteration for
150 x 1500 corners, measured), while the per-view normal equations take a fraction of a
second (docs/solve.md).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armcal.cell_config.errors import IdentificationError, InputDataError

from ..identifiability import project_out
from ..jacobians import params_to_vector, position_jacobian_params
from ..kinematics import fk, fk_matrix
from ..parallel import thread_map
from ..poses import rotvec_deg_from_rotation, skew
from ..prior_fit import _rigid_columns, prior_sigmas, workspace_configurations, workspace_grams, workspace_prior_root
from ..robot_model import ANGLE_KINDS, RobotModel
from .model import CornerData, JointModel, torque_proxy
from .references import reference_rows
from .trust_region import minimise

log = logging.getLogger(__name__)

F_SCALE = 3.0
"""Knee of the soft-L1 loss, in corner-noise sigmas."""
REJECT_SIGMAS = 5.0
"""A corner whose residual norm exceeds this many sigmas after the robust pass is rejected
(for Gaussian noise |r| / sigma is Rayleigh: P(> 5) = 3.7e-6)."""
RAYLEIGH_MEDIAN = float(np.sqrt(2 * np.log(2)))
ROBUST_GTOL = 1e-2
FINAL_GTOL = 1e-6
"""Gradient tolerances of the trust region, in the scaled variables (unit curvature per
coordinate: 1 is about one standard error of a well-determined unknown)."""
DEFAULT_CORNER_NOISE_PX = 0.1
"""Corner noise the residuals are judged against (saddle refinement gives 0.02-0.05 px; JPEG
adds biases near edges). A fit whose residuals are much larger does not describe the data."""
CONTRADICTION_FACTOR = 3.0
"""Residual RMS (overall or of one view) above this many corner-noise sigmas: the model (or
that view) contradicts the corner noise."""
OFFSET_SIGMAS = 6.0
OFFSET_FLOOR_DEG = 0.005
"""A view's joint offsets (RMS over its 6 joints) beyond this many robust sigmas of all
views', and beyond this size on some joint, contradict the arm's repeatability."""
OFFICE_PRINT_SCALE_SIGMA = 0.003
"""Prior sigma of the print's scale in x and y without a measurement (office print, 0.1-0.5 %)."""
GAUGE_PREFERENCE = ("theta6", "d6", "a6", "alpha6", "beta6", "d1", "theta1", "d3")
"""Which parameter of a confounded set is held at nominal (the frame conventions)."""


@dataclass
class JointPriors:
    """Prior sigmas (1-sigma; lengths mm, angles deg, intrinsics px or unitless)."""

    prior_length_mm: float = 1.0
    prior_angle_deg: float = 0.1
    focal_rel: float = 0.02
    principal_px: float = 20.0
    k1: float = 0.05
    k2: float = 0.02
    p: float = 0.005
    k3: float = 0.01
    board_scale: tuple[float, float] = (0.0, 0.0)
    """Prior mean of scale_x, scale_y (relative; 0 = as the layout says)."""
    board_scale_sigma: tuple[float, float] = (OFFICE_PRINT_SCALE_SIGMA, OFFICE_PRINT_SCALE_SIGMA)
    shape_mm: float = 3.0
    compliance_deg_per_m: float = 0.1
    joint_noise_deg: float = 0.001
    """Starting value of the per-view joint noise sigma (estimated from the data)."""
    references: tuple = ()
    """Scale references (:class:`.references.ScaleReference`): distances measured on the print
    by caliper, scale bar or steel rule, one residual row each (docs/board.md)."""

    @classmethod
    def from_measurement(cls, layout, measured_mm=None, sigma_mm=None, **kw) -> JointPriors:
        """Priors with the board scale from a measurement of the squares area (W, H) mm and
        the rule's sigma (mm); without one, an unmeasured office print."""
        if measured_mm is None:
            return cls(**kw)
        w, h = layout.size_mm
        mw, mh = (float(v) for v in measured_mm)
        if not (mw > 0 and mh > 0 and sigma_mm is not None and sigma_mm > 0):
            raise InputDataError(f"board measurement: expected positive width, height and "
                                 f"sigma, got {measured_mm} and {sigma_mm}")
        return cls(board_scale=(mw / w - 1, mh / h - 1),
                   board_scale_sigma=(float(sigma_mm) / w, float(sigma_mm) / h), **kw)


@dataclass
class JointInit:
    """A starting point: mount, board pose, and optionally the MDH vector and camera.

    Eye-to-hand: ``T_flange_cam`` holds T_flange_board and ``T_base_board`` T_base_cam (the
    flange-side and base-side slots of :class:`.model.JointModel`)."""

    T_flange_cam: np.ndarray
    T_base_board: np.ndarray
    mdh_vector: np.ndarray | None = None
    source: str = ""


@dataclass
class JointResult:
    """Everything the joint estimate produced. Vectors over :attr:`names` (mm, rad, px).

    ``T_flange_cam`` and ``T_base_board`` are the model's flange-side and base-side slots:
    eye-to-hand they hold T_flange_board and T_base_cam (:attr:`T_flange_board`,
    :attr:`T_base_cam` name them)."""

    robot: RobotModel
    camera: Any
    T_flange_cam: np.ndarray
    T_base_board: np.ndarray
    names: list[str]
    x: np.ndarray
    x_start: np.ndarray
    std_error: np.ndarray
    covariance: np.ndarray
    held: list[str]
    sigma_px: float
    sigma_joint_deg: float
    rms_px: float
    residuals_px: np.ndarray
    inliers: np.ndarray
    per_view_rms_px: np.ndarray
    per_view_corners: np.ndarray
    view_offsets_deg: np.ndarray
    predicted: dict
    scale_budget: dict
    """The print-scale part of :attr:`error_budget` (kept for readers of the older form)."""
    error_budget: dict
    """The predicted error with each source removed, and what limits it (:mod:`.budget`)."""
    identifiability: dict
    solver: dict
    init_source: str
    model: JointModel = field(repr=False, default=None)  # type: ignore[assignment]
    priors: JointPriors = field(repr=False, default=None)  # type: ignore[assignment]
    problems: list[str] = field(default_factory=list)

    @property
    def setup(self) -> str:
        return self.model.setup if self.model is not None else "eye-in-hand"

    @property
    def T_flange_board(self) -> np.ndarray:
        """(4, 4) the board on the flange, mm (eye-to-hand only)."""
        if self.setup != "eye-to-hand":
            raise ValueError("T_flange_board: an eye-in-hand estimate has the board in the base")
        return self.T_flange_cam

    @property
    def T_base_cam(self) -> np.ndarray:
        """(4, 4) the fixed camera in the base frame, mm (eye-to-hand only)."""
        if self.setup != "eye-to-hand":
            raise ValueError("T_base_cam: an eye-in-hand estimate has the camera on the flange")
        return self.T_base_board

    def value(self, name: str) -> float:
        return float(self.x[self.names.index(name)])

    def sigma(self, name: str) -> float:
        return float(self.std_error[self.names.index(name)])

    def to_dict(self) -> dict:
        """Plain numbers (mm, deg) for solution.yaml and results.json."""
        m = self.model

        def entry(name, to_user=1.0, unit=""):
            return {"value": float(self.value(name) * to_user),
                    "std_error": float(self.sigma(name) * to_user), "unit": unit}

        def pose(prefix, T):
            return {"translation_mm": [float(v) for v in T[:3, 3]],
                    "rotation_deg": [float(v) for v in rotvec_deg_from_rotation(T[:3, :3])],
                    "matrix": [[float(v) for v in row] for row in T],
                    "std_error_translation_mm": [self.sigma(f"{prefix}_t{a}_mm") for a in "xyz"],
                    "std_error_rotation_deg": [float(np.rad2deg(self.sigma(f"{prefix}_r{a}_rad")))
                                               for a in "xyz"]}
        params = []
        nominal = params_to_vector(m.robot.params, m.robot.has_beta)
        ident = m.mdh_vector(self.x)
        free = {n: i for i, n in zip(m.free, m.names[:len(m.free)], strict=True)}
        for k, name in enumerate(m.robot.parameter_names()):
            angle = name.rstrip("0123456789") in ANGLE_KINDS
            f = np.rad2deg if angle else (lambda v: v)
            se = self.sigma(name) if name in free else None
            params.append({"name": name, "unit": "deg" if angle else "mm",
                           "nominal": float(f(nominal[k])), "identified": float(f(ident[k])),
                           "delta": float(f(ident[k] - nominal[k])),
                           "std_error": None if se is None else float(f(se)),
                           "status": "identified" if name in free else "held_at_nominal"})
        geometry = {"scale_x": entry("scale_x"), "scale_y": entry("scale_y"),
                    "bow_x_mm": entry("bow_x_mm", unit="mm"), "bow_y_mm": entry("bow_y_mm", unit="mm"),
                    "twist_mm": entry("twist_mm", unit="mm")}
        w, h = 2 * m.half_w, 2 * m.half_h
        geometry["size_mm"] = [float(w * (1 + self.value("scale_x"))),
                               float(h * (1 + self.value("scale_y")))]
        geometry["size_std_error_mm"] = [float(w * self.sigma("scale_x")),
                                         float(h * self.sigma("scale_y"))]
        intr = {n: entry(n, unit="px" if n in ("fx", "fy", "cx", "cy") else "")
                for n in m.names[m.s_intr]}
        comp = {f"joint{j + 1}": entry(f"compliance_j{j + 1}", np.rad2deg(1.0), "deg/m")
                for j in m.compliance_joints} if m.compliance else None
        bad = np.flatnonzero(~self.inliers)
        refs = tuple(self.priors.references) if self.priors is not None else ()
        on_print = reference_rows(refs, self.x[m.s_geom], m.half_w, m.half_h)[0]
        references = [{**r.to_dict(), "estimated_mm": float(r.distance_mm + z * r.sigma_mm),
                       "residual_sigmas": float(z)} for r, z in zip(refs, on_print, strict=True)]
        if self.setup == "eye-to-hand":
            transforms = {"setup": self.setup,
                          "T_flange_board": pose("flange_board", self.T_flange_cam),
                          "T_base_cam": pose("base_cam", self.T_base_board)}
        else:
            transforms = {"T_flange_cam": pose("mount", self.T_flange_cam),
                          "T_base_board": pose("board", self.T_base_board)}
        return {
            **transforms,
            "board": geometry, "scale_references": references, "intrinsics": intr, "compliance": comp,
            "parameters": params, "held_at_nominal": list(self.held),
            "residuals": {
                "rms_px": float(self.rms_px), "sigma_px": float(self.sigma_px),
                "joint_noise_sigma_deg": float(self.sigma_joint_deg),
                "corners": int(self.inliers.size), "corners_used": int(self.inliers.sum()),
                "views": int(len(self.per_view_rms_px)),
                "per_view_rms_px": [float(v) for v in self.per_view_rms_px],
                "per_view_corners": [int(v) for v in self.per_view_corners],
                "view_joint_offsets_deg": [[float(v) for v in row] for row in self.view_offsets_deg],
            },
            "outliers": [{"view": int(m.data.view[k]), "corner_ij": [int(v) for v in m.data.ij[k]],
                          "residual_px": [float(v) for v in self.residuals_px[k]]} for k in bad],
            "predicted_position_error_mm": self.predicted,
            "scale_budget": self.scale_budget,
            "error_budget": self.error_budget,
            "identifiability": self.identifiability,
            "solver": self.solver,
            "initialisation": self.init_source,
            "problems": list(self.problems),
        }


# --- gauge -------------------------------------------------------------------------------


def gauge_free(robot: RobotModel, n: int = 100) -> tuple[np.ndarray, list[str]]:
    """MDH parameters camera-pose data can determine at all, and those held (the gauge).

    The flange pose (position and orientation) on ``n`` configurations spread in the joint
    limits, with a rigid motion of the base (the board pose) and of the flange (the camera
    mount) as nuisance: a parameter whose column lies in the span of the nuisance and the
    other free parameters is held, in the order of ``GAUGE_PREFERENCE`` first.
    """
    from ..jacobians import pose_jacobian_params

    qg = np.random.default_rng(0).uniform(robot.limits[:, 0], robot.limits[:, 1], (n, 6))
    Jp, Jw = pose_jacobian_params(robot.params, qg, robot.has_beta)
    R, p = fk(robot.params, qg)
    names = robot.parameter_names()
    L = float(np.sqrt(np.mean(np.sum(p**2, axis=1))))
    J = np.concatenate([Jp, Jw * L], axis=1).transpose(0, 1, 2).reshape(-1, len(names))
    nui = np.zeros((n, 6, 12))
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))

    nui[:, 0:3, 0:3] = eye                     # base translation
    nui[:, 0:3, 3:6] = -skew(p)                # base rotation: dp = w x p
    nui[:, 3:6, 3:6] = eye * L
    nui[:, 0:3, 6:9] = R                       # flange-frame translation
    nui[:, 3:6, 9:12] = R * L                  # flange-frame rotation
    scale = np.array([L if nm.rstrip("0123456789") in ANGLE_KINDS else 1.0 for nm in names])
    A = project_out(J / scale, nui.reshape(-1, 12))

    def rank(cols):
        if not cols:
            return 0
        s = np.linalg.svd(A[:, cols], compute_uv=False)
        return int(np.sum(s > 1e-8 * s[0]))

    free = list(range(len(names)))
    full = rank(free)
    order = [names.index(nm) for nm in GAUGE_PREFERENCE if nm in names]
    order += [i for i in reversed(range(len(names))) if i not in order]
    for i in order:
        if len(free) == full:
            break
        trial = [k for k in free if k != i]
        if rank(trial) == full:
            free = trial
    held = [names[i] for i in range(len(names)) if i not in free]
    return np.array(free, int), held


# --- initialisation ----------------------------------------------------------------------


def initialise(robot: RobotModel, camera, layout, data: CornerData,
               mount_guess: np.ndarray | None = None, setup: str = "eye-in-hand") -> JointInit:
    """Start point without staged results: per-view PnP, a classical hand-eye
    (``cv2.calibrateHandEye``, Tsai and Park) on the nominal arm, the mount guess; the
    candidate whose board pose reprojects best (median over every corner) wins.

    Eye-to-hand the same algebra holds with the roles swapped: T_base_cam = T_base_flange @
    T_flange_board @ T_board_cam is fixed as T_base_board = T_base_flange @ T_flange_cam @
    T_cam_board is eye-in-hand, so the hand-eye of the inverted PnP poses is T_flange_board
    (``mount_guess`` is then a T_flange_board) and the fixed frame is T_base_cam."""
    from ..handeye import classical_hand_eye
    from ..pose_design import estimate_T_base_board
    from ..vision.pose import solve_pose

    b = data.bounds()
    s = layout.square_mm

    def view_pose(v: int) -> np.ndarray | None:
        a, e = b[v], b[v + 1]
        if e - a < 6:
            return None
        obj = np.c_[data.ij[a:e, 1] * s, data.ij[a:e, 0] * s, np.zeros(e - a)]
        sol = solve_pose(obj, data.pixels[a:e], camera.camera_matrix, camera.dist_coeffs)
        return sol.T_board_cam if sol.ok else None

    # OpenCV's PnP releases the interpreter lock: the views share the cores
    found = thread_map(view_pose, range(data.n_views), name="armcal-pnp")
    if setup == "eye-to-hand":      # the moving frame (the board) in the fixed one (the camera)
        found = [None if T is None else np.linalg.inv(T) for T in found]
    pose_list = [T for T in found if T is not None]
    q_list = [data.q[v] for v, T in enumerate(found) if T is not None]
    if len(pose_list) < 1:
        raise IdentificationError("initialisation: no view gives a camera pose (PnP)")
    poses, qs = np.array(pose_list), np.array(q_list)
    T_bf = fk_matrix(robot.params, qs)
    candidates = []
    if len(poses) >= 3:
        for method in ("tsai", "park"):
            try:
                candidates.append((f"classical hand-eye ({method}, cv2.calibrateHandEye)",
                                   classical_hand_eye(T_bf, poses, method)))
            except Exception as exc:                                  # noqa: BLE001
                log.info("hand-eye %s failed: %s", method, exc)
    if mount_guess is not None:
        candidates.append(("mount guess", np.asarray(mount_guess, float)))
    if not candidates:
        raise IdentificationError("initialisation: fewer than 3 views with a camera pose and no "
                                  "mount guess: give --mount-guess")
    best = None
    for label, T_fc in candidates:
        # a hand-eye of views the setup does not describe can return a reflection, not a pose
        if not np.all(np.isfinite(T_fc)) or np.linalg.det(T_fc[:3, :3]) < 0.5:
            log.info("initialisation %s: not a rotation, left out", label)
            continue
        T_bb = estimate_T_base_board(robot, qs, poses, T_fc)
        err = median_reprojection_px(robot, camera, layout, data, T_fc, T_bb, setup)
        log.info("initialisation %s: median reprojection %.3f px", label, err)
        if best is None or err < best[0]:
            best = (err, label, T_fc, T_bb)
    if best is None:
        raise IdentificationError("initialisation: no usable start (hand-eye failed)")
    return JointInit(best[2], best[3], None, f"{best[1]}, median reprojection {best[0]:.3g} px")


def median_reprojection_px(robot, camera, layout, data, T_fc, T_bb,
                           setup: str = "eye-in-hand") -> float:
    """Median corner reprojection error (px) of ``data`` at a start (the nominal arm, mount
    ``T_fc`` = T_flange_cam and ``T_bb`` = T_base_board, (4, 4) mm; eye-to-hand T_flange_board
    and T_base_cam): how the routine and :func:`initialise` rank candidate starts; inf when a
    corner falls behind the camera."""
    m = _model(robot, np.arange(len(robot.parameter_names())), camera, layout, data, T_fc, T_bb,
               False, False, setup)
    x = _start_vector(m, robot, camera, T_fc, T_bb, None)
    r = m.residuals(x)
    d = np.hypot(r[:, 0], r[:, 1])
    return float(np.median(d)) if np.all(np.isfinite(d)) else float("inf")


def _model(robot, free, camera, layout, data, T_fc, T_bb, compliance, view_noise,
           setup: str = "eye-in-hand") -> JointModel:
    K = camera.camera_matrix
    return JointModel(robot, free, 5 if camera.dist_coeffs.size >= 5 else 4, float(K[0, 1]),
                      layout.square_mm, layout.size_mm, data, T_fc[:3, :3], T_bb[:3, :3],
                      compliance=compliance, view_noise=view_noise, setup=setup)


def _start_vector(m: JointModel, robot, camera, T_fc, T_bb, mdh_vector) -> np.ndarray:
    x = np.zeros(m.n_total)
    full = params_to_vector(robot.params, robot.has_beta) if mdh_vector is None else \
        np.asarray(mdh_vector, float)
    x[m.s_mdh] = full[m.free]
    x[m.s_mount_t] = T_fc[:3, 3]
    x[m.s_board_t] = T_bb[:3, 3]
    K, D = camera.camera_matrix, camera.dist_coeffs
    x[m.s_intr] = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], D[:m.n_dist]])
    return x


# --- the estimate ------------------------------------------------------------------------


class _Objective:
    """Whitened robust objective, gradient and Gauss-Newton Hessian in scaled variables."""

    def __init__(self, model: JointModel, x0: np.ndarray, C: np.ndarray,
                 x_prior: np.ndarray, sigma_px: float, sigma_q: float, robust: bool,
                 weights: np.ndarray, references: tuple = ()):
        self.m, self.x0 = model, x0
        self.references = tuple(references)
        self.n_global = model.n
        self.C, self.x_prior = C, x_prior
        self.sigma_px, self.sigma_q, self.robust = sigma_px, sigma_q, robust
        self.base_w = weights
        self._key = None
        self.evaluations = 0
        # Variables scaled to unit curvature at the start (from the start's Hessian, which
        # is then kept for the first iteration).
        self.d = np.ones(model.n_total)
        self._dd = np.ones((model.n_total, model.n_total))
        z0 = np.zeros(model.n_total)
        g, H, _ = self.evaluate(z0)
        self.d = 1.0 / np.sqrt(np.maximum(np.diag(H), 1e-300))
        self._dd = np.outer(self.d, self.d)
        self._g, self._H = g * self.d, H * self._dd

    def x(self, z):
        return self.x0 + self.d * z

    def _corner_terms(self, r, sl=slice(None)):
        """Loss (rho) and weight of each corner of ``r`` (n, 2), the corners ``sl``."""
        s = (r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]) / self.sigma_px**2
        if self.robust:
            f2 = F_SCALE**2
            t = np.sqrt(1 + s / f2)
            rho, w = 2 * f2 * (t - 1), 1 / t
        else:
            rho, w = s, np.ones_like(s)
        return rho * self.base_w[sl], w * self.base_w[sl]

    def _weights(self, r, sl):
        """The corners' weights alone (normal_equations asks block by block)."""
        s = (r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]) / self.sigma_px**2
        if self.robust:
            return (1 / np.sqrt(1 + s / F_SCALE**2)) * self.base_w[sl]
        return np.ones_like(s) * self.base_w[sl]

    def _prior(self, x):
        rp = self.C @ (x[:self.m.n] - self.x_prior)
        dq = x[self.m.n:]
        return rp, dq / self.sigma_q

    def evaluate(self, z):
        key = z.tobytes()
        if self._key != key:
            x = self.x(z)
            r, H, g = self.m.normal_equations(x, self._weights)
            rho, _ = self._corner_terms(r)
            H /= self.sigma_px**2
            g /= self.sigma_px**2
            n = self.m.n
            rp, rq = self._prior(x)
            H[:n, :n] += self.C.T @ self.C
            g[:n] += self.C.T @ rp
            k = np.arange(n, self.m.n_total)
            H[k, k] += 1 / self.sigma_q**2
            g[n:] += rq / self.sigma_q
            rr, Jr = reference_rows(self.references, x[self.m.s_geom], self.m.half_w, self.m.half_h)
            sg = self.m.s_geom
            H[sg, sg] += Jr.T @ Jr
            g[sg] += Jr.T @ rr
            val = 0.5 * (rho.sum() + rp @ rp + rq @ rq + rr @ rr)
            self._key, self._g, self._H = key, g * self.d, H * self._dd
            self._f = val if np.isfinite(val) else np.inf
        return self._g, self._H, self._f


def _priors_matrix(m: JointModel, robot: RobotModel, priors: JointPriors, camera,
                   x_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, n) C and (n,) x_prior: the prior residual is C (x - x_prior)."""
    rows, x_prior = [], np.zeros(m.n)
    names = robot.parameter_names()
    nominal = params_to_vector(robot.params, robot.has_beta)
    x_prior[m.s_mdh] = nominal[m.free]
    sd = prior_sigmas(names, priors.prior_length_mm, np.deg2rad(priors.prior_angle_deg))
    q_c = np.median(m.data.q, axis=0)
    q_sd = np.maximum(m.data.q.std(axis=0), np.deg2rad(1.0))
    grams = workspace_grams(robot, workspace_configurations(robot, q_c, q_sd,
                                                            np.random.default_rng(0)))
    root = scale_honest_root(workspace_prior_root(grams, sd[m.free], m.free), robot, m.free,
                             sd[m.free])
    block = np.zeros((len(m.free), m.n))
    block[:, m.s_mdh] = root
    rows.append(block)

    def diag(sl, sig, mean=None):
        k = np.arange(m.n)[sl]
        B = np.zeros((len(k), m.n))
        B[np.arange(len(k)), k] = 1.0 / np.asarray(sig, float)
        rows.append(B)
        if mean is not None:
            x_prior[sl] = mean

    K = camera.camera_matrix
    intr_sd = [priors.focal_rel * K[0, 0], priors.focal_rel * K[1, 1], priors.principal_px,
               priors.principal_px, priors.k1, priors.k2, priors.p, priors.p, priors.k3][:m.n_intr]
    diag(m.s_intr, intr_sd, x_start[m.s_intr])
    diag(m.s_geom, [*priors.board_scale_sigma, priors.shape_mm, priors.shape_mm, priors.shape_mm],
         [*priors.board_scale, 0.0, 0.0, 0.0])
    if m.compliance:
        diag(m.s_comp, [np.deg2rad(priors.compliance_deg_per_m)] * len(m.compliance_joints), 0.0)
    return np.concatenate(rows, axis=0), x_prior


def _views_information(m: JointModel, x: np.ndarray, inliers: np.ndarray, views) -> np.ndarray | None:
    """(n_total, n_total) J^T J of the inlier pixels of ``views`` ((V,) bool), or None when
    ``views`` is None (the error budget's ``more_views`` then doubles every view)."""
    if views is None:
        return None
    chosen = np.asarray(views, bool).reshape(-1)
    if len(chosen) != len(m.data.q):
        raise InputDataError(f"joint estimate: more_views has {len(chosen)} entries for {len(m.data.q)} views")
    return m.normal_equations(x, (inliers & chosen[m.data.view]).astype(float))[1]


def _with_reference_rows(m: JointModel, C: np.ndarray, x: np.ndarray, references) -> np.ndarray:
    """(K + R, n) the priors' rows with the scale references' Jacobian rows at ``x`` below
    them: the information the posterior and the error budget count besides the pixels (the
    references are near-linear in the print's geometry: their curvature over its sigma is
    below 1e-6 of a row's, docs/board.md)."""
    if not references:
        return C
    _, J = reference_rows(references, x[m.s_geom], m.half_w, m.half_h)
    rows = np.zeros((len(J), m.n))
    rows[:, m.s_geom] = J
    return np.vstack([C, rows])


def scale_direction(robot: RobotModel, free: np.ndarray) -> np.ndarray:
    """(F,) unit vector of the free MDH parameters along which the arm grows uniformly (every
    free length in proportion to its nominal value, angles fixed)."""
    names = robot.parameter_names()
    nominal = params_to_vector(robot.params, robot.has_beta)
    u = np.array([0.0 if names[i].rstrip("0123456789") in ANGLE_KINDS else nominal[i]
                  for i in free])
    return u / np.linalg.norm(u)


def scale_honest_root(root: np.ndarray, robot: RobotModel, free: np.ndarray,
                      sd: np.ndarray) -> np.ndarray:
    """The identification's workspace prior with its precision along the arm's overall scale
    replaced by what the tolerances say about it.

    The workspace metric weighs a deviation by how much it changes the arm's shape, and a
    uniform growth changes it everywhere, so that prior holds the scale about 10x tighter
    than independent length tolerances do (1 mm on ~0.9 m of free links: 0.11 %). In
    identification the camera sees the scale through the board; here nothing does, so this
    one direction must carry the tolerances' honest spread, or the print's scale would be
    overruled and the predicted error too small (measured in docs/solve.md).
    """
    u = scale_direction(robot, free)
    G = root.T @ root
    P = np.eye(len(u)) - np.outer(u, u)
    G = P @ G @ P + float(np.sum(u**2 / sd**2)) * np.outer(u, u)
    ev, V = np.linalg.eigh(0.5 * (G + G.T))
    return (V * np.sqrt(np.maximum(ev, 0.0))).T


def solve_joint(robot: RobotModel, camera, layout, data: CornerData, *,
                init: JointInit | None = None, mount_guess: np.ndarray | None = None,
                priors: JointPriors | None = None, compliance: bool | tuple[int, ...] = False,
                view_noise: bool = True, corner_noise_px: float = DEFAULT_CORNER_NOISE_PX,
                max_iter: int = 200, joint_noise_fixed: bool = False,
                setup: str = "eye-in-hand", region_q: np.ndarray | None = None,
                more_views: np.ndarray | None = None, more_views_what: str | None = None) -> JointResult:
    """The joint estimate from decoded corners (see the module docstring).

    Args:
        robot: NOMINAL model (prior mean, held parameters, limits for the workspace prior).
        camera: CameraModel to start from (the prior's centre for the intrinsics).
        layout: BoardLayout (nominal square size, board size for the shape terms).
        data: the fitted views' corners and joint readings.
        init: a start (staged results); default from :func:`initialise`.
        mount_guess: (4, 4) rough T_flange_cam for :func:`initialise`.
        priors: :class:`JointPriors` (board measurement, tolerances).
        compliance: estimate gravity compliance: True for joints 2 and 3, or the 1-based joints
            (``(2,)``: the shoulder alone).
        view_noise: per-view joint offsets (random effects), default on.
        corner_noise_px: corner noise the residuals are judged against (``problems``).
        setup: ``"eye-in-hand"`` (camera on the flange, board fixed) or ``"eye-to-hand"``
            (camera fixed in the base, board on the flange; ``init`` and ``mount_guess`` then
            carry T_flange_board and T_base_cam, docs/solve.md "Eye-to-hand").
        region_q: (M, 6) joints (rad) that span the region the model is used in (the routine
            passes the sphere's fitted poses and the fixed-camera routine every view: the
            region each one's truth score samples): the
            predicted error is for configurations drawn uniformly from their joint box, as a
            check there draws them. None: the fitted views' own joints.
        more_views: (V,) bool, the views the error budget's ``more_views`` makes twice (the
            routine passes its sphere's, so that "twice the sphere points" is what it says);
            None: every view. more_views_what: how the budget names them.
        joint_noise_fixed: hold the per-view offsets' sigma at ``priors.joint_noise_deg``
            instead of estimating it. With a large value (tens of degrees) every view's
            camera pose is free: a camera-only calibration (intrinsics and print from the
            board alone), as benchmarks/mrcal_peer.py compares with mrcal.

    Raises:
        InputDataError: too few views or corners, a camera model the joint model cannot
            refine. IdentificationError: the solver produced non-finite values or failed.
    """
    t0 = time.perf_counter()
    priors = priors or JointPriors()
    _check_inputs(camera, data)
    free, held = gauge_free(robot)
    if init is None:
        init = initialise(robot, camera, layout, data, mount_guess, setup)
    m = _model(robot, free, camera, layout, data, init.T_flange_cam, init.T_base_board,
               compliance, view_noise, setup)
    x = _start_vector(m, robot, camera, init.T_flange_cam, init.T_base_board, init.mdh_vector)
    x_start = x.copy()
    C, x_prior = _priors_matrix(m, robot, priors, camera, x_start)
    sigma_q = np.deg2rad(max(priors.joint_noise_deg, 1e-6))
    x, sigma_px, inliers, info_passes = _robust_passes(m, x, C, x_prior, sigma_q, priors, max_iter)
    x, sigma_px, sigma_q, Hd, final_passes = _final_passes(
        m, x, C, x_prior, sigma_px, sigma_q, inliers, priors, max_iter,
        estimate_joint_noise=view_noise and not joint_noise_fixed)
    info_passes += final_passes
    C_all = _with_reference_rows(m, C, x, priors.references)
    cov, _, _ = _posterior(m, Hd, C_all, sigma_px, sigma_q)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    r_all = m.residuals(x)
    rms = float(np.sqrt(np.mean(np.sum(r_all[inliers] ** 2, axis=1))))
    per_view, per_n = _per_view_rms(data, r_all, inliers)
    identified = robot.with_params(m.params(x))
    if m.compliance:    # the fitted sag goes with the geometry it was fitted with
        c = np.zeros(robot.n_joints)
        c[list(m.compliance_joints)] = x[m.s_comp]
        identified = identified.with_compliance(c)
    cam = _camera_from(camera, m, x)
    q_eval = None if region_q is None else region_configurations(robot, region_q)
    predicted = predicted_error(m, x, cov, sigma_q=sigma_q if view_noise else 0.0, q_eval=q_eval)
    from .budget import error_budget, scale_budget

    budget = error_budget(m, x, Hd, C_all, sigma_px, sigma_q, predicted, q_eval=q_eval,
                          references=len(C_all) - len(C),
                          more_views_raw=_views_information(m, x, inliers, more_views),
                          more_views_what=more_views_what)
    ident = _identifiability(m, x, Hd, sigma_px, sigma_q, cov)
    res = JointResult(
        robot=identified, camera=cam, T_flange_cam=m.T_flange_cam(x), T_base_board=m.T_base_board(x),
        names=list(m.names), x=x[:m.n].copy(), x_start=x_start[:m.n], std_error=se[:m.n],
        covariance=cov, held=held, sigma_px=sigma_px,
        sigma_joint_deg=float(np.rad2deg(sigma_q)) if view_noise else 0.0, rms_px=rms,
        residuals_px=r_all, inliers=inliers, per_view_rms_px=per_view, per_view_corners=per_n,
        view_offsets_deg=np.rad2deg(x[m.n:].reshape(-1, 6)) if view_noise else np.zeros((0, 6)),
        predicted=predicted, scale_budget=scale_budget(budget), error_budget=budget,
        identifiability=ident,
        solver={"method": "trust-region Gauss-Newton, steps by eliminating the per-view offsets",
                "passes": info_passes, "time_s": float(time.perf_counter() - t0),
                "loss": f"soft_l1, knee {F_SCALE:g} sigma, then squares on inliers",
                "reject_sigmas": REJECT_SIGMAS},
        init_source=init.source, model=m, priors=priors)
    res.problems = contradictions(res, corner_noise_px)
    return res


def _check_inputs(camera, data: CornerData) -> None:
    """InputDataError unless the camera model is one the joint model refines and at least 3
    views have 6 or more corners."""
    if camera.dist_coeffs.size not in (4, 5):
        raise InputDataError(f"camera model: the joint estimate refines 4 or 5 distortion "
                             f"coefficients (k1, k2, p1, p2[, k3]), got {camera.dist_coeffs.size}")
    counts = np.bincount(data.view, minlength=data.n_views)
    if data.n_views < 3 or np.sum(counts >= 6) < 3:
        raise InputDataError(f"joint estimate: need at least 3 views with 6 or more corners, "
                             f"got {int(np.sum(counts >= 6))}")


def _robust_passes(m: JointModel, x: np.ndarray, C, x_prior, sigma_q: float, priors: JointPriors,
                   max_iter: int) -> tuple[np.ndarray, float, np.ndarray, list[dict]]:
    """Robust (soft_l1) passes, only to find the outliers, so to a loose tolerance: the corner
    noise sigma (px) shrinks from the start's misfit to the data's.

    Returns (x, sigma_px, inliers (N,) bool, the passes' solver reports)."""
    r0 = m.residuals(x)
    d0 = np.hypot(r0[:, 0], r0[:, 1])
    if not np.all(np.isfinite(d0)):
        raise IdentificationError("joint estimate: the start point puts corners behind the camera")
    sigma_px = max(float(np.median(d0)) / RAYLEIGH_MEDIAN, 1e-3)
    weights = np.ones(len(d0))
    passes = []
    for _ in range(3):
        obj = _Objective(m, x, C, x_prior, sigma_px, sigma_q, True, weights, priors.references)
        x, info = minimise(obj, max_iter, ROBUST_GTOL)
        passes.append({"robust": True, "sigma_px": sigma_px, **info})
        if not np.all(np.isfinite(x)):
            raise IdentificationError("joint estimate: the solver produced non-finite values")
        d = np.hypot(*m.residuals(x).T)
        new = max(float(np.median(d)) / RAYLEIGH_MEDIAN, 1e-4)
        settled = abs(np.log(new / sigma_px)) < np.log(2.0)
        sigma_px = new
        if settled:
            break
    return x, sigma_px, d <= REJECT_SIGMAS * sigma_px, passes


def _final_passes(m: JointModel, x: np.ndarray, C, x_prior, sigma_px: float, sigma_q: float,
                  inliers: np.ndarray, priors: JointPriors, max_iter: int, *,
                  estimate_joint_noise: bool) -> tuple[np.ndarray, float, float, np.ndarray, list[dict]]:
    """Plain least squares on the inliers; the corner noise (px) and, when
    ``estimate_joint_noise``, the per-view offsets' sigma (rad) re-estimated to consistency.

    Returns (x, sigma_px, sigma_q, the data's information matrix at x, the passes' reports)."""
    passes = []
    for _ in range(6):
        obj = _Objective(m, x, C, x_prior, sigma_px, sigma_q, False, inliers.astype(float),
                         priors.references)
        x, info = minimise(obj, max_iter, FINAL_GTOL)
        passes.append({"robust": False, "sigma_px": sigma_px,
                       "sigma_joint_deg": float(np.rad2deg(sigma_q)), **info})
        if not np.all(np.isfinite(x)):
            raise IdentificationError("joint estimate: the solver produced non-finite values")
        Hd = m.normal_equations(x, inliers.astype(float))[1]
        C_all = _with_reference_rows(m, C, x, priors.references)
        _, var_dq, edf_px = _posterior(m, Hd, C_all, sigma_px, sigma_q)
        r = m.residuals(x)[inliers]
        new_px = max(float(np.sqrt(np.sum(r * r) / max(r.size - edf_px, 1.0))), 1e-5)
        if estimate_joint_noise:
            dq = x[m.n:]
            new_q = max(float(np.sqrt((dq @ dq + var_dq.sum()) / len(dq))), np.deg2rad(1e-6))
        else:
            new_q = sigma_q
        settled = (abs(np.log(new_px / sigma_px)) < 0.02 and abs(np.log(new_q / sigma_q)) < 0.05)
        sigma_px, sigma_q = new_px, new_q
        if settled:
            break
    return x, sigma_px, sigma_q, Hd, passes


def _per_view_rms(data: CornerData, r_all: np.ndarray, inliers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V,) RMS pixel residual of each view's inliers (nan for none) and (V,) their count."""
    b = data.bounds()
    per_view = np.full(data.n_views, np.nan)
    per_n = np.zeros(data.n_views, int)
    for v in range(data.n_views):
        rv = r_all[b[v]:b[v + 1]][inliers[b[v]:b[v + 1]]]
        per_n[v] = len(rv)
        if len(rv):
            per_view[v] = float(np.sqrt(np.mean(np.sum(rv**2, axis=1))))
    return per_view, per_n


def _reduce_views(m: JointModel, H: np.ndarray, sigma_q: float):
    """Eliminate the per-view offsets from a full information matrix (data + priors on the
    global part, in x units; the offsets' prior 1 / sigma_q^2 is added here).

    Returns (S (n, n) the global information with the offsets marginalised, per-view
    (H_vv^-1 (6, 6), H_vg (6, n)) for recovering their variances)."""
    n = m.n
    S = H[:n, :n].copy()
    blocks = []
    for v in range((m.n_total - n) // 6):
        sl = slice(n + 6 * v, n + 6 * v + 6)
        Hvv = H[sl, sl] + np.eye(6) / sigma_q**2
        Hvg = H[sl, :n]
        Hinv = np.linalg.inv(Hvv)
        S -= Hvg.T @ Hinv @ Hvg
        blocks.append((Hinv, Hvg))
    return S, blocks


def _inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive (semi-)definite matrix, Jacobi-scaled for accuracy."""
    d = 1 / np.sqrt(np.maximum(np.diag(S), 1e-300))
    return np.linalg.pinv(S * np.outer(d, d), rcond=1e-15, hermitian=True) * np.outer(d, d)


def _posterior(m, Hd_raw, C, sigma_px, sigma_q):
    """Posterior covariance of the global unknowns (n, n), the offsets' variances (6V,), and
    the effective number of parameters fitted to the pixels (trace of the hat matrix).

    ``Hd_raw``: J^T J of the inlier pixels (unscaled), full (n_total)."""
    Hd = Hd_raw / sigma_px**2
    H = Hd.copy()
    H[:m.n, :m.n] += C.T @ C
    S, blocks = _reduce_views(m, H, sigma_q)
    cov = _inverse(S)
    parts = []
    trace_prior = float(np.sum(cov * (C.T @ C)))
    for Hinv, Hvg in blocks:
        T = Hinv @ Hvg
        cvv = Hinv + T @ cov @ T.T
        parts.append(np.diag(cvv))
        trace_prior += float(np.trace(cvv)) / sigma_q**2
    edf_px = m.n_total - trace_prior
    var_dq = np.concatenate(parts) if parts else np.zeros(0)
    return cov, var_dq, edf_px


def _camera_from(camera, m: JointModel, x: np.ndarray):
    from ..vision.camera_model import CameraModel

    k = x[m.s_intr]
    K = np.array(camera.camera_matrix, float)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = k[:4]
    D = np.array(camera.dist_coeffs, float)
    D[:m.n_dist] = k[4:4 + m.n_dist]
    return CameraModel(camera.image_size, K, D, camera.name)


def joint_reading_step_rad(q: np.ndarray) -> float:
    """The step the joint readings come in (rad): the coarsest of 0.01, 0.001 and 0.0001 deg of
    which every joint of most views (over half) is a whole multiple (a controller's register
    scale: armcal's Modbus map reads int32 millidegrees), else 0 (readings in floating point).
    Most, not all: the routine's step-0 views carry the joints it commanded (IK's floats), the
    other views the joints it read. q: (V, n) rad."""
    qd = np.rad2deg(np.atleast_2d(np.asarray(q, dtype=float)))
    for step_deg in (1e-2, 1e-3, 1e-4):
        k = qd / step_deg
        whole = np.all(np.abs(k - np.round(k)) < 1e-6, axis=1)          # (V,) every joint a multiple
        if qd.size and whole.mean() > 0.5:
            return float(np.deg2rad(step_deg))
    return 0.0


def _through(Jq: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """(S, V, 3) flange displacements of joint offsets ``dq`` (S, V, 6) through ``Jq`` (V, 3, 6):
    ``einsum("vij,svj->svi")`` as one batched matrix product per configuration (BLAS)."""
    return np.matmul(dq.transpose(1, 0, 2), Jq.transpose(0, 2, 1)).transpose(1, 0, 2)


REGION_CONFIGURATIONS = 200
"""Configurations the predicted error is evaluated at in a region (as many as the truth score
of tools/routine/truth.py draws; the core does not import the routine)."""
REGION_SEED = 20261222
"""The region's draws: fixed, so a replay predicts the same, and a seed of its own, never the
simulated world's (the prediction knows nothing of the world it is scored against)."""


def region_configurations(robot: RobotModel, region_q: np.ndarray, n: int = REGION_CONFIGURATIONS) -> np.ndarray:
    """(n, 6) joints (rad) drawn uniformly from the joint box of ``region_q`` (M, 6) rad, within
    the robot's limits, from :data:`REGION_SEED`: where :func:`predicted_error` predicts."""
    from ..truth_score import sample_joint_box

    return sample_joint_box(region_q, np.random.default_rng(REGION_SEED), n, limits=robot.limits)


def predicted_error(m: JointModel, x: np.ndarray, cov: np.ndarray, samples: int = 2000,
                    sigma_q: float = 0.0, q_eval: np.ndarray | None = None) -> dict:
    """Predicted TRUE flange position error over the data's configurations, or over ``q_eval``
    (K, 6) joints as read (rad; :func:`region_configurations`), mm.

    The arm's parameter covariance (MDH and compliance block of ``cov``) propagated to the
    flange position at every fitted view's joints (or at ``q_eval``, the compliance applied
    there), after the best rigid alignment with a point fixed in the flange free (the base
    frame and the last link's fixed part with the mount are gauges, as in the truth score's
    "any flange point"), plus the joint readings' own step (:func:`joint_reading_step_rad`:
    a reading is off the link by up to half a step, uniformly, at every pose the model is
    used at): the mean error norm, its spread over draws (p5 and p95 of the per-draw mean), the p95
    over the configurations (``pose_p95_mm``, the mean over draws; ``pose_p95_upper_mm``, its
    p95 over draws: what a TRUE p95 over many fresh poses stays under in 95 % of worlds) and the
    per-configuration RMS of the model's part alone (``rms_mm``, what the error budget shares
    out). With ``sigma_q`` (rad, the estimated per-view joint noise: repeatability, backlash)
    also ``*_with_arm_scatter``: what a check against the arm at fresh poses sees, the model's
    error plus the arm's own scatter at each pose.
    """
    params = m.params(x)
    if q_eval is None:
        q, tau = m.joints(x), m.tau
    else:
        tau = torque_proxy(m.robot, q_eval, m.compliance_joints)
        q = np.array(q_eval, dtype=float)
        for k, j in enumerate(m.compliance_joints):
            q[:, j] += x[m.s_comp][k] * tau[:, k]
    R, p = fk(params, q)
    J = position_jacobian_params(params, q, m.robot.has_beta)[:, :, m.free]   # (V, 3, F)
    cols = [J]
    idx = list(range(m.s_mdh.start, m.s_mdh.stop))
    from ..jacobians import joint_jacobian

    Jq = joint_jacobian(params, q)[:, 0:3, :]                                  # (V, 3, 6)
    if m.compliance:
        cc = np.stack([Jq[:, :, j] * tau[:, k:k + 1] for k, j in enumerate(m.compliance_joints)],
                      axis=2)
        cols.append(cc)
        idx += list(range(m.s_comp.start, m.s_comp.stop))
    # the gauges of the truth score's "any flange point": the base frame (a rigid motion) and
    # a point fixed in the flange (the last link's fixed part and the mount, one transform)
    rigid = np.concatenate([_rigid_columns(p), R.reshape(-1, 3)], axis=1)
    Jall = np.concatenate(cols, axis=2).reshape(-1, len(idx))
    Jall = project_out(Jall, rigid)
    S = cov[np.ix_(idx, idx)]
    S = 0.5 * (S + S.T)
    ev, V = np.linalg.eigh(S)
    root = V * np.sqrt(np.maximum(ev, 0.0))
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(samples, len(idx))) @ root.T
    model_err = draws @ Jall.T                                                 # (samples, 3V)
    Q, _ = np.linalg.qr(rigid)

    def per_pose(err: np.ndarray) -> np.ndarray:
        err = err - (err @ Q) @ Q.T                       # the rigid gauge, as the truth score's
        return np.linalg.norm(err.reshape(samples, -1, 3), axis=2)            # (samples, V)

    def per_draw_mean(err: np.ndarray) -> np.ndarray:
        return per_pose(err).mean(axis=1)

    step = joint_reading_step_rad(m.data.q)
    reading = _through(Jq, step * rng.uniform(-0.5, 0.5, size=(samples, len(q), 6)))
    poses = per_pose(model_err + reading.reshape(samples, -1))
    per_draw = poses.mean(axis=1)
    # the p95 over the configurations of one draw: the statistic a check at many poses reports
    pose_p95 = np.percentile(poses, 95, axis=1)
    per_cfg_rms = np.sqrt(np.einsum("ij,jk,ik->i", Jall, S, Jall).reshape(-1, 3).sum(axis=1))
    out = {"mean_mm": float(per_draw.mean()), "p95_mm": float(np.percentile(per_draw, 95)),
           "p5_mm": float(np.percentile(per_draw, 5)),
           "pose_p95_mm": float(pose_p95.mean()),
           "pose_p95_upper_mm": float(np.percentile(pose_p95, 95)),
           "rms_mm": float(np.sqrt(np.mean(per_cfg_rms**2))),
           "max_configuration_rms_mm": float(per_cfg_rms.max()),
           "configurations": int(len(q)),
           "region": ("the fitted views' joints" if q_eval is None else
                      "drawn uniformly from the joint box of the calibrated region"),
           "joint_reading_step_deg": float(np.rad2deg(step)),
           "what": "arm parameter uncertainty propagated to the flange position (at the fitted "
                   "views' joints, or drawn from the calibrated region's joint box: region), after "
                   "the best rigid alignment with a point fixed in the flange free, plus the joint "
                   "readings' step: mean_mm is the mean error over the configurations, p5_mm and "
                   "p95_mm the 5th and 95th percentiles of that mean over draws; pose_p95_mm is "
                   "the p95 over the configurations (its mean over draws), pose_p95_upper_mm its "
                   "p95 over draws; rms_mm is the parameters' part alone; sampling error only (a "
                   "model error the residuals do not show is not in it)"}
    if sigma_q > 0:
        scatter = _through(Jq, sigma_q * rng.normal(size=(samples, len(q), 6)))
        per = per_draw_mean(model_err + reading.reshape(samples, -1) + scatter.reshape(samples, -1))
        out.update({"mean_mm_with_arm_scatter": float(per.mean()),
                    "p95_mm_with_arm_scatter": float(np.percentile(per, 95)),
                    "arm_scatter_sigma_deg": float(np.rad2deg(sigma_q))})
    return out


def _identifiability(m, x, Hd, sigma_px, sigma_q, cov) -> dict:
    """What the pixels alone determine of the MDH parameters: the data information with
    everything else (mount, board pose, camera, print, compliance, view offsets) marginalised
    (a Schur complement), in mm-equivalent units (angles times the arm's reach)."""
    H, _ = _reduce_views(m, Hd / sigma_px**2, sigma_q)
    a = np.arange(m.s_mdh.start, m.s_mdh.stop)
    o = np.setdiff1d(np.arange(m.n), a)
    Hoo_inv = _inverse(H[np.ix_(o, o)])
    S = H[np.ix_(a, a)] - H[np.ix_(a, o)] @ Hoo_inv @ H[np.ix_(o, a)]
    _, p = fk(m.params(x), m.joints(x))
    L = float(np.sqrt(np.mean(np.sum(p**2, axis=1))))
    names = [m.names[i] for i in a]
    scale = np.array([L if nm.rstrip("0123456789") in ANGLE_KINDS else 1.0 for nm in names])
    Ss = S / np.outer(scale, scale)
    ev = np.sort(np.linalg.eigvalsh(0.5 * (Ss + Ss.T)))[::-1]
    sv = np.sqrt(np.maximum(ev, 0.0)) * sigma_px        # back to "px per mm-equivalent" x sigma
    rank = int(np.sum(ev > 1e-10 * ev[0])) if ev.size and ev[0] > 0 else 0
    w, V = np.linalg.eigh(0.5 * (Ss + Ss.T))
    weakest = V[:, 0]
    order = np.argsort(-np.abs(weakest))[:4]
    text = " ".join(f"{weakest[i] / np.max(np.abs(weakest)):+.2f}*{names[i]}" for i in order)
    post = np.sqrt(np.maximum(np.diag(cov)[a], 0.0))
    data_only = np.sqrt(np.maximum(np.diag(np.linalg.pinv(S, rcond=1e-14, hermitian=True)), 0))
    return {"parameters": len(a), "rank": rank,
            "condition_number": float(np.sqrt(ev[0] / ev[rank - 1])) if rank else float("inf"),
            "length_scale_mm": L,
            "singular_values_scaled": [float(v) for v in sv],
            "weakest_direction": text,
            "std_error_data_only": {n: float(v) for n, v in zip(names, data_only, strict=True)},
            "std_error_posterior": {n: float(v) for n, v in zip(names, post, strict=True)},
            "what": "MDH information in the pixels with every other unknown marginalised; "
                    "the global scale is a null direction of the pixels (priors fix it)"}


def contradictions(res: JointResult, corner_noise_px: float) -> list[str]:
    """Ways the residuals contradict the corner noise (empty when consistent): the overall
    RMS, or views whose RMS is more than ``CONTRADICTION_FACTOR`` noise sigmas."""
    limit = CONTRADICTION_FACTOR * corner_noise_px
    out = []
    if res.rms_px > limit:
        out.append(f"reprojection RMS {res.rms_px:.3f} px is more than {CONTRADICTION_FACTOR:g}x "
                   f"the corner noise {corner_noise_px:g} px")
    bad = [v for v, rms in enumerate(res.per_view_rms_px) if np.isfinite(rms) and rms > limit]
    if bad:
        worst = sorted(bad, key=lambda v: -res.per_view_rms_px[v])
        out.append(f"{len(bad)} view(s) reproject above {limit:.3g} px: "
                   + ", ".join(f"view {v} ({res.per_view_rms_px[v]:.3f} px)" for v in worst[:10])
                   + (" ..." if len(bad) > 10 else ""))
    dq = np.asarray(res.view_offsets_deg)
    if dq.size:
        # A view whose joints sit far off the others' scatter (the arm was disturbed, a reading
        # is stale): its offset absorbs the disagreement, so its residuals alone do not show it.
        robust = max(float(np.median(np.abs(dq))) / 0.6745, 1e-9)
        size = np.sqrt(np.mean(dq**2, axis=1))
        off = [int(v) for v in np.flatnonzero((size > OFFSET_SIGMAS * robust)
                                              & (np.abs(dq).max(axis=1) > OFFSET_FLOOR_DEG))]
        if off:
            worst = sorted(off, key=lambda v: -size[v])
            out.append(f"{len(off)} view(s) need joint offsets far beyond the others' "
                       f"({robust:.2g} deg): "
                       + ", ".join(f"view {v} ({np.abs(dq[v]).max():.3g} deg)" for v in worst[:10])
                       + (" ..." if len(off) > 10 else ""))
    return out


def view_position_errors(res: JointResult, data: CornerData) -> np.ndarray:
    """(V,) flange position error (mm) of the estimate at views it was NOT fitted to.

    Each view's corners are predicted through the estimate (arm, mount, board, print,
    camera, compliance; no per-view offsets), and the camera displacement that best explains
    their residuals (a 6-dof twist, least squares) is carried to the flange origin: how far
    the flange really was from where the model puts it, measured by the pixels alone.
    NaN for views with fewer than 6 corners.
    """
    m0 = res.model
    m = JointModel(m0.robot, m0.free, m0.n_dist, m0.skew_px, m0.square_mm,
                   (2 * m0.half_w, 2 * m0.half_h), data, m0.R_fc_ref, m0.R_bb_ref,
                   compliance=tuple(j + 1 for j in m0.compliance_joints), view_noise=False,
                   setup=m0.setup)
    r, L, _, _ = m.linearise(res.x)
    f_cams = m.flange_origin_in_camera(res.x)            # (V, 3): fixed eye-in-hand, per view else
    b = data.bounds()
    out = np.full(data.n_views, np.nan)
    for v in range(data.n_views):
        a, e = b[v], b[v + 1]
        if e - a < 6:
            continue
        A = L[a:e, :, :6].reshape(-1, 6)
        tw = np.linalg.lstsq(A, -r[a:e].ravel(), rcond=None)[0]
        nu, om = tw[:3], tw[3:]
        # a point fixed to the camera, at f_cam, moves by nu + om x f_cam in the camera frame
        # (eye-to-hand the board and flange move by the opposite twist: the same norm)
        out[v] = float(np.linalg.norm(nu + np.cross(om, f_cams[v])))
    return out
