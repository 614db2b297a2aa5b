"""A loose scale bar lying on the simulated board: its geometry and how the camera sees it.

A calibrated scale bar is a stiff bar (carbon, invar) with two coded marks at a certified
distance; photogrammetry fixes its scale with one. The simulated one is a box lying on the
print, its top face carrying two marks. A mark is a cross (a 2 x 2 checker, its saddle the mark's
point, found to a few hundredths of a pixel as the board's corners are) with an ArUco marker
(OpenCV's ``DICT_4X4_50``) beside it that names it (calibration/vision/marks.py)::

    bar = world.scale_bar          # built from the cell's simulation.scale_bar (drivers/sim/world.py)
    bar.mark_points_board()        # (2, 3) TRUE mark centres in the board frame, mm
    overlay_bar(levels, rays, T_board_cam, bar, levels=(black, white))   # over a band of levels

Frames: the bar frame has its origin on the board plane under the middle of the bar, x along
the bar, and the board frame's z (into the board: a camera in front of it sits at negative z),
so the box spans z from -(lift_mm + height_mm) (its top face, towards the camera) to -lift_mm.

Rendering: every pixel corner's ray (the renderer's undistorted table) meets the bar's box or
not (slab test); a pixel whose four corners agree takes the top face's colour there (white,
or the black of a cross's square or a marker's cell), the bar's side grey, or keeps the board's level; a pixel whose
corners disagree is area sampled on a k x k grid of rays placed bilinearly between its
corners, the samples that miss the bar taking the pixel's board level. The box occludes the
board: the board's corners under it are simply not seen (the detector finds what is left).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from armcal.calibration.vision.marks import MarkGeometry

SIDE_LEVEL = 90.0
"""Grey level of the bar's sides (a dark anodised or carbon edge)."""
MARKER_DICTIONARY = "DICT_4X4_50"
"""The ArUco dictionary of the bar's marks (calibration/vision/marks.py reads the same)."""
MARKER_CELLS = 6
"""Cells across one marker: 4 x 4 code bits inside a one-cell black border."""


@functools.lru_cache(maxsize=64)
def marker_cells(marker_id: int) -> np.ndarray:
    """(6, 6) bool, True where the marker ``marker_id`` of :data:`MARKER_DICTIONARY` is black
    (row = the marker's +y, column = +x, as its image is drawn)."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, MARKER_DICTIONARY))
    img = cv2.aruco.generateImageMarker(d, int(marker_id), MARKER_CELLS, borderBits=1)
    cells = img < 128
    cells.setflags(write=False)
    return cells


@dataclass(frozen=True)
class SimulatedScaleBar:
    """A bar lying on the print.

    centre_mm: (x, y) board point under the bar's middle, mm. yaw_deg: its direction from the
    board's +x towards +y. length_mm, width_mm, height_mm: the box. mark_distance_mm: the TRUE
    distance between the two marks' centres, mm (a certificate states it within its sigma).
    ids: the two markers' ArUco ids (first at -x, second at +x). mark: how the marks are
    printed (:class:`~armcal.calibration.vision.marks.MarkGeometry`: marker side, cross square,
    the cross's centre from its marker's along the marker's +x; mm). lift_mm: the underside's
    height over the board plane (a bow lifts it), mm.
    """

    centre_mm: tuple[float, float]
    yaw_deg: float
    length_mm: float
    width_mm: float
    height_mm: float
    mark_distance_mm: float
    ids: tuple[int, int]
    mark: MarkGeometry = MarkGeometry()
    lift_mm: float = 0.0

    def T_board_bar(self) -> np.ndarray:
        """(4, 4) bar frame in the board frame: x along the bar, z = the board's z (so the
        top face is at bar z = -(lift + height))."""
        a = np.radians(self.yaw_deg)
        T = np.eye(4)
        T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        T[:2, 3] = self.centre_mm
        return T

    @property
    def top_z_mm(self) -> float:
        """The top face's z in the bar (and board) frame, mm (negative: towards the camera)."""
        return -(self.lift_mm + self.height_mm)

    def mark_points_bar(self) -> np.ndarray:
        """(2, 3) the marks' centres in the bar frame, mm."""
        h = self.mark_distance_mm / 2
        return np.array([[-h, 0.0, self.top_z_mm], [h, 0.0, self.top_z_mm]])

    def mark_points_board(self) -> np.ndarray:
        """(2, 3) the marks' TRUE centres in the board frame, mm."""
        T = self.T_board_bar()
        return self.mark_points_bar() @ T[:3, :3].T + T[:3, 3]


def _hits(bar: SimulatedScaleBar, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Codes (N,) uint8 of rays ``origin + t dirs`` (bar frame, dirs (N, 3)): 0 missing the
    bar, 1 its top face white, 2 a marker's black cell, 3 a side."""
    lo = np.array([-bar.length_mm / 2, -bar.width_mm / 2, bar.top_z_mm])
    hi = np.array([bar.length_mm / 2, bar.width_mm / 2, -bar.lift_mm])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t1 = (lo - origin) * inv
        t2 = (hi - origin) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    tmin = np.where(np.isnan(tmin), -np.inf, tmin)
    tmax = np.where(np.isnan(tmax), np.inf, tmax)
    t_near = tmin.max(axis=1)
    hit = (t_near <= tmax.min(axis=1)) & (t_near > 0)
    codes = np.zeros(len(dirs), np.uint8)
    if not hit.any():
        return codes
    face = tmin.argmax(axis=1)
    top = hit & (face == 2)
    codes[hit & ~top] = 3
    p = origin + t_near[top, None] * dirs[top]
    codes[top] = 1 + _marker_black(bar, p[:, 0], p[:, 1])
    return codes


def _marker_black(bar: SimulatedScaleBar, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N,) uint8 1 where top-face points (bar frame x, y mm) fall on black ink: a cross's
    black quadrants or a marker's black cell."""
    out = np.zeros(len(x), np.uint8)
    s, c = bar.mark.marker_mm, bar.mark.cross_mm
    for k, xk in enumerate((-bar.mark_distance_mm / 2, bar.mark_distance_mm / 2)):
        du = x - xk
        cross = (np.abs(du) < c) & (np.abs(y) < c) & (du * y > 0)
        out[cross] = 1
        cx = xk - bar.mark.offset_mm
        u = (x - cx + s / 2) / s * MARKER_CELLS
        v = (y + s / 2) / s * MARKER_CELLS
        inside = (u >= 0) & (u < MARKER_CELLS) & (v >= 0) & (v < MARKER_CELLS)
        if inside.any():
            cells = marker_cells(bar.ids[k])
            out[inside] = cells[v[inside].astype(int), u[inside].astype(int)]
    return out


def overlay_bar(img: np.ndarray, rays: np.ndarray, T_board_cam: np.ndarray, bar: SimulatedScaleBar,
                *, levels: tuple[float, float], supersample: int = 4) -> None:
    """Draw ``bar`` over ``img`` in place.

    img: (r, w) float32 grey levels of r pixel rows (the board already rendered). rays: (r+1,
    w+1, 2) undistorted normalised coordinates of those rows' pixel corners. T_board_cam:
    (4, 4) the camera in the board frame (mm). levels: (black, white) grey levels of the ink
    and the paper; the sides are :data:`SIDE_LEVEL`. supersample: k of the k x k samples in a
    pixel the bar's outline or a marker's edge crosses.
    """
    T_bar_cam = np.linalg.inv(bar.T_board_bar()) @ T_board_cam
    R, c = T_bar_cam[:3, :3], T_bar_cam[:3, 3]
    box = _image_box(bar, T_bar_cam, rays)
    if box is None:
        return
    r0, r1, c0, c1 = box
    sub = np.asarray(rays[r0:r1 + 1, c0:c1 + 1], np.float64)
    d = np.concatenate([sub, np.ones(sub.shape[:2] + (1,))], axis=2).reshape(-1, 3) @ R.T
    codes = _hits(bar, c, d).reshape(sub.shape[:2])
    k00, k01, k10, k11 = codes[:-1, :-1], codes[:-1, 1:], codes[1:, :-1], codes[1:, 1:]
    level = np.array([np.nan, levels[1], levels[0], SIDE_LEVEL], np.float32)
    patch = img[r0:r1, c0:c1]
    same = (k00 == k01) & (k00 == k10) & (k00 == k11)
    solid = same & (k00 > 0)
    patch[solid] = level[k00[solid]]
    mixed = np.argwhere(~same)
    if len(mixed):
        patch[mixed[:, 0], mixed[:, 1]] = _sampled(bar, c, R, sub, mixed, patch, level, supersample)


def _sampled(bar, c, R, sub, mixed, patch, level, k) -> np.ndarray:
    """Area-sampled levels of the ``mixed`` (M, 2) pixels (row, col in ``patch``), on the
    board renderer's n-rooks pattern: an edge near a pixel axis is placed to 1/k^2 px, not 1/k."""
    from .render import sample_pattern

    uu, vv = (np.asarray(v, np.float64) for v in sample_pattern(k))
    i, j = mixed[:, 0][:, None], mixed[:, 1][:, None]
    p00, p01, p10, p11 = sub[i, j], sub[i, j + 1], sub[i + 1, j], sub[i + 1, j + 1]   # (M, 1, 2)
    u, v = uu[None, :, None], vv[None, :, None]
    xy = (1 - v) * ((1 - u) * p00 + u * p01) + v * ((1 - u) * p10 + u * p11)          # (M, k*k, 2)
    d = np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=2).reshape(-1, 3) @ R.T
    codes = _hits(bar, c, d).reshape(len(mixed), k * k)
    board = patch[mixed[:, 0], mixed[:, 1]].astype(np.float64)
    lv = np.where(codes > 0, level[codes], board[:, None])
    return lv.mean(axis=1).astype(np.float32)


def _image_box(bar: SimulatedScaleBar, T_bar_cam: np.ndarray, rays: np.ndarray):
    """(r0, r1, c0, c1) pixel-corner rows and columns that may see the bar (its box's corners
    projected through the rays' own pinhole, padded), or None when it is out of these rows."""
    x = np.array([-1, 1]) * bar.length_mm / 2
    y = np.array([-1, 1]) * bar.width_mm / 2
    z = np.array([bar.top_z_mm, -bar.lift_mm])
    P = np.array(np.meshgrid(x, y, z)).reshape(3, -1).T                 # (8, 3) bar frame
    Tc = np.linalg.inv(T_bar_cam)
    Pc = P @ Tc[:3, :3].T + Tc[:3, 3]
    if np.any(Pc[:, 2] <= 1.0):
        return 0, rays.shape[0] - 1, 0, rays.shape[1] - 1      # the bar reaches behind the camera
    n = Pc[:, :2] / Pc[:, 2:3]
    lo, hi = n.min(axis=0), n.max(axis=0)
    inside = ((rays[..., 0] >= lo[0]) & (rays[..., 0] <= hi[0])
              & (rays[..., 1] >= lo[1]) & (rays[..., 1] <= hi[1]))
    rr = np.flatnonzero(inside.any(axis=1))
    cc = np.flatnonzero(inside.any(axis=0))
    if rr.size == 0 or cc.size == 0:
        return None
    r0 = max(int(rr[0]) - 2, 0)
    r1 = min(int(rr[-1]) + 2, rays.shape[0] - 1)
    c0 = max(int(cc[0]) - 2, 0)
    c1 = min(int(cc[-1]) + 2, rays.shape[1] - 1)
    return r0, r1, c0, c1
