"""The TRUE error of a calibrated arm model against a known (simulated) arm.

An accuracy figure on simulated data is the error against the simulated arm on poses the fit
did not use, after removing what no calibration can know: where the base frame is. The base
frame of an identified model is a gauge (any rigid motion of it, paired with the opposite
motion of the measurement frame, fits the data equally), so model and truth are compared
after the best rigid alignment of the model's points onto the true ones::

    rng = np.random.default_rng(1)
    q = sample_joint_box(q_fit, rng, 200, scale=2.0, limits=robot.limits)   # (200, 6) rad
    _, p_true = fk(true_params, q_true_of(q))          # where the flange really is
    _, p_model = fk(corrected.params, q_reported)      # where the model says it is
    score = truth_score(p_model, p_true)               # {"mean_mm": ..., "rotation_deg": ...}

The alignment is fitted on the very points it scores (the most favourable gauge), so a model
with a pure base offset scores zero, and anything else (wrong lengths, angles, compliance not
modelled) shows.
"""

from __future__ import annotations

import numpy as np

from .poses import so3_exp


def rigid_alignment(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) minimising sum |R P_i + t - Q_i|^2 over proper rotations (Kabsch).

    P, Q: (N, 3) corresponding points, N >= 3 not all on one line for a unique rotation.
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError(f"rigid_alignment needs two (N, 3) arrays with N >= 3, got {P.shape} and {Q.shape}")
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    H = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, qc - R @ pc


def error_stats(errors: np.ndarray) -> dict:
    """{"mean_mm", "rms_mm", "p95_mm", "max_mm", "n"} of per-point errors (mm)."""
    e = np.asarray(errors, dtype=float)
    return {"mean_mm": float(e.mean()), "rms_mm": float(np.sqrt(np.mean(e * e))),
            "p95_mm": float(np.percentile(e, 95)), "max_mm": float(e.max()), "n": int(e.size)}


def truth_score(p_model: np.ndarray, p_true: np.ndarray) -> dict:
    """Position error of a model against the truth after the best rigid alignment.

    p_model, p_true: (N, 3) mm, the model's and the true positions of the same point for the
    same N configurations. Returns :func:`error_stats` of |R p_model + t - p_true| plus the
    alignment taken out ("rotation_deg": its angle, "translation_mm": |t| — the gauge, not an
    error).
    """
    R, t = rigid_alignment(p_model, p_true)
    e = np.linalg.norm(np.asarray(p_model) @ R.T + t - np.asarray(p_true), axis=1)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
    return {**error_stats(e), "rotation_deg": angle, "translation_mm": float(np.linalg.norm(t))}


def sample_joint_box(q_region: np.ndarray, rng: np.random.Generator, n: int, *, scale: float = 1.0,
                     limits: np.ndarray | None = None) -> np.ndarray:
    """(n, J) configurations drawn uniformly from the joint-space box of ``q_region``.

    q_region: (M, J) configurations (rad) spanning a region (e.g. the fitted poses); the box
    is their per-joint [min, max]. scale: the box's size about its centre (2.0: twice as wide
    in every joint). limits: (J, 2) joint limits the box is clipped to.
    """
    q = np.atleast_2d(np.asarray(q_region, dtype=float))
    lo, hi = q.min(axis=0), q.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * float(scale)
    lo, hi = mid - half, mid + half
    if limits is not None:
        lim = np.asarray(limits, dtype=float)
        lo, hi = np.maximum(lo, lim[:, 0]), np.minimum(hi, lim[:, 1])
    return lo + rng.uniform(size=(int(n), q.shape[1])) * (hi - lo)


def truth_score_any_flange_point(p_model: np.ndarray, R_model: np.ndarray, p_true: np.ndarray) -> dict:
    """As :func:`truth_score`, with the point on the flange free as well as the base frame.

    The fixed part of the last link (d6, a6, alpha6 and the theta6 offset) and the camera
    mount form one rigid transform that no camera and joint data can split, so a calibration
    from the camera leaves the flange origin where the nominal last link puts it. This score
    fits, besides the base alignment (R, t), a point o fixed in the model's flange frame:
    error_i = |R (p_model_i + R_model_i o) + t - p_true_i|, so it measures the arm up to that
    flange-side gauge (what a tool-centre-point calibration fixes on a real cell).
    Adds "flange_point_mm": o (3,). R_model: (N, 3, 3) the model's flange rotations.
    """
    from scipy.optimize import least_squares

    P = np.asarray(p_model, dtype=float)
    Rm = np.asarray(R_model, dtype=float)
    Q = np.asarray(p_true, dtype=float)
    R0, t0 = rigid_alignment(P, Q)

    def residual(x):
        R = so3_exp(x[:3]) @ R0
        pts = P + np.einsum("nij,j->ni", Rm, x[6:9])
        return (pts @ R.T + t0 + x[3:6] - Q).ravel()

    sol = least_squares(residual, np.zeros(9), method="lm", x_scale=np.r_[np.full(3, 1e-3), np.ones(6)])
    e = np.linalg.norm(sol.fun.reshape(-1, 3), axis=1)
    return {**error_stats(e), "flange_point_mm": sol.x[6:9].tolist()}
