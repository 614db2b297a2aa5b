"""The pixel measurement model of the joint estimate and its analytic Jacobians.

Corner k of view v (joint readings q_v) is board point (X, Y) = (j s, i s) mm of the nominal
layout. Its pixel is predicted through::

    P_board = (X (1 + scale_x), Y (1 + scale_y), shape(X, Y))            board frame, mm
    P_cam   = inv(T_base_flange(q_v + dq_v) @ T_flange_cam) @ T_base_board @ P_board
    pixel   = project(P_cam; fx, fy, cx, cy, k1, k2, p1, p2, k3)        OpenCV model, px

- ``T_base_flange``: the MDH chain (calibration/kinematics.py) with the free parameters.
- ``dq_v``: optional gravity compliance of joints 2 and 3 (or one of them), ``dq_j = c_j * tau_j(q_v)``
  with ``tau_j`` the horizontal lever (m) of the wrist centre about joint j's axis on the
  nominal arm (a proxy of the gravity torque; ``c_j`` in rad per m).
- ``shape``: ``bow_x (1 - u^2) + bow_y (1 - w^2) + twist u w`` with u, w in [-1, 1] across
  the squares area (mrcal's two parabolic factors plus a twist), mm along board z.
- Rotations of the mount and the board pose are ``R_ref @ Exp(omega)`` with a fixed
  reference; the optimiser works on the rotation vector omega (unconstrained).

Eye-to-hand (``setup="eye-to-hand"``: the camera fixed in the base frame, the board on the
flange) is the same chain with the two transforms' roles swapped::

    P_cam   = inv(T_base_cam) @ T_base_flange(q_v + dq_v) @ T_flange_board @ P_board

The parameter vector keeps its slots: the "mount" slot is then ``T_flange_board`` (the
transform on the flange), the "board" slot ``T_base_cam`` (the transform fixed in the base),
named ``flange_board_*`` and ``base_cam_*``. The board moving in the camera frame by a twist
is the camera moving by the opposite one, so the factorisation below holds unchanged.

The Jacobian is factored per view: every pose-like unknown (MDH, mount, board pose,
compliance) moves the camera of view v by a 6-vector twist ``G_v @ dx_pose`` (camera frame:
``dP_cam = -nu + P_cam x omega``), and each corner only needs ``A_k = dpixel/dtwist``
(2 x 6) plus its direct columns (intrinsics, board geometry). ``J_k = [A_k G_v | E_k]``.
The normal equations are accumulated per view from the (6+Q)-wide local blocks, which is
what makes 150 views of 1500 corners cheap (docs/solve.md).

Units: mm, radians, pixels. Frames ``T_a_b`` map points from b to a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jacobians import joint_jacobian, pose_jacobian_params, vector_to_params
from ..kinematics import COMPLIANCE_JOINTS, compliant_joints, fk, gravity_levers_m
from ..poses import right_jacobian, skew, so3_exp
from ..robot_model import RobotModel

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
"""Estimated intrinsics, in this order (k3 only for a 5-coefficient model)."""
GEOMETRY_NAMES = ("scale_x", "scale_y", "bow_x_mm", "bow_y_mm", "twist_mm")
POSE_NAMES = ("tx_mm", "ty_mm", "tz_mm", "rx_rad", "ry_rad", "rz_rad")
SETUPS = ("eye-in-hand", "eye-to-hand")
"""Camera on the flange and board fixed (the routine's default), or the other way round."""
POSE_PREFIXES = {"eye-in-hand": ("mount_", "board_"), "eye-to-hand": ("flange_board_", "base_cam_")}
"""Name prefixes of the (flange-side, base-side) transform slots per setup."""
CHUNK = 8192
"""Corners linearised at a time (whole views; their temporaries stay in the cache)."""


@dataclass
class CornerData:
    """Decoded corners of the fitted views.

    Attributes:
        q: (V, 6) joint readings, rad.
        view: (N,) int view of each corner, non-decreasing (each view's corners contiguous).
        ij: (N, 2) int inner-corner ids (i row, j column): board point (j s, i s, 0) mm.
        pixels: (N, 2) detected pixels (OpenCV convention).
    """

    q: np.ndarray
    view: np.ndarray
    ij: np.ndarray
    pixels: np.ndarray

    def __post_init__(self) -> None:
        self.q = np.atleast_2d(np.asarray(self.q, float))
        self.view = np.asarray(self.view, int).ravel()
        self.ij = np.asarray(self.ij, int).reshape(-1, 2)
        self.pixels = np.asarray(self.pixels, float).reshape(-1, 2)
        if not (len(self.view) == len(self.ij) == len(self.pixels)):
            raise ValueError("view, ij and pixels must have one row per corner")
        if len(self.view) and (np.any(np.diff(self.view) < 0) or self.view[0] < 0
                               or self.view[-1] >= len(self.q)):
            raise ValueError("corners must be grouped by view, views in 0..V-1 in order")

    @property
    def n_views(self) -> int:
        return len(self.q)

    def subset(self, keep: np.ndarray) -> CornerData:
        """The same views with only the corners where ``keep`` (N,) bool is true."""
        keep = np.asarray(keep, bool)
        return CornerData(self.q, self.view[keep], self.ij[keep], self.pixels[keep])

    def bounds(self) -> np.ndarray:
        """(V + 1,) start index of each view's corners (and N at the end)."""
        return np.searchsorted(self.view, np.arange(self.n_views + 1))


class JointModel:
    """Residuals and factored Jacobians of the pixel model for one data set.

    Args:
        robot: the nominal model (template of the MDH parameters; limits unused).
        free: (F,) indices (``parameter_index()`` order) of the estimated MDH parameters;
            the others stay at ``robot``'s values.
        n_dist: 4 or 5 distortion coefficients (k3 estimated only with 5).
        skew_px: the camera matrix's fixed skew term.
        square_mm, board_size_mm: nominal square side and (width, height) of the squares area.
        data: the :class:`CornerData`.
        R_flange_cam_ref, R_base_board_ref: (3, 3) reference rotations of the local rotation
            vectors.
        compliance: estimate gravity compliance terms: True for joints 2 and 3, or the 1-based
            joints (``(2,)``: the shoulder alone; :func:`~armcal.calibration.kinematics.compliant_joints`).
        view_noise: add per-view joint offsets ``dq_v`` (6 per view, after the global
            parameters): the arm's repeatability and backlash, which move every corner of a
            view together (random effects; the solver gives them a zero-mean prior).
        setup: ``"eye-in-hand"`` (the slots are T_flange_cam and T_base_board) or
            ``"eye-to-hand"`` (T_flange_board and T_base_cam; ``R_flange_cam_ref`` is then
            the reference of R_flange_board and ``R_base_board_ref`` that of R_base_cam).

    The parameter vector ``x`` (absolute values, mm / rad / px) is laid out as
    ``[mdh (F), mount t (3), mount omega (3), board t (3), board omega (3), compliance (C),
    intrinsics (8 or 9), geometry (5)]`` (:attr:`n` entries, named by :attr:`names`), then,
    with ``view_noise``, ``dq`` (V, 6) flattened (:attr:`n_total` entries in all).
    """

    def __init__(self, robot: RobotModel, free: np.ndarray, n_dist: int, skew_px: float,
                 square_mm: float, board_size_mm: tuple[float, float], data: CornerData,
                 R_flange_cam_ref: np.ndarray, R_base_board_ref: np.ndarray,
                 compliance: bool | tuple[int, ...] = False, view_noise: bool = False,
                 setup: str = "eye-in-hand"):
        if n_dist not in (4, 5):
            raise ValueError(f"the joint model handles 4 or 5 distortion coefficients, got {n_dist}")
        if setup not in SETUPS:
            raise ValueError(f"the joint model's setup is one of {', '.join(SETUPS)}, got {setup!r}")
        self.setup = setup
        self.eye_to_hand = setup == "eye-to-hand"
        self.robot = robot
        self.free = np.asarray(free, int)
        self.n_dist = int(n_dist)
        self.skew_px = float(skew_px)
        self.square_mm = float(square_mm)
        self.half_w, self.half_h = 0.5 * float(board_size_mm[0]), 0.5 * float(board_size_mm[1])
        self.data = data
        self.R_fc_ref = np.asarray(R_flange_cam_ref, float)
        self.R_bb_ref = np.asarray(R_base_board_ref, float)
        self.compliance_joints = compliant_joints(compliance)
        """0-based joints with a compliance term, in the order of the ``s_comp`` slots."""
        self.compliance = bool(self.compliance_joints)
        self.view_noise = bool(view_noise)
        F = len(self.free)
        C = len(self.compliance_joints)
        self.n_intr = 4 + self.n_dist
        starts = np.cumsum([0, F, 3, 3, 3, 3, C, self.n_intr, len(GEOMETRY_NAMES)])
        (self.s_mdh, self.s_mount_t, self.s_mount_w, self.s_board_t, self.s_board_w,
         self.s_comp, self.s_intr, self.s_geom) = [slice(a, b) for a, b in zip(starts[:-1], starts[1:], strict=True)]
        self.n_pose = int(starts[6])
        self.n = int(starts[-1])
        self.n_total = self.n + (6 * data.n_views if view_noise else 0)
        self.n_direct = self.n - self.n_pose
        all_names = robot.parameter_names()
        flange_side, base_side = POSE_PREFIXES[setup]
        self.names = ([all_names[i] for i in self.free]
                      + [flange_side + n for n in POSE_NAMES] + [base_side + n for n in POSE_NAMES]
                      + [f"compliance_j{j + 1}" for j in self.compliance_joints]
                      + list(INTRINSIC_NAMES[:self.n_intr]) + list(GEOMETRY_NAMES))
        # Board points (nominal) and the shape basis.
        X = data.ij[:, 1] * self.square_mm
        Y = data.ij[:, 0] * self.square_mm
        self.X, self.Y = X.astype(float), Y.astype(float)
        u = (self.X - self.half_w) / self.half_w
        w = (self.Y - self.half_h) / self.half_h
        self.shape_basis = np.stack([1 - u**2, 1 - w**2, u * w], axis=1)   # (N, 3)
        self.tau = torque_proxy(robot, data.q, self.compliance_joints)
        self.bounds = data.bounds()
        self._chunks = self._view_chunks()
        self._chunk_buf: np.ndarray | None = None
        self._ne_key: tuple[bytes, bytes] | None = None
        self._ne: tuple = ()

    # --- parameter vector ----------------------------------------------------------------

    def mdh_vector(self, x: np.ndarray) -> np.ndarray:
        """(P,) every MDH parameter (held ones from the template)."""
        from ..jacobians import params_to_vector

        v = params_to_vector(self.robot.params, self.robot.has_beta)
        v[self.free] = x[self.s_mdh]
        return v

    def params(self, x: np.ndarray) -> np.ndarray:
        """(6, 5) MDH parameters of ``x``."""
        return vector_to_params(self.mdh_vector(x), self.robot.params, self.robot.has_beta)

    def T_flange_cam(self, x: np.ndarray) -> np.ndarray:
        """(4, 4) the flange-side slot: T_flange_cam (eye-in-hand) or T_flange_board
        (eye-to-hand), mm."""
        T = np.eye(4)
        T[:3, :3] = self.R_fc_ref @ so3_exp(x[self.s_mount_w])
        T[:3, 3] = x[self.s_mount_t]
        return T

    def T_base_board(self, x: np.ndarray) -> np.ndarray:
        """(4, 4) the base-side slot: T_base_board (eye-in-hand) or T_base_cam (eye-to-hand), mm."""
        T = np.eye(4)
        T[:3, :3] = self.R_bb_ref @ so3_exp(x[self.s_board_w])
        T[:3, 3] = x[self.s_board_t]
        return T

    def joints(self, x: np.ndarray) -> np.ndarray:
        """(V, 6) effective joint angles (readings plus compliance), rad."""
        q = self.data.q.copy()
        if self.view_noise:
            q = q + x[self.n:].reshape(-1, 6)
        if self.compliance:
            c = x[self.s_comp]
            for k, j in enumerate(self.compliance_joints):
                q[:, j] += c[k] * self.tau[:, k]
        return q

    def board_points(self, x: np.ndarray) -> np.ndarray:
        """(N, 3) corner positions on the (scaled, shaped) print, board frame, mm."""
        g = x[self.s_geom]
        B = self.shape_basis
        # elementwise, not B @ g: a (N, 3) x (3,) product is one a multi-threaded BLAS splits
        return np.stack([self.X * (1 + g[0]), self.Y * (1 + g[1]),
                         B[:, 0] * g[2] + B[:, 1] * g[3] + B[:, 2] * g[4]], axis=1)

    # --- evaluation ----------------------------------------------------------------------

    def flange_origin_in_camera(self, x: np.ndarray) -> np.ndarray:
        """(V, 3) the flange origin in each view's camera frame, mm (no per-view offsets
        beyond those in ``x``)."""
        _, _, R_bf, p_bf, T_fc, _, R_cb, c, _, _ = self._camera_poses(x)
        if self.eye_to_hand:
            return np.einsum("vij,vj->vi", R_cb, p_bf - c)
        return np.broadcast_to(-T_fc[:3, :3].T @ T_fc[:3, 3], (len(c), 3)).copy()

    def _camera_poses(self, x: np.ndarray):
        """The views' geometry: (params, qe, R_bf (V,3,3), p_bf (V,3), the flange-side slot
        (4,4), the base-side slot (4,4), R_cam_base (V,3,3), the camera centre in base c
        (V,3), R_cam_board (V,3,3), t_cam_board (V,3))."""
        params = self.params(x)
        qe = self.joints(x)
        R_bf, p_bf = fk(params, qe)
        T_fc = self.T_flange_cam(x)
        T_bb = self.T_base_board(x)
        if self.eye_to_hand:        # T_fc is T_flange_board, T_bb is T_base_cam
            V = len(qe)
            R_cb = np.broadcast_to(T_bb[:3, :3].T, (V, 3, 3)).copy()
            c = np.broadcast_to(T_bb[:3, 3], (V, 3)).copy()
            R_c_board = R_cb @ R_bf @ T_fc[:3, :3]
            o = p_bf + np.einsum("vij,j->vi", R_bf, T_fc[:3, 3])          # board origin, base
            t_c_board = np.einsum("vij,vj->vi", R_cb, o - c)
            return params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c, R_c_board, t_c_board
        R_bc = R_bf @ T_fc[:3, :3]
        c = p_bf + np.einsum("vij,j->vi", R_bf, T_fc[:3, 3])
        R_cb = np.transpose(R_bc, (0, 2, 1))
        R_c_board = R_cb @ T_bb[:3, :3]
        t_c_board = np.einsum("vij,vj->vi", R_cb, T_bb[:3, 3] - c)
        return params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c, R_c_board, t_c_board

    def _intrinsics(self, x: np.ndarray):
        k = x[self.s_intr]
        fx, fy, cx, cy = k[:4]
        k1, k2, p1, p2 = k[4:8]
        k3 = k[8] if self.n_dist == 5 else 0.0
        return fx, fy, cx, cy, k1, k2, p1, p2, k3

    def _points_in_camera(self, x: np.ndarray, R_c_board: np.ndarray, t_c_board: np.ndarray,
                          Pb: np.ndarray) -> np.ndarray:
        """(N, 3) corners in their view's camera frame (one small product per view)."""
        P = np.empty_like(Pb)
        b = self.bounds
        for k in range(len(R_c_board)):
            a, e = b[k], b[k + 1]
            if a < e:
                P[a:e] = Pb[a:e] @ R_c_board[k].T + t_c_board[k]
        return P

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(N, 2) predicted minus detected pixel."""
        *_, R_c_board, t_c_board = self._camera_poses(x)
        P = self._points_in_camera(x, R_c_board, t_c_board, self.board_points(x))
        uv = self._project(x, P)
        return uv - self.data.pixels

    def _project(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of the camera-frame points ``P`` (N, 3)."""
        fx, fy, cx, cy, k1, k2, p1, p2, k3 = self._intrinsics(x)
        iz = 1.0 / P[:, 2]
        xn, yn = P[:, 0] * iz, P[:, 1] * iz
        r2 = xn * xn + yn * yn
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy2 = 2 * xn * yn
        xd = xn * radial + p1 * xy2 + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + p2 * xy2
        uv = np.empty((len(P), 2))
        uv[:, 0] = fx * xd + self.skew_px * yd + cx
        uv[:, 1] = fy * yd + cy
        return uv

    def local_jacobian(self, x: np.ndarray):
        """Residuals and the factored Jacobian at ``x``, every corner's local block stored.

        Returns:
            r: (N, 2) px.
            Lt: (6 + Q, 2, N) local Jacobian: ``Lt[c, i, k]`` is d pixel_i of corner k /
                d local unknown c: the camera twist (6: nu then omega, camera frame) then the
                direct parameters (intrinsics, geometry; Q).
            G: (V, 6, n_pose) d camera twist / d pose parameters per view.
            Gq: (V, 6, 6) d camera twist / d joint angle per view.

        The solver does not store it (:meth:`normal_equations` uses each block of corners as
        it is made); for tests, :meth:`dense_jacobian` and per-view fits.
        """
        x = np.asarray(x, float)
        (params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c, R_c_board,
         t_c_board) = self._camera_poses(x)
        P = self._points_in_camera(x, R_c_board, t_c_board, self.board_points(x))
        N = len(P)
        r = np.empty((N, 2))
        Lt = np.empty((6 + self.n_direct, 2, N))
        Rt = R_c_board.reshape(-1, 9).T                                       # (9, V)
        for a, e in self._chunks:
            sl = slice(a, e)
            self._local_rows(x, P[sl], Rt[:, self.data.view[sl]], sl, r[sl], Lt[:, :, sl])
        G, Gq = self._twist_jacobian(x, params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c)
        return r, Lt, G, Gq

    def _local_rows(self, x: np.ndarray, P: np.ndarray, Rt: np.ndarray, sl: slice,
                    r: np.ndarray, Lt: np.ndarray, weigh=None) -> None:
        """Fill ``r`` (n, 2) and ``Lt`` (6 + Q, 2, n) of :meth:`local_jacobian` for the
        corners ``sl`` from their camera-frame points ``P`` (n, 3) and their views'
        ``R_c_board`` as ``Rt`` (9, n) (``R[i, k]`` at ``3 i + k``); the distortion terms are
        shared between the pixel and its derivatives. With ``weigh``, a function of the
        residuals ``r`` giving the corners' square-root weights (n,), ``Lt`` is the weighted
        Jacobian (each corner's rows times its square-root weight; ``r`` is not weighted)."""
        fx, fy, cx, cy, k1, k2, p1, p2, k3 = self._intrinsics(x)
        s = self.skew_px
        pix = self.data.pixels[sl]
        X, Y, basis = self.X[sl], self.Y[sl], self.shape_basis[sl]
        iz = 1.0 / P[:, 2]
        xn, yn = P[:, 0] * iz, P[:, 1] * iz
        xx, yy, xy = xn * xn, yn * yn, xn * yn
        r2 = xx + yy
        r4 = r2 * r2
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        t_p1x, t_p1y = 2 * xy, r2 + 2 * yy          # d(xd, yd)/d p1
        t_p2x = r2 + 2 * xx                          # d(xd, yd)/d p2 = (t_p2x, 2 xy)
        xd = xn * radial + p1 * t_p1x + p2 * t_p2x
        yd = yn * radial + p1 * t_p1y + p2 * t_p1x
        r[:, 0] = fx * xd + s * yd + cx - pix[:, 0]
        r[:, 1] = fy * yd + cy - pix[:, 1]
        sw = None if weigh is None else weigh(r)
        # d(xd, yd)/d(xn, yn); dxd/dy = dyd/dx
        dR2 = 2 * (k1 + r2 * (2 * k2 + 3 * k3 * r2))
        dxd_dx = radial + xx * dR2 + 2 * p1 * yn + 6 * p2 * xn
        dxd_dy = xy * dR2 + 2 * p1 * xn + 2 * p2 * yn
        dyd_dy = radial + yy * dR2 + 6 * p1 * yn + 2 * p2 * xn
        # pixel row i: d/d(xn, yn) = (a, b); d/dP = (a, b, -(a xn + b yn)) / z. For the camera
        # twist dP = -nu + P x omega the rotation columns are d/dP x P = (b + e yn, -a - e xn,
        # a yn - b xn) with e = a xn + b yn (the z cancels).
        rows = [(fx * dxd_dx + s * dxd_dy, fx * dxd_dy + s * dyd_dy), (fy * dxd_dy, fy * dyd_dy)]
        if sw is not None:         # every twist and print column is linear in (a, b)
            rows = [(a * sw, b * sw) for a, b in rows]
        g0 = 6 + self.n_intr
        for i, (a, b) in enumerate(rows):
            e = a * xn + b * yn
            dx, dy, dz = a * iz, b * iz, -e * iz                     # d pixel_i / d P_cam
            np.negative(dx, out=Lt[0, i])
            np.negative(dy, out=Lt[1, i])
            np.negative(dz, out=Lt[2, i])
            np.add(b, e * yn, out=Lt[3, i])
            np.subtract(-a, e * xn, out=Lt[4, i])
            np.subtract(a * yn, b * xn, out=Lt[5, i])
            # geometry: dP_cam = R_c_board @ dP_board
            cols = [dx * Rt[k] + dy * Rt[3 + k] + dz * Rt[6 + k] for k in range(3)]
            np.multiply(cols[0], X, out=Lt[g0, i])
            np.multiply(cols[1], Y, out=Lt[g0 + 1, i])
            for j in range(3):
                np.multiply(cols[2], basis[:, j], out=Lt[g0 + 2 + j, i])
        # intrinsics (fx, fy, cx, cy, k1, k2, p1, p2[, k3]); u = fx xd + s yd + cx, v = fy yd + cy
        one = 1.0 if sw is None else sw
        Lt[6, 0], Lt[6, 1] = xd * one, 0.0
        Lt[7, 0], Lt[7, 1] = 0.0, yd * one
        Lt[8, 0], Lt[8, 1] = one, 0.0
        Lt[9, 0], Lt[9, 1] = 0.0, one
        dk1x, dk1y = xn * r2, yn * r2
        if sw is not None:
            dk1x *= sw
            dk1y *= sw
        terms = [(dk1x, dk1y), (dk1x * r2, dk1y * r2), (t_p1x * one, t_p1y * one),
                 (t_p2x * one, t_p1x * one)]
        if self.n_dist == 5:
            terms.append((dk1x * r4, dk1y * r4))
        for col, (ddx, ddy) in enumerate(terms, start=10):
            Lt[col, 0] = fx * ddx + s * ddy
            Lt[col, 1] = fy * ddy

    def linearise(self, x: np.ndarray):
        """Residuals and the factored Jacobian at ``x``, per corner.

        Returns:
            r: (N, 2) px. L: (N, 2, 6 + Q) local Jacobian per corner (a view of
            :meth:`local_jacobian`'s ``Lt``): d pixel / d camera twist (6) then d pixel / d
            direct parameters (intrinsics, geometry; Q).
            G: (V, 6, n_pose) d camera twist / d pose parameters per view.
            Gq: (V, 6, 6) d camera twist / d joint angle per view.
        """
        r, Lt, G, Gq = self.local_jacobian(x)
        return r, Lt.transpose(2, 1, 0), G, Gq

    def _twist_jacobian(self, x, params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c
                        ) -> tuple[np.ndarray, np.ndarray]:
        if self.eye_to_hand:
            return self._twist_jacobian_fixed_camera(x, params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c)
        V = len(qe)
        G = np.zeros((V, 6, self.n_pose))
        nu_mdh, w_mdh, Gq = self._flange_twist_at_camera(params, qe, p_bf, R_cb, c)
        G[:, 0:3, self.s_mdh] = nu_mdh
        G[:, 3:6, self.s_mdh] = w_mdh
        # mount
        G[:, 0:3, self.s_mount_t] = T_fc[:3, :3].T
        G[:, 3:6, self.s_mount_w] = right_jacobian(x[self.s_mount_w])
        # board pose: the board moving is the camera moving the other way
        W = T_bb[:3, :3] @ right_jacobian(x[self.s_board_w])             # base-frame axes
        G[:, 0:3, self.s_board_t] = -R_cb
        a = c - T_bb[:3, 3]
        G[:, 0:3, self.s_board_w] = R_cb @ skew(a) @ W
        G[:, 3:6, self.s_board_w] = -(R_cb @ W)
        self._compliance_columns(G, Gq)
        return G, Gq

    def _twist_jacobian_fixed_camera(self, x, params, qe, R_bf, p_bf, T_fb, T_bc, R_cb, c
                                     ) -> tuple[np.ndarray, np.ndarray]:
        """G (V, 6, n_pose) and Gq (V, 6, 6) of the eye-to-hand chain.

        A board twist (v, w) in the camera frame (dP_cam = v + w x P_cam) is the camera twist
        (-v, -w). The flange's twist (Jp, Jw) in base moves the board's points as a point of
        the flange body at the camera centre c moves: v = R_cb (Jp + Jw x (c - p_bf)),
        w = R_cb Jw (the eye-in-hand formula with the fixed camera's centre, negated)."""
        V = len(qe)
        G = np.zeros((V, 6, self.n_pose))
        nu_mdh, w_mdh, Gq_flange = self._flange_twist_at_camera(params, qe, p_bf, R_cb, c)
        G[:, 0:3, self.s_mdh] = -nu_mdh
        G[:, 3:6, self.s_mdh] = -w_mdh
        # T_flange_board: its translation moves the board by R_bf dt (base), its rotation
        # turns it about the board origin o by W dw (base axes)
        G[:, 0:3, self.s_mount_t] = -(R_cb @ R_bf)
        W = R_bf @ (T_fb[:3, :3] @ right_jacobian(x[self.s_mount_w]))  # (V, 3, 3)
        o = p_bf + np.einsum("vij,j->vi", R_bf, T_fb[:3, 3])
        G[:, 0:3, self.s_mount_w] = -(R_cb @ skew(o - c) @ W)
        G[:, 3:6, self.s_mount_w] = -(R_cb @ W)
        # T_base_cam: the camera itself moves (translation in base, rotation in its own axes)
        G[:, 0:3, self.s_board_t] = R_cb
        G[:, 3:6, self.s_board_w] = right_jacobian(x[self.s_board_w])
        Gq = -Gq_flange
        self._compliance_columns(G, Gq)
        return G, Gq

    def _flange_twist_at_camera(self, params, qe, p_bf, R_cb, c
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The camera-frame twist of the point of the flange body at the camera centre ``c``
        (V, 3) mm, base frame: both setups' arm columns (eye-in-hand as they are, eye-to-hand
        negated). The flange's twist (Jp, Jw) in base moves that point by
        nu = R_cb (Jp + Jw x (c - p_bf)) and turns it by w = R_cb Jw.

        Returns nu (V, 3, n_free) and w (V, 3, n_free) per free MDH parameter, and Gq
        (V, 6, 6): (nu, w) per joint angle (rad)."""
        Jp, Jw = pose_jacobian_params(params, qe, self.robot.has_beta)
        Jp, Jw = Jp[:, :, self.free], Jw[:, :, self.free]
        lever = c - p_bf                                                  # (V, 3)
        lin = Jp + np.cross(Jw, lever[:, :, None], axis=1)
        Jq = joint_jacobian(params, qe)                                     # (V, 6, 6)
        vq, wq = Jq[:, 0:3, :], Jq[:, 3:6, :]
        Gq = np.concatenate([R_cb @ (vq + np.cross(wq, lever[:, :, None], axis=1)),
                             R_cb @ wq], axis=1)                             # (V, 6, 6)
        return R_cb @ lin, R_cb @ Jw, Gq

    def _compliance_columns(self, G: np.ndarray, Gq: np.ndarray) -> None:
        """Fill G's (V, 6, n_pose) compliance columns in place: each compliant joint's twist
        column of Gq (V, 6, 6) times its torque proxy (the model fits a rad/m per joint)."""
        if self.compliance:
            for k, j in enumerate(self.compliance_joints):
                G[:, :, self.s_comp.start + k] = Gq[:, :, j] * self.tau[:, k:k + 1]

    def dense_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(2N, n_total) full Jacobian of the residuals (rows u0, v0, u1, ...). For tests
        and small problems; the solver never forms it."""
        _, L, G, Gq = self.linearise(x)
        v = self.data.view
        J = np.zeros((len(v), 2, self.n_total))
        J[:, :, :self.n_pose] = np.einsum("nik,nkp->nip", L[:, :, :6], G[v])
        J[:, :, self.n_pose:self.n] = L[:, :, 6:]
        if self.view_noise:
            Jd = np.einsum("nik,nkp->nip", L[:, :, :6], Gq[v])                # (N, 2, 6)
            for k in range(6):
                J[np.arange(len(v)), :, self.n + 6 * v + k] = Jd[:, :, k]
        return J.reshape(-1, self.n_total)

    def normal_equations(self, x: np.ndarray, weights=None):
        """Weighted Gauss-Newton normal equations of the pixel term.

        Args:
            weights: (N,) non-negative per-corner weights (both coordinates), default 1; or
                a function ``weights(r, sl) -> (n,)`` of the residuals ``r`` (n, 2) of the
                corners ``sl`` (a slice), for weights that depend on the residuals (a robust
                loss), evaluated as the residuals are made.

        Returns:
            r (N, 2), H (n_total, n_total) = J^T W J, g (n_total,) = J^T W r, accumulated
            per view from the local blocks (never forming J, nor storing every corner's
            block: blocks of whole views are linearised and accumulated while in the cache).

        The last result is kept, keyed by ``x`` and the weights: the solver asks again at
        the same point when a pass ends, the next one starts and the covariance is taken.
        """
        x = np.asarray(x, float)
        key = x.tobytes()
        if self._ne_key is not None and self._ne_key[0] == key:
            r = self._ne[0]
            w = self._weights(weights, r, slice(0, len(r)))
            if w.tobytes() == self._ne_key[1]:
                return r.copy(), self._ne[1].copy(), self._ne[2].copy()
        (params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c, R_c_board,
         t_c_board) = self._camera_poses(x)
        P = self._points_in_camera(x, R_c_board, t_c_board, self.board_points(x))
        N = len(P)
        m = 6 + self.n_direct
        V = self.data.n_views
        r = np.empty((N, 2))
        w = np.empty(N)
        S = np.zeros((V, m, m))
        b = np.zeros((V, m))
        Rt = R_c_board.reshape(-1, 9).T                                       # (9, V)
        if self._chunk_buf is None:
            self._chunk_buf = np.empty((m, 2, max(e - a for a, e in self._chunks)))
        for a0, e0 in self._chunks:
            sl = slice(a0, e0)
            Lc = self._chunk_buf[:, :, :e0 - a0]

            def weigh(rc, sl=sl):
                w[sl] = self._weights(weights, rc, sl)
                return np.sqrt(w[sl])

            self._local_rows(x, P[sl], Rt[:, self.data.view[sl]], sl, r[sl], Lc, weigh)
            rw = r[sl].T * np.sqrt(w[sl])                                      # (2, n)
            for k in range(self.data.view[a0], self.data.view[e0 - 1] + 1):
                a, e = self.bounds[k] - a0, self.bounds[k + 1] - a0
                if a == e:
                    continue
                # the two pixel rows' (m, n_v) blocks, square-root weighted, as they lie
                A0, A1 = Lc[:, 0, a:e], Lc[:, 1, a:e]
                S[k] = A0 @ A0.T
                S[k] += A1 @ A1.T
                b[k] = A0 @ rw[0, a:e] + A1 @ rw[1, a:e]
        G, Gq = self._twist_jacobian(x, params, qe, R_bf, p_bf, T_fc, T_bb, R_cb, c)
        n_p = self.n_pose
        H = np.zeros((self.n_total, self.n_total))
        g = np.zeros(self.n_total)
        Gt = np.transpose(G, (0, 2, 1))                                     # (V, n_p, 6)
        n = self.n
        H[:n_p, :n_p] = (Gt @ S[:, :6, :6] @ G).sum(axis=0)
        H[:n_p, n_p:n] = (Gt @ S[:, :6, 6:]).sum(axis=0)
        H[n_p:n, :n_p] = H[:n_p, n_p:n].T
        H[n_p:n, n_p:n] = S[:, 6:, 6:].sum(axis=0)
        g[:n_p] = (Gt @ b[:, :6, None])[:, :, 0].sum(axis=0)
        g[n_p:n] = b[:, 6:].sum(axis=0)
        if self.view_noise:
            SGq = S[:, :6, :6] @ Gq                                          # (V, 6, 6)
            Gqt = np.transpose(Gq, (0, 2, 1))
            idx = np.arange(V)
            H[n:, n:].reshape(V, 6, V, 6)[idx, :, idx, :] = Gqt @ SGq        # own block
            H[:n_p, n:] = (Gt @ SGq).transpose(1, 0, 2).reshape(n_p, -1)
            H[n_p:n, n:] = (S[:, 6:, :6] @ Gq).transpose(1, 0, 2).reshape(n - n_p, -1)
            H[n:, :n] = H[:n, n:].T
            g[n:] = (Gqt @ b[:, :6, None]).ravel()
        self._ne_key, self._ne = (key, w.tobytes()), (r, H, g)
        return r.copy(), H.copy(), g.copy()

    @staticmethod
    def _weights(weights, r: np.ndarray, sl: slice) -> np.ndarray:
        if weights is None:
            w = np.ones(len(r))
        elif callable(weights):
            w = np.asarray(weights(r, sl), float)
        else:
            w = np.asarray(weights, float)[sl]
        if w.shape != (len(r),) or np.any(w < 0):
            raise ValueError("normal_equations: expected one non-negative weight per corner")
        return w

    def _view_chunks(self) -> list[tuple[int, int]]:
        """Corner ranges of whole views, about ``CHUNK`` corners each (a larger view alone)."""
        out, a = [], 0
        b = self.bounds
        for k in range(self.data.n_views):
            if b[k + 1] - a > CHUNK and b[k] > a:
                out.append((a, int(b[k])))
                a = int(b[k])
        if b[-1] > a:
            out.append((a, int(b[-1])))
        return out


def torque_proxy(robot: RobotModel, q: np.ndarray, joints: tuple[int, ...] = COMPLIANCE_JOINTS) -> np.ndarray:
    """(V, len(joints)) gravity torque proxy of the 0-based ``joints`` (among
    :data:`COMPLIANCE_JOINTS`) on the nominal arm: the wrist centre's horizontal lever (m) about
    each joint's axis (:func:`~armcal.calibration.kinematics.gravity_levers_m`, the same lever an
    identified model applies in :meth:`RobotModel.effective_joints`)."""
    levers = gravity_levers_m(robot.params, q)
    return levers[:, [COMPLIANCE_JOINTS.index(j) for j in joints]]
