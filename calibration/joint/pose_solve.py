"""The joint estimate from flange poses: hand-eye, intrinsics and print from every corner.

Synopsis::

    res = solve_poses(data, "eye-in-hand", image_size, camera=None)   # data: PoseViews
    res.transforms["T_flange_cam"], res.transforms["T_base_target"]    # (4, 4) mm
    res.std_errors                  # {"T_flange_cam": {"translation_mm": (3,), "rotation_deg": (3,)}, ...}
    res.camera                      # CameraModel (intrinsics refined from the pixels)
    res.sigma_px, res.sigma_t_mm, res.sigma_r_deg      # the estimated variance components
    res.predict(T_base_flange, points)                 # (K, 2) px of a new view, from its pose alone
    res.predicted_rms_px(T_base_flange, points)        # its expected reprojection RMS
    res.prediction_scale            # that RMS's factor from the fitted views' own leave-one-out
    res.field                                          # the pose errors' smooth part, or None

What it minimises (model: :mod:`.pose_model`)::

    sum_k rho(|r_k|^2 / sigma_px^2) + sum_v (|nu_v|^2 / sigma_t^2 + |w_v|^2 / sigma_r^2) + priors

- r_k: pixel residual of corner k; rho soft-L1 with its knee at ``F_SCALE`` sigmas (robust
  pass), then plain squares on the corners kept (final passes and covariance).
- (nu_v, w_v): the robot's pose error of view v at the flange, a random effect. Its two
  sigmas and the corner sigma are estimated from the data by variance-component estimation
  (each sigma^2 = its group's sum of squares over the group's redundancy, Foerstner), so the
  intrinsics come from the corners, as in a camera calibration, and the two transforms from
  the views' mean, weighed by how well the robot really repeats its reported poses.
- priors: loose ones on the intrinsics (around the start), the print's scale (5 %: the
  robot's translations measure it) and shape (2 mm); the two transforms are free.

A view whose pose error is far outside the estimated distribution (a wrong pose, a mistyped
row) is left out and named (:attr:`PoseResult.dropped_views`), up to ``max_dropped`` of them.

A new view is predicted from its flange pose through the two transforms and the intrinsics,
with its own pose error taken as the fitted views' errors interpolated to its flange pose
(:mod:`.pose_field`: a real arm's error depends on where it is) when that interpolation
predicts the fitted views better than zero in their own leave-one-out, else as zero. The
field is fitted after the estimate, on its effects: the transforms are the same either way.
The new view's expected RMS is the plug-in one (its pose error's covariance, the globals'
covariance, the corner noise) with the first two scaled by the fitted views' own closed-form
leave-one-out (:func:`prediction_scale`), which counts what estimating those covariances from
the same few views leaves out.

Units: mm, radians inside (degrees in the reports), pixels. ``T_a_b`` maps b to a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from armcal.cell_config.errors import IdentificationError, InputDataError

from ..poses import rotvec_deg_from_rotation, so3_log, transform
from ..vision.camera_model import CameraModel
from .pose_field import PoseErrorField, fit_pose_error_field
from .pose_model import FRAMES, PoseModel, PoseViews
from .trust_region import minimise

F_SCALE = 3.0
"""Knee of the soft-L1 loss on corners, in corner sigmas."""
REJECT_SIGMAS = 5.0
"""A corner further than this many sigmas from its prediction after the robust pass is left out."""
VIEW_CHI2 = 40.0
"""A view whose pose error exceeds this chi-square (6 dof: p = 3e-7; :func:`view_chi2`) is
left out."""
HANDEYE_METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
                   "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
                   "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}


@dataclass(frozen=True)
class PosePriors:
    """Prior sigmas (one sigma): the start's intrinsics are the prior's centre."""

    focal_rel: float = 0.05
    principal_rel: float = 0.05        # of the image width
    k12: float = 0.5
    p12: float = 0.05
    k3: float = 1.0
    scale: float = 0.05                # the print's scale, each axis: the robot's translations
    #                                    measure it, and a stated size can be off by a printer's
    #                                    scaling (one public set's grid is 2 % smaller than said)
    shape_mm: float = 2.0              # bow and twist
    free_mm: float = 1e4               # the two transforms' "flat" prior
    free_rad: float = 10.0


@dataclass
class PoseStart:
    """A start for the fit: intrinsics, both transforms, each view's pose error."""

    camera: CameraModel
    T_L: np.ndarray
    T_R: np.ndarray
    effects: np.ndarray                # (V, 6) nu mm, w rad
    method: str
    median_px: float                   # median reprojection through the poses at the start
    pnp_rms_px: float                  # per-view PnP residual RMS (the corner-level floor)


@dataclass
class PoseResult:
    """The flange-pose joint estimate (see the module docstring)."""

    setup: str
    model: PoseModel
    x: np.ndarray
    cov: np.ndarray = field(repr=False)          # (n, n) of the globals, physical units
    camera: CameraModel
    transforms: dict[str, np.ndarray]
    std_errors: dict[str, dict[str, np.ndarray]]
    geometry: dict[str, float]
    geometry_std: dict[str, float]
    sigma_px: float
    cov_effects: np.ndarray                      # (6, 6) of the pose errors (nu mm, w rad); the views' mean
    pixel_variance: float | None                 # the "pixel" model's s2 (px^2), else None
    rms_px: float                                # fitted corners, with their views' effects
    pose_rms_px: float                           # fitted corners through the reported poses alone
    inliers: np.ndarray
    view_rows: np.ndarray                        # (V_used,) indices of the input's views used
    dropped_views: list[tuple[int, str]]
    start: PoseStart
    iterations: int
    field: PoseErrorField | None = None          # the pose errors' smooth part over the flange poses
    prediction_scale: float = 1.0                # the fitted views' own leave-one-out: :func:`prediction_scale`

    def expected_effect(self, T_base_flange: np.ndarray) -> np.ndarray | None:
        """(6,) the pose error (nu mm, w rad) a new view at this flange pose (4, 4) is expected
        to carry: the field's mean there, or None (zero) without a field."""
        return None if self.field is None else self.field.mean(T_base_flange)

    @property
    def sigma_t_mm(self) -> float:
        """RMS per axis of the robot's pose error in translation, mm."""
        return float(np.sqrt(np.mean(np.diag(self.cov_effects)[:3])))

    @property
    def sigma_r_deg(self) -> float:
        """RMS per axis of the robot's pose error in rotation, deg."""
        return float(np.rad2deg(np.sqrt(np.mean(np.diag(self.cov_effects)[3:]))))

    def predict(self, T_base_flange: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K, 2) px of target points (K, 3) mm at a new flange pose (4, 4), from the pose alone
        (and the fitted views' pose errors near it: :attr:`field`)."""
        return self.model.predict(self.x, T_base_flange, points, self.expected_effect(T_base_flange))

    def predicted_rms_px(self, T_base_flange: np.ndarray, points: np.ndarray) -> float:
        """Expected reprojection RMS (px, 2-D) of a new view at a flange pose (4, 4) with
        target points (K, 3) mm: per corner k (Jacobians ``Jl_k`` (2, 6) of the pose error,
        ``Jg_k`` (2, n) of the globals)::

            var_k = s (tr(Jl_k C_E rho Jl_k^T) + tr(Jg_k Cov_g Jg_k^T)) + 2 sigma_px^2
            RMS   = sqrt(mean_k var_k)

        ``C_E`` the estimated covariance of the view's pose error (the "pixel" model: its own
        ``s2 G^-1``), ``rho`` the share the field leaves there (1 without a field), ``Cov_g``
        the globals' posterior covariance, ``s`` :attr:`prediction_scale`: the fitted views'
        own leave-one-out's measured over expected squared error, at least 1
        (:func:`prediction_scale`), which counts what the plug-in terms leave out when the
        pose errors depend on the pose and are estimated from few views."""
        _, Jg, Jl = self.model.jacobian(self.x, T_base_flange, points, self.expected_effect(T_base_flange))
        cov_E = self.cov_effects
        if self.pixel_variance is not None:
            J2 = Jl.reshape(-1, 6)
            cov_E = self.pixel_variance * np.linalg.inv(J2.T @ J2 / len(J2))
        if self.field is not None:
            cov_E = cov_E * self.field.variance_ratio(T_base_flange)
        var = (self.prediction_scale * (np.einsum("nij,jk,nik->n", Jl, cov_E, Jl)
                                        + np.einsum("nij,jk,nik->n", Jg, self.cov, Jg))
               + 2 * self.sigma_px**2)
        return float(np.sqrt(np.mean(var)))

    def to_dict(self) -> dict:
        """Plain numbers in mm and deg, frames named."""
        out: dict = {"setup": self.setup}
        for name, T in self.transforms.items():
            se = self.std_errors[name]
            out[name] = {
                "matrix": [[float(v) for v in row] for row in T],
                "translation_mm": [float(v) for v in T[:3, 3]],
                "rotation_vector_deg": [float(v) for v in rotvec_deg_from_rotation(T[:3, :3])],
                "std_translation_mm": [float(v) for v in se["translation_mm"]],
                "std_rotation_deg": [float(v) for v in se["rotation_deg"]],
            }
        out["print"] = {k: float(v) for k, v in self.geometry.items()}
        out["print_std"] = {k: float(v) for k, v in self.geometry_std.items()}
        sd = np.sqrt(np.diag(self.cov_effects))
        out["noise"] = {"corner_px": self.sigma_px, "robot_pose_mm": self.sigma_t_mm,
                        "robot_pose_deg": self.sigma_r_deg,
                        "robot_pose_sigma_mm_deg": [float(v) for v in np.r_[sd[:3], np.rad2deg(sd[3:])]],
                        "robot_pose_correlation": [[round(float(v), 4) for v in row]
                                                   for row in self.cov_effects / np.outer(sd, sd)]}
        out["fit"] = {"rms_px": self.rms_px, "through_poses_rms_px": self.pose_rms_px,
                      "corners": int(self.inliers.size), "inliers": int(self.inliers.sum()),
                      "views": int(len(self.view_rows)), "start_method": self.start.method,
                      "start_median_px": self.start.median_px,
                      "free_pose_rms_px": self.start.pnp_rms_px, "iterations": self.iterations,
                      "prediction_scale": float(self.prediction_scale)}
        out["dropped_views"] = [[int(v), why] for v, why in self.dropped_views]
        out["pose_error_field"] = None if self.field is None else self.field.to_dict()
        return out


# --- the start ------------------------------------------------------------------------------

def intrinsics_from_views(data: PoseViews, image_size: tuple[int, int], n_dist: int = 5,
                          start: CameraModel | None = None) -> tuple[CameraModel, float]:
    """A camera model from the views' own corners (cv2.calibrateCamera, free poses), and its
    RMS (px). ``n_dist`` 4 fixes k3; ``start`` is used as the intrinsic guess."""
    b = data.bounds()
    obj = [data.points[b[v]:b[v + 1]].astype(np.float32) for v in range(data.n_views)]
    img = [data.pixels[b[v]:b[v + 1]].astype(np.float32).reshape(-1, 1, 2) for v in range(data.n_views)]
    flags = cv2.CALIB_FIX_K3 if n_dist == 4 else 0
    K0, D0 = None, None
    if start is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        K0 = start.camera_matrix.copy()
        D0 = np.zeros(5)
        D0[:min(5, len(start.dist_coeffs))] = start.dist_coeffs[:5]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)     # one thread: the same sums in the same order, run after run
    try:
        rms, K, D, _, _ = cv2.calibrateCamera(obj, img, tuple(int(v) for v in image_size), K0, D0,
                                              flags=flags,
                                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    except cv2.error as exc:
        raise IdentificationError(f"camera calibration from the views failed: {exc.msg}") from None
    finally:
        cv2.setNumThreads(threads)
    return CameraModel(image_size, K, np.asarray(D, float).ravel()[:5], "from the images"), float(rms)


def view_poses(data: PoseViews, camera: CameraModel) -> tuple[np.ndarray, float]:
    """(V, 4, 4) T_cam_target of every view by PnP with ``camera``, and the residual RMS (px)."""
    b = data.bounds()
    T = np.empty((data.n_views, 4, 4))
    sq, n = 0.0, 0
    for v in range(data.n_views):
        P, uv = data.points[b[v]:b[v + 1]], data.pixels[b[v]:b[v + 1]]
        ok, rvec, tvec = cv2.solvePnP(P, uv, camera.camera_matrix, camera.dist_coeffs,
                                      flags=cv2.SOLVEPNP_IPPE if len(P) >= 4 else cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise IdentificationError(f"view {v}: PnP failed")
        rvec, tvec = cv2.solvePnPRefineLM(P, uv, camera.camera_matrix, camera.dist_coeffs, rvec, tvec)
        T[v] = transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        pred, _ = cv2.projectPoints(P, rvec, tvec, camera.camera_matrix, camera.dist_coeffs)
        sq += float(np.sum((pred.reshape(-1, 2) - uv) ** 2))
        n += len(P)
    return T, float(np.sqrt(sq / max(n, 1)))


def mean_transform(Ts: np.ndarray) -> np.ndarray:
    """(4, 4) robust mean of (V, 4, 4) transforms: the chordal mean of the rotations of the
    views within 3 median deviations, and the median translation."""
    R = Ts[:, :3, :3]
    Rm = Rotation.from_matrix(R).mean().as_matrix()
    ang = np.linalg.norm(so3_log(np.einsum("ji,vjk->vik", Rm, R)), axis=1)
    keep = ang <= max(3 * np.median(ang), 1e-12)
    Rm = Rotation.from_matrix(R[keep]).mean().as_matrix()
    return transform(Rm, np.median(Ts[keep, :3, 3], axis=0))


def closed_form_start(data: PoseViews, camera: CameraModel, setup: str,
                      pnp: tuple[np.ndarray, float] | None = None) -> PoseStart:
    """The best of OpenCV's five hand-eye closed forms (by median reprojection through the
    reported poses), the fixed frame from a robust mean over the views. ``pnp``: the views'
    :func:`view_poses`, when already known (they do not depend on the flange poses)."""
    T_ct, pnp_rms = pnp if pnp is not None else view_poses(data, camera)
    T_bf = data.T_base_flange
    grip = T_bf if setup == "eye-in-hand" else np.linalg.inv(T_bf)
    best: PoseStart | None = None
    for name, method in HANDEYE_METHODS.items():
        try:
            Rx, tx = cv2.calibrateHandEye(list(grip[:, :3, :3]), list(grip[:, :3, 3]), list(T_ct[:, :3, :3]),
                                          list(T_ct[:, :3, 3]), method=method)
        except cv2.error:
            continue
        Rx = _nearest_rotation(Rx)
        if Rx is None or not np.all(np.isfinite(tx)):
            continue                   # garbage in (inconsistent poses): no rotation comes out
        X = transform(Rx, np.asarray(tx).ravel())       # T_flange_cam or T_base_cam
        T_L = np.linalg.inv(X)
        if setup == "eye-in-hand":       # T_base_target = T_base_flange T_flange_cam T_cam_target
            T_R = mean_transform(T_bf @ X @ T_ct)
        else:                            # T_flange_target = T_flange_base T_base_cam T_cam_target
            T_R = mean_transform(np.linalg.inv(T_bf) @ X @ T_ct)
        effects = view_effects(setup, T_bf, T_L, T_R, T_ct)
        start = PoseStart(camera, T_L, T_R, effects, name, 0.0, pnp_rms)
        start.median_px = _median_through_poses(data, camera, setup, T_L, T_R)
        if best is None or start.median_px < best.median_px:
            best = start
    if best is None:
        raise IdentificationError("no hand-eye closed form succeeded on these views "
                                  "(too few, or no rotation between them)")
    return best


def _nearest_rotation(R: np.ndarray) -> np.ndarray | None:
    """The rotation nearest ``R`` (3, 3), or None when ``R`` is not close to one."""
    R = np.asarray(R, float)
    if not np.all(np.isfinite(R)):
        return None
    U, s, Vt = np.linalg.svd(R)
    if np.linalg.det(U @ Vt) < 0 or s.min() < 0.5:
        return None
    return U @ Vt


def view_effects(setup: str, T_bf: np.ndarray, T_L: np.ndarray, T_R: np.ndarray,
                 T_ct: np.ndarray) -> np.ndarray:
    """(V, 6) the pose error E_v that makes each view's chain equal its PnP pose."""
    if setup == "eye-in-hand":      # L E B R = T_ct, B = inv(T_bf)
        E = np.linalg.inv(T_L) @ T_ct @ np.linalg.inv(T_R) @ T_bf
    else:                           # L A E R = T_ct, A = T_bf
        E = np.linalg.inv(T_bf) @ np.linalg.inv(T_L) @ T_ct @ np.linalg.inv(T_R)
    return np.c_[E[:, :3, 3], so3_log(E[:, :3, :3])]


def _errors_through_poses(data, camera, setup, T_L, T_R) -> np.ndarray:
    """(N,) px distance of each point from its prediction through its view's reported pose."""
    m = PoseModel(setup, data, 5, float(camera.camera_matrix[0, 1]), _extent(data.points),
                  T_L[:3, :3], T_R[:3, :3])
    x = np.zeros(m.n_total)
    x[m.s_intr] = _intrinsic_vector(camera, 5)
    x[m.s_L_t], x[m.s_R_t] = T_L[:3, 3], T_R[:3, 3]
    return np.linalg.norm(m.residuals(x), axis=1)


def _median_through_poses(data, camera, setup, T_L, T_R) -> float:
    return float(np.median(_errors_through_poses(data, camera, setup, T_L, T_R)))


def per_view_median_px(data: PoseViews, camera: CameraModel, setup: str, T_L: np.ndarray,
                       T_R: np.ndarray) -> np.ndarray:
    """(V,) median px error of each view through its reported pose and the given transforms."""
    e = _errors_through_poses(data, camera, setup, T_L, T_R)
    b = data.bounds()
    return np.array([np.median(e[b[v]:b[v + 1]]) for v in range(data.n_views)])


def _extent(points: np.ndarray) -> tuple[float, float, float, float]:
    return (float(points[:, 0].min()), float(points[:, 0].max()),
            float(points[:, 1].min()), float(points[:, 1].max()))


def _intrinsic_vector(camera: CameraModel, n_dist: int) -> np.ndarray:
    D = np.zeros(5)
    D[:min(5, len(camera.dist_coeffs))] = camera.dist_coeffs[:5]
    return np.r_[camera.fx, camera.fy, camera.principal_point, D[:n_dist]]


# --- the objective --------------------------------------------------------------------------

class _PoseObjective:
    """Whitened objective, gradient and Gauss-Newton Hessian in scaled variables (for
    :func:`.trust_region.minimise`)."""

    def __init__(self, m: PoseModel, x0: np.ndarray, prior_mean: np.ndarray, prior_sd: np.ndarray,
                 sigmas: tuple[float, np.ndarray], robust: bool, keep: np.ndarray):
        self.m, self.x0 = m, x0
        self.n_global = m.n
        self.prior_mean, self.prior_w = prior_mean, 1.0 / np.asarray(prior_sd) ** 2
        self.sigma_px, self.cov_E = sigmas
        # (6, 6) for every view alike, or (V, 6, 6) per view (the "pixel" model)
        self.W_E = np.broadcast_to(np.linalg.inv(self.cov_E), (m.data.n_views, 6, 6))
        self.robust, self.keep = robust, keep.astype(float)
        self.evaluations = 0
        self._key: bytes | None = None
        self.d = np.ones(m.n_total)
        g, H, _ = self.evaluate(np.zeros(m.n_total))
        self.d = 1.0 / np.sqrt(np.maximum(np.diag(H), 1e-300))
        self._key = None

    def x(self, z: np.ndarray) -> np.ndarray:
        return self.x0 + self.d * z

    def corner_weights(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rho, weight) per corner for residuals ``r`` (N, 2)."""
        s = np.sum(r * r, axis=1) / self.sigma_px**2
        if self.robust:
            t = np.sqrt(1 + s / F_SCALE**2)
            return 2 * F_SCALE**2 * (t - 1) * self.keep, self.keep / t
        return s * self.keep, self.keep.copy()

    def normal_equations(self, x: np.ndarray):
        """(H, g, value) in physical units: corners, priors and the views' effects."""
        m = self.m
        n, V = m.n, m.data.n_views
        r, Jg, Jl = m.jacobian(x)
        rho, w = self.corner_weights(r)
        w = w / self.sigma_px**2
        b = m.data.bounds()
        H = np.zeros((m.n_total, m.n_total))
        g = np.zeros(m.n_total)
        E = m.view_effects(x)
        Jg2 = Jg.reshape(-1, n)
        Jl2 = Jl.reshape(-1, 6)
        w2 = np.repeat(w, 2)
        r2 = r.ravel()
        Jgw = Jg2 * w2[:, None]
        H[:n, :n] = Jgw.T @ Jg2
        g[:n] = Jgw.T @ r2
        for v in range(V):
            rows = slice(2 * b[v], 2 * b[v + 1])
            s = slice(n + 6 * v, n + 6 * v + 6)
            Jlw = Jl2[rows] * w2[rows, None]
            H[:n, s] = Jgw[rows].T @ Jl2[rows]
            H[s, :n] = H[:n, s].T
            H[s, s] = Jlw.T @ Jl2[rows] + self.W_E[v]
            g[s] = Jlw.T @ r2[rows] + self.W_E[v] @ E[v]
        dx = x[:n] - self.prior_mean
        H[np.arange(n), np.arange(n)] += self.prior_w
        g[:n] += self.prior_w * dx
        value = 0.5 * (float(rho.sum()) + float(np.einsum("vi,vij,vj->", E, self.W_E, E))
                       + float(np.sum(self.prior_w * dx * dx)))
        return H, g, value

    def evaluate(self, z: np.ndarray):
        key = z.tobytes()
        if self._key != key:
            H, g, f = self.normal_equations(self.x(z))
            self._key = key
            self._cached = (g * self.d, H * np.outer(self.d, self.d), f if np.isfinite(f) else np.inf)
        return self._cached


def _prior(m: PoseModel, start: PoseStart, priors: PosePriors) -> tuple[np.ndarray, np.ndarray]:
    mean = np.zeros(m.n)
    sd = np.zeros(m.n)
    cam = start.camera
    mean[m.s_intr] = _intrinsic_vector(cam, m.n_dist)
    sd[m.s_intr] = np.r_[priors.focal_rel * cam.fx, priors.focal_rel * cam.fy,
                         priors.principal_rel * cam.width, priors.principal_rel * cam.width,
                         priors.k12, priors.k12, priors.p12, priors.p12, priors.k3][:m.n_intr]
    mean[m.s_L_t], mean[m.s_R_t] = start.T_L[:3, 3], start.T_R[:3, 3]
    sd[m.s_L_t] = sd[m.s_R_t] = priors.free_mm
    sd[m.s_L_w] = sd[m.s_R_w] = priors.free_rad
    sd[m.s_geom] = [priors.scale, priors.scale, priors.shape_mm, priors.shape_mm, priors.shape_mm]
    return mean, sd


# --- the solve ------------------------------------------------------------------------------

def solve_poses(data: PoseViews, setup: str, image_size: tuple[int, int], *,
                camera: CameraModel | None = None, priors: PosePriors | None = None,
                n_dist: int = 5, effects: str = "pixel", max_dropped: float = 0.2,
                view_chi2_limit: float = VIEW_CHI2, max_iter: int = 100,
                vce_rounds: int = 12, pose_field: bool = True) -> PoseResult:
    """The flange-pose joint estimate (see the module docstring).

    Args:
        data: every usable view's corners and reported flange pose.
        setup: "eye-in-hand" or "eye-to-hand".
        image_size: (w, h) px.
        camera: a start for the intrinsics (the prior's centre); None: calibrated from the
            views' own corners first.
        n_dist: 4 (k1 k2 p1 p2) or 5 (and k3) distortion coefficients.
        effects: the pose errors' covariance, one of :data:`EFFECT_MODELS`. The default,
            "pixel", won on every development set of docs/benchmarks.md ("Real images"); "full"
            is the right model when the errors really are alike in the flange frame (the
            synthetic worlds of the tests).
        max_dropped: at most this share of the views may be left out as outliers.
        view_chi2_limit: a view whose pose error's :func:`view_chi2` exceeds this is left out.
        pose_field: interpolate the views' pose errors to a new view's flange pose
            (:mod:`.pose_field`, kept only when it passes its own cross-validation); False:
            a new view's pose error is always taken as zero.
    Raises:
        InputDataError: fewer than 3 views or a view with fewer than 4 points.
        IdentificationError: the fit failed or more views disagree with their poses than
            ``max_dropped`` allows.
    """
    priors = priors or PosePriors()
    _check(data)
    if camera is None:
        camera, _ = intrinsics_from_views(data, image_size, n_dist)
    rows = np.arange(data.n_views)
    dropped: list[tuple[int, str]] = []
    # Views are screened under the full covariance, where each view's error is what its corners
    # say it is; the "pixel" model lets an error drift along what a view cannot see, which hides
    # a wrong pose among the others. The final fit then uses the chosen model on the views kept.
    screen = "full" if effects == "pixel" else effects
    while True:
        res = _solve_once(data.select(rows), setup, camera, priors, n_dist, screen, max_iter, vce_rounds)
        E = res.model.view_effects(res.x)
        chi2 = view_chi2(E)
        worst = int(np.argmax(chi2))
        if chi2[worst] <= view_chi2_limit or len(rows) <= 3:
            break
        if len(dropped) + 1 > max_dropped * data.n_views:
            raise IdentificationError(
                f"{len(dropped) + 1} of {data.n_views} views disagree with their reported flange "
                f"poses (view {rows[worst]}: {np.linalg.norm(E[worst, :3]):.2f} mm, "
                f"{np.rad2deg(np.linalg.norm(E[worst, 3:])):.3f} deg off); check the pairing of "
                f"images and poses")
        dropped.append((int(rows[worst]),
                        f"its pose disagrees with its image by {np.linalg.norm(E[worst, :3]):.2f} mm, "
                        f"{np.rad2deg(np.linalg.norm(E[worst, 3:])):.3f} deg (chi2 {chi2[worst]:.0f})"))
        rows = np.delete(rows, worst)
    if screen != effects:
        res = _solve_once(data.select(rows), setup, camera, priors, n_dist, effects, max_iter, vce_rounds)
    res.view_rows, res.dropped_views = rows, dropped
    if pose_field:
        res.field = _field_of(res, data.T_base_flange[rows])
    res.prediction_scale = prediction_scale(res)
    return res


def prediction_scale(res: PoseResult) -> float:
    """The factor on the pose-error and parameter terms of :meth:`PoseResult.predicted_rms_px`
    that makes the prediction agree with the fitted views' own leave-one-view-out.

    Those terms are plug-in ones: the pose errors' covariance ``C_E`` (and the field's
    hyper-parameters) estimated from the same V views and taken as known, the transforms'
    covariance the one of the independent-effects model. When the views' errors really are
    independent draws of the default "pixel" model (one variance), that is right on average
    even with 7 views (its variance-component estimate counts the share the transforms
    absorb, and the mean square of a new view needs no Student-t factor: that widens
    quantiles, not the mean square). When they depend on the pose, as a real arm's do, the
    transforms absorb more of them in-sample than that model allows for, and a full 6 x 6
    ``C_E`` (21 variances) estimated from 7 views weighs the views worse than its covariance
    says: with few views the plug-in is optimistic (tests/test_pose_solve.py, 7 views of a
    pose-dependent error: 0.70 of the measured RMS; ``effects="full"`` on 7 views of
    independent errors: the transforms' term a 3.6th of what they cost). No
    degrees-of-freedom factor of one term covers the first, so the whole is measured on the
    fitted views, in closed form (no refit; the second it does not see, below). View v's
    kept corners' residuals ``r_v`` (2 K_v,) at its left-out pose error (the field's mean
    from the other views, zero without a field) become, with the globals re-estimated
    without v (one Gauss-Newton deletion step of the marginal model,
    the pose errors integrated out)::

        W_v     = (Jl_v C_v Jl_v^T + sigma_px^2 I)^-1          C_v: view v's C_E
        I_v     = Jg_v^T W_v Jg_v                               its information on the globals
        P_v     = (Cov_g^-1 - I_v)^-1                           the globals' covariance without v
        r_v^-v  = (I + Jg_v P_v Jg_v^T W_v) r_v
        e_v     = tr(Jl_v C_v rho_v Jl_v^T) + tr(Jg_v P_v Jg_v^T)   what the prediction expects
        s       = max(1, sum_v (|r_v^-v|^2 - 2 K_v sigma_px^2) / sum_v e_v)

    ``rho_v`` the field's left-out variance ratio (:meth:`.PoseErrorField.leave_one_out`, its
    ``variance_scale`` included; 1 without a field). ``s`` is at least 1: a plug-in that the
    views find pessimistic is kept as it is (a ratio of two sums of V terms; below 1 it would
    trust the few views' luck). Not counted: ``C_E`` and the field are not re-estimated
    without v, and the deletion step is linear. So the cost of estimating a full 6 x 6 from
    few views is not seen: ``effects="full"`` on 7 views of independent errors stays at 0.65
    of the measured mean square (0.64 without the scale); the default "pixel" model's one
    variance is what this scale is right for (7 views of those errors: 0.39 -> 0.89).
    """
    m, x = res.model, res.x
    r, Jg, Jl = m.jacobian(x)
    b = m.data.bounds()
    V = m.data.n_views
    E = m.view_effects(x)
    if res.field is not None:
        left_out, ratios = res.field.leave_one_out()
    else:
        left_out, ratios = np.zeros_like(E), np.ones(V)
    Jl2 = Jl.reshape(-1, 6)
    info = np.linalg.inv(res.cov)
    measured = expected = 0.0
    for v in range(V):
        rows = np.arange(b[v], b[v + 1])[res.inliers[b[v]:b[v + 1]]]
        if len(rows) == 0:
            continue
        Jl_v = Jl[rows].reshape(-1, 6)
        Jg_v = Jg[rows].reshape(-1, m.n)
        C_v = res.cov_effects
        if res.pixel_variance is not None:
            J2 = Jl2[2 * b[v]:2 * b[v + 1]]
            C_v = res.pixel_variance * np.linalg.inv(J2.T @ J2 / len(J2))
        r_v = (r[rows] + Jl[rows] @ (left_out[v] - E[v])).ravel()   # linear in the pose error
        # W_v by Woodbury: (A C A^T + s I)^-1 = (I - A (s C^-1 + A^T A)^-1 A^T) / s, A = Jl_v
        s2 = res.sigma_px**2
        AtA, AtB = Jl_v.T @ Jl_v, Jl_v.T @ Jg_v
        M_inv = np.linalg.inv(s2 * np.linalg.inv(C_v) + AtA)
        BtB = Jg_v.T @ Jg_v
        I_v = (BtB - AtB.T @ M_inv @ AtB) / s2
        Wr = (r_v - Jl_v @ (M_inv @ (Jl_v.T @ r_v))) / s2
        P_v = np.linalg.inv(info - I_v)
        r_loo = r_v + Jg_v @ (P_v @ (Jg_v.T @ Wr))
        measured += float(r_loo @ r_loo) - len(r_v) * s2
        expected += ratios[v] * float(np.sum(C_v * AtA)) + float(np.sum(P_v * BtB))
    if expected <= 0.0 or not np.isfinite(measured):
        return 1.0
    return float(max(1.0, measured / expected))


def _field_of(res: PoseResult, T_base_flange: np.ndarray) -> PoseErrorField | None:
    """The pose-error field of a finished fit over its views' flange poses (V, 4, 4)."""
    _, _, Jl = res.model.jacobian(res.x)
    b = res.model.data.bounds()
    keep = np.repeat(res.inliers, 2)
    Jl2 = Jl.reshape(-1, 6)
    jacobians = [Jl2[2 * b[v]:2 * b[v + 1]][keep[2 * b[v]:2 * b[v + 1]]] for v in range(res.model.data.n_views)]
    return fit_pose_error_field(T_base_flange, res.model.view_effects(res.x), jacobians)


CHI2_3_MEDIAN = 2.3660
"""Median of the chi-square distribution with 3 degrees of freedom."""


def view_chi2(E: np.ndarray) -> np.ndarray:
    """(V,) each view's pose error (V, 6) as a chi-square with 6 dof against the bulk of the
    views: translation and rotation scaled by their robust (median-based) sigmas, so that a
    few wrong poses cannot widen the yardstick they are measured with."""
    t2 = np.sum(E[:, :3] ** 2, axis=1)
    r2 = np.sum(E[:, 3:] ** 2, axis=1)
    s_t2 = max(float(np.median(t2)) / CHI2_3_MEDIAN, 1e-12)
    s_r2 = max(float(np.median(r2)) / CHI2_3_MEDIAN, 1e-18)
    return t2 / s_t2 + r2 / s_r2


def _check(data: PoseViews) -> None:
    if data.n_views < 3:
        raise InputDataError(f"the flange-pose solve needs at least 3 views, got {data.n_views}")
    counts = np.diff(data.bounds())
    if np.any(counts < 4):
        v = int(np.argmax(counts < 4))
        raise InputDataError(f"view {v} has {counts[v]} points (need 4)")


def _solve_once(data: PoseViews, setup: str, camera: CameraModel, priors: PosePriors,
                n_dist: int, effects: str, max_iter: int, vce_rounds: int) -> PoseResult:
    if effects not in EFFECT_MODELS:
        raise ValueError(f"effects must be one of {EFFECT_MODELS}, got {effects!r}")
    start = closed_form_start(data, camera, setup)
    m = PoseModel(setup, data, n_dist, float(camera.camera_matrix[0, 1]), _extent(data.points),
                  start.T_L[:3, :3], start.T_R[:3, :3])
    x = np.zeros(m.n_total)
    x[m.s_intr] = _intrinsic_vector(camera, n_dist)
    x[m.s_L_t], x[m.s_R_t] = start.T_L[:3, 3], start.T_R[:3, 3]
    x[m.n:] = start.effects.ravel()
    mean, sd = _prior(m, start, priors)
    sigmas = (max(start.pnp_rms_px / np.sqrt(2), 0.01),
              _effect_covariance(start.effects, effects, None, local_gram(m, x)))
    keep = np.ones(len(data.view), bool)
    obj = _PoseObjective(m, x, mean, sd, sigmas, True, keep)
    x, info = minimise(obj, max_iter, 1e-2)
    r = m.residuals(x)
    keep = np.linalg.norm(r, axis=1) <= REJECT_SIGMAS * sigmas[0] * np.sqrt(2)
    iterations = info["iterations"]
    for k in range(vce_rounds):
        obj = _PoseObjective(m, x, mean, sd, sigmas, False, keep)
        x, info = minimise(obj, max_iter, 1e-6 if k == vce_rounds - 1 else 1e-4)
        iterations += info["iterations"]
        if not np.all(np.isfinite(x)):
            raise IdentificationError(f"the flange-pose fit diverged ({info['message']})")
        new = _variance_components(obj, x, keep, effects)
        change = max(abs(new[0] / sigmas[0] - 1),
                     float(np.max(np.abs(np.sqrt(np.diagonal(new[1], axis1=-2, axis2=-1)
                                                 / np.diagonal(sigmas[1], axis1=-2, axis2=-1)) - 1))))
        sigmas = new
        if change < 1e-3:
            break
    obj = _PoseObjective(m, x, mean, sd, sigmas, False, keep)
    x, info = minimise(obj, max_iter, 1e-6)
    iterations += info["iterations"]
    H, _, _ = obj.normal_equations(x)
    cov_all = np.linalg.inv(H)
    return _result(m, x, cov_all[:m.n, :m.n], start, sigmas, keep, iterations)


EFFECT_MODELS = ("full", "diagonal", "isotropic", "pixel")
"""Covariance of the per-view pose errors: a full 6 x 6, independent axes, one sigma for the
translations and one for the rotations, or per view the one whose pixel displacement has the
same variance in every view and direction ("pixel")."""


def local_gram(m: PoseModel, x: np.ndarray) -> np.ndarray:
    """(V, 6, 6) each view's ``J^T J`` of its pose error, per pixel coordinate."""
    _, _, Jl = m.jacobian(x)
    b = m.data.bounds()
    Jl2 = Jl.reshape(-1, 6)
    return np.array([Jl2[2 * b[v]:2 * b[v + 1]].T @ Jl2[2 * b[v]:2 * b[v + 1]] / max(2 * (b[v + 1] - b[v]), 1)
                     for v in range(m.data.n_views)])


def _pixel_covariance(E: np.ndarray, G: np.ndarray, S: np.ndarray | None) -> np.ndarray:
    """(V, 6, 6) ``s2 G_v^-1``: every view's pose error moves its corners by the same pixel
    variance ``s2`` per coordinate (``G_v`` (V, 6, 6): the view's local ``J^T J`` per
    coordinate), ``s2`` by the EM update."""
    q = np.einsum("vi,vij,vj->v", E, G, E)
    if S is not None:
        q = q + np.einsum("vij,vji->v", G, S)
    s2 = max(float(q.mean()) / 6.0, 1e-10)
    return s2 * np.linalg.inv(G)


def _effect_covariance(E: np.ndarray, model: str, S: np.ndarray | None = None,
                       G: np.ndarray | None = None) -> np.ndarray:
    """(6, 6) covariance of the pose errors (V, 6) (plus their posterior covariances ``S``
    (V, 6, 6), the EM update), constrained to ``model``, with floors (1e-4 mm, 1e-7 rad)."""
    if model == "pixel":
        if G is None:
            raise ValueError("the pixel model needs the views' local Gram matrices")
        return _pixel_covariance(E, G, S)
    M = np.einsum("vi,vj->ij", E, E) / len(E)
    if S is not None:
        M = M + S.mean(axis=0)
    d = np.maximum(np.diag(M), np.r_[np.full(3, 1e-8), np.full(3, 1e-14)])
    if model == "isotropic":
        return np.diag(np.r_[np.full(3, d[:3].mean()), np.full(3, d[3:].mean())])
    if model == "diagonal":
        return np.diag(d)
    M = 0.5 * (M + M.T)
    M[np.diag_indices(6)] = d
    ev, V = np.linalg.eigh(M / np.sqrt(np.outer(d, d)))
    return (V * np.maximum(ev, 1e-6)) @ V.T * np.sqrt(np.outer(d, d))


def _variance_components(obj: _PoseObjective, x: np.ndarray, keep: np.ndarray,
                         effects: str) -> tuple[float, np.ndarray]:
    """New (sigma_px, covariance of the pose errors (6, 6)) at ``x``: the corner sigma^2 as
    their sum of squares over their redundancy ``n - tr(H_c H^-1)`` (Foerstner), the pose
    errors' covariance by the EM update (their mean outer product plus their posterior
    covariance)."""
    m = obj.m
    H, _, _ = obj.normal_equations(x)
    S = np.linalg.inv(H)
    E = m.view_effects(x)
    idx = np.arange(m.n, m.n_total).reshape(-1, 6)
    S_vv = S[idx[:, :, None], idx[:, None, :]]                         # (V, 6, 6)
    # the corners' share of H: all of it minus the priors' and the effects' terms
    Hc = H.copy()
    n = m.n
    Hc[np.arange(n), np.arange(n)] -= obj.prior_w
    for v in range(m.data.n_views):
        Hc[idx[v][:, None], idx[v][None, :]] -= obj.W_E[v]
    red_px = 2 * keep.sum() - float(np.sum(Hc * S))
    r = m.residuals(x)[keep]
    s_px = np.sqrt(np.sum(r * r) / max(red_px, 1.0))
    return float(max(s_px, 1e-4)), _effect_covariance(E, effects, S_vv, local_gram(m, x))


def _transform_std(m: PoseModel, x: np.ndarray, cov: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """Standard errors of the reported transforms' translations (mm) and rotations (deg, as a
    small rotation vector in the reported frame), by the linearised map from the unknowns."""
    names = list(m.reported_transforms(x))
    out = {}
    for name, (st, sw) in zip(names, ((m.s_L_t, m.s_L_w), (m.s_R_t, m.s_R_w)), strict=True):
        cols = np.r_[np.arange(st.start, st.stop), np.arange(sw.start, sw.stop)]
        T0 = m.reported_transforms(x)[name]
        J = np.zeros((6, 6))
        for k, c in enumerate(cols):
            h = 1e-6
            xp = x.copy()
            xp[c] += h
            T = m.reported_transforms(xp)[name]
            J[:3, k] = (T[:3, 3] - T0[:3, 3]) / h
            J[3:, k] = so3_log(T0[:3, :3].T @ T[:3, :3]) / h
        C = J @ cov[np.ix_(cols, cols)] @ J.T
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        out[name] = {"translation_mm": sd[:3], "rotation_deg": np.rad2deg(sd[3:])}
    return out


def _result(m: PoseModel, x: np.ndarray, cov: np.ndarray, start: PoseStart,
            sigmas: tuple[float, np.ndarray], keep: np.ndarray, iterations: int) -> PoseResult:
    sigma_px, cov_E = sigmas
    pixel_variance = None
    if cov_E.ndim == 3:            # the "pixel" model: s2 G_v^-1 per view
        pixel_variance = float(np.mean(np.einsum("vij,vji->v", local_gram(m, x), cov_E)) / 6.0)
        cov_E = cov_E.mean(axis=0)
    r = m.residuals(x)
    rms = float(np.sqrt(np.mean(np.sum(r[keep] ** 2, axis=1))))
    x0 = x.copy()
    x0[m.n:] = 0.0
    r0 = m.residuals(x0)
    pose_rms = float(np.sqrt(np.mean(np.sum(r0[keep] ** 2, axis=1))))
    K = np.array([[x[0], start.camera.camera_matrix[0, 1], x[2]], [0, x[1], x[3]], [0, 0, 1]])
    D = np.zeros(5)
    D[:m.n_dist] = x[m.s_intr][4:]
    camera = CameraModel(start.camera.image_size, K, D, "flange-pose joint estimate")
    g = x[m.s_geom]
    gs = np.sqrt(np.diag(cov)[m.s_geom])
    names = ("scale_x", "scale_y", "bow_x_mm", "bow_y_mm", "twist_mm")
    return PoseResult(m.setup, m, x, cov, camera, m.reported_transforms(x), _transform_std(m, x, cov),
                      dict(zip(names, map(float, g), strict=True)),
                      dict(zip(names, map(float, gs), strict=True)),
                      sigma_px, cov_E, pixel_variance, rms, pose_rms, keep,
                      np.arange(m.data.n_views), [], start, iterations)


__all__ = ["FRAMES", "PosePriors", "PoseResult", "PoseStart", "closed_form_start",
           "intrinsics_from_views", "mean_transform", "per_view_median_px", "prediction_scale", "solve_poses",
           "view_chi2", "view_poses"]
