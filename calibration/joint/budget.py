"""What limits the joint estimate: its predicted error with each error source removed in turn.

Synopsis::

    budget = error_budget(m, x, Hd, C, sigma_px, sigma_q, predicted)   # a plain dict
    budget["sources"]["print_scale"]["share_of_mean_square_error"]      # 0.99
    budget["dominant"]                                                   # "print_scale" or None
    budget["more_views"]["predicted_mean_mm"]                            # twice the views

The predicted error (:func:`.solve.predicted_error`) is the arm's parameter covariance
carried to the flange. Each source is removed from the information that covariance comes
from, and the prediction is made again:

- ``print_scale``: scale_x and scale_y known exactly (the covariance conditioned on them: the
  global information with their rows and columns dropped, then inverted);
- ``camera``: the intrinsics (fx, fy, cx, cy and the distortion) known exactly, likewise;
- ``corner_noise``: the corner noise sigma_px divided by ``NOISE_REMOVED`` (the pixel
  information times its square); the limit sigma_px -> 0 itself is singular (the per-view
  offsets then take up every view's pose); 1/1000 of the noise has reached it (the share
  moves by 4e-4 from 1/1000 to 1/10 000, tests/test_error_budget.py), and beyond 1/10 000 the
  information's elimination loses its digits;
- ``arm_scatter``: the per-view joint offsets' sigma_q -> 0 (the offsets pinned at zero: the
  views' information reaches the arm undiluted): what a more repeatable arm or approach gives.

The share of a source is ``1 - rms_removed^2 / rms^2`` of the prediction's RMS, as the
scale share always was; the shares need not add to one (the sources are not independent:
without corner noise, arm scatter alone limits, and the other way round).

``more_views`` is what more data like this buys: the pixels' information (the global part,
the per-view offsets marginalised, so the views' scatter is in it) times ``MORE_VIEWS``, the
priors unchanged -- twice the views, if the new views are like the old ones. Given the
information of a subset of the views (``more_views_raw``: the routine's sphere views), it is
that subset's information added once more instead: the sphere made twice, the other steps
once, which is what doubling ``routine.sphere.points`` gives.

``more_references`` (when the estimate has scale references) is what measuring the print
again buys: the references' information (their rows, the last ``references`` rows of the
priors) times ``MORE_REFERENCES``, the rest unchanged -- each reference's sigma divided by
sqrt(2), or as many further spans of the same sigma (the images fix the two scales' ratio,
so a span of either axis narrows the one common scale; docs/board.md).
"""

from __future__ import annotations

import numpy as np

from .model import JointModel

DOMINATES = 0.5
"""A source is named as the limit when its share of the predicted mean square error exceeds this."""
NOISE_REMOVED = 1000.0
"""The corner noise is divided by this for the ``corner_noise`` source (see the module docstring)."""
ARM_SCATTER_REMOVED = 1e-4
"""sigma_q is multiplied by this for the ``arm_scatter`` source (the offsets are then held to
1e-4 of their spread: their elimination removes a 1e-8 share of the information)."""
MORE_VIEWS = 2.0
"""The data information is multiplied by this for ``more_views`` (twice the sphere points)."""
MORE_REFERENCES = 2.0
"""The scale references' information is multiplied by this for ``more_references``."""

SOURCES = ("print_scale", "camera", "corner_noise", "arm_scatter")
WHAT = {"print_scale": "the print's scale_x and scale_y known exactly",
        "camera": "the camera intrinsics (focal lengths, principal point, distortion) known exactly",
        "corner_noise": f"the corner noise divided by {NOISE_REMOVED:g}",
        "arm_scatter": "the per-view joint offsets (repeatability, backlash) at zero"}


BUDGET_SAMPLES = 500
"""Draws of each "source removed" prediction: its mean to about 2 % (the reference prediction
takes 2000), a quarter of the time, for a figure the summary rounds to two digits."""


def _conditioned(S: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(n, n) covariance of the global unknowns given those at ``known`` (indices) exactly:
    the information ``S`` (n, n) without their rows and columns, inverted, zeros at theirs."""
    from .solve import _inverse

    n = len(S)
    keep = np.setdiff1d(np.arange(n), known)
    cov = np.zeros((n, n))
    cov[np.ix_(keep, keep)] = _inverse(S[np.ix_(keep, keep)])
    return cov


def _global_information(m: JointModel, Hd_raw: np.ndarray, C: np.ndarray, sigma_px: float,
                        sigma_q: float) -> np.ndarray:
    """(n, n) information about the global unknowns: pixels (``Hd_raw`` = J^T J of the
    inliers, unscaled) whitened by sigma_px, the per-view offsets (prior sigma_q)
    marginalised, plus the priors C^T C."""
    from .solve import _reduce_views

    H = Hd_raw / sigma_px**2
    H[:m.n, :m.n] += C.T @ C
    if m.n_total == m.n:                       # no per-view offsets in this model
        return H
    return _reduce_views(m, H, sigma_q)[0]


def error_budget(m: JointModel, x: np.ndarray, Hd_raw: np.ndarray, C: np.ndarray, sigma_px: float,
                 sigma_q: float, predicted: dict, q_eval: np.ndarray | None = None,
                 references: int = 0, more_views_raw: np.ndarray | None = None,
                 more_views_what: str | None = None) -> dict:
    """The predicted error with each source removed, each source's share, the dominant one
    (share over ``DOMINATES``, else None) and what ``MORE_VIEWS`` times the data would give.

    m, x: the joint model and its solution (global and per-view parts). Hd_raw: (n_total,
    n_total) J^T J of the inlier pixels. C: (K, n) priors. sigma_px (px), sigma_q (rad): the
    estimated corner and per-view joint noise. predicted: :func:`.solve.predicted_error` of
    the full covariance (the reference); q_eval: (K, 6) joints as read (rad) it was evaluated
    at (None: the fitted views'). references: how many of C's last rows are the scale
    references' rows (:func:`.solve._with_reference_rows` puts them there; the caller must say
    how many: with 0, ``more_references`` is None even if C holds some). more_views_raw:
    (n_total, n_total) J^T J of the inlier pixels of the views ``more_views`` repeats (None:
    every view, the data times ``MORE_VIEWS``); more_views_what: what they are, for the entry's
    ``what``. Lengths in mm. The
    removals take fewer draws than the reference (:data:`BUDGET_SAMPLES`), so a source with a
    small share can show a removed mean a little above the reference's; the shares come from
    the analytic RMS and are exact.
    """
    from .solve import _inverse, predicted_error

    total = float(predicted["rms_mm"]) ** 2
    S = _global_information(m, Hd_raw, C, sigma_px, sigma_q)
    idx = np.arange(m.n)
    covs = {"print_scale": _conditioned(S, idx[m.s_geom][:2]),
            "camera": _conditioned(S, idx[m.s_intr]),
            "corner_noise": _inverse(_global_information(m, Hd_raw, C, sigma_px / NOISE_REMOVED, sigma_q))}
    if m.n_total > m.n:
        covs["arm_scatter"] = _inverse(_global_information(m, Hd_raw, C, sigma_px,
                                                           sigma_q * ARM_SCATTER_REMOVED))
    sources: dict[str, dict] = {}
    for name in SOURCES:
        if name not in covs:
            sources[name] = {"predicted_mean_mm_if_removed": float(predicted["mean_mm"]),
                             "predicted_rms_mm_if_removed": float(predicted["rms_mm"]),
                             "share_of_mean_square_error": 0.0,
                             "what": WHAT[name] + " (not modelled in this estimate)"}
            continue
        removed = predicted_error(m, x, covs[name], samples=BUDGET_SAMPLES, q_eval=q_eval)
        share = 0.0 if total <= 0 else max(0.0, 1.0 - removed["rms_mm"] ** 2 / total)
        sources[name] = {"predicted_mean_mm_if_removed": float(removed["mean_mm"]),
                         "predicted_rms_mm_if_removed": float(removed["rms_mm"]),
                         "share_of_mean_square_error": float(share), "what": WHAT[name]}
    prior = C.T @ C
    if more_views_raw is None:
        S_more = MORE_VIEWS * (S - prior) + prior
        more_what = (f"{MORE_VIEWS:g} times the data information (the per-view offsets marginalised), "
                     f"priors unchanged: {MORE_VIEWS:g}x the views, like these")
    else:
        S_more = S + _global_information(m, more_views_raw, np.zeros((0, m.n)), sigma_px, sigma_q)
        more_what = (f"the information of {more_views_what or 'a subset of the views'} added once more (the "
                     "per-view offsets marginalised): those views made twice, like these, the rest once")
    more = predicted_error(m, x, _inverse(S_more), samples=BUDGET_SAMPLES, q_eval=q_eval)
    more_refs = None
    if references:
        R = C[len(C) - references:]
        again = predicted_error(m, x, _inverse(S + (MORE_REFERENCES - 1.0) * (R.T @ R)), samples=BUDGET_SAMPLES,
                                q_eval=q_eval)
        more_refs = {"factor": MORE_REFERENCES, "predicted_mean_mm": float(again["mean_mm"]),
                     "predicted_rms_mm": float(again["rms_mm"]),
                     "what": f"the {references} scale references' information times {MORE_REFERENCES:g}: each "
                             f"one's sigma divided by {np.sqrt(MORE_REFERENCES):.3g}, or as many further spans of "
                             "the same sigma"}
    ranked = sorted(SOURCES, key=lambda s: -float(sources[s]["share_of_mean_square_error"]))
    return {"predicted_mean_mm": float(predicted["mean_mm"]), "predicted_rms_mm": float(predicted["rms_mm"]),
            "sources": sources, "ranked": ranked, "dominant": dominant_source(sources),
            "more_views": {"factor": MORE_VIEWS if more_views_raw is None else None,
                           "predicted_mean_mm": float(more["mean_mm"]),
                           "predicted_rms_mm": float(more["rms_mm"]), "what": more_what},
            "more_references": more_refs,
            "what": "the predicted mean flange error with each source removed in turn; share = "
                    "1 - rms_removed^2 / rms^2 (the shares need not add to one)"}


def scale_budget(budget: dict) -> dict:
    """The print-scale part of :func:`error_budget` in the older ``scale_budget`` form."""
    s = budget["sources"]["print_scale"]
    return {"predicted_mean_mm_if_scale_known": s["predicted_mean_mm_if_removed"],
            "predicted_rms_mm_if_scale_known": s["predicted_rms_mm_if_removed"],
            "share_of_mean_square_error": s["share_of_mean_square_error"]}


SPECIFIC = ("print_scale", "camera")
"""Sources that are one group of unknowns. The corner noise's share holds theirs too (without
noise the pixels would fix the camera and the print's shape), so one of these over
``DOMINATES`` is named before the noise: it is the more specific cause and the one to act on."""


def dominant_source(sources: dict) -> str | None:
    """The source named as the limit: the specific source (``SPECIFIC``) with the largest share
    over ``DOMINATES``, else the corner noise or the arm scatter, whichever is larger and over
    it, else None (no single source dominates)."""
    for group in (SPECIFIC, tuple(s for s in SOURCES if s not in SPECIFIC)):
        top = max(group, key=lambda s: sources[s]["share_of_mean_square_error"])
        if sources[top]["share_of_mean_square_error"] > DOMINATES:
            return top
    return None
