"""The simulated camera's scene of a standard target (ChArUco, chessboard) on the cell's print.

The coded board has its own analytic renderer (drivers/sim/render.py); this one draws
the print of any :class:`~armcal.calibration.vision.grid_board.GridBoard` through the same
geometry and the same optics:

1. Geometry: :func:`~armcal.drivers.sim.render.render_board_points` gives the target
   point (mm, target frame) every pixel corner sees through the TRUE camera model (full
   OpenCV distortion, undistorted to 1e-10 px) on the cell's print as it really is (its scale,
   bows, twist and waviness: :class:`~armcal.calibration.vision.print_shape.PrintShape`),
   exactly as the coded board's frames are made.
2. The print, analytically (:class:`TargetPrint`): a chessboard's squares; a ChArUco board's
   black squares and its markers cell by cell (placement and ids from OpenCV's board, cells
   from ``cv2.aruco.generateImageMarker``, as ``armcal board generate`` prints them); a white
   margin of ``margin_mm``; beyond the page the background. The margin's rulers and title are
   not drawn. Every edge of such a print lies on a multiple of one pitch (5/14 mm for the
   shipped 20 mm squares with 15 mm 5x5 markers), so the colours are tabulated once on that
   grid and each sample is an exact lookup (the layout is evaluated directly when no pitch of
   at least 0.05 mm exists).
3. Area sampling: a pixel whose four corners see the same colour takes it; every other pixel
   is the mean of ``supersample`` x ``supersample`` samples (the n-rooks pattern of
   :func:`~armcal.drivers.sim.render.sample_pattern`, placed bilinearly between the
   pixel's corners, as the coded renderer samples its mixed pixels). Corners land within
   0.02 px of the exact projection (tests/test_target_scene.py).
4. Optics and sensor: :func:`~armcal.drivers.sim.render.optics_band` (blur,
   vignetting) here, :func:`~armcal.drivers.sim.render.sensor_image` (exposure, noise)
   and the MJPG coding in the simulated camera, unchanged.

What the coded renderer does and this one does not: the exact edge and corner coverage of
single-edge pixels (here they are sampled), worker processes (the bands render on this
process's threads), and a feature smaller than a pixel lying between its four corners is
missed (a ChArUco marker cell is 1/(bits + 2) of the marker: keep it above the pixel's
footprint on the print, ~0.7 mm at 400 mm for the shipped 1080p camera).
"""

from __future__ import annotations

import functools
import os

import numpy as np

from armcal.calibration.parallel import thread_map
from armcal.calibration.vision.grid_board import GridBoard
from armcal.calibration.vision.targets import CharucoTarget
from armcal.cell_config.errors import VisionError
from armcal.drivers.sim.render import (
    BACKGROUND_LEVEL,
    BLACK_LEVEL,
    WHITE_LEVEL,
    band_rows,
    optics_band,
    render_board_points,
    sample_pattern,
)

BLACK, WHITE, OFF_PAGE = 0, 1, 2
LEVELS = np.array([BLACK_LEVEL, WHITE_LEVEL, BACKGROUND_LEVEL], np.float32)
SUPERSAMPLE = 6
"""Samples per axis in a pixel whose corners see different colours (36 per pixel: on the
tests' bent prints through the distorted lens, corner RMS 0.011-0.012 px as with 64, 0.019-0.022
with 16)."""
_CHUNK = 1 << 15
"""Mixed pixels sampled at a time (their samples stay a few MB)."""


class TargetPrint:
    """The colour of a standard target's print at target points: :meth:`classes`.

    ``board``: the GridBoard (squares ``rows`` x ``cols`` of ``square_mm``, the target's
    ``margin_mm``). ChArUco: ``marker_of`` (rows, cols) int, the marker index in each square
    (-1: a black square), ``marker_xy`` (M, 2) mm the top-left corner of each marker,
    ``cells`` (M, n, n) bool its cells (True white), n = the dictionary's bits + 2.
    """

    def __init__(self, board: GridBoard):
        self.board = board
        self.square_mm = board.square_mm
        self.margin_mm = float(board.target.margin_mm)
        self.size_mm = board.size_mm
        self.marker_of: np.ndarray | None = None
        if isinstance(board.target, CharucoTarget):
            self._charuco(board.target)
        self._raster_mm, self._raster = self._exact_raster()

    def _charuco(self, target: CharucoTarget) -> None:
        import cv2

        from armcal.calibration.vision.targets import aruco_dictionary

        ob = target.opencv_board()
        dictionary = aruco_dictionary(target.dictionary)
        n = int(dictionary.markerSize) + 2
        corners = np.asarray(ob.getObjPoints(), np.float64)          # (M, 4, 3): TL, TR, BR, BL
        ids = np.asarray(ob.getIds()).ravel()
        s = self.square_mm
        self.marker_of = np.full((self.board.rows, self.board.cols), -1, np.int32)
        top_left = corners[:, 0, :2]
        for k, (x, y) in enumerate(top_left):
            self.marker_of[int(y // s), int(x // s)] = k
        # OpenCV's float32 corners are off by ~6e-5 mm far from the origin (542.49994 for 542.5)
        self.marker_xy = np.round(top_left, 3).astype(np.float32)
        self.cell_mm = float(target.marker_mm) / n
        self.n_cells = n
        self.cells = np.stack([cv2.aruco.generateImageMarker(dictionary, int(m), n, borderBits=1) > 127
                               for m in ids])

    def _edges_mm(self) -> list[float]:
        """Every coordinate, mm, at which the print's colour can change along x or y."""
        edges = [self.square_mm, self.margin_mm]
        if self.marker_of is not None:
            edges += [self.cell_mm, *np.unique(self.marker_xy.astype(np.float64)).tolist()]
        return edges

    def _exact_raster(self) -> tuple[float, np.ndarray | None]:
        """(pitch mm, classes on a grid of that pitch from the page's corner), or (0, None).

        Every edge of the print lies on a multiple of one pitch (the greatest common divisor
        of the square, the marker cell, the markers' offsets and the margin, as fractions), so
        the colour is constant on each raster cell and a lookup is exact. None when the edges
        share no pitch of at least 0.05 mm or the raster would pass 64 M cells."""
        from fractions import Fraction
        from math import gcd, lcm

        fractions = []
        for v in self._edges_mm():
            f = Fraction(float(v)).limit_denominator(1000)
            if abs(float(f) - v) > 1e-5:
                return 0.0, None
            fractions.append(f)
        den = lcm(*(f.denominator for f in fractions))
        num = gcd(*(int(f * den) for f in fractions))
        pitch = num / den
        w, h = self.size_mm
        nx, ny = (round((w + 2 * self.margin_mm) / pitch), round((h + 2 * self.margin_mm) / pitch))
        if pitch < 0.05 or nx * ny > 64_000_000:
            return 0.0, None
        centres_x = (np.arange(nx) + 0.5) * pitch - self.margin_mm
        centres_y = (np.arange(ny) + 0.5) * pitch - self.margin_mm
        rows = [self._analytic(centres_x, np.full(nx, y)) for y in centres_y]
        return pitch, np.stack(rows)

    def classes(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """uint8 BLACK, WHITE or OFF_PAGE at target points X, Y (mm, any equal shapes): a
        lookup in the exact raster where there is one, else :meth:`_analytic`."""
        if self._raster is None:
            return self._analytic(X, Y)
        X = np.asarray(X, np.float32)
        Y = np.asarray(Y, np.float32)
        inv = np.float32(1.0 / self._raster_mm)
        mg = np.float32(self.margin_mm)
        with np.errstate(invalid="ignore"):
            ix = np.floor((X + mg) * inv)
            iy = np.floor((Y + mg) * inv)
            ny, nx = self._raster.shape
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.full(X.shape, OFF_PAGE, np.uint8)
        out[inside] = self._raster[iy[inside].astype(np.intp), ix[inside].astype(np.intp)]
        return out

    def _analytic(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """uint8 BLACK, WHITE or OFF_PAGE at target points X, Y (mm), from the layout."""
        X = np.asarray(X, np.float32)
        Y = np.asarray(Y, np.float32)
        s = np.float32(self.square_mm)
        w, h = self.size_mm
        mg = self.margin_mm
        out = np.full(X.shape, OFF_PAGE, np.uint8)
        with np.errstate(invalid="ignore"):
            on_page = (X >= -mg) & (X < w + mg) & (Y >= -mg) & (Y < h + mg)
            out[on_page] = WHITE
            inside = (X >= 0) & (X < w) & (Y >= 0) & (Y < h)
        Xi, Yi = X[inside], Y[inside]
        c = np.clip(np.floor(Xi / s).astype(np.int32), 0, self.board.cols - 1)
        r = np.clip(np.floor(Yi / s).astype(np.int32), 0, self.board.rows - 1)
        if self.marker_of is None:
            # a chessboard: square (0, 0) black, (r + c) even black (targets.py, target_files.py)
            colour = np.where((r + c) % 2 == 0, BLACK, WHITE).astype(np.uint8)
        else:
            k = self.marker_of[r, c]
            colour = np.where(k < 0, BLACK, WHITE).astype(np.uint8)
            has = np.flatnonzero(k >= 0)
            km = k[has]
            u = (Xi[has] - self.marker_xy[km, 0]) / np.float32(self.cell_mm)
            v = (Yi[has] - self.marker_xy[km, 1]) / np.float32(self.cell_mm)
            n = self.n_cells
            in_marker = (u >= 0) & (u < n) & (v >= 0) & (v < n)
            cj = np.clip(np.floor(u).astype(np.int32), 0, n - 1)
            ci = np.clip(np.floor(v).astype(np.int32), 0, n - 1)
            white = self.cells[km, ci, cj]
            colour[has] = np.where(in_marker & ~white, BLACK, WHITE)
        out[inside] = colour
        return out


@functools.lru_cache(maxsize=4)
def target_print(board: GridBoard) -> TargetPrint:
    """The (cached) :class:`TargetPrint` of ``board``."""
    return TargetPrint(board)


def target_levels(board: GridBoard, camera, T_board_cam: np.ndarray, *, print_shape=None,
                  supersample: int = SUPERSAMPLE, cancelled=None) -> np.ndarray:
    """(h, w) float32 grey levels of the print as ``camera`` (the TRUE CameraModel) sees it from
    ``T_board_cam`` (4, 4, mm: camera points to target points), before blur, vignetting,
    exposure and noise. ``cancelled``: a callable asked between stages; True stops the render
    with :class:`~armcal.drivers.sim.render.RenderCancelled`."""
    from armcal.drivers.sim.render import RenderCancelled

    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise VisionError(f"supersample must be an integer 1..16, got {supersample!r}")

    def check() -> None:
        if cancelled is not None and cancelled():
            raise RenderCancelled("render cancelled")

    paper = target_print(board)
    XY = render_board_points(camera, T_board_cam, print_shape)          # (h+1, w+1, 2) float32 mm
    check()
    cls = paper.classes(XY[..., 0], XY[..., 1])
    k00, k01, k10, k11 = cls[:-1, :-1], cls[:-1, 1:], cls[1:, :-1], cls[1:, 1:]
    img = LEVELS[k00]
    mixed = (k00 != k01) | (k00 != k10) | (k00 != k11)
    flat = np.flatnonzero(mixed)
    a, b = sample_pattern(supersample)                  # (k*k,) offsets along u and v in the pixel
    cols = XY.shape[1]
    corners = XY.reshape(-1, 2)
    levels = img.reshape(-1)
    au, bv, ab = a[None, :], b[None, :], (a * b)[None, :]

    def sample(start: int) -> None:
        check()
        part = flat[start:start + _CHUNK]
        iy, ix = np.divmod(part, cols - 1)
        i00 = iy * cols + ix
        P00, P01, P10, P11 = corners[i00], corners[i00 + 1], corners[i00 + cols], corners[i00 + cols + 1]
        d_u, d_v, d_uv = P01 - P00, P10 - P00, P11 - P01 - P10 + P00
        # bilinear between the pixel's corners: (n, k*k) per coordinate
        X = P00[:, :1] + d_u[:, :1] * au + d_v[:, :1] * bv + d_uv[:, :1] * ab
        Y = P00[:, 1:] + d_u[:, 1:] * au + d_v[:, 1:] * bv + d_uv[:, 1:] * ab
        levels[part] = LEVELS[paper.classes(X, Y)].mean(axis=1)

    # chunks write disjoint pixels: on the band threads (numpy releases the GIL in the loops)
    thread_map(sample, list(range(0, flat.size, _CHUNK)), workers=min(4, os.cpu_count() or 1),
               name="target-scene")
    return img


def render_target_scene(board: GridBoard, camera, T_board_cam: np.ndarray, *, blur_px: float = 0.0,
                        vignetting: float = 0.0, print_shape=None, supersample: int = SUPERSAMPLE,
                        cancelled=None) -> np.ndarray:
    """What reaches the sensor: (h, w) float32, :func:`target_levels` through the coded
    renderer's optics (blur ``blur_px`` sigma px, then vignetting), as
    :func:`~armcal.drivers.sim.render.render_scene` is for the coded board."""
    for name, value, lo, hi in (("blur_px", blur_px, 0, 50), ("vignetting", vignetting, 0, 1)):
        if not lo <= value <= hi:
            raise VisionError(f"{name} must be in [{lo}, {hi}], got {value!r}")
    levels = target_levels(board, camera, T_board_cam, print_shape=print_shape, supersample=supersample,
                           cancelled=cancelled)
    if not (blur_px > 0 or vignetting > 0):
        return levels
    out = np.empty_like(levels)
    for rows in band_rows(levels.shape[0]):
        optics_band(levels, camera, rows, out, blur_px=float(blur_px), vignetting=float(vignetting))
    return out
