"""One interface over every calibration target armcal detects: arrays in, arrays out.

Four kinds, one spec key ``type`` (docs/board.md, "Target types"):

- ``coded``: armcal's coded checkerboard (board.py, detect.py), the default when ``type`` is
  absent. Partial views decode.
- ``chessboard``: a plain checkerboard of ``cols`` x ``rows`` INNER corners, ``square_mm``.
  The whole board must be in view.
- ``charuco``: OpenCV's ChArUco board, ``squares_x`` x ``squares_y`` squares of
  ``square_mm`` with ArUco markers of ``marker_mm`` from ``dictionary``, current or legacy
  (``legacy_pattern``) layout. Partial views work: every corner carries its id.
- ``circles``: a symmetric grid of ``cols`` x ``rows`` black discs, ``spacing_mm`` apart,
  optionally with the disc at (0, 0) printed larger (``origin_diameter_mm``, as ROS-Industrial
  robot_cal_tools' modified circle grid). The whole grid must be in view.

::

    target = target_from_dict(load_yaml(path), str(path))   # a spec or a layout.yaml
    det = target.detect(gray)                                 # TargetDetection
    obj = target.object_points(det.ids)                       # (K, 3) mm, target frame
    # det.pixels (K, 2) px are the images of obj, OpenCV pixel convention

Target frame (every kind, mm): x along the columns, y along the rows, z = x cross y (into the
target, away from a camera that looks at it), like the coded board:

- coded: origin at the outer top-left corner of square (0, 0); point ids are the inner-corner
  ids of :class:`~.board.BoardLayout` (``inner_corner_id(i, j)``).
- chessboard: (cols + 1) x (rows + 1) squares, square (0, 0) (top left) black; origin at its
  outer top-left corner; corner (r, c), 0 <= r < rows, 0 <= c < cols, is ((c+1) s, (r+1) s, 0),
  id r * cols + c.
- charuco: OpenCV's own frame and corner ids: origin at the outer top-left corner of the
  squares, corner (r, c) at ((c+1) s, (r+1) s, 0), id r * (squares_x - 1) + c.
- circles: origin at the centre of disc (0, 0); disc (r, c) at (c p, r p, 0), id r * cols + c.

Orientation: the coded board and ChArUco read their rotation from their marks. A chessboard
whose cols + rows is odd (9 x 6) is told from its 180-degree turn by the colour of its corner
squares; one with cols + rows even, and every symmetric circle grid, looks the same turned by
180 degrees, so armcal orders it canonically: the target's +y axis points down the image
(id 0 in the upper rows). A camera rolled by more than 90 degrees about such a target sees
it with the ids turned; prefer an odd x even chessboard or ChArUco when views may roll.
Grids with cols == rows are refused (a quarter turn would also look the same), except a circle
grid with an origin disc: that grid is oriented by its large disc, at any roll (of the
arrangements of the grid found, the one whose (0, 0) is the largest corner blob).

Sub-pixel: every chessboard and ChArUco corner is refined at full resolution by armcal's
saddle refinement (:func:`~.detect.refine_saddle`, through :func:`~.detect.refine_corners`)
from the first estimate (armcal's saddle grid or OpenCV's corners); where it does not settle,
a ChArUco corner keeps OpenCV's position and a chessboard corner cv2.cornerSubPix's, if that
fits its neighbours as well as the view's settled corners (:meth:`ChessboardTarget._second_fits`),
else it is dropped; circle centres are the
blob centres of cv2.findCirclesGrid with the perspective shift of a disc's image centroid
removed (:func:`_unbias_disc_centres`).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, ClassVar

import cv2
import numpy as np

from armcal.cell_config.errors import VisionError
from armcal.cell_config.fields import Fields
from armcal.cell_config.numbers import plain_number

from .board import MAX_ORIGIN_PX, MAX_SQUARE_MM, MIN_MARGIN_MM, BoardLayout, BoardSpec, build_layout
from .detect import DetectorParams, _NotFound, _off_grid, detect_board, find_candidates, link_grid, refine_corners
from .neighbour_fit import neighbour_residuals

TARGET_KINDS = ("coded", "chessboard", "charuco", "circles")
DEFAULT_MARGIN_MM = 15.0
MAX_PAGE_MM = 10000.0
"""page_mm and size_mm: at most 10 m."""
"""White margin around a standard target's pattern on the print (holds the two rulers)."""
DEFAULT_PX_PER_MM = 10.0
"""board.png resolution of the standard targets."""
MAX_GRID = 500
"""Largest count of corners, discs or squares along one side of a standard target."""
MIN_POINTS = 4
"""A view with fewer points is not a detection (a homography or PnP needs 4)."""
_MAX_GRID_DEVIATION = 0.25   # a corner this many squares off its neighbours' grid is dropped


@dataclass
class TargetDetection:
    """What :meth:`Target.detect` found in one image.

    ``ids`` (K,) int point ids of the target (ascending); ``pixels`` (K, 2) float64 their
    image positions (OpenCV convention: pixel centres at integers). Both are empty when
    ``ok`` is False and ``reason`` (one line) says why. ``diagnostics``: counts, the path
    taken, timings ``t_*_ms``. ``step_px`` (K,) is the local square (or disc spacing) size in
    px at each point, None when not ok.
    """

    ok: bool
    ids: np.ndarray
    pixels: np.ndarray
    reason: str = ""
    diagnostics: dict = field(default_factory=dict)
    step_px: np.ndarray | None = None


def _fail(reason: str, diag: dict) -> TargetDetection:
    return TargetDetection(False, np.zeros(0, np.int64), np.zeros((0, 2)), reason, diag)


class Target(ABC):
    """A planar calibration target: its points, their ids and a detector (module docstring)."""

    kind: ClassVar[str]
    name: str

    @abstractmethod
    def all_ids(self) -> np.ndarray:
        """(P,) int64 every point id, ascending."""

    @abstractmethod
    def object_points(self, ids=None) -> np.ndarray:
        """(K, 3) float64 mm: the points ``ids`` (K,) (default all) in the target frame, z = 0.
        VisionError for an id the target does not have."""

    @property
    @abstractmethod
    def size_mm(self) -> tuple[float, float]:
        """(x, y) extent in mm of the points' area, origin at (0, 0); the print's scale and
        bow act over it (print_shape.PrintShape's ``size_mm``)."""

    @abstractmethod
    def detect(self, gray: np.ndarray, centre=None) -> TargetDetection:
        """Points in a gray uint8 (h, w) image. ``centre`` (u, v) px seeds the coded board's
        grid (default the image centre); the standard targets ignore it."""

    @property
    def partial_views(self) -> bool:
        """True when a view of part of the target still detects (its points carry ids)."""
        return False

    @abstractmethod
    def to_dict(self) -> dict:
        """The spec as a mapping, with ``type``; :func:`target_from_dict` reads it back."""

    @property
    def n_points(self) -> int:
        return int(len(self.all_ids()))

    def _ids(self, ids) -> np.ndarray:
        n = self.n_points
        out = np.arange(n) if ids is None else np.asarray(ids).astype(np.int64).ravel()
        bad = (out < 0) | (out >= n)
        if bad.any():
            raise VisionError(f"{self.kind} target {self.name or ''}: point id {int(out[bad][0])} "
                              f"out of range 0..{n - 1}")
        return out


def _gray_problem(gray) -> str:
    if gray is None or not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.dtype != np.uint8:
        return "image is not a 2-D uint8 gray image"
    return ""


# --- coded -----------------------------------------------------------------------------------

class CodedTarget(Target):
    """armcal's coded board: :class:`~.board.BoardLayout` and :func:`~.detect.detect_board`
    behind the target interface. Point id = ``layout.inner_corner_id(i, j)``."""

    kind: ClassVar[str] = "coded"

    def __init__(self, layout: BoardLayout, spec: BoardSpec | None = None,
                 params: DetectorParams | None = None):
        self.layout = layout
        self.spec = spec
        self.params = params
        self.name = layout.name

    def all_ids(self) -> np.ndarray:
        return np.arange(self.layout.n_inner_corners, dtype=np.int64)

    def object_points(self, ids=None) -> np.ndarray:
        return self.layout.inner_corner_points(self._ids(ids))

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.layout.size_mm

    @property
    def partial_views(self) -> bool:
        return True

    def detect(self, gray: np.ndarray, centre=None) -> TargetDetection:
        det = detect_board(gray, self.layout, self.params, centre)
        if not det.ok:
            return _fail(det.reason, det.diagnostics)
        ids = np.asarray(self.layout.inner_corner_id(det.ids[:, 0], det.ids[:, 1]), np.int64)
        return TargetDetection(True, ids, det.pixels, "", det.diagnostics, det.step_px)

    def to_dict(self) -> dict:
        body = self.spec.to_dict() if self.spec is not None else self.layout.to_dict()
        return {"type": "coded", **body}


# --- standard targets: shared grid geometry ---------------------------------------------------

class _GridTarget(Target):
    """Points on a regular grid: ``_grid()`` gives (points per row, rows, pitch mm, offset mm);
    point (r, c) is (offset + c pitch, offset + r pitch, 0), id r * per_row + c."""

    name: str
    margin_mm: float
    px_per_mm: float
    description: str

    @abstractmethod
    def _grid(self) -> tuple[int, int, float, float]:
        ...

    def all_ids(self) -> np.ndarray:
        nc, nr, _, _ = self._grid()
        return np.arange(nc * nr, dtype=np.int64)

    def object_points(self, ids=None) -> np.ndarray:
        nc, _, pitch, offset = self._grid()
        r, c = np.divmod(self._ids(ids), nc)
        return np.column_stack([offset + c * pitch, offset + r * pitch, np.zeros(len(r))])

    def _common_dict(self) -> dict:
        out: dict[str, Any] = {"type": self.kind}
        if self.name:
            out["name"] = self.name
        if self.description:
            out["description"] = self.description
        return out

    def _print_dict(self) -> dict:
        return {"margin_mm": plain_number(self.margin_mm), "px_per_mm": plain_number(self.px_per_mm)}

    def _second_estimate(self, gray: np.ndarray, px: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimate kept for K corners whose saddle refinement did not settle: (K, 2) px
        and (K,) bool, False where none is kept, from their first estimates ``px`` (K, 2) at
        local steps ``step`` (K,) px. Default: none (the corner is dropped); the grid check
        of :meth:`_grid_result` and :meth:`_second_fits` still have to pass every corner kept."""
        return px, np.zeros(len(px), bool)

    def _second_fits(self, rc: np.ndarray, px: np.ndarray, settled: np.ndarray, which: np.ndarray,
                     step: np.ndarray) -> np.ndarray:
        """(Q,) bool: which second estimates ``which`` (Q,) int (indices into the K points at
        grid (row, column) ``rc`` (K, 2), image ``px`` (K, 2), local steps ``step`` (K,) px)
        are kept, given the points ``settled`` (K,) bool that the saddle refinement settled on
        (the grid check comes after). Default: all."""
        return np.ones(len(which), bool)

    def _grid_result(self, gray: np.ndarray, px: np.ndarray, ids: np.ndarray, refine: bool,
                     diag: dict, t0: float) -> TargetDetection:
        """Refine ``px`` (K, 2) of points ``ids`` (K,) (saddle refinement when ``refine``; where
        it does not settle, the target's :meth:`_second_estimate` or nothing), drop those with
        no estimate or off the grid of their neighbours (and second estimates that
        :meth:`_second_fits` refuses), sort by id; not ok when fewer than MIN_POINTS remain."""
        nc, nr, pitch, _ = self._grid()
        obj = self.object_points(ids)[:, :2]
        step = _local_step_px(obj, px, pitch)
        ok = np.isfinite(px).all(1)
        if refine:
            refined, ok_r = refine_corners(gray, np.where(ok[:, None], px, 0.0), step, _REFINE)
            unsettled = ok & ~ok_r
            diag["not_refined"] = int(unsettled.sum())
            second, ok_second = self._second_estimate(gray, px[unsettled], step[unsettled])
            refined[unsettled] = second
            px, ok = refined, ok & ok_r
            second_at = np.flatnonzero(unsettled)[ok_second]
            diag["second_estimate"] = 0
            if len(second_at):
                # judged before the grid check: a second estimate refused there would otherwise
                # also take its neighbours' midpoint and parallelogram tests with it
                fits = self._second_fits(np.column_stack([ids // nc, ids % nc]), px, ok, second_at, step)
                ok[second_at[fits]] = True
                diag["second_estimate"] = int(fits.sum())
        grid = np.full((nr, nc, 2), np.nan)
        grid[ids[ok] // nc, ids[ok] % nc] = px[ok]
        off = _off_grid(grid, ids // nc, ids % nc, _MAX_GRID_DEVIATION) & ok
        diag["off_grid"] = int(off.sum())
        ok &= ~off
        diag["t_detect_ms"] = 1e3 * (time.perf_counter() - t0)
        if ok.sum() < MIN_POINTS:
            return _fail(f"only {int(ok.sum())} points refined and on the grid (at least {MIN_POINTS})", diag)
        order = np.argsort(ids[ok], kind="stable")
        return TargetDetection(True, ids[ok][order].astype(np.int64), px[ok][order].astype(np.float64), "",
                               diag, step[ok][order])


_REFINE = DetectorParams()
"""The coded detector's refinement settings (saddle, sigma 0.08 of the local step in 1..2 px,
asymmetry < 0.2), used for every standard target's corners."""
_SUBPIX = DetectorParams(refine="subpix")
"""The coded detector's cornerSubPix settings: a chessboard's second estimate."""


def _local_step_px(obj_xy: np.ndarray, px: np.ndarray, pitch_mm: float) -> np.ndarray:
    """(K,) px: the image length of one grid step at each point, the shorter of the steps
    along x and y through the homography fitted to ``obj_xy`` (K, 2) mm -> ``px`` (K, 2)
    (rows with NaN are left out of the fit; their step is the median)."""
    good = np.isfinite(px).all(1)
    step = np.full(len(px), np.nan)
    H = None
    if good.sum() >= 4:
        H, _ = cv2.findHomography(obj_xy[good].astype(np.float64), px[good].astype(np.float64), 0)
    if H is not None:
        base = np.column_stack([obj_xy, np.ones(len(obj_xy))])
        p0 = base @ H.T
        lens = []
        for d in ((pitch_mm, 0.0), (0.0, pitch_mm)):
            p1 = (base + [d[0], d[1], 0.0]) @ H.T
            lens.append(np.linalg.norm(p1[:, :2] / p1[:, 2:] - p0[:, :2] / p0[:, 2:], axis=1))
        step = np.minimum(lens[0], lens[1])
    finite = np.isfinite(step)
    fill = float(np.median(step[finite])) if finite.any() else 20.0
    return np.where(finite, step, fill)


def _handedness(P: np.ndarray) -> float:
    """Cross product (image coordinates) of the mean column step and mean row step of a
    (rows, cols, 2) point grid: > 0 when the grid's (x, y) is the target's right-handed frame
    seen from the front (x right, y down in an upright view)."""
    with np.errstate(invalid="ignore"):
        xd = np.nanmean((P[:, 1:] - P[:, :-1]).reshape(-1, 2), axis=0)
        yd = np.nanmean((P[1:] - P[:-1]).reshape(-1, 2), axis=0)
    return float(xd[0] * yd[1] - xd[1] * yd[0])


def _arrangements(G: np.ndarray, cols: int, rows: int) -> list[np.ndarray]:
    """The right-handed arrangements (rows, cols, 2) of a detected point grid G (n0, n1, 2):
    of the eight symmetries of a rectangle, those of the target's shape whose (x, y) is a
    right-handed frame in the image. Two for cols != rows (one and its 180-degree turn)."""
    out = []
    for T in (G, G.transpose(1, 0, 2)):
        if T.shape[:2] != (rows, cols):
            continue
        for fr in (1, -1):
            for fc in (1, -1):
                P = T[::fr, ::fc]
                if _handedness(P) > 0:
                    out.append(P)
    return out


def _y_down(candidates: list[np.ndarray]) -> np.ndarray:
    """The arrangement whose +y axis points most down the image (the canonical order of a
    target that looks the same turned by 180 degrees)."""
    def down(P):
        with np.errstate(invalid="ignore"):
            return float(np.nanmean((P[1:] - P[:-1])[..., 1]))
    return max(candidates, key=down)


# --- chessboard ---------------------------------------------------------------------------------

@dataclass(frozen=True, eq=True)
class ChessboardTarget(_GridTarget):
    """A plain checkerboard: ``cols`` x ``rows`` inner corners, squares of ``square_mm``.

    Detection (:meth:`detect`): armcal's own saddle grid (the coded detector's first stages,
    detect.find_candidates / link_grid, on the image halved) when it spans exactly the board,
    else cv2.findChessboardCorners on the image halved (INTER_AREA, CALIB_CB_FAST_CHECK);
    then the orientation (colours, or canonical) and every corner refined at full resolution
    by refine_saddle. The whole board must be in view. Why this order, measured on 28 random
    1080p views (benchmarks/target_detection.py --views 28, docs/benchmarks.md): the saddle
    grid found all 28 boards in 7.7 ms CPU median (12.5 ms at most); findChessboardCorners at
    half size all 28 in 5.4 ms median but up to 0.43 s, with CALIB_CB_FAST_CHECK 27 of them,
    up to 0.89 s; at full size with its default adaptive threshold 0.18 s median and up to
    21 s.
    """

    cols: int
    rows: int
    square_mm: float
    name: str = ""
    description: str = ""
    margin_mm: float = DEFAULT_MARGIN_MM
    px_per_mm: float = DEFAULT_PX_PER_MM
    kind: ClassVar[str] = "chessboard"

    def _grid(self) -> tuple[int, int, float, float]:
        return self.cols, self.rows, self.square_mm, self.square_mm

    def _second_estimate(self, gray: np.ndarray, px: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cv2.cornerSubPix from the grid estimate where the saddle refinement does not settle
        (half window 0.2 of the local step, 2-12 px; kept when it moves less than 0.4 of the
        step), as the ChArUco target keeps OpenCV's cornerSubPix corner. The saddle's
        point-symmetry test rejects a corner whose two dark squares differ in grey, as under
        the glare of a glossy print, and there the saddle itself is pulled into the lighter of
        the two; cornerSubPix's gradient-orthogonality condition holds along the edges of an
        X-junction whatever its squares' greys. On ViSP's real set such a corner sits 0.11 px
        from the view's PnP prediction, its saddle 0.54 and OpenCV's corner 0.41 px
        (docs/vision.md, "A corner whose saddle does not settle"). :meth:`_second_fits`
        decides whether it is kept."""
        return refine_corners(gray, px, step, _SUBPIX)

    def _second_fits(self, rc: np.ndarray, px: np.ndarray, settled: np.ndarray, which: np.ndarray,
                     step: np.ndarray) -> np.ndarray:
        """A second estimate is kept where it fits the grid of its neighbours no worse than the
        view's settled corners fit theirs: its distance from the homography of its settled
        neighbours (:func:`~.neighbour_fit.neighbour_residuals`) at most the 95th percentile of
        the same distance over the settled corners. The rule scales with the view itself (its
        noise, blur, print); cornerSubPix is pulled by a shadow's or occluder's edge and by a
        glare spot's gradient inside the squares, and such a corner is refused (docs/vision.md,
        "A corner whose saddle does not settle")."""
        everyone = np.flatnonzero(settled)
        own = neighbour_residuals(rc, px, everyone, settled, step[everyone])
        own = own[np.isfinite(own)]
        if not len(own):
            return np.zeros(len(which), bool)
        res = neighbour_residuals(rc, px, which, settled, step[which])
        return np.isfinite(res) & (res <= np.percentile(own, 95))

    @property
    def size_mm(self) -> tuple[float, float]:
        """The squares area: (cols + 1) x (rows + 1) squares."""
        return (self.cols + 1) * self.square_mm, (self.rows + 1) * self.square_mm

    @property
    def colour_oriented(self) -> bool:
        """True when the colours tell the board from its 180-degree turn (cols + rows odd)."""
        return (self.cols + self.rows) % 2 == 1

    def to_dict(self) -> dict:
        return {**self._common_dict(), "cols": self.cols, "rows": self.rows,
                "square_mm": plain_number(self.square_mm), **self._print_dict()}

    def detect(self, gray: np.ndarray, centre=None) -> TargetDetection:
        t0 = time.perf_counter()
        diag: dict[str, Any] = {}
        problem = _gray_problem(gray)
        if problem:
            return _fail(problem, diag)
        G = _chessboard_saddle(gray, self.cols, self.rows, diag)
        if G is None:
            G = _chessboard_opencv(gray, self.cols, self.rows, diag)
        diag["t_grid_ms"] = 1e3 * (time.perf_counter() - t0)
        if G is None:
            return _fail(diag.get("saddle", "no chessboard found"), diag)
        candidates = _arrangements(G, self.cols, self.rows)
        if len(candidates) != 2:
            return _fail(f"the corner grid found is not a {self.cols} x {self.rows} grid", diag)
        P, why = _orient_by_colour(gray, candidates, self.colour_oriented, diag)
        if P is None:
            return _fail(why, diag)
        ids = np.arange(self.cols * self.rows, dtype=np.int64)
        return self._grid_result(gray, P.reshape(-1, 2), ids, True, diag, t0)


def _chessboard_opencv(gray: np.ndarray, cols: int, rows: int, diag: dict) -> np.ndarray | None:
    """(rows, cols, 2) full-resolution px of cv2.findChessboardCorners on the image halved
    (images under 1280 px wide: as they are), in OpenCV's order; None if it finds nothing.
    CALIB_CB_FAST_CHECK only: it gives up quickly on a frame without a board (measured: the
    whole detect on a uniform-noise frame 0.15 s CPU, 1.3 s without it), and OpenCV's default
    adaptive threshold can take seconds (the class docstring). This is the fallback, for
    boards the saddle grid misses."""
    h, w = gray.shape
    f = 2 if w >= 1280 else 1
    small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
    found, corners = cv2.findChessboardCorners(small, (cols, rows), flags=cv2.CALIB_CB_FAST_CHECK)
    if not found or corners is None or len(corners) != cols * rows:
        diag["opencv"] = "not found"
        return None
    diag["path"] = f"findChessboardCorners at 1/{f}"
    # a pixel centre of the 1/f image is the centre of f x f full pixels (INTER_AREA)
    return corners.reshape(rows, cols, 2).astype(np.float64) * f + (f - 1) / 2.0


def _chessboard_saddle(gray: np.ndarray, cols: int, rows: int, diag: dict) -> np.ndarray | None:
    """(A, B, 2) full-resolution px (NaN where a cell has no corner) of armcal's saddle grid
    (the coded detector's first stages) when it spans exactly cols x rows corners; None (and
    the reason in ``diag['saddle']``) otherwise."""
    params = DetectorParams()
    sub: dict[str, Any] = {}
    try:
        cands = find_candidates(gray, params, None, sub)
        cells, index = link_grid(cands, params, sub)
    except _NotFound as exc:            # the stage's reason
        diag["saddle"] = f"no chessboard found ({exc})"
        return None
    cells = cells - cells.min(0)
    extent = cells.max(0) + 1
    diag["saddle_grid"] = [int(extent[0]), int(extent[1])]
    if sorted(extent.tolist()) != sorted([cols, rows]):
        diag["saddle"] = (f"no complete {cols} x {rows} chessboard in view (a grid of {extent[0]} x "
                       f"{extent[1]} corners found; a chessboard needs all its corners)")
        return None
    G = np.full((int(extent[0]), int(extent[1]), 2), np.nan)
    G[cells[:, 0], cells[:, 1]] = cands.full_res(index)
    diag["path"] = "armcal saddle grid"
    return G


def _orient_by_colour(gray: np.ndarray, candidates: list[np.ndarray], by_colour: bool,
                      diag: dict) -> tuple[np.ndarray | None, str]:
    """The arrangement whose inner square (0, 0) and every (r + c) even square are dark
    (square (r+1, c+1) of the board, black when r + c is even); for a board that looks the
    same turned by 180 degrees (``by_colour`` False), the canonical one (:func:`_y_down`)."""
    contrast = [_parity_contrast(gray, P) for P in candidates]
    diag["colour_contrast"] = [round(c, 1) for c in contrast]
    if not by_colour:
        diag["orientation"] = "canonical (+y down the image; the board looks the same turned by 180 deg)"
        return _y_down(candidates), ""
    best = int(np.argmax(contrast))
    if not contrast[best] > 8.0:
        return None, "chessboard colours unreadable (no dark/light square contrast)"
    diag["orientation"] = "colour"
    return candidates[best], ""


def _parity_contrast(gray: np.ndarray, P: np.ndarray) -> float:
    """Mean grey of the inner squares whose top-left corner (r, c) has r + c odd minus that of
    those with r + c even, sampled at the squares' centres (bilinear; NaN corners skipped)."""
    c = 0.25 * (P[:-1, :-1] + P[1:, :-1] + P[:-1, 1:] + P[1:, 1:])
    r_idx, c_idx = np.indices(c.shape[:2])
    good = np.isfinite(c).all(2)
    xy = c[good].astype(np.float32)
    vals = cv2.remap(gray, xy[:, 0].reshape(1, -1), xy[:, 1].reshape(1, -1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).ravel().astype(np.float64)
    even = ((r_idx + c_idx) % 2 == 0)[good]
    if not even.any() or even.all():
        return 0.0
    return float(vals[~even].mean() - vals[even].mean())


# --- ChArUco ------------------------------------------------------------------------------------

ARUCO_DICTIONARIES = tuple(sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_")
                                  and isinstance(getattr(cv2.aruco, n), int)))
"""OpenCV's predefined ArUco / AprilTag dictionary names (cv2.aruco.DICT_*)."""


@lru_cache(maxsize=32)
def aruco_dictionary(name: str):
    """cv2.aruco.Dictionary of a predefined name (one of :data:`ARUCO_DICTIONARIES`)."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def dictionary_size(name: str) -> int:
    """Number of markers in a predefined dictionary."""
    return int(aruco_dictionary(name).bytesList.shape[0])


@lru_cache(maxsize=32)
def _charuco_board(squares_x: int, squares_y: int, square_mm: float, marker_mm: float, dictionary: str,
                   legacy: bool):
    board = cv2.aruco.CharucoBoard((squares_x, squares_y), float(square_mm), float(marker_mm),
                                   aruco_dictionary(dictionary))
    board.setLegacyPattern(bool(legacy))
    return board


@dataclass(frozen=True, eq=True)
class CharucoTarget(_GridTarget):
    """OpenCV's ChArUco board: ``squares_x`` x ``squares_y`` squares of ``square_mm``, ArUco
    markers of side ``marker_mm`` from ``dictionary`` (ids 0, 1, ... row by row) in the white
    squares; ``legacy_pattern`` selects the layout of OpenCV before 4.6.0 (it differs only
    when squares_y is even: square (0, 0) is then white and carries marker 0).

    Detection: cv2.aruco.CharucoDetector.detectBoard (markers, then the corners between
    them; where OpenCV rejects the whole board for one marker out of place, again without the
    markers :func:`consistent_markers` leaves out), then every corner refined by refine_saddle
    at full resolution and checked against the grid of its neighbours. Partial views work.
    """

    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float
    dictionary: str
    legacy_pattern: bool = False
    name: str = ""
    description: str = ""
    margin_mm: float = DEFAULT_MARGIN_MM
    px_per_mm: float = DEFAULT_PX_PER_MM
    kind: ClassVar[str] = "charuco"

    def _grid(self) -> tuple[int, int, float, float]:
        return self.squares_x - 1, self.squares_y - 1, self.square_mm, self.square_mm

    def _second_estimate(self, gray: np.ndarray, px: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's own sub-pixel corner stays where the saddle refinement does not settle (a
        corner against a marker, a blurred one): still a measurement (detectBoard refines its
        corners with cv2.cornerSubPix)."""
        return px, np.ones(len(px), bool)

    @property
    def size_mm(self) -> tuple[float, float]:
        """The squares area: squares_x x squares_y squares."""
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    @property
    def partial_views(self) -> bool:
        return True

    @property
    def n_markers(self) -> int:
        return self.squares_x * self.squares_y // 2

    def opencv_board(self):
        """The cv2.aruco.CharucoBoard (cached; treat as read-only)."""
        return _charuco_board(self.squares_x, self.squares_y, self.square_mm, self.marker_mm,
                              self.dictionary, self.legacy_pattern)

    def to_dict(self) -> dict:
        return {**self._common_dict(), "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_mm": plain_number(self.square_mm), "marker_mm": plain_number(self.marker_mm),
                "dictionary": self.dictionary, "legacy_pattern": bool(self.legacy_pattern),
                **self._print_dict()}

    def detect(self, gray: np.ndarray, centre=None) -> TargetDetection:
        t0 = time.perf_counter()
        diag: dict[str, Any] = {}
        problem = _gray_problem(gray)
        if problem:
            return _fail(problem, diag)
        board = self.opencv_board()
        detector = _charuco_detector(board)
        corners, cids, mcorners, mids = detector.detectBoard(gray)
        diag["markers"] = 0 if mids is None else int(len(mids))
        diag["opencv_corners"] = 0 if cids is None else int(len(cids))
        if (cids is None or len(cids) < MIN_POINTS) and diag["markers"] >= 2:
            # OpenCV rejects the whole board when one marker is out of place (its checkMarkers):
            # a false marker read from the background, or a second copy of an id. Leave out
            # the markers their neighbours disagree with and interpolate from the others.
            keep = consistent_markers(board, mcorners, mids)
            diag["markers_left_out"] = int(len(mids) - keep.sum())
            if diag["markers_left_out"] and keep.sum() >= 2:
                kept_corners = tuple(c for c, k in zip(mcorners, keep, strict=True) if k)
                corners, cids, _, _ = detector.detectBoard(gray, markerCorners=kept_corners,
                                                           markerIds=mids[keep])
                diag["opencv_corners"] = 0 if cids is None else int(len(cids))
        diag["t_opencv_ms"] = 1e3 * (time.perf_counter() - t0)
        if cids is None or len(cids) < MIN_POINTS:
            return _fail(f"no ChArUco board found ({diag['markers']} markers of this board, "
                         f"{diag['opencv_corners']} corners)", diag)
        ids = cids.ravel().astype(np.int64)
        px = corners.reshape(-1, 2).astype(np.float64)
        return self._grid_result(gray, px, ids, True, diag, t0)


def consistent_markers(board, marker_corners, marker_ids, tolerance: float = 0.35) -> np.ndarray:
    """(M,) bool: which of the M detected markers agree with their neighbours on the board.

    ``marker_corners``: M arrays of (1, 4, 2) px, ``marker_ids`` (M, 1), as OpenCV's marker
    detection gives them. Each marker's four corners give its own linear map from the board
    (mm) to the image (px); its local map is the median of those over it and its neighbours
    (the markers whose centres lie within three squares of its own on the board). Two
    neighbours agree when the image vector between their centres is the board vector mapped
    by the mean of their two local maps, to within ``tolerance`` of its length; a marker is
    kept when it agrees with more than half of its neighbours. A marker with no neighbour, or
    with an id not on this board, is left out (it gives no ChArUco corner)."""
    index = {int(i): k for k, i in enumerate(np.asarray(board.getIds()).ravel())}
    ids = np.asarray(marker_ids).ravel().astype(int)
    on_board = np.array([i in index for i in ids])
    if on_board.sum() < 2:
        return np.zeros(len(ids), bool)
    obj = board.getObjPoints()
    quad_px = np.array([np.asarray(c, float).reshape(4, 2) for c in marker_corners])
    quad_mm = np.array([np.asarray(obj[index[i]], float)[:, :2] if i in index else np.full((4, 2), np.nan)
                        for i in ids])
    centre_px, centre_mm = quad_px.mean(1), quad_mm.mean(1)
    # each marker's linear map board -> image (2, 2), least squares over its four corners
    d_mm, d_px = quad_mm - centre_mm[:, None], quad_px - centre_px[:, None]
    linear = np.linalg.pinv(np.nan_to_num(d_mm)) @ d_px                  # (M, 2, 2): row vectors
    board_vec = centre_mm[None] - centre_mm[:, None]                     # (M, M, 2) mm
    image_vec = centre_px[None] - centre_px[:, None]
    distance_mm = np.linalg.norm(board_vec, axis=2)
    near = (distance_mm > 0) & (distance_mm <= 3.0 * float(board.getSquareLength()))  # not the same id
    # the median map of each marker's neighbourhood: one marker's four corners are few and,
    # on a small marker, noisy, and a false marker among them moves a median little
    local = np.array([np.median(linear[row | (np.arange(len(ids)) == j)], axis=0) for j, row in enumerate(near)])
    maps = 0.5 * (local[:, None] + local[None])
    expected = np.einsum("ijk,ijkl->ijl", np.nan_to_num(board_vec), maps)
    agree = near & (np.linalg.norm(image_vec - expected, axis=2) <= tolerance * np.linalg.norm(expected, axis=2))
    return on_board & near.any(1) & (2 * agree.sum(1) > near.sum(1))


def _charuco_detector(board):
    """OpenCV's ChArUco detector with two marker settings changed from the defaults: the error
    correction rate 0.6 -> 1.0 and the marker cells sampled at 10 px instead of 4. Small, soft
    markers (a marker of half the square, seen at 5-8 px per bit) are otherwise lost: on a
    public real set (docs/real-datasets.md, rct-charuco-abb) the defaults found 277 of the 378
    corners these settings find, with no false corner here or on the other real ChArUco sets."""
    params = cv2.aruco.DetectorParameters()
    params.errorCorrectionRate = 1.0
    params.perspectiveRemovePixelPerCell = 10
    return cv2.aruco.CharucoDetector(board, cv2.aruco.CharucoParameters(), params)


# --- circles ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=True)
class CirclesTarget(_GridTarget):
    """A symmetric grid of ``cols`` x ``rows`` black discs of ``diameter_mm``, ``spacing_mm``
    centre to centre, on white; with ``origin_diameter_mm`` the disc at grid point (0, 0) is
    printed larger (robot_cal_tools' "modified circle grid"), and cols == rows is allowed.

    Detection: cv2.findCirclesGrid (CALIB_CB_SYMMETRIC_GRID, a SimpleBlobDetector that takes
    discs up to a quarter of the image); the orientation: without an origin disc canonical
    (the grid looks the same turned by 180 degrees), with one the arrangement whose (0, 0) is
    the largest of the four corner blobs, which must be clearly the largest
    (:data:`ORIGIN_BLOB_RATIO`); then the perspective shift of each disc's image centroid
    removed, each disc with its own radius. The whole grid must be in view.
    """

    cols: int
    rows: int
    spacing_mm: float
    diameter_mm: float
    name: str = ""
    description: str = ""
    margin_mm: float = DEFAULT_MARGIN_MM
    px_per_mm: float = DEFAULT_PX_PER_MM
    origin_diameter_mm: float | None = None
    kind: ClassVar[str] = "circles"

    def _grid(self) -> tuple[int, int, float, float]:
        return self.cols, self.rows, self.spacing_mm, 0.0

    def diameters_mm(self, ids=None) -> np.ndarray:
        """(K,) float64 mm: the printed diameter of the discs ``ids`` (K,) (default all)."""
        ids = self._ids(ids)
        out = np.full(len(ids), float(self.diameter_mm))
        if self.origin_diameter_mm is not None:
            out[ids == 0] = float(self.origin_diameter_mm)
        return out

    @property
    def size_mm(self) -> tuple[float, float]:
        """The disc centres' area: (cols - 1) x (rows - 1) spacings."""
        return (self.cols - 1) * self.spacing_mm, (self.rows - 1) * self.spacing_mm

    def to_dict(self) -> dict:
        origin = ({} if self.origin_diameter_mm is None else
                  {"origin_diameter_mm": plain_number(self.origin_diameter_mm)})
        return {**self._common_dict(), "cols": self.cols, "rows": self.rows,
                "spacing_mm": plain_number(self.spacing_mm), "diameter_mm": plain_number(self.diameter_mm),
                **origin, **self._print_dict()}

    def detect(self, gray: np.ndarray, centre=None) -> TargetDetection:
        t0 = time.perf_counter()
        diag: dict[str, Any] = {}
        problem = _gray_problem(gray)
        if problem:
            return _fail(problem, diag)
        h, w = gray.shape
        blobs = _blob_detector(h * w)
        found, centres = cv2.findCirclesGrid(gray, (self.cols, self.rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID,
                                             blobDetector=blobs)
        diag["t_opencv_ms"] = 1e3 * (time.perf_counter() - t0)
        if not found or centres is None or len(centres) != self.cols * self.rows:
            return _fail(f"no complete {self.cols} x {self.rows} circle grid found", diag)
        G = centres.reshape(self.rows, self.cols, 2).astype(np.float64)
        candidates = _arrangements(G, self.cols, self.rows)
        # a square grid has four right-handed arrangements, told apart only by an origin disc
        square_with_origin = self.cols == self.rows and self.origin_diameter_mm is not None
        if len(candidates) != (4 if square_with_origin else 2):
            return _fail(f"the disc grid found is not a {self.cols} x {self.rows} grid", diag)
        if self.origin_diameter_mm is None:
            diag["orientation"] = "canonical (+y down the image; the grid looks the same turned by 180 deg)"
            P = _y_down(candidates)
        else:
            oriented, why = _orient_by_origin_disc(gray, blobs, candidates, diag)
            if oriented is None:
                return _fail(why, diag)
            P = oriented
        px = P.reshape(-1, 2)
        ids = np.arange(self.cols * self.rows, dtype=np.int64)
        px, diag["centroid_shift_px"] = _unbias_disc_centres(self.object_points(ids)[:, :2], px,
                                                             0.5 * self.diameters_mm(ids))
        return self._grid_result(gray, px, ids, False, diag, t0)


ORIGIN_BLOB_RATIO = 1.25
"""A circle grid's origin disc is told when its blob is at least this many times the size
(diameter) of each of the three other corner discs' blobs. On rct-circles-10x10 (a print of
2 x the diameter) the ratio seen is 1.55 to 2.4 (docs/benchmarks.md)."""


def _orient_by_origin_disc(gray: np.ndarray, blobs, candidates: list[np.ndarray],
                           diag: dict) -> tuple[np.ndarray | None, str]:
    """The arrangement (rows, cols, 2) among ``candidates`` whose point (0, 0) has the clearly
    largest blob (:func:`_corner_blob_size`): of the grid's four corners for a square grid, of
    two opposite ones otherwise (the other two are no right-handed arrangement's (0, 0)); None
    and the reason when none is clearly the largest."""
    origins = [_corner_blob_size(gray, blobs, P) for P in candidates]   # one corner per arrangement
    order = np.argsort(origins)[::-1]
    diag["corner_blob_px"] = [round(origins[i], 2) for i in order]
    if len(origins) < 2 or not origins[order[0]] >= ORIGIN_BLOB_RATIO * origins[order[1]]:
        seen = ", ".join(f"{v:.1f}" for v in sorted(origins, reverse=True))
        return None, (f"no corner disc clearly the largest (corner blobs {seen} px across; the origin disc "
                      f"needs {ORIGIN_BLOB_RATIO:g} x the next)")
    diag["orientation"] = "origin disc (the largest corner blob is (0, 0))"
    return candidates[int(order[0])], ""


def _corner_blob_size(gray: np.ndarray, blobs, P: np.ndarray) -> float:
    """The size (diameter, px; 0 when none) of the blob at point (0, 0) of the disc grid ``P``
    (rows, cols, 2) px: the blob detector ``blobs`` (findCirclesGrid's, which gives centres,
    not sizes) run on the image around it, 1.5 grid steps each way, the blob nearest to it
    within half a step. On rct-circles-10x10 the whole detection takes 16 ms CPU per view this
    way and 22 ms with the blob detector run on the whole image again; the origin blob is 1.55
    to 2.4 x the next corner's one way, 1.44 to 2.35 x the other."""
    centre = P[0, 0]
    step = max(float(np.linalg.norm(P[0, 1] - centre)), float(np.linalg.norm(P[1, 0] - centre)))
    half = int(np.ceil(1.5 * step))
    h, w = gray.shape
    x0, y0 = max(0, int(centre[0]) - half), max(0, int(centre[1]) - half)
    x1, y1 = min(w, int(centre[0]) + half + 1), min(h, int(centre[1]) + half + 1)
    keypoints = blobs.detect(np.ascontiguousarray(gray[y0:y1, x0:x1]))
    if not keypoints:
        return 0.0
    xy = np.array([k.pt for k in keypoints], np.float64) + (x0, y0)
    near = np.linalg.norm(xy - centre, axis=1)
    k = int(np.argmin(near))
    return float(keypoints[k].size) if near[k] <= 0.5 * step else 0.0


def _blob_detector(image_area_px: int):
    """OpenCV's SimpleBlobDetector with its defaults except the area range: discs of 16 px^2
    up to a quarter of the image (the default stops at 5000 px^2, an 80 px disc)."""
    p = cv2.SimpleBlobDetector.Params()
    p.minArea = 16.0
    p.maxArea = float(image_area_px) / 4.0
    return cv2.SimpleBlobDetector.create(p)


def _unbias_disc_centres(obj_xy: np.ndarray, px: np.ndarray, radius_mm: float | np.ndarray,
                         passes: int = 2) -> tuple[np.ndarray, float]:
    """Image positions of the disc centres from blob centroids ``px`` (K, 2) of discs at
    ``obj_xy`` (K, 2) mm of radius ``radius_mm`` (one for all, or (K,), each disc's own).

    A disc's image under a perspective map H is an ellipse whose centre is not the image of
    the disc's centre (the near half looks larger). The ellipse's centre is the pole of the
    line at infinity, H Q^-1 H^T (0, 0, 1) with Q the disc's conic, in closed form below; the
    difference to H (c, 1) is taken off each centroid. H is fitted to the centroids, then to
    the corrected centres. Returns the centres (K, 2) and the largest shift (px).
    """
    out = px.copy()
    shift = np.zeros_like(px)
    for _ in range(passes):
        H, _ = cv2.findHomography(obj_xy.astype(np.float64), out, 0)
        if H is None:
            return px, 0.0
        cx, cy = obj_xy[:, 0], obj_xy[:, 1]
        h3 = H[2]
        # Q^-1 = T diag(1, 1, -1/r^2) T^T with T the translation to the centre c
        wgt = -(h3[0] * cx + h3[1] * cy + h3[2]) / np.asarray(radius_mm, np.float64) ** 2
        v = np.column_stack([h3[0] + cx * wgt, h3[1] + cy * wgt, wgt])
        e = v @ H.T
        c = np.column_stack([cx, cy, np.ones(len(cx))]) @ H.T
        shift = e[:, :2] / e[:, 2:] - c[:, :2] / c[:, 2:]
        out = px - shift
    return out, float(np.abs(shift).max()) if len(shift) else 0.0


# --- parsing ------------------------------------------------------------------------------------

_COMMON_KEYS = {"type", "name", "description", "margin_mm", "px_per_mm", "origin_px", "page_mm", "size_mm"}
"""Keys every standard target takes; origin_px, page_mm, size_mm are written into layout.yaml
by ``armcal board generate`` (informational: checked as two numbers, then ignored)."""


def _common(f: Fields) -> dict:
    for key in ("origin_px", "page_mm", "size_mm"):
        if f.has(key):
            f.numbers(key, length=2, min=0.0, max=MAX_ORIGIN_PX if key == "origin_px" else MAX_PAGE_MM)
    return {"name": f.text("name", ""), "description": f.text("description", ""),
            "margin_mm": f.number("margin_mm", DEFAULT_MARGIN_MM, min=MIN_MARGIN_MM, max=1000.0),
            "px_per_mm": f.number("px_per_mm", DEFAULT_PX_PER_MM, min=0.1, max=100.0)}


def _count(f: Fields, key: str, least: int, what: str) -> int:
    value = f.raw(key)
    if isinstance(value, int) and not isinstance(value, bool):   # messages that say why
        if value < least:
            raise f.error(key, f"too few {what}: at least {least}, got {value}")
        if value > MAX_GRID:
            raise f.error(key, f"at most {MAX_GRID} {what}, got {value}")
    return f.integer(key, min=least, max=MAX_GRID)


def _not_square(f: Fields, cols: int, rows: int, what: str, other: str = "") -> None:
    if cols == rows:
        raise f.error("rows", f"cols = rows = {rows}: a square grid of {what} looks the same turned by "
                              f"90 deg, so its ids could not be told apart; use different counts (e.g. 9 and 6){other}")


def _chessboard(f: Fields) -> ChessboardTarget:
    f.unknown_keys(_COMMON_KEYS | {"cols", "rows", "square_mm"})
    cols = _count(f, "cols", 3, "inner corners per row (cols)")
    rows = _count(f, "rows", 3, "inner corners per column (rows)")
    _not_square(f, cols, rows, "corners")
    return ChessboardTarget(cols, rows, f.number("square_mm", min=0.1, max=MAX_SQUARE_MM), **_common(f))


def _charuco(f: Fields) -> CharucoTarget:
    f.unknown_keys(_COMMON_KEYS | {"squares_x", "squares_y", "square_mm", "marker_mm", "dictionary",
                                   "legacy_pattern"})
    sx = _count(f, "squares_x", 3, "squares along x (3 x 3 squares give the fewest corners, 4)")
    sy = _count(f, "squares_y", 3, "squares along y (3 x 3 squares give the fewest corners, 4)")
    square = f.number("square_mm", min=0.1, max=MAX_SQUARE_MM)
    marker = f.number("marker_mm", min=0.01, max=MAX_SQUARE_MM)
    if marker >= square:
        raise f.error("marker_mm", f"{marker:g} mm must be smaller than square_mm ({square:g} mm): "
                                   "the marker sits inside a white square")
    name = f.text("dictionary")
    if name not in ARUCO_DICTIONARIES:
        raise f.error("dictionary", f"unknown ArUco dictionary {name[:40]!r} (OpenCV's predefined names, "
                                    "e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250, DICT_APRILTAG_36h11)")
    need, have = sx * sy // 2, dictionary_size(name)
    if need > have:
        raise f.error("dictionary", f"a {sx} x {sy} ChArUco board needs {need} markers, {name} has "
                                    f"only {have}: use a larger dictionary or fewer squares")
    return CharucoTarget(sx, sy, square, marker, name, f.flag("legacy_pattern", False), **_common(f))


MIN_ORIGIN_RATIO = 1.5
"""origin_diameter_mm at least this many times diameter_mm: detection needs its blob
ORIGIN_BLOB_RATIO x the other corners' and a tilted view shrinks the far discs' blobs."""


def _circles(f: Fields) -> CirclesTarget:
    f.unknown_keys(_COMMON_KEYS | {"cols", "rows", "spacing_mm", "diameter_mm", "origin_diameter_mm"})
    cols = _count(f, "cols", 3, "discs per row (cols)")
    rows = _count(f, "rows", 3, "discs per column (rows)")
    with_origin = f.has("origin_diameter_mm")
    if not with_origin:
        _not_square(f, cols, rows, "discs", " or a larger origin disc (origin_diameter_mm)")
    spacing = f.number("spacing_mm", min=0.1, max=MAX_SQUARE_MM)
    diameter = f.number("diameter_mm", 0.5 * spacing, min=0.01, max=MAX_SQUARE_MM)
    if not 0.1 * spacing <= diameter <= 0.8 * spacing:
        raise f.error("diameter_mm", f"expected {0.1 * spacing:g} to {0.8 * spacing:g} mm (0.1 to 0.8 x "
                                     f"spacing_mm, so neighbouring discs stay apart), got {diameter:g}")
    origin = None
    if with_origin:
        origin = f.number("origin_diameter_mm", min=0.01, max=MAX_SQUARE_MM)
        least = MIN_ORIGIN_RATIO * diameter
        if not least <= origin <= spacing:
            raise f.error("origin_diameter_mm", f"expected {least:g} to {spacing:g} mm ({MIN_ORIGIN_RATIO:g} x "
                                                f"diameter_mm, so it stays clearly the largest disc in a tilted "
                                                f"view, to spacing_mm, so it stays apart from its neighbours and "
                                                f"on the print), got {origin:g}")
    return CirclesTarget(cols, rows, spacing, diameter, **_common(f), origin_diameter_mm=origin)


StandardTarget = ChessboardTarget | CharucoTarget | CirclesTarget
"""The targets printed by target_files.py (every kind but coded)."""

_PARSERS = {"chessboard": _chessboard, "charuco": _charuco, "circles": _circles}


def target_from_dict(data: Any, source: str = "board") -> Target:
    """The target of a parsed spec or layout.yaml mapping; ``type`` absent means coded (a
    coded layout.yaml, with ``bits``, or a coded board spec). Errors (ConfigError, one line)
    name ``source`` and the key; a coded spec that cannot be coded uniquely is a VisionError."""
    f = Fields(data, source)
    kind = f.text("type", "coded", choices=TARGET_KINDS)
    if kind == "coded":
        if "bits" in data:
            return CodedTarget(BoardLayout.from_dict(data, source))
        spec = BoardSpec.from_dict(data, source)
        return CodedTarget(build_layout(spec), spec)
    return _PARSERS[kind](f)
