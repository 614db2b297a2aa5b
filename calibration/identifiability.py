"""Which kinematic parameters a set of measurements can determine, before solving.

The stacked residual Jacobian is split into kinematic columns (the MDH parameters) and
nuisance columns (measurement-frame origin and rotation, always estimated). The nuisance
columns are projected out first, so a parameter that only moves the end point the way a frame
shift does (d1 against the frame origin, theta1 against an estimated rotation about Z) shows up
as undetermined instead of the frame. Columns are scaled to common units first: lengths in mm,
angles times a characteristic length ``length_scale_mm`` (the RMS distance of the end points
from the base origin), so a singular value is "mm of end-point motion per mm-equivalent".

Then:
- SVD of the scaled, projected columns: singular values, numerical rank (values above
  ``rank_tol`` times the largest), condition number of the determined part, and the null-space
  directions as named combinations (``0.707*d2 - 0.707*d3``).
- QR with column pivoting picks ``rank`` independent parameters (largest remaining influence
  first); the others are the ones held at nominal.

Synopsis::

    ana = analyse(J_kin, J_nuisance, names, scale)
    ana.free          # indices of parameters to identify
    ana.held          # names held at nominal
    ana.combinations  # undetermined combinations as text
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

RANK_TOL = 1e-8
"""Relative singular value below which a direction counts as structurally undetermined.

This separates exact (or numerically exact) degeneracy from weak determination; weak
directions are not cut here but regularised with a data-chosen strength in identification.
"""


@dataclass
class Identifiability:
    """Result of :func:`analyse` (singular values in mm per mm-equivalent parameter unit)."""

    names: list[str]
    singular_values: np.ndarray
    rank: int
    condition_number: float
    """sigma_max / sigma_min over the determined part (the ``rank`` largest values)."""
    condition_number_all: float
    """sigma_max / sigma_min over every parameter (inf when some is exactly undetermined)."""
    free: np.ndarray
    """Indices (into ``names``) of the parameters to identify, in pivot order."""
    held: list[str]
    combinations: list[str] = field(default_factory=list)
    """Undetermined directions, one text per null-space vector (scaled units)."""
    length_scale_mm: float = 1.0

    def to_dict(self) -> dict:
        return {
            "rank": int(self.rank),
            "parameters": len(self.names),
            "condition_number": float(self.condition_number),
            "condition_number_all": float(self.condition_number_all),
            "length_scale_mm": float(self.length_scale_mm),
            "singular_values": [float(s) for s in self.singular_values],
            "identified": [self.names[i] for i in sorted(self.free)],
            "held_at_nominal": list(self.held),
            "undetermined_combinations": list(self.combinations),
        }


def project_out(J: np.ndarray, J_nuisance: np.ndarray) -> np.ndarray:
    """Columns of J (m, P) with their component in the span of J_nuisance (m, K) removed."""
    if J_nuisance.shape[1] == 0:
        return J
    Q, _ = np.linalg.qr(J_nuisance)
    return J - Q @ (Q.T @ J)


def _combination_text(v: np.ndarray, names: list[str], min_weight: float = 0.05) -> str:
    """``+1.000*d3 -1.000*d2``: a direction (scaled units) the data cannot see."""
    v = v / np.max(np.abs(v)) * np.sign(v[np.argmax(np.abs(v))])
    order = np.argsort(-np.abs(v))
    terms = [f"{v[i]:+.3f}*{names[i]}" for i in order if abs(v[i]) >= min_weight]
    return " ".join(terms).lstrip("+")


def analyse(J_kin: np.ndarray, J_nuisance: np.ndarray, names: list[str], scale: np.ndarray,
            rank_tol: float = RANK_TOL, length_scale_mm: float = 1.0) -> Identifiability:
    """Identifiability of the kinematic parameters from stacked residual Jacobians.

    Args:
        J_kin: (m, P) derivatives of the residuals (mm) w.r.t. the parameters (mm or rad).
        J_nuisance: (m, K) derivatives w.r.t. the always-estimated nuisance parameters.
        names: P parameter names.
        scale: (P,) mm-equivalent per parameter unit (1 for lengths, L for angles).
        rank_tol: relative singular-value threshold for the numerical rank.
    """
    A = project_out(np.asarray(J_kin, float), np.asarray(J_nuisance, float)) / scale
    P = A.shape[1]
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.zeros(0)
    s_full = np.zeros(P)
    s_full[:len(s)] = s
    smax = s_full[0] if P else 0.0
    rank = int(np.sum(s_full > rank_tol * smax)) if smax > 0 else 0
    cond = float(smax / s_full[rank - 1]) if rank else float("inf")
    cond_all = float(smax / s_full[-1]) if P and s_full[-1] > 0 else float("inf")
    _, _, piv = scipy.linalg.qr(A, mode="economic", pivoting=True)
    free = np.array(piv[:rank], dtype=int)
    held = [names[i] for i in sorted(piv[rank:])]
    combos = []
    if rank < P:
        # Null-space basis with one held parameter per vector (coefficient 1, the other held
        # ones 0): each vector says what that held parameter is confounded with.
        _, _, Vt = np.linalg.svd(A, full_matrices=A.shape[0] < A.shape[1])
        N = Vt[rank:].T                                    # (P, P - rank)
        held_idx = np.array(sorted(piv[rank:]), dtype=int)
        try:
            N = N @ np.linalg.inv(N[held_idx])
        except np.linalg.LinAlgError:   # keep the SVD basis: the text is then in its terms, still correct
            pass
        for v in N.T:
            combos.append(_combination_text(v, names))
    return Identifiability(list(names), s_full, rank, cond, cond_all, free, held, combos,
                           length_scale_mm)
