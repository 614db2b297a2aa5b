"""The smooth part of a robot's pose errors over its flange poses, for predicting a new view.

A real arm's reported flange pose is off by an error that depends on where the arm is: link
lengths, joint offsets, gear and gravity effects are smooth functions of the configuration,
so two views taken at nearby flange poses have nearby errors. The flange-pose joint estimate
(:mod:`.pose_solve`) measures each fitted view's error ``E_v`` (6,) (nu mm, w rad, at the
flange) as a random effect; this module interpolates them (Gaussian-process regression,
"kriging") to the flange pose of a view the fit never saw::

    field = fit_pose_error_field(T_base_flange, E, J)    # None: no smooth part found
    field.mean(T_new)            # (6,) the expected pose error at a new flange pose
    field.variance_ratio(T_new)  # its remaining variance over the error's whole variance
    field.expected_flange_pose(T_new, setup)   # (4, 4) where the flange is expected to be
    PoseErrorField.from_dict(field.to_dict())  # the field as solution.yaml carries it

Model: ``Cov(E_u, E_v) = C (k(u, v) + nugget [u == v])`` with the squared-exponential kernel
``k = exp(-|t_u - t_v|^2 / (2 l_t^2) - angle(R_u, R_v)^2 / (2 l_r^2))`` on the flange
positions (mm) and orientations (rad), the same kernel for the six components (their common
covariance ``C`` cancels from the mean). The nugget is the part of the error that is new in
every view (repeatability, backlash); ``1 / (1 + nugget)`` of the variance is the smooth part.

The three hyper-parameters (``l_t``, ``l_r``, ``nugget``) are chosen by leave-one-view-out
over the fitted views themselves, on the pixel scale the held-out views are scored on: each
view's error predicted from the others (the closed form of Rasmussen and Williams, eq. 5.12),
its misprediction mapped to pixels by that view's own Jacobian ``J_v`` (2 K_v, 6). A kernel is
kept only when it predicts the views better than "no smooth part" (every error predicted as
zero, today's prediction), so a robot whose errors do not repeat with its pose gets none.

The variance left at a new pose is the process's posterior variance times one factor, the
same leave-one-out's measured mispredictions over what the process expected for them, when
that is above 1 (``variance_scale``): picking the best of a grid on a dozen views is
optimistic, and the held-out uncertainty should say so. A factor below 1 is not applied: far
from every fitted view the field predicts zero, whose variance is the whole one.

Units: mm, radians; ``T_a_b`` maps points from frame b to frame a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..poses import invert_transform, rotation_from_rotvec_deg, rotvec_deg_from_rotation, so3_exp, so3_log, transform

LENGTH_FACTORS = (0.1, 0.2, 0.35, 0.5, 1.0, 2.0, np.inf)
"""Length scales tried, in units of the median distance between the fitted views' flange
positions (orientations); inf: that distance is ignored."""
NUGGETS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
"""The white part's variance over the smooth part's, tried."""
MIN_VIEWS = 6
"""Fewer fitted views than this: no field (too few to cross-validate three hyper-parameters)."""


@dataclass(frozen=True)
class PoseErrorField:
    """The fitted views' pose errors, interpolated over the flange poses (module docstring).

    Attributes:
        T_base_flange: (V, 4, 4) the fitted views' reported flange poses, mm.
        effects: (V, 6) their pose errors (nu mm, w rad) as the joint estimate measured them.
        length_mm: the kernel's length over flange positions (inf: positions ignored).
        length_rad: its length over flange orientations (inf: orientations ignored).
        nugget: the white part's variance over the smooth part's.
        cv_px: leave-one-view-out RMS (px) of the fitted views' errors with this field.
        cv_zero_px: the same with every error predicted as zero (no field).
        variance_scale: the leave-one-out's measured squared mispredictions (px^2) over the
            ones the process expected (its posterior variance share times each view's own
            squared error), at least 1: multiplies :meth:`variance_ratio`.
    """

    T_base_flange: np.ndarray
    effects: np.ndarray
    length_mm: float
    length_rad: float
    nugget: float
    cv_px: float
    cv_zero_px: float
    variance_scale: float = 1.0

    def _kernel_to(self, T_base_flange: np.ndarray) -> np.ndarray:
        t2, r2 = pose_distances(np.asarray(T_base_flange, float).reshape(-1, 4, 4), self.T_base_flange)
        return kernel(t2, r2, self.length_mm, self.length_rad)

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        t2, r2 = pose_distances(self.T_base_flange, self.T_base_flange)
        A = kernel(t2, r2, self.length_mm, self.length_rad) + self.nugget * np.eye(len(t2))
        return np.linalg.solve(A, rhs)

    def mean(self, T_base_flange: np.ndarray) -> np.ndarray:
        """(6,) the expected pose error (nu mm, w rad) at a flange pose (4, 4)."""
        k = self._kernel_to(T_base_flange)[0]
        return k @ self._solve(self.effects)

    def variance_ratio(self, T_base_flange: np.ndarray) -> float:
        """The pose error's variance left at a flange pose (4, 4) once the field's mean is
        known, over its whole variance: the process's posterior share (1 far from every fitted
        view, the nugget's ``nugget / (1 + nugget)`` at least) times :attr:`variance_scale`,
        at most 1 (far away the field predicts zero, the plain prediction)."""
        k = self._kernel_to(T_base_flange)[0]
        share = max(1.0 - k @ self._solve(k) / (1.0 + self.nugget), self.nugget / (1.0 + self.nugget))
        return float(min(1.0, self.variance_scale * share))

    def leave_one_out(self) -> tuple[np.ndarray, np.ndarray]:
        """Each fitted view's error as the field predicts it from the other views: ``(V, 6)``
        the means (nu mm, w rad) and ``(V,)`` the variance ratios, as :meth:`mean` and
        :meth:`variance_ratio` would give them at that view's flange pose with the view left
        out (the closed form of Rasmussen and Williams, eq. 5.12; same hyper-parameters)."""
        t2, r2 = pose_distances(self.T_base_flange, self.T_base_flange)
        A_inv = np.linalg.inv(kernel(t2, r2, self.length_mm, self.length_rad) + self.nugget * np.eye(len(t2)))
        d = np.diag(A_inv)
        means = self.effects - (A_inv @ self.effects) / d[:, None]
        share = np.maximum(1.0 / (d * (1.0 + self.nugget)), self.nugget / (1.0 + self.nugget))
        return means, np.minimum(1.0, self.variance_scale * share)

    def expected_flange_pose(self, T_base_flange: np.ndarray, setup: str) -> np.ndarray:
        """(4, 4) the flange pose the arm is expected to be at when it reports ``T_base_flange``
        (4, 4), mm: the reported pose with the field's mean error there applied as the joint
        estimate applies a view's error (calibration/joint/pose_model.py): ``T @ E`` with a
        target on the flange (eye-to-hand), ``T @ inv(E)`` with the camera on it (eye-in-hand),
        where ``E = (Exp(w), nu)``."""
        T = np.asarray(T_base_flange, float).reshape(4, 4)
        e = self.mean(T)
        E = transform(so3_exp(e[3:]), e[:3])
        if setup == "eye-to-hand":
            return T @ E
        if setup == "eye-in-hand":
            return T @ invert_transform(E)
        raise ValueError(f"setup must be eye-in-hand or eye-to-hand, not {setup!r}")

    def to_dict(self) -> dict:
        """Plain numbers (mm, deg): the hyper-parameters, the cross-validation and the fitted
        views the field interpolates (each view's reported flange pose and its error, as
        ``x, y, z, rx, ry, rz``: mm and a rotation vector in degrees), enough for
        :meth:`from_dict` to give the same field back."""
        views = [{"flange_pose": [*map(float, T[:3, 3]), *map(float, rotvec_deg_from_rotation(T[:3, :3]))],
                  "error": [*map(float, e[:3]), *map(float, np.rad2deg(e[3:]))]}
                 for T, e in zip(self.T_base_flange, self.effects, strict=True)]
        return {"length_mm": float(self.length_mm), "length_deg": float(np.rad2deg(self.length_rad)),
                "nugget": float(self.nugget), "smooth_share": float(1.0 / (1.0 + self.nugget)),
                "views": int(len(self.effects)),
                "cv_rms_px": float(self.cv_px), "cv_rms_px_without": float(self.cv_zero_px),
                "variance_scale": float(self.variance_scale), "fitted_views": views}

    @classmethod
    def from_dict(cls, data: dict) -> PoseErrorField:
        """The field :meth:`to_dict` wrote (solution.yaml's ``pose_error_field``)."""
        views = data["fitted_views"]
        T = np.stack([transform(rotation_from_rotvec_deg(v["flange_pose"][3:]), v["flange_pose"][:3])
                      for v in views])
        E = np.array([[*v["error"][:3], *np.deg2rad(v["error"][3:])] for v in views], float)
        return cls(T, E, float(data["length_mm"]), float(np.deg2rad(data["length_deg"])), float(data["nugget"]),
                   float(data["cv_rms_px"]), float(data["cv_rms_px_without"]), float(data["variance_scale"]))


def pose_distances(Ta: np.ndarray, Tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) squared distances between flange positions (mm^2) and squared rotation angles
    between flange orientations (rad^2) of poses (A, 4, 4) and (B, 4, 4)."""
    dt = Ta[:, None, :3, 3] - Tb[None, :, :3, 3]
    R_rel = np.einsum("aji,bjk->abik", Ta[:, :3, :3], Tb[:, :3, :3]).reshape(-1, 3, 3)
    r2 = np.sum(so3_log(R_rel) ** 2, axis=1).reshape(len(Ta), len(Tb))
    return np.sum(dt * dt, axis=-1), r2


def kernel(t2: np.ndarray, r2: np.ndarray, length_mm: float, length_rad: float) -> np.ndarray:
    """The squared-exponential kernel of squared distances ``t2`` (mm^2) and ``r2`` (rad^2)."""
    return np.exp(-0.5 * (t2 / length_mm**2 + r2 / length_rad**2))


def fit_pose_error_field(T_base_flange: np.ndarray, effects: np.ndarray,
                         jacobians: list[np.ndarray]) -> PoseErrorField | None:
    """The field that predicts the fitted views' pose errors best, leaving each out in turn.

    Args:
        T_base_flange: (V, 4, 4) the fitted views' reported flange poses, mm.
        effects: (V, 6) their pose errors (nu mm, w rad) from the joint estimate.
        jacobians: V arrays (2 K_v, 6): d pixel / d pose error of each view's corners.
    Returns:
        the best field, or None when none predicts the views' pixels better than zero does
        (or there are fewer than :data:`MIN_VIEWS` views).
    """
    T = np.asarray(T_base_flange, float).reshape(-1, 4, 4)
    E = np.asarray(effects, float).reshape(-1, 6)
    V = len(E)
    if V < MIN_VIEWS:
        return None
    n_px = sum(len(J) for J in jacobians)

    def cv_sq(res: np.ndarray) -> float:
        return sum(float(np.sum((J @ r) ** 2)) for J, r in zip(jacobians, res, strict=True))

    zero = cv_sq(E)
    t2, r2 = pose_distances(T, T)
    off = ~np.eye(V, dtype=bool)
    med_t = float(np.sqrt(np.median(t2[off])))
    med_r = float(np.sqrt(np.median(r2[off])))
    best: tuple[float, float, float, float] | None = None
    for ft in LENGTH_FACTORS:
        for fr in LENGTH_FACTORS:
            if np.isinf(ft) and np.isinf(fr):
                continue                       # a constant kernel: a mean error, which the transforms hold
            l_t, l_r = ft * max(med_t, 1e-6), fr * max(med_r, 1e-9)
            K = kernel(t2, r2, l_t, l_r)
            for nugget in NUGGETS:
                A_inv = np.linalg.inv(K + nugget * np.eye(V))
                loo = (A_inv @ E) / np.diag(A_inv)[:, None]       # E_v minus its prediction from the others
                sq = cv_sq(loo)
                if sq < zero and (best is None or sq < best[0]):
                    best = (sq, l_t, l_r, nugget)
    if best is None:
        return None
    sq, l_t, l_r, nugget = best
    # the process's own expectation of those mispredictions: view v's error, left out, keeps
    # 1 / (A^-1_vv (1 + nugget)) of its variance, and |J_v E_v|^2 is that variance's draw
    A_inv = np.linalg.inv(kernel(t2, r2, l_t, l_r) + nugget * np.eye(V))
    share = 1.0 / (np.diag(A_inv) * (1.0 + nugget))
    expected = sum(float(s * np.sum((J @ e) ** 2)) for J, e, s in zip(jacobians, E, share, strict=True))
    scale = max(1.0, sq / expected) if expected > 0 else 1.0
    corners = max(n_px // 2, 1)
    return PoseErrorField(T.copy(), E.copy(), l_t, l_r, nugget, float(np.sqrt(sq / corners)),
                          float(np.sqrt(zero / corners)), float(scale))


__all__ = ["PoseErrorField", "fit_pose_error_field", "kernel", "pose_distances"]
