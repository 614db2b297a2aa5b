"""Camera pose in the board frame from one image: the paper's centre window, or all corners.

Synopsis::

    m = measure_pose(gray, layout, camera, method="all")      # or "window" (the paper's)
    if m.ok:
        m.T_board_cam          # (4, 4) maps camera points (mm) to board points (mm)
        m.T_board_cam[:3, 3]   # camera centre in the board frame, mm
        m.rms_px, m.n_corners, m.ambiguity_ratio

Methods (docs/vision.md):

- ``window`` (paper Sec. 2.2): the board is decoded from every detected corner, then the
  m x n window of squares whose corners are all decoded and whose centroid is nearest the
  principal point is used; PnP on its (m+1) x (n+1) corners at
  their absolute board coordinates (the decoded offset), so the pose is directly
  T_board_cam. Only the centre of the image is used, where distortion is smallest.
- ``all``: PnP on every decoded corner with the full distortion model.

PnP: ``cv2.solvePnPGeneric(..., flags=cv2.SOLVEPNP_IPPE)`` returns both solutions of the
planar two-fold ambiguity; each is refined with ``cv2.solvePnPRefineLM``, solutions that put
any corner behind the camera are discarded, and the lower reprojection RMS wins.
``ambiguity_ratio`` = RMS of the other solution / RMS of the chosen one (inf when the other
is behind the camera): near 1 means the view cannot tell the two apart (a small, far,
nearly frontal patch), and the measurement is refused below ``min_ambiguity_ratio``.
A corner whose residual exceeds ``outlier_px`` after the first solve is dropped and the pose
solved again once (a guard against a wrong corner id; ``n_outliers`` counts them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .detect import Detection, DetectorParams
from .grid_board import detect_grid
from .image import to_gray

METHODS = ("window", "all")


@dataclass
class PoseSolution:
    """One PnP result. ``T_board_cam`` (4, 4) mm; ``rms_px`` over the points used."""

    ok: bool
    T_board_cam: np.ndarray
    rms_px: float
    ambiguity_ratio: float
    residuals_px: np.ndarray
    reason: str = ""


@dataclass
class PoseMeasurement:
    """What :func:`measure_pose` returns for one image.

    Attributes:
        ok: a pose was measured.
        T_board_cam: (4, 4) float64, maps camera-frame points (mm) to the board frame;
            all NaN when not ok.
        rms_px: reprojection RMS (px) over the corners used; NaN when not ok.
        n_corners: corners used in the final PnP.
        reason: why not ok ("" when ok).
        method: "window" or "all".
        window: (row, col) of the centre window's top-left square (method "window").
        ambiguity_ratio: RMS of the rejected IPPE solution over the chosen one's.
        n_outliers: corners dropped by the residual guard.
        ids: (n_corners, 2) int corner ids (i, j) used; pixels: (n_corners, 2) px.
        detection: the full :class:`Detection` (all corners, diagnostics).
    """

    ok: bool
    T_board_cam: np.ndarray
    rms_px: float
    n_corners: int
    reason: str
    method: str
    window: tuple[int, int] | None = None
    ambiguity_ratio: float = float("nan")
    n_outliers: int = 0
    ids: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    detection: Detection | None = None

    @property
    def camera_centre_mm(self) -> np.ndarray:
        """(3,) camera centre in the board frame, mm."""
        return self.T_board_cam[:3, 3]

    @property
    def rotation_vector(self) -> np.ndarray:
        """(3,) rotation vector (rad) of R_board_cam."""
        if not self.ok:
            return np.full(3, np.nan)
        return cv2.Rodrigues(self.T_board_cam[:3, :3])[0].ravel()


def _nan_pose() -> np.ndarray:
    return np.full((4, 4), np.nan)


def solve_pose(points_board: np.ndarray, pixels: np.ndarray, camera_matrix: np.ndarray,
               dist_coeffs: np.ndarray, *, min_ambiguity_ratio: float = 1.2) -> PoseSolution:
    """Planar PnP with the two-fold ambiguity resolved explicitly.

    Args:
        points_board: (N, 3) board points, mm, z = 0 (N >= 4).
        pixels: (N, 2) their image points, px (OpenCV convention).
        camera_matrix: (3, 3); dist_coeffs: OpenCV order.
        min_ambiguity_ratio: refuse when the runner-up solution reprojects within this
            factor of the best.
    Returns:
        PoseSolution with T_board_cam (4, 4) and per-point residuals (N,) px.
    """
    obj = np.ascontiguousarray(points_board, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pixels, np.float64).reshape(-1, 1, 2)
    if len(obj) < 4:
        return PoseSolution(False, _nan_pose(), float("nan"), float("nan"), np.zeros(0),
                            f"{len(obj)} corners, PnP needs at least 4")
    K = np.asarray(camera_matrix, np.float64)
    D = np.asarray(dist_coeffs, np.float64)
    try:
        n, rvecs, tvecs, ippe_err = cv2.solvePnPGeneric(obj, img, K, D, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error as exc:
        return PoseSolution(False, _nan_pose(), float("nan"), float("nan"), np.zeros(0),
                            f"PnP failed: {str(exc).strip().splitlines()[-1]}")
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-12)
    cands = []
    ippe_err = np.zeros(n) if ippe_err is None else np.asarray(ippe_err, np.float64).ravel()
    for k, (r, t) in enumerate(zip(rvecs[:n], tvecs[:n], strict=True)):
        # A runner-up already 20x worse than the winner before refinement is left as it is
        # (refining only helps it; it matters here only through the ambiguity ratio).
        if k == 0 or ippe_err.size <= k or ippe_err[k] < 20 * ippe_err[0] + 1.0:
            r, t = cv2.solvePnPRefineLM(obj, img, K, D, r.copy(), t.copy(), crit)
        R = cv2.Rodrigues(r)[0]
        z = obj.reshape(-1, 3) @ R[2] + t.ravel()[2]
        if not np.all(z > 0):           # discarded below: no need to project it
            cands.append((False, float("inf"), R, t.ravel(), np.zeros(0)))
            continue
        proj, _ = cv2.projectPoints(obj, r, t, K, D)
        res = np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1)
        rms = float(np.sqrt(np.mean(res ** 2)))
        cands.append((bool(np.all(z > 0)), rms, R, t.ravel(), res))
    front = [c for c in cands if c[0]]
    if not front:
        return PoseSolution(False, _nan_pose(), float("nan"), float("nan"), np.zeros(0),
                            "no PnP solution has the board in front of the camera")
    front.sort(key=lambda c: c[1])
    best = front[0]
    # The two IPPE solutions are mirror images about the viewing direction. When refinement
    # pulls the runner-up onto the winner they are one pose and the view is unambiguous.
    distinct = [c for c in front[1:]
                if np.degrees(np.arccos(np.clip((np.trace(c[2].T @ best[2]) - 1) / 2, -1, 1))) > 0.05]
    ratio = distinct[0][1] / max(best[1], 1e-12) if distinct else float("inf")
    T_cam_board = np.eye(4)
    T_cam_board[:3, :3], T_cam_board[:3, 3] = best[2], best[3]
    T = np.linalg.inv(T_cam_board)
    if ratio < min_ambiguity_ratio:
        return PoseSolution(False, T, best[1], ratio, best[4],
                            f"planar pose ambiguous: the two PnP solutions reproject within "
                            f"{ratio:.2f}x of each other")
    return PoseSolution(True, T, best[1], ratio, best[4])


def centre_window(ids: np.ndarray, pixels: np.ndarray, layout, centre_px) -> tuple[int, int] | None:
    """(row, col) of the m x n window whose (m+1) x (n+1) corners are all in ``ids`` and whose
    corner centroid is nearest ``centre_px``; windows touching the board edge (fewer inner
    corners) are used only when no other is complete. None if no window is complete."""
    m, n = layout.window
    R, C = layout.rows + 1, layout.cols + 1
    have = np.zeros((R, C))
    su = np.zeros((R, C))
    sv = np.zeros((R, C))
    have[ids[:, 0], ids[:, 1]] = 1
    su[ids[:, 0], ids[:, 1]] = pixels[:, 0]
    sv[ids[:, 0], ids[:, 1]] = pixels[:, 1]

    def box(a):
        c = np.pad(np.cumsum(np.cumsum(a, 0), 1), ((1, 0), (1, 0)))
        return c[m + 1:, n + 1:] - c[:-m - 1, n + 1:] - c[m + 1:, :-n - 1] + c[:-m - 1, :-n - 1]

    cnt, bu, bv = box(have), box(su), box(sv)          # index (row, col) of the window
    rows = np.arange(cnt.shape[0])[:, None]
    cols = np.arange(cnt.shape[1])[None, :]
    inner = (rows >= 1) & (rows + m <= layout.rows - 1) & (cols >= 1) & (cols + n <= layout.cols - 1)
    # expected inner corners of each window placement
    ni = np.minimum(rows + m, layout.rows - 1) - np.maximum(rows, 1) + 1
    nj = np.minimum(cols + n, layout.cols - 1) - np.maximum(cols, 1) + 1
    complete = cnt == ni * nj
    for mask in (complete & inner, complete):
        if mask.any():
            with np.errstate(invalid="ignore", divide="ignore"):
                d = np.hypot(bu / cnt - centre_px[0], bv / cnt - centre_px[1])
            d = np.where(mask, d, np.inf)
            r, c = np.unravel_index(int(np.argmin(d)), d.shape)
            return int(r), int(c)
    return None


def window_radius(layout) -> int:
    """Grid radius (squares from the seed) the detector must read for the centre window: the
    window in any orientation plus a ring for overlapping windows to cross-check."""
    m, n = layout.window
    return (n + 1) // 2 + 2


def measure_pose(image: np.ndarray, layout, camera, method: str = "all", *,
                 params: DetectorParams | None = None, detection: Detection | None = None,
                 outlier_px: float = 2.0, min_ambiguity_ratio: float = 1.2) -> PoseMeasurement:
    """Detect the board in ``image`` and measure T_board_cam.

    Args:
        image: (h, w) uint8 gray (a 3-channel BGR image is converted). Must match
            ``camera.image_size``.
        layout: BoardLayout (square_mm, rows, cols, window, bits).
        camera: CameraModel (camera_matrix, dist_coeffs, image_size).
        method: "window" (paper: centre m x n window) or "all" (every decoded corner).
        params: detector tuning (default DetectorParams(): the whole grid is read and
            decoded for both methods; ``DetectorParams(max_radius=window_radius(layout))``
            reads only the squares around the centre, faster but decoded from fewer windows).
        detection: reuse a detection of this image instead of detecting again (``image``
            is then not looked at and may be None).
        outlier_px: residual above which a corner is dropped once and PnP re-run.
        min_ambiguity_ratio: see :func:`solve_pose`.
    Returns:
        PoseMeasurement; ``ok`` False with a ``reason`` instead of raising for any image
        problem (blank, wrong size, no board, undecodable).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")

    def fail(reason: str, det: Detection | None = None) -> PoseMeasurement:
        return PoseMeasurement(False, _nan_pose(), float("nan"), 0, reason, method, detection=det)

    if detection is None:
        if image is None:
            return fail("no image")
        img = to_gray(image)
        if img.ndim != 2:
            return fail(f"image has shape {img.shape}, expected (h, w) gray")
        if img.dtype != np.uint8:
            if img.dtype == np.uint16:
                img = (img >> 8).astype(np.uint8)
            else:
                return fail(f"image has dtype {img.dtype}, expected uint8")
        w, h = camera.image_size
        if img.shape != (h, w):
            return fail(f"image is {img.shape[1]}x{img.shape[0]}, the camera model is {w}x{h}")
    K, D = camera.camera_matrix, camera.dist_coeffs
    centre = (float(K[0, 2]), float(K[1, 2]))
    if detection is None:
        # Both methods decode from every detected corner (the many overlapping windows make the
        # decoding robust); "window" then picks its window from the decoded corners.
        detection = detect_grid(img, layout, params or DetectorParams(), centre=centre)
    det = detection
    if not det.ok:
        return fail(det.reason, det)
    ids, px = det.ids, det.pixels
    window = None
    if method == "window":
        window = centre_window(ids, px, layout, centre)
        if window is None:
            return fail("no complete decoding window of corners around the image centre", det)
        m, n = layout.window
        r, c = window
        sel = ((ids[:, 0] >= r) & (ids[:, 0] <= r + m) & (ids[:, 1] >= c) & (ids[:, 1] <= c + n))
        ids, px = ids[sel], px[sel]
    s = float(layout.square_mm)
    obj = np.c_[ids[:, 1] * s, ids[:, 0] * s, np.zeros(len(ids))]
    sol = solve_pose(obj, px, K, D, min_ambiguity_ratio=min_ambiguity_ratio)
    n_out = 0
    if sol.ok and sol.residuals_px.size and sol.residuals_px.max() > outlier_px:
        # A wrong id is off by a square (tens of px) against a good fit; a slightly wrong
        # camera model gives smooth residuals whose maximum stays within a few RMS.
        limit = max(outlier_px, 4 * float(np.median(sol.residuals_px)))
        keep = sol.residuals_px <= limit
        n_out = int((~keep).sum())
        if n_out:
            ids, px, obj = ids[keep], px[keep], obj[keep]
            sol = solve_pose(obj, px, K, D, min_ambiguity_ratio=min_ambiguity_ratio)
        if sol.ok and sol.residuals_px.max() > max(outlier_px, 5 * sol.rms_px):
            sol.ok = False
            sol.reason = f"corners disagree with one pose (max residual {sol.residuals_px.max():.1f} px)"
    if not sol.ok:
        return PoseMeasurement(False, _nan_pose(), sol.rms_px, len(ids), sol.reason, method, window,
                               sol.ambiguity_ratio, n_out, ids, px, det)
    return PoseMeasurement(True, sol.T_board_cam, sol.rms_px, len(ids), "", method, window,
                           sol.ambiguity_ratio, n_out, ids, px, det)
