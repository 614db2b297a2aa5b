"""Is the camera set up well enough for a calibration run? The numbers of one frame.

Synopsis::

    from armcal.calibration.vision.setup_check import check_frame, Thresholds
    c = check_frame(gray, layout, camera_model)        # gray: (h, w) uint8
    c.ready, c.problems                                # bool, list[str] (empty when ready)
    c.edge_width_px                                    # median 10-90 % edge width at the corners
    c.clipped_fraction, c.black_level, c.white_level   # exposure
    c.corners_detected, c.corners_decoded
    c.board_area_mm2, c.view_fraction, c.distance_mm   # decoded board area, distance to it
    c.rms_px, c.corner_noise_px, c.model_fits          # the camera model against the corners
    c.status_line(), c.to_dict()

What each figure is (docs/camera-check.md has the thresholds and their reasons):

- **Sharpness** (:func:`edge_widths`): across every grid edge between two decoded corners,
  at 0.3 and 0.7 of the way along it, the image is sampled (bilinear, 0.25 px steps) on a
  line perpendicular to the edge, 0.24 of the square to each side (at most 12 px) -- clear
  of the half-disc marks and of the corner's other edges. The profile is normalised between
  its two plateaus and the 10-90 % rise distance read off by counting samples (robust to
  noise; the sample grid falls at random sub-pixel offsets, so the median over hundreds of
  edges resolves well below the 0.25 px step). For a Gaussian blur of sigma px it is
  about sqrt((2.56 sigma)^2 + 0.8^2) px (the 0.8 px is the pixel's own box and the
  interpolation): the number a person turns the focus ring to minimise. It saturates when
  the profile is too short for the blur: at squares under about 4 edge widths.
- **Exposure**: the plateaus give the black and white levels of the squares (medians over
  edges); the clipped fraction is the share of pixels at 0 or 255 inside the decoded board
  (convex hull of its corners), and over the whole image.
- **Board**: corners detected (grid) and decoded (with ids); decoded board area (convex
  hull of the decoded corners' board points, mm^2) and the share of the image it covers;
  distance from the camera centre along the optical axis to the board plane (mm).
- **Model fit**: PnP of all decoded corners with the camera model gives the reprojection
  RMS (vector RMS, px). The corner noise is measured without the model
  (:func:`corner_noise_px`: local cubic fits of 4 x 4 blocks of corners). A model that fits
  reprojects within a small factor of that noise; a wrong one (focal length, distortion,
  principal point) does not.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from .detect import Detection
from .grid_board import detect_grid


@dataclass(frozen=True)
class Thresholds:
    """When a frame is good enough for a run (docs/camera-check.md explains each)."""

    max_edge_width_px: float = 4.0        # median 10-90 % edge width (blur sigma about 1.4 px)
    max_clipped_fraction: float = 0.01    # pixels at 0 or 255 inside the board
    max_white_level: float = 250.0        # white squares must stay below saturation
    min_contrast: float = 40.0            # white minus black level, grey levels
    min_corners_decoded: int = 100
    max_rms_ratio: float = 3.0            # reprojection RMS / corner noise ...
    rms_floor_px: float = 0.05            # ... unless the RMS is below this anyway
    max_model_rms_px: float = 5.0         # beyond this the model is not refined but refused
    print_explains: float = 0.25          # "the print too": print-fitted / flat mean square below this ...
    max_print_bow_mm: float = 1.0         # ... with bows and twist within this ...
    max_print_scale: float = 0.01         # ... and scales within this


@dataclass
class EdgeSamples:
    """Edge profiles measured across the grid edges.

    xy: (E, 2) px where each profile crosses its edge. width_px: (E,) 10-90 % width.
    dark, bright: (E,) plateau levels (grey). valid: (E,) bool, a usable profile.
    """

    xy: np.ndarray
    width_px: np.ndarray
    dark: np.ndarray
    bright: np.ndarray
    valid: np.ndarray


_PROFILE_STEP = 0.25      # px between profile samples
_PROFILE_MAX_HALF = 12.0  # px


def grid_neighbours(ids: np.ndarray) -> np.ndarray:
    """(P, 2) index pairs of decoded corners that are grid neighbours (ids differ by one
    along a row or a column). ``ids`` (N, 2) int corner ids (i, j)."""
    ids = np.asarray(ids, int)
    if not len(ids):
        return np.zeros((0, 2), int)
    lo = ids.min(0)
    shape = ids.max(0) - lo + 2
    at = np.full(shape, -1, int)
    at[ids[:, 0] - lo[0], ids[:, 1] - lo[1]] = np.arange(len(ids))
    pairs = []
    for di, dj in ((0, 1), (1, 0)):
        nb = at[ids[:, 0] - lo[0] + di, ids[:, 1] - lo[1] + dj]
        have = nb >= 0
        pairs.append(np.stack([np.flatnonzero(have), nb[have]], 1))
    return np.concatenate(pairs)


def edge_widths(gray: np.ndarray, ids: np.ndarray, pixels: np.ndarray, max_edges: int = 500) -> EdgeSamples:
    """Sharpness and square levels from profiles across the grid edges (module docstring).

    gray: (h, w) uint8. ids: (N, 2) decoded corner ids; pixels: (N, 2) their image points.
    max_edges: at most this many grid edges are measured (evenly spread over the list, two
    profiles each), which bounds the time per frame.
    """
    pairs = grid_neighbours(ids)
    if len(pairs) > max_edges:
        pairs = pairs[np.linspace(0, len(pairs) - 1, max_edges).astype(int)]
    empty = np.zeros(0)
    if not len(pairs):
        return EdgeSamples(np.zeros((0, 2)), empty, empty, empty, np.zeros(0, bool))
    c, n = pixels[pairs[:, 0]], pixels[pairs[:, 1]]
    d = n - c
    side = np.linalg.norm(d, axis=1)
    t_hat = d / side[:, None]
    normal = np.stack([-t_hat[:, 1], t_hat[:, 0]], 1)
    centres = np.concatenate([c + 0.3 * d, c + 0.7 * d])                      # (E, 2)
    normal = np.concatenate([normal, normal])
    half = np.minimum(0.24 * np.concatenate([side, side]), _PROFILE_MAX_HALF)  # (E,)
    m = int(np.ceil(_PROFILE_MAX_HALF / _PROFILE_STEP))
    k = np.arange(-m, m + 1) * _PROFILE_STEP                                  # (M,)
    # every profile has M samples; a shorter one repeats its end samples (clipped offsets)
    u = np.clip(k[None, :], -half[:, None], half[:, None])                    # (E, M)
    pts = (centres[:, None, :] + u[..., None] * normal[:, None, :]).astype(np.float32)
    prof = cv2.remap(gray, pts, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    n_in = np.floor(half / _PROFILE_STEP).astype(int)                         # samples each side
    rows = np.arange(len(prof))[:, None]
    lo_end = prof[rows, m - n_in[:, None] + np.arange(3)].mean(1)   # the 3 outermost real samples
    hi_end = prof[rows, m + n_in[:, None] - np.arange(3)].mean(1)
    flip = hi_end < lo_end
    prof[flip] = prof[flip, ::-1]
    dark, bright = np.minimum(lo_end, hi_end), np.maximum(lo_end, hi_end)
    contrast = bright - dark
    g = (prof - dark[:, None]) / np.maximum(contrast, 1e-9)[:, None]
    inside = np.abs(k)[None, :] <= n_in[:, None] * _PROFILE_STEP + 1e-9        # the real samples
    below10 = ((g < 0.1) & inside).sum(1)
    below90 = ((g < 0.9) & inside).sum(1)
    width = (below90 - below10) * _PROFILE_STEP
    inner = np.all((c > 1) & (c < np.array(gray.shape[::-1]) - 2), axis=1)
    inner = np.concatenate([inner, inner])
    valid = (contrast > 15.0) & (n_in >= 4) & inner
    return EdgeSamples(centres, width, dark, bright, valid)


def corner_noise_px(ids: np.ndarray, pixels: np.ndarray, block: int = 4) -> tuple[float, int]:
    """The decoded corners' own scatter (vector RMS, px), without any camera model, and how
    many blocks it was measured on (NaN, 0 when no block is complete).

    Every ``block`` x ``block`` set of decoded corners (stride 2 in ids) is fitted by a cubic
    polynomial of its ids, separately in u and v (10 terms: perspective and the lens'
    distortion are that smooth over three squares, to well under the noise on the renders);
    the median over blocks of the residual RMS per point, for the freedom left
    (``block``^2 - 10 points per coordinate), is the figure. The median keeps the few blocks
    where the view bends faster (the image corners of a wide lens) from inflating it.
    """
    ids = np.asarray(ids, int)
    if len(ids) < block * block:
        return float("nan"), 0
    lo = ids.min(0)
    shape = ids.max(0) - lo + 1
    if shape[0] < block or shape[1] < block:
        return float("nan"), 0
    at = np.full(shape, -1, int)
    at[ids[:, 0] - lo[0], ids[:, 1] - lo[1]] = np.arange(len(ids))
    win = np.lib.stride_tricks.sliding_window_view(at, (block, block))[::2, ::2].reshape(-1, block * block)
    win = win[(win >= 0).all(1)]
    if not len(win):
        return float("nan"), 0
    a, b = np.meshgrid(np.arange(block, dtype=float), np.arange(block, dtype=float), indexing="ij")
    x, y = b.ravel() - (block - 1) / 2, a.ravel() - (block - 1) / 2
    A = np.stack([x ** i * y ** j for i in range(4) for j in range(4 - i)], 1)     # (P, 10)
    uv = pixels[win]                                                               # (B, P, 2)
    residual_maker = np.eye(len(A)) - A @ np.linalg.pinv(A)                    # (P, P)
    r = residual_maker @ uv                                                        # (B, P, 2)
    dof = A.shape[0] - A.shape[1]
    per_block = np.sqrt((r ** 2).sum((1, 2)) / dof)
    return float(np.median(per_block)), int(len(win))


@dataclass
class FrameCheck:
    """The setup numbers of one frame (see the module docstring); ``problems`` lists what
    is not good enough for a run, empty when ``ready``."""

    image_size: tuple[int, int]
    corners_detected: int
    corners_decoded: int
    detection_reason: str
    edge_width_px: float = float("nan")
    edge_width_p90_px: float = float("nan")
    edges_measured: int = 0
    black_level: float = float("nan")
    white_level: float = float("nan")
    clipped_fraction: float = float("nan")
    clipped_fraction_image: float = float("nan")
    board_area_mm2: float = 0.0
    view_fraction: float = 0.0
    distance_mm: float = float("nan")
    rms_px: float = float("nan")
    corner_noise_px: float = float("nan")
    model_fits: bool | None = None
    rms_print_px: float = float("nan")
    print_off: bool | None = None
    print_fit: dict[str, Any] | None = None
    print_summary: str = ""
    window: tuple[int, int] | None = None
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        return not self.problems

    @property
    def contrast(self) -> float:
        return self.white_level - self.black_level

    @property
    def rms_ratio(self) -> float:
        return self.rms_px / self.corner_noise_px if self.corner_noise_px > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (NaN as None), for the session event and reports."""
        out = asdict(self)
        out["ready"] = self.ready
        for key, value in out.items():
            if isinstance(value, float) and not np.isfinite(value):
                out[key] = None
        out["image_size"] = list(self.image_size)
        out["window"] = None if self.window is None else list(self.window)
        return out

    def status_line(self) -> str:
        """One line for ``--watch``: the figures a person adjusts focus and exposure by."""
        def f(v, fmt):
            return "-" if v is None or not np.isfinite(v) else format(v, fmt)

        fit = {None: "no model", True: "fits", False: "MISFIT"}[self.model_fits]
        if self.print_off:
            fit += ", print not flat or to scale"
        line = (f"edge {f(self.edge_width_px, '.2f')} px | black {f(self.black_level, '.0f')} "
                f"white {f(self.white_level, '.0f')} clipped {f(100 * self.clipped_fraction, '.2f')} % | "
                f"corners {self.corners_detected} decoded {self.corners_decoded} | "
                f"board {self.board_area_mm2 / 100:.0f} cm2 at {f(self.distance_mm, '.0f')} mm | "
                f"rms {f(self.rms_px, '.3f')} px vs noise {f(self.corner_noise_px, '.3f')} ({fit})")
        return line + (" | READY" if self.ready else " | NOT READY: " + "; ".join(self.problems))


def _hull_area(points: np.ndarray) -> float:
    if len(points) < 3:
        return 0.0
    hull = cv2.convexHull(points.astype(np.float32))
    return float(cv2.contourArea(hull))


def check_frame(gray: np.ndarray, layout, camera_model=None, thresholds: Thresholds | None = None, *,
                detection: Detection | None = None,
                scale_prior: tuple[tuple[float, float], tuple[float, float]] | None = None,
                ) -> tuple[FrameCheck, dict[str, Any]]:
    """All setup numbers of one frame, and the verdict.

    gray: (h, w) uint8. layout: the BoardLayout. camera_model: the cell's CameraModel, or
    None (no model yet: the fit is not checked). detection: reuse one of this image.
    scale_prior: ((scale_x, scale_y), (sigma_x, sigma_y)) of the print from the cell's
    measurement (:func:`print_scale_prior`), for the print's fit when the model misfits.
    Returns (FrameCheck, extras): extras holds the per-corner and per-edge arrays the
    annotated picture draws (``detection``, ``edges``, ``residuals_px``, ``pose``).
    """
    from .pose import centre_window, solve_pose

    th = thresholds or Thresholds()
    h, w = gray.shape
    det = detection if detection is not None else detect_grid(gray, layout)
    check = FrameCheck((w, h), int(det.diagnostics.get("grid_corners", 0)), len(det.ids), det.reason)
    lit = cv2.inRange(gray, 1, 254)                                   # 255 where not clipped
    check.clipped_fraction_image = 1.0 - cv2.countNonZero(lit) / float(w * h)
    extras: dict[str, Any] = {"detection": det, "edges": None, "residuals_px": None, "pose": None}
    # a board with fewer corners than the threshold (a chessboard) must show every one
    if not det.ok or len(det.ids) < min(th.min_corners_decoded, layout.n_inner_corners):
        why = det.reason if not det.ok else f"only {len(det.ids)} corners decoded"
        check.problems.append(f"board not decoded ({why}): bring the board into view")
        return check, extras
    ids, px = det.ids, det.pixels
    edges = edge_widths(gray, ids, px)
    extras["edges"] = edges
    ok = edges.valid
    check.edges_measured = int(ok.sum())
    if ok.any():
        wd = np.sort(edges.width_px[ok])
        # the interquartile mean: robust like the median, but not stuck on the 0.25 px steps
        check.edge_width_px = float(wd[len(wd) // 4:max(len(wd) // 4 + 1, 3 * len(wd) // 4)].mean())
        check.edge_width_p90_px = float(np.percentile(edges.width_px[ok], 90))
        check.black_level = float(np.median(edges.dark[ok]))
        check.white_level = float(np.median(edges.bright[ok]))
    mask = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(px).astype(np.int32)), 255)
    n_in = cv2.countNonZero(mask)
    check.clipped_fraction = 1.0 - cv2.countNonZero(cv2.bitwise_and(lit, mask)) / n_in if n_in else float("nan")
    s = float(layout.square_mm)
    check.board_area_mm2 = _hull_area(np.c_[ids[:, 1] * s, ids[:, 0] * s])
    check.view_fraction = _hull_area(px) / float(w * h)
    check.corner_noise_px = corner_noise_px(ids, px)[0]
    if camera_model is not None:
        K, D = camera_model.camera_matrix, camera_model.dist_coeffs
        check.window = centre_window(ids, px, layout, (float(K[0, 2]), float(K[1, 2])))
        obj = np.c_[ids[:, 1] * s, ids[:, 0] * s, np.zeros(len(ids))]
        sol = solve_pose(obj, px, K, D, min_ambiguity_ratio=1.0)
        if np.all(np.isfinite(sol.T_board_cam)):
            T = sol.T_board_cam
            extras["pose"], extras["residuals_px"] = T, sol.residuals_px
            check.rms_px = float(sol.rms_px)
            axis = T[:3, 2]
            check.distance_mm = float(-T[2, 3] / axis[2]) if abs(axis[2]) > 1e-6 else float(abs(T[2, 3]))
            limit = max(th.rms_floor_px, th.max_rms_ratio * check.corner_noise_px) \
                if np.isfinite(check.corner_noise_px) else th.rms_floor_px
            check.model_fits = bool(check.rms_px <= limit)
            if not check.model_fits and check.rms_px <= th.max_model_rms_px:
                _print_or_lens(check, th, limit, layout, camera_model, ids, px, T, scale_prior)
        else:
            check.model_fits = False
    _verdict(check, th)
    return check, extras


def print_scale_prior(layout, measured_mm, sigma_mm) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The print's scale prior ((scale_x, scale_y), (sigma_x, sigma_y)) from a measurement of
    the squares area (W, H) mm with the rule's sigma mm (routine.joint.board_measured_mm);
    None without one."""
    if measured_mm is None:
        return None
    w, h = layout.size_mm
    return ((float(measured_mm[0]) / w - 1.0, float(measured_mm[1]) / h - 1.0),
            (float(sigma_mm) / w, float(sigma_mm) / h))


def _print_or_lens(c: FrameCheck, th: Thresholds, limit: float, layout, camera_model, ids, px, T,
                   scale_prior) -> None:
    """The model misfits the flat exact print: fit the print's scales, bows and twist with the
    pose (calibration/vision/print_fit.py). If that fits, the lens model is fine and the print
    is not (a warning); if not, the model is wrong, and the print too when the print terms took
    most of the misfit and look like a print (docs/camera-check.md, "The print or the lens")."""
    from .print_fit import fit_print

    s = float(layout.square_mm)
    xy = np.c_[ids[:, 1] * s, ids[:, 0] * s]
    fit = fit_print([(xy, px, T)], camera_model, layout.size_mm, corner_noise_px=c.corner_noise_px
                    if np.isfinite(c.corner_noise_px) else th.rms_floor_px, scale_prior=scale_prior)
    c.rms_print_px = fit.rms_print_px
    c.print_fit = fit.to_dict()
    looks_like_print = fit.plausible(th.max_print_bow_mm, th.max_print_scale)
    what = fit.describe(scale_measured=scale_prior is not None)
    c.print_summary = what
    if fit.rms_print_px <= limit and looks_like_print:
        c.model_fits, c.print_off = True, True
        c.warnings.append(f"the print is not flat or not to scale ({what}): measure it (docs/board.md), the "
                          f"lens model is fine (reprojection RMS {c.rms_px:.3f} px on the flat layout, "
                          f"{fit.rms_print_px:.3f} px with the print's shape fitted, corner noise "
                          f"{c.corner_noise_px:.3f} px)")
    else:
        c.print_off = bool(looks_like_print and fit.rms_print_px ** 2 < th.print_explains * c.rms_px ** 2)


def _verdict(c: FrameCheck, th: Thresholds) -> None:
    if not np.isfinite(c.edge_width_px):
        c.problems.append("sharpness not measurable (no clean edge profile between decoded corners)")
    elif c.edge_width_px > th.max_edge_width_px:
        c.problems.append(f"blurred: edge width {c.edge_width_px:.2f} px > {th.max_edge_width_px:g} px: "
                          "focus the lens")
    if c.clipped_fraction > th.max_clipped_fraction or c.white_level >= th.max_white_level:
        c.problems.append(f"clipped: {100 * c.clipped_fraction:.1f} % of the board's pixels at 0 or 255, "
                          f"white level {c.white_level:.0f}: reduce exposure or gain")
    elif c.contrast < th.min_contrast:
        c.problems.append(f"too little contrast: white - black = {c.contrast:.0f} grey levels < "
                          f"{th.min_contrast:g}: more light or exposure")
    if c.model_fits is False and not c.rms_px <= th.max_model_rms_px:
        c.problems.append(f"camera model far off: reprojection RMS {c.rms_px:.3f} px > {th.max_model_rms_px:g} px "
                          f"(another camera, lens or resolution?): fix camera.model, or remove it so that the "
                          f"run calibrates the camera first")
    elif c.model_fits is False:
        fitted = (f", {c.rms_print_px:.3f} px with the print's scale and bow fitted"
                  if np.isfinite(c.rms_print_px) else "")
        c.problems.append(f"camera model does not fit: reprojection RMS {c.rms_px:.3f} px against a corner "
                          f"noise of {c.corner_noise_px:.3f} px (limit {th.max_rms_ratio:g}x, at least "
                          f"{th.rms_floor_px:g} px{fitted}): calibrate the camera or fix camera.model"
                          + (f"; the print is also not flat or not to scale ({c.print_summary}): measure it "
                             f"(docs/board.md)"
                             if c.print_off else ""))
