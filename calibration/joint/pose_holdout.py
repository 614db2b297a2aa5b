"""Held-out views for the flange-pose joint estimate: how well a view the fit never saw is
predicted from its reported flange pose alone, against how well the fit expected::

    ho = held_out(data, "eye-in-hand", image_size, folds=10)
    ho.rms_px, ho.predicted_rms_px          # measured and predicted (2-D RMS over all corners)

Each fold fits on the other views (intrinsics from those views' corners when no camera is
given) and predicts the held-out views' corners through their poses, the pose error of a
held-out view at the fold's pose-error field there (zero without one; :mod:`.pose_field`);
the prediction's expected RMS is :meth:`.PoseResult.predicted_rms_px`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armcal.cell_config.errors import IdentificationError

from ..vision.camera_model import CameraModel
from .pose_model import PoseViews
from .pose_solve import PosePriors, solve_poses


@dataclass
class HeldOut:
    """Held-out errors of every view (V,), each fit leaving its fold out."""

    folds: int
    rms_px: float                      # 2-D RMS over every held-out corner
    predicted_rms_px: float            # what the fits expected, same pooling
    per_view_rms_px: np.ndarray        # (V,) nan where the fold's fit failed
    per_view_predicted_px: np.ndarray  # (V,)
    failed: list[tuple[int, str]]      # (view, reason) of folds whose fit failed


def fold_of_views(n_views: int, folds: int) -> np.ndarray:
    """(V,) fold index of each view: interleaved (view v in fold v mod K), so each fold spans
    the whole recording rather than one stretch of it."""
    return np.arange(n_views) % max(1, min(folds, n_views))


def held_out(data: PoseViews, setup: str, image_size: tuple[int, int], *, folds: int = 10,
             camera: CameraModel | None = None, priors: PosePriors | None = None,
             n_dist: int = 5, effects: str = "pixel", pose_field: bool = True) -> HeldOut:
    """K-fold held-out errors (``folds`` >= number of views is leave-one-view-out)."""
    V = data.n_views
    k = min(folds, V)
    fold = fold_of_views(V, k)
    b = data.bounds()
    err = np.full(V, np.nan)
    pred = np.full(V, np.nan)
    sq_all, var_all, failed = [], [], []
    for f in range(k):
        test = np.flatnonzero(fold == f)
        train = np.flatnonzero(fold != f)
        try:
            res = solve_poses(data.select(train), setup, image_size, camera=camera, priors=priors,
                              n_dist=n_dist, effects=effects, pose_field=pose_field)
        except IdentificationError as exc:
            failed += [(int(v), str(exc)) for v in test]
            continue
        for v in test:
            P, uv = data.points[b[v]:b[v + 1]], data.pixels[b[v]:b[v + 1]]
            sq = np.sum((res.predict(data.T_base_flange[v], P) - uv) ** 2, axis=1)
            p = res.predicted_rms_px(data.T_base_flange[v], P)
            err[v], pred[v] = np.sqrt(np.mean(sq)), p
            sq_all.append(sq)
            var_all.append(np.full(len(P), p * p))
    if not sq_all:
        raise IdentificationError("no held-out fold could be fitted: " + (failed[0][1] if failed else "?"))
    return HeldOut(k, float(np.sqrt(np.mean(np.concatenate(sq_all)))),
                   float(np.sqrt(np.mean(np.concatenate(var_all)))), err, pred, failed)
