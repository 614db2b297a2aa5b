"""The pixel model of the joint estimate from flange poses, and its analytic Jacobian.

The robot reports its flange pose ``T_base_flange`` per view (no joint angles, so no arm to
identify); one camera sees one planar target. Two setups::

    eye-in-hand  (camera on the flange, target fixed):  unknowns T_flange_cam, T_base_target
    eye-to-hand  (target on the flange, camera fixed):  unknowns T_flange_target, T_base_cam

Corner k of view v, target point ``p_k`` (mm), is predicted through one chain::

    P_cam = L @ A_v @ E_v @ B_v @ R @ shape(p_k)                  camera frame, mm
    pixel = project(P_cam; fx, fy, cx, cy, k1, k2, p1, p2[, k3])  OpenCV model, px

    eye-in-hand: L = T_cam_flange, A_v = I,                B_v = T_flange_base(v), R = T_base_target
    eye-to-hand: L = T_cam_base,   A_v = T_base_flange(v), B_v = I,                R = T_flange_target

- ``E_v = (Exp(w_v), nu_v)``: the robot's pose error of view v at the flange (a random
  effect: zero mean, ``sigma_t`` mm and ``sigma_r`` rad per axis, estimated by the solver).
  Without it the 50-100 corners of a view would count as independent measurements of one
  robot pose, and the pose error would be pushed into the intrinsics.
- ``shape(p) = (x (1 + scale_x), y (1 + scale_y), bow_x (1 - u^2) + bow_y (1 - w^2) +
  twist u w)`` with u, w in [-1, 1] across the target's points (as the coded board's).
- Rotations of L and R are ``R_ref @ Exp(omega)``; the optimiser works on omega.

Parameter vector ``x``: ``[intrinsics (8 or 9), L t (3), L omega (3), R t (3), R omega (3),
geometry (5)]`` (:attr:`PoseModel.n` globals), then ``(nu, w)`` per view (6 V).
Units: mm, radians, pixels. ``T_a_b`` maps points from frame b to frame a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..poses import right_jacobian, so3_exp, transform
from ..vision.projection import INTRINSIC_NAMES, project, project_jacobian

SETUPS = ("eye-in-hand", "eye-to-hand")
GEOMETRY_NAMES = ("scale_x", "scale_y", "bow_x_mm", "bow_y_mm", "twist_mm")
POSE_NAMES = ("tx_mm", "ty_mm", "tz_mm", "rx_rad", "ry_rad", "rz_rad")
FRAMES = {
    # setup: (name of L, name of R, name of inv(L) as reported, name of R as reported)
    "eye-in-hand": ("T_cam_flange", "T_base_target", "T_flange_cam", "T_base_target"),
    "eye-to-hand": ("T_cam_base", "T_flange_target", "T_base_cam", "T_flange_target"),
}


@dataclass
class PoseViews:
    """Detected target points of the fitted views, with each view's flange pose.

    Attributes:
        T_base_flange: (V, 4, 4) reported flange poses, mm.
        view: (N,) int view of each point, non-decreasing, in 0..V-1.
        points: (N, 3) the points' nominal target coordinates, mm (z = 0 on a flat print).
        pixels: (N, 2) detected pixels (OpenCV convention).
        ids: (N,) int the target's point ids (for reports).
    """

    T_base_flange: np.ndarray
    view: np.ndarray
    points: np.ndarray
    pixels: np.ndarray
    ids: np.ndarray

    def __post_init__(self) -> None:
        self.T_base_flange = np.asarray(self.T_base_flange, float).reshape(-1, 4, 4)
        self.view = np.asarray(self.view, int).ravel()
        self.points = np.asarray(self.points, float).reshape(-1, 3)
        self.pixels = np.asarray(self.pixels, float).reshape(-1, 2)
        self.ids = np.asarray(self.ids, int).ravel()
        n = len(self.view)
        if not (len(self.points) == len(self.pixels) == len(self.ids) == n):
            raise ValueError("view, points, pixels and ids need one row per point")
        if n and (np.any(np.diff(self.view) < 0) or self.view[0] < 0
                  or self.view[-1] >= len(self.T_base_flange)):
            raise ValueError("points must be grouped by view, views in 0..V-1 in order")

    @property
    def n_views(self) -> int:
        return len(self.T_base_flange)

    def bounds(self) -> np.ndarray:
        """(V + 1,) start of each view's points."""
        return np.searchsorted(self.view, np.arange(self.n_views + 1))

    def select(self, views) -> PoseViews:
        """The given views (indices, in that order), renumbered 0.."""
        views = np.asarray(views, int)
        b = self.bounds()
        parts = [np.arange(b[v], b[v + 1]) for v in views]
        idx = np.concatenate(parts) if parts else np.zeros(0, int)
        new_view = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)]) if parts else idx
        return PoseViews(self.T_base_flange[views], new_view, self.points[idx],
                         self.pixels[idx], self.ids[idx])

    def subset(self, keep: np.ndarray) -> PoseViews:
        """The same views with only the points where ``keep`` (N,) bool is true."""
        keep = np.asarray(keep, bool)
        return PoseViews(self.T_base_flange, self.view[keep], self.points[keep],
                         self.pixels[keep], self.ids[keep])


class PoseModel:
    """Residuals and Jacobians of the flange-pose pixel model (see the module docstring).

    Args:
        setup: "eye-in-hand" or "eye-to-hand".
        data: the :class:`PoseViews`.
        n_dist: 4 or 5 distortion coefficients.
        skew_px: the camera matrix's fixed skew.
        extent_mm: (x0, x1, y0, y1) of the target's points (the shape terms' square).
        R_L_ref, R_R_ref: (3, 3) reference rotations of L and R.
    """

    def __init__(self, setup: str, data: PoseViews, n_dist: int, skew_px: float,
                 extent_mm: tuple[float, float, float, float], R_L_ref: np.ndarray,
                 R_R_ref: np.ndarray):
        if setup not in SETUPS:
            raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")
        if n_dist not in (4, 5):
            raise ValueError(f"the pose model handles 4 or 5 distortion coefficients, got {n_dist}")
        self.setup, self.data = setup, data
        self.n_dist, self.skew_px = int(n_dist), float(skew_px)
        self.R_L_ref = np.asarray(R_L_ref, float)
        self.R_R_ref = np.asarray(R_R_ref, float)
        self.n_intr = 4 + self.n_dist
        starts = np.cumsum([0, self.n_intr, 3, 3, 3, 3, len(GEOMETRY_NAMES)])
        (self.s_intr, self.s_L_t, self.s_L_w, self.s_R_t, self.s_R_w,
         self.s_geom) = [slice(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:], strict=True)]
        self.n = int(starts[-1])
        self.n_total = self.n + 6 * data.n_views
        L, R, _, _ = FRAMES[setup]
        self.names = (list(INTRINSIC_NAMES[:self.n_intr]) + [f"{L}_{p}" for p in POSE_NAMES]
                      + [f"{R}_{p}" for p in POSE_NAMES] + list(GEOMETRY_NAMES))
        x0, x1, y0, y1 = map(float, extent_mm)
        self.centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        self.half = np.maximum(np.array([0.5 * (x1 - x0), 0.5 * (y1 - y0)]), 1e-9)
        T = data.T_base_flange
        eye = np.broadcast_to(np.eye(4), T.shape).copy()
        if setup == "eye-in-hand":
            self.A, self.B = eye, np.linalg.inv(T)
        else:
            self.A, self.B = T.copy(), eye
        self._basis = self.shape_basis(data.points)

    # --- the parameter vector ------------------------------------------------------------

    def L(self, x: np.ndarray) -> np.ndarray:
        """(4, 4) T_cam_flange (eye-in-hand) or T_cam_base (eye-to-hand)."""
        return transform(self.R_L_ref @ so3_exp(x[self.s_L_w]), x[self.s_L_t])

    def R(self, x: np.ndarray) -> np.ndarray:
        """(4, 4) T_base_target (eye-in-hand) or T_flange_target (eye-to-hand)."""
        return transform(self.R_R_ref @ so3_exp(x[self.s_R_w]), x[self.s_R_t])

    def view_effects(self, x: np.ndarray) -> np.ndarray:
        """(V, 6) each view's flange pose error (nu mm, w rad)."""
        return x[self.n:].reshape(-1, 6)

    def shape_basis(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) the bow, bow and twist functions at the target points (N, 3)."""
        u = (points[:, 0] - self.centre[0]) / self.half[0]
        w = (points[:, 1] - self.centre[1]) / self.half[1]
        return np.stack([1 - u * u, 1 - w * w, u * w], axis=1)

    def target_points(self, x: np.ndarray, points: np.ndarray, basis: np.ndarray) -> np.ndarray:
        """(N, 3) the points on the scaled, shaped print, target frame, mm."""
        g = x[self.s_geom]
        return np.stack([points[:, 0] * (1 + g[0]), points[:, 1] * (1 + g[1]),
                         points[:, 2] + basis @ g[2:]], axis=1)

    # --- evaluation ----------------------------------------------------------------------

    def _chain(self, x: np.ndarray, A: np.ndarray, B: np.ndarray, E: np.ndarray,
               view: np.ndarray, p0: np.ndarray):
        """Every frame's point along the chain, per point (N, 3) each, and the matrices."""
        L, R = self.L(x), self.R(x)
        RE = so3_exp(E[:, 3:])
        bounds = np.searchsorted(view, np.arange(len(RE) + 1))
        p1 = p0 @ R[:3, :3].T + R[:3, 3]
        p2 = _per_view(B[:, :3, :3], B[:, :3, 3], p1, bounds)
        p3 = _per_view(RE, E[:, :3], p2, bounds)
        p4 = _per_view(A[:, :3, :3], A[:, :3, 3], p3, bounds)
        P = p4 @ L[:3, :3].T + L[:3, 3]
        return L, R, RE, p2, p4, P

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(N, 2) predicted minus detected pixel."""
        d = self.data
        p0 = self.target_points(x, d.points, self._basis)
        *_, P = self._chain(x, self.A, self.B, self.view_effects(x), d.view, p0)
        return project(P, x[self.s_intr], self.skew_px) - d.pixels

    def predict(self, x: np.ndarray, T_base_flange: np.ndarray, points: np.ndarray,
                effect: np.ndarray | None = None) -> np.ndarray:
        """(K, 2) pixels of target points (K, 3) for a new flange pose (4, 4), the view's pose
        error ``effect`` (6,) (nu mm, w rad; None: zero): what a held-out view is scored on."""
        T = np.asarray(T_base_flange, float).reshape(1, 4, 4)
        A, B = (np.eye(4)[None], np.linalg.inv(T)) if self.setup == "eye-in-hand" else (T, np.eye(4)[None])
        points = np.asarray(points, float).reshape(-1, 3)
        E = np.zeros((1, 6)) if effect is None else np.asarray(effect, float).reshape(1, 6)
        p0 = self.target_points(x, points, self.shape_basis(points))
        *_, P = self._chain(x, A, B, E, np.zeros(len(points), int), p0)
        return project(P, x[self.s_intr], self.skew_px)

    def jacobian(self, x: np.ndarray, T_base_flange: np.ndarray | None = None,
                 points: np.ndarray | None = None, effect: np.ndarray | None = None):
        """Residuals and Jacobian, per point.

        Without arguments: the fitted data. With ``T_base_flange`` (4, 4) and ``points``
        (K, 3): a new view, its pose error at ``effect`` (6,) (None: zero; for predicted
        uncertainty).

        Returns:
            r: (N, 2) px (predicted minus detected; for a new view, the prediction itself).
            Jg: (N, 2, n) d pixel / d global unknowns.
            Jl: (N, 2, 6) d pixel / d the point's view's (nu, w).
        """
        if T_base_flange is None:
            d = self.data
            A, B, E, view, pts, basis = (self.A, self.B, self.view_effects(x), d.view,
                                         d.points, self._basis)
            target = d.pixels
        else:
            T = np.asarray(T_base_flange, float).reshape(1, 4, 4)
            A, B = (np.eye(4)[None], np.linalg.inv(T)) if self.setup == "eye-in-hand" else (T, np.eye(4)[None])
            pts = np.asarray(points, float).reshape(-1, 3)
            E = np.zeros((1, 6)) if effect is None else np.asarray(effect, float).reshape(1, 6)
            view, basis = np.zeros(len(pts), int), self.shape_basis(pts)
            target = np.zeros((len(pts), 2))
        p0 = self.target_points(x, pts, basis)
        L, R, RE, p2, p4, P = self._chain(x, A, B, E, view, p0)
        uv, dP, dI = project_jacobian(P, x[self.s_intr], self.skew_px)
        N = len(P)
        # Per view: camera <- flange (M_A), camera <- R's frame (M_B), camera <- target (M_T).
        # A rotation's derivative -R [p]x J is -[R p]x (R J): a cross product of each point's
        # rotated position with three per-view columns, never a per-point 3 x 3 product.
        M_A = L[:3, :3] @ A[:, :3, :3]
        M_AE = M_A @ RE
        M_B = M_AE @ B[:, :3, :3]
        M_T = M_B @ R[:3, :3]
        dP_dx = np.zeros((N, 3, self.n))
        dP_dx[:, :, self.s_L_t] = np.eye(3)
        dP_dx[:, :, self.s_L_w] = _rotation_columns(p4 @ L[:3, :3].T, L[:3, :3] @ right_jacobian(x[self.s_L_w]))
        bounds = np.searchsorted(view, np.arange(len(M_T) + 1))
        dP_dx[:, :, self.s_R_t] = M_B[view]
        M_Tv = M_T[view]
        dP_dx[:, :, self.s_R_w] = _rotation_columns(_per_view(M_T, None, p0, bounds),
                                                    (M_T @ right_jacobian(x[self.s_R_w]))[view])
        g0 = self.s_geom.start
        dP_dx[:, :, g0] = M_Tv[:, :, 0] * pts[:, :1]
        dP_dx[:, :, g0 + 1] = M_Tv[:, :, 1] * pts[:, 1:2]
        dP_dx[:, :, g0 + 2:g0 + 5] = M_Tv[:, :, 2:3] * basis[:, None, :]
        Jg = _contract(dP, dP_dx)
        Jg[:, :, self.s_intr] += dI
        dP_dE = np.empty((N, 3, 6))
        dP_dE[:, :, :3] = M_A[view]
        dP_dE[:, :, 3:] = _rotation_columns(_per_view(M_AE, None, p2, bounds),
                                            (M_AE @ right_jacobian(E[:, 3:]))[view])
        Jl = _contract(dP, dP_dE)
        return uv - target, Jg, Jl

    def reported_transforms(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The setup's two transforms by frame name: eye-in-hand ``T_flange_cam`` and
        ``T_base_target``; eye-to-hand ``T_base_cam`` and ``T_flange_target``."""
        _, _, L_name, R_name = FRAMES[self.setup]
        return {L_name: np.linalg.inv(self.L(x)), R_name: self.R(x)}


def _rotation_columns(a: np.ndarray, C: np.ndarray) -> np.ndarray:
    """(N, 3, 3) ``-[a]x C``: the derivative of ``R p`` by a rotation's parameters when
    ``a = R p`` (N, 3) and ``C = R J`` (3, 3 or N, 3, 3); column k is ``C[:, k] x a``."""
    C = np.broadcast_to(C, (len(a), 3, 3))
    out = np.empty((len(a), 3, 3))
    for k in range(3):
        out[:, :, k] = np.cross(C[:, :, k], a)
    return out


def _contract(dP: np.ndarray, D: np.ndarray) -> np.ndarray:
    """(N, 2, m) ``dP @ D`` for (N, 2, 3) and (N, 3, m), as three broadcast products (numpy's
    batched matmul of tiny matrices is several times slower)."""
    return dP[:, :, 0, None] * D[:, None, 0] + dP[:, :, 1, None] * D[:, None, 1] + dP[:, :, 2, None] * D[:, None, 2]


def _per_view(M: np.ndarray, t: np.ndarray | None, p: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(N, 3) ``M_v p + t_v`` for points ``p`` (N, 3) grouped by view (``bounds`` (V + 1,)),
    one small matrix product per view."""
    out = np.empty_like(p)
    for v in range(len(M)):
        a, b = bounds[v], bounds[v + 1]
        out[a:b] = p[a:b] @ M[v].T
        if t is not None:
            out[a:b] += t[v]
    return out
