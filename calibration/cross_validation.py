"""K-fold and leave-one-out cross-validation of an identification.

Every fold is a full :func:`~armcal.calibration.identification.identify` on the other rows
(same settings, so ``auto`` frame choice and prior widening are re-decided per fold); its
held-out rows are scored by the fold's own model and measurement frame, and the nominal model
by a frame fitted on the same fitted rows (the fair "before"). Each row is held out exactly
once, so the statistics cover every row.

Synopsis::

    cv = cross_validate(robot, q, m, folds="loo")            # or folds=5, seed=0
    cv["after"]["mean"], cv["before"]["mean"]                # mm, over every row
    cv["per_point_after_mm"]                                 # (N,) list
"""

from __future__ import annotations

import numpy as np

from armcal.cell_config.errors import InputDataError

from . import tool_kinematics as tk
from .identification import error_stats, identify
from .identify_settings import IdentifySettings


def make_folds(n: int, folds: int | str, seed: int = 0) -> list[np.ndarray]:
    """Row indices held out per fold: ``"loo"`` (one row each) or K shuffled near-equal parts."""
    if folds == "loo":
        return [np.array([k]) for k in range(n)]
    k = int(folds)
    if not 2 <= k <= n:
        raise InputDataError(f"cross-validation folds must be 'loo' or 2..{n} (the rows), "
                             f"got {folds!r}")
    order = np.random.default_rng(seed).permutation(n)
    return [np.sort(part) for part in np.array_split(order, k)]


def cross_validate(robot, q: np.ndarray, m: np.ndarray, folds: int | str = "loo", seed: int = 0,
                   centre: int = 0, R_meas_tool: np.ndarray | None = None,
                   settings: IdentifySettings | None = None, R_meas_base: np.ndarray | None = None) -> dict:
    """Held-out position errors of ``identify`` over folds (see the module docstring).

    Args:
        q (N, n) rad, m (N, 3) mm, R_meas_tool (N, 3, 3) or None: as for ``identify``.
        folds: ``"loo"`` or K. seed: the K-fold shuffle.
        settings, R_meas_base: passed to ``identify`` (its hold-out fraction is not used: the
            folds are the held-out rows).

    Returns:
        {"folds", "after", "before" (error_stats, mm), "per_point_after_mm",
        "per_point_before_mm", "frame_rotation" (count per choice), "widened_folds"}.
    """
    q, m = np.asarray(q, float), np.asarray(m, float)
    n = len(q)
    parts = make_folds(n, folds, seed)
    after, before = np.full(n, np.nan), np.full(n, np.nan)
    frames: dict[str, int] = {}
    widened = 0
    for hold in parts:
        rest = np.setdiff1d(np.arange(n), hold)
        c = centre if centre not in hold else int(rest[0])
        res = identify(robot, q, m, settings, centre=c, holdout_index=hold, R_meas_tool=R_meas_tool,
                       R_meas_base=R_meas_base)
        after[hold] = np.linalg.norm(res.predict_measurements(q[hold]) - m[hold], axis=1)
        assert res.nominal_frame is not None
        R0, t0 = res.nominal_frame
        p0 = tk.forward(res.nominal, tk.nominal_vector(res.nominal), q[hold])[1]
        before[hold] = np.linalg.norm(p0 @ R0.T + t0 - m[hold], axis=1)
        frames[res.solver["frame_rotation"]] = frames.get(res.solver["frame_rotation"], 0) + 1
        widened += bool(res.regularisation.get("widened"))
    return {"folds": "loo" if folds == "loo" else int(folds), "seed": int(seed),
            "after": error_stats(after), "before": error_stats(before),
            "per_point_after_mm": after.tolist(), "per_point_before_mm": before.tolist(),
            "frame_rotation": frames, "widened_folds": int(widened)}

