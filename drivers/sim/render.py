"""Synthetic camera images of the coded board, for tests, benchmarks and the simulated cell.

The board is evaluated analytically (no texture): every pixel corner's ray is undistorted
once per camera (``cv2.undistortPointsIter`` to 1e-10 px, cached with the other per-camera
maps) and intersected with the print for the pose at hand: the plane z = 0 is one homography
of the rays (``cv2.perspectiveTransform``), into which a print's scale folds (it is affine in
the plane); a bent print (:class:`~armcal.calibration.vision.print_shape.PrintShape`) adds
a smooth displacement, solved exactly on a grid of nodes 8 pixel corners apart (4 or 2
where the grid's own second differences say bilinear interpolation would err by more than
0.002 px) and interpolated in between by ``cv2.resize``. The printed pattern is read there: a table of the print's
colour per 1/16 of a square, looked up with one ``cv2.remap`` (cells a mark's arc crosses get
the exact half-disc test). Pixels whose four corners see the same colour in the same square
take it. A pixel that one straight square edge crosses gets its exact area coverage (the
edge's position over the pixel's parallelogram footprint), and so does a pixel holding one
square corner (the four quadrants' areas: the footprint clipped by the two edge lines); the
others (mark outlines, the page edge, footprints too large to tell) are area sampled on a
``supersample`` x ``supersample`` grid (marks and page edge at half of it) bilinearly placed
between their corners. Every visible board corner lands
within 0.005 px of ``cv2.projectPoints`` of the print's true corner (tests/test_render.py:
worst 0.001 px over near, far, tilted and rolled views of the realistic bent print).

A frame is its scene (:func:`render_scene`: grey levels, blur, vignetting; float32) through
the sensor (:func:`sensor_image`: exposure gain, noise, 8 bits), both in four horizontal
bands on as many threads as there are cores (the image does not depend on how many)::

    img = render_view(layout, camera, T_board_cam, blur_px=0.6, noise_sigma=2.0,
                      rng=np.random.default_rng(1), print_shape=None)   # (h, w) uint8
    scene = render_scene(layout, camera, T_board_cam, blur_px=0.6)   # a camera standing still:
    img = sensor_image(scene, noise_sigma=2.0, rng=rng)              # one scene, many frames
    ids, uv = visible_corners(layout, camera, T_board_cam)   # ground truth for detectors

Pixel convention: OpenCV's (pixel centres at integers), so ``uv`` from ``cv2.projectPoints``
lands exactly on the rendered corners. Grey levels before exposure and vignetting: black
print ``BLACK_LEVEL``, white print and margin ``WHITE_LEVEL``, beyond the page
``BACKGROUND_LEVEL`` (mid grey); rays that miss the board plane or meet it behind the camera
are background.

Differences from a real camera: no motion blur, no rolling shutter, no lens flare, no defocus
varying with depth (blur is one Gaussian), the print is matte (its shape is what
``print_shape`` says, flat by default).
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict

import numpy as np

from armcal.calibration.poses import look_at
from armcal.cell_config.errors import VisionError

from ...calibration.vision.board import BoardLayout
from ...calibration.vision.camera_model import CameraModel

BLACK_LEVEL = 30.0
WHITE_LEVEL = 220.0
BACKGROUND_LEVEL = 128.0
_UNDISTORT_EPS_PX = 1e-10
_CHUNK = 1 << 14
_CACHE_SIZE = 3
_EDGE_FOOTPRINT_MM = 2.0
"""Pixels straddling one straight square edge get the exact area coverage only when their
footprint on the print is smaller than this (the half-disc marks keep 0.2 s = 4 mm clear of
every edge of the default board); larger footprints are area sampled."""


class _CameraTables:
    """What the renderer precomputes once per camera model (cached for the last few).

    rays: (h+1, w+1, 2) float64 undistorted normalised coordinates of every pixel corner.
    rays32: the same as float32, (h+1)*(w+1) x 1 x 2, the per-frame working copy.
    box: (4, 2) corners of the bounding box of the rays (a linear function's extremes).
    r2: (h, w) float32 squared radius from the principal point over the half diagonal.
    max_radius: largest ray radius (the lens' field of view).
    """

    def __init__(self, camera: CameraModel):
        import cv2

        w, h = camera.image_size
        # every pixel corner, written in place (a fresh 33 MB array is paid for page by page:
        # meshgrids and stacks of it took most of the table's second)
        pts = np.empty((h + 1, w + 1, 2))
        pts[..., 0] = np.arange(w + 1, dtype=np.float64) - 0.5
        pts[..., 1] = (np.arange(h + 1, dtype=np.float64) - 0.5)[:, None]
        pts = pts.reshape(-1, 1, 2)
        rays = np.empty_like(pts)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, _UNDISTORT_EPS_PX)

        def undistort(part):
            a, b = part
            cv2.undistortPointsIter(pts[a:b], camera.camera_matrix, camera.dist_coeffs, None, None, criteria,
                                    dst=rays[a:b])

        # point by point, so in parts on the band threads
        edges = np.linspace(0, len(pts), _BANDS + 1).astype(int)
        _in_bands(undistort, list(zip(edges[:-1], edges[1:], strict=True)))
        rays = rays.reshape(h + 1, w + 1, 2)
        self.rays: np.ndarray | None = rays
        self.rays32 = rays.astype(np.float32).reshape(-1, 1, 2)
        x, y = rays[..., 0], rays[..., 1]
        lo, hi = (float(x.min()), float(y.min())), (float(x.max()), float(y.max()))
        self.box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]])
        cx, cy = camera.principal_point
        pu, pv = np.arange(w) - cx, (np.arange(h) - cy)[:, None]
        self.r2 = ((pu * pu + pv * pv) / (0.25 * (w * w + h * h))).astype(np.float32)
        self.max_radius = float(np.sqrt(np.max(x * x + y * y)))
        self.shape = (h + 1, w + 1)
        self._camera = camera
        self._nodes: dict[int, np.ndarray] = {}
        self._nodes_lock = threading.Lock()

    @classmethod
    def adopted(cls, camera: CameraModel, rays32: np.ndarray, box: np.ndarray) -> _CameraTables:
        """Tables made from another process's ``rays32`` and ``box`` (see
        :func:`adopt_camera_tables`): what the band renderer reads, without undistorting
        again. No float64 ``rays``, so no :func:`pixel_corner_rays` from them."""
        w, h = camera.image_size
        self = cls.__new__(cls)
        self.rays = None
        self.rays32 = rays32.reshape(-1, 1, 2)
        self.box = np.asarray(box, dtype=np.float64).reshape(4, 2)
        cx, cy = camera.principal_point
        pu, pv = np.arange(w) - cx, (np.arange(h) - cy)[:, None]
        self.r2 = ((pu * pu + pv * pv) / (0.25 * (w * w + h * h))).astype(np.float32)
        self.max_radius = float("nan")
        self.shape = (h + 1, w + 1)
        self._camera = camera
        self._nodes = {}
        self._nodes_lock = threading.Lock()
        return self

    def node_rays(self, n: int) -> np.ndarray:
        """(rows, cols, 2) float64 undistorted rays of the bent print's interpolation grid of
        step ``n`` pixel corners: node (i, j) sits at pixel corner (n i - n/2 - 1/2, n j - n/2 -
        1/2) (row, column; half way between corners, the first ones outside the image), where
        ``cv2.resize`` by ``n`` puts a source pixel (see :func:`_bend_displacement`). Built once
        per step; the same corner coordinates as ``rays`` otherwise."""
        with self._nodes_lock:
            hit = self._nodes.get(n)
        if hit is not None:
            return hit
        import cv2

        camera = self._camera
        rows, cols = (_grid_nodes(self.shape[0], n), _grid_nodes(self.shape[1], n))
        u = n * np.arange(cols, dtype=np.float64) - n / 2 - 1.0       # pixel = corner - 1/2
        v = n * np.arange(rows, dtype=np.float64) - n / 2 - 1.0
        uu, vv = np.meshgrid(u, v)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, _UNDISTORT_EPS_PX)
        pts = np.stack([uu, vv], axis=-1).reshape(-1, 1, 2)
        rays = cv2.undistortPointsIter(pts, camera.camera_matrix, camera.dist_coeffs, None, None,
                                       criteria).reshape(rows, cols, 2)
        with self._nodes_lock:
            self._nodes[n] = rays
        return rays


def _grid_nodes(corners: int, n: int) -> int:
    """Nodes of a step-n interpolation grid (see _CameraTables.node_rays) covering ``corners``
    pixel corners: up-sampled by ``cv2.resize``, corner p of the grid lands at output p + n,
    and every corner must lie between two nodes (none extrapolated)."""
    return int(np.ceil((corners + n - 0.5) / n + 0.5))


class _Cache:
    """A small thread-safe least-recently-used store of precomputed tables (the render
    threads share them). Two threads asking for a missing entry at once both build it; the
    tables are pure functions of their key, so either result is the same."""

    def __init__(self, size: int):
        self.size = int(size)
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key, build):
        """The entry for ``key``, built by ``build()`` (no arguments) when missing."""
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                self._entries.move_to_end(key)
                return hit
        value = build()
        with self._lock:
            self._entries[key] = value
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return value


_camera_cache = _Cache(_CACHE_SIZE)


def pixel_corner_rays(camera: CameraModel) -> np.ndarray:
    """(h+1, w+1, 2) float64 undistorted normalised coordinates (x/z, y/z) of every pixel
    corner (u, v) = (-0.5 .. w-0.5, -0.5 .. h-0.5). Cached for the last few cameras."""
    rays = _camera_tables(camera).rays
    if rays is None:
        raise VisionError("pixel_corner_rays: this process's tables of the camera were adopted "
                          "(adopt_camera_tables) and hold only the float32 rays")
    return rays


def _camera_tables(camera: CameraModel) -> _CameraTables:
    return _camera_cache.get(camera.key(), lambda: _CameraTables(camera))


def camera_table_arrays(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """The renderer's per-camera ray table as arrays another process can adopt
    (:func:`adopt_camera_tables`) instead of building its own (about a second of CPU at
    1080p): ``rays32``, ((h+1)*(w+1), 1, 2) float32 undistorted normalised coordinates of
    every pixel corner, and ``box``, (4, 2) float64 corners of their bounding box."""
    tables = _camera_tables(camera)
    return tables.rays32, tables.box


def adopt_camera_tables(camera: CameraModel, rays32: np.ndarray, box: np.ndarray) -> None:
    """Use ``rays32`` and ``box`` (:func:`camera_table_arrays` of the same camera, e.g. a
    shared-memory map of another process's) as this process's tables of ``camera``: renders
    are then bit for bit those of the process that built them."""
    w, h = camera.image_size
    rays32 = np.asarray(rays32)
    if rays32.dtype != np.float32 or rays32.size != 2 * (w + 1) * (h + 1):
        raise VisionError(f"adopt_camera_tables: expected {(w + 1) * (h + 1)} float32 rays for a "
                          f"{w}x{h} camera, got {rays32.size // 2} {rays32.dtype}")
    tables = _CameraTables.adopted(camera, rays32, box)
    _camera_cache.get(camera.key(), lambda: tables)


def _check_pose(T_board_cam: np.ndarray) -> np.ndarray:
    T = np.asarray(T_board_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VisionError(f"T_board_cam must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise VisionError("T_board_cam rotation is not a proper rotation matrix")
    return T


_MISS_MM = -1.0e6
"""Board coordinate given to rays that miss the plane: far off any page, and far enough that
every area sample interpolated towards it is off the page too (bilinear weights >= 1/256)."""
_SHAPE_ITERATIONS = 3
"""Fixed-point steps of the ray / bent-print intersection: each shrinks the error by the
print's slope times the ray's obliqueness (< 0.01), so 3 leave < 1e-6 mm."""


def _board_points(tables, T: np.ndarray, print_shape=None, rows: tuple[int, int] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """X, Y: the two planes of :func:`_board_xy` (views)."""
    XY = _board_xy(tables, T, print_shape, rows)
    return XY[..., 0], XY[..., 1]


def _board_xy(tables, T: np.ndarray, print_shape=None, rows: tuple[int, int] | None = None) -> np.ndarray:
    """Layout coordinates (X, Y) (mm, float32, (h+1, w+1, 2)) of the print each pixel corner sees
    (``rows`` = (r0, r1): only corner rows r0..r1-1, for a _CameraTables).

    The map from normalised image coordinates d = (x, y, 1) to the plane z = 0 is the
    homography rows (C_x r3 - C_z r1, C_y r3 - C_z r2, r3) with r_i the rows of R_board_cam;
    the ray meets the plane in front of the camera when -C_z * (r3 . d) > 0, else
    X = Y = _MISS_MM. That test is linear in d, so when it holds at the corners of the rays'
    bounding box it holds for every ray and is skipped. A bent print (``print_shape``) is met
    by fixed-point iteration from the plane: X = X0 + Z(x, y) * (X0 - C_x) / -C_z, where Z is
    the print's height at the layout point (x, y) under the current estimate; the result is
    mapped back through the print's scale to layout coordinates.
    ``tables`` is a _CameraTables or a (..., 2) array of rays (float64 or float32).
    """
    import cv2

    if isinstance(tables, _CameraTables):
        rays, box, shape = tables.rays32, tables.box, tables.shape
        if rows is not None:
            r0, r1 = rows
            rays = rays[r0 * shape[1]:r1 * shape[1]]
            shape = (r1 - r0, shape[1])
    else:
        rays = np.ascontiguousarray(tables, dtype=np.float64)
        shape = rays.shape[:-1]
        rays = rays.reshape(-1, 1, 2)
        box = None
    R, C = T[:3, :3], T[:3, 3]
    H = np.stack([C[0] * R[2] - C[2] * R[0], C[1] * R[2] - C[2] * R[1], R[2]])
    grid = isinstance(tables, _CameraTables) and print_shape is not None and not print_shape.exact
    if grid:
        # straight to layout coordinates: the print's scale is affine in the plane, so it
        # joins the homography; a bend is a smooth correction added below
        H = _layout_of_plane(print_shape) @ H
    XY = cv2.perspectiveTransform(rays, H).reshape(*shape, 2)
    X, Y = XY[..., 0], XY[..., 1]
    all_hit = False
    if box is not None:
        # -C_z (r3 . d) > 0 is linear in d, so over the rays (the undistorted image of a pixel
        # rectangle) it is least on their border: test the bounding box, then the border rays
        all_hit = bool(np.all(-C[2] * (box @ R[2, :2] + R[2, 2]) > 0))
        if not all_hit:
            grid2 = rays.reshape(*shape, 2)
            edge = np.concatenate([grid2[0], grid2[-1], grid2[:, 0], grid2[:, -1]]).astype(np.float64)
            all_hit = bool(np.all(-C[2] * (edge @ R[2, :2] + R[2, 2]) > 0))
    miss = None
    if not all_hit:
        # -C_z (r3 . d), one pass over the rays
        side = (-C[2] * np.array([[R[2, 0], R[2, 1], R[2, 2]]])).astype(rays.dtype)
        miss = (cv2.transform(rays, side).reshape(shape) <= 0)
    if print_shape is not None and not print_shape.exact and not (grid and print_shape.flat):
        if grid:    # a camera's tables: solved on a coarse grid, the displacement interpolated
            # (grid nodes whose rays miss the plane give a displacement of no meaning, which
            # only reaches pixels next to the horizon)
            r0 = 0 if rows is None else rows[0]
            np.add(XY, _bend_displacement(tables, H, r0, XY.shape[:2], C, print_shape), out=XY)
        else:       # a plain array of rays: at every ray
            if miss is not None:
                X[miss] = 0.0
                Y[miss] = 0.0
            XY = np.stack(_on_print(X, Y, C, print_shape), axis=-1)
    if miss is not None:
        np.copyto(XY, np.asarray(_MISS_MM, XY.dtype), where=miss[..., None])
    return XY


_SHAPE_STEP = 8
"""Largest pixel-corner spacing of the grid on which a bent print's ray intersection is
solved (halved while its interpolation error is estimated above _BEND_BUDGET_PX; bands start
on multiples of it). The displacement a bend causes is smooth over the image, so it is
interpolated bilinearly in between (tests/test_render.py: under 0.005 px at every corner even
for a print waving 0.1 mm at a 150 mm wavelength; the shipped cells' bows, twists and
waviness take the full step)."""


def _layout_of_plane(shape) -> np.ndarray:
    """(3, 3) affine map from board-plane points (mm) to the layout point whose ink is there
    on a flat print of ``shape``'s scale (:meth:`PrintShape.to_layout_xy`)."""
    cx, cy = shape.centre
    ix, iy = 1.0 / (1.0 + shape.scale_x), 1.0 / (1.0 + shape.scale_y)
    return np.array([[ix, 0.0, cx * (1.0 - ix)], [0.0, iy, cy * (1.0 - iy)], [0.0, 0.0, 1.0]])


def _bend_displacement(tables: _CameraTables, H: np.ndarray, r0: int, shape, C, print_shape) -> np.ndarray:
    """(rows, cols, 2) float32 displacement of the layout point a bent print shows along the
    rays of pixel-corner rows r0 .. r0 + rows - 1 (a band; r0 a multiple of _SHAPE_STEP),
    whose flat-print layout points are ``H`` (3, 3) of the rays.

    The displacement is smooth over the image: it is solved exactly (:func:`_on_print`) at
    the nodes of a grid of step n pixel corners (:meth:`_CameraTables.node_rays`) and
    interpolated bilinearly in between by ``cv2.resize`` (an n-fold up-sampling, exact at the
    nodes; several times faster than a remap, which reads a map per pixel). The error of
    bilinear interpolation, (h_u^2 |D_uu| + h_v^2 |D_vv|) / 8, is estimated from the second
    differences of the grid at n = _SHAPE_STEP; it scales with n^2, so n is the largest of
    8, 4, 2 whose estimate is below _BEND_BUDGET_PX (2 if none is). tests/test_render.py
    measures the error against the exact intersection at every corner."""
    import cv2

    cx, cy = print_shape.centre
    rows, cols = int(shape[0]), int(shape[1])

    def solve(n):
        m0 = r0 // n
        nodes = tables.node_rays(n)[m0:m0 + _grid_nodes(rows, n), :_grid_nodes(cols, n)]
        flat = cv2.perspectiveTransform(np.ascontiguousarray(nodes).reshape(-1, 1, 2), H).reshape(nodes.shape)
        xl, yl = flat[..., 0], flat[..., 1]
        x, y = _on_print(cx + (xl - cx) * (1.0 + print_shape.scale_x), cy + (yl - cy) * (1.0 + print_shape.scale_y),
                         C, print_shape)
        return np.stack([x - xl, y - yl], axis=-1), xl, yl

    n = _SHAPE_STEP
    D, xl, yl = solve(n)
    est = _interpolation_error_px(D, xl, yl, n, print_shape.size_mm)
    while n > 2 and est > _BEND_BUDGET_PX:
        n //= 2
        est /= 4.0
    if n != _SHAPE_STEP:
        D = solve(n)[0]
    D = D.astype(np.float32)
    fine = cv2.resize(D, (D.shape[1] * n, D.shape[0] * n), interpolation=cv2.INTER_LINEAR)
    return fine[n:n + rows, n:n + cols]


_BEND_BUDGET_PX = 2.0e-3
"""Largest estimated interpolation error (px) of a bent print's displacement grid. The
estimate overstates the true error about twice (tests/test_render.py measures the true one:
under 0.005 px at every corner of the squares area, 99 % under 0.001 px)."""


def _interpolation_error_px(D, xl, yl, n: int, size_mm) -> float:
    """Estimated worst bilinear interpolation error (px) of the grid values D (r, c, 2) at
    nodes n pixel corners apart, with node layout coordinates xl, yl (r, c): per cell, (|second
    difference along u| + |along v|) / 8 (mm, the worse component) over the footprint of a
    pixel there (the shorter node spacing / n, mm per px). Only cells on the squares area
    (and 5 % around it) count, where the corners are: farther out the height is held
    constant, and rays that miss the plane have no meaningful point."""
    a = np.abs(D[:, 2:] - 2.0 * D[:, 1:-1] + D[:, :-2])
    b = np.abs(D[2:] - 2.0 * D[1:-1] + D[:-2])
    d2u = np.maximum(a[..., 0], a[..., 1])[1:-1]                                       # (r-2, c-2)
    d2v = np.maximum(b[..., 0], b[..., 1])[:, 1:-1]
    e = (d2u + d2v) / 8.0
    step_u = np.hypot(np.diff(xl, axis=1), np.diff(yl, axis=1))                         # (r, c-1)
    step_v = np.hypot(np.diff(xl, axis=0), np.diff(yl, axis=0))                         # (r-1, c)
    step = np.minimum(np.minimum(step_u[1:-1, :-1], step_u[1:-1, 1:]),
                      np.minimum(step_v[:-1, 1:-1], step_v[1:, 1:-1]))
    W, H = float(size_mm[0]), float(size_mm[1])
    near = (xl > -0.05 * W) & (xl < 1.05 * W) & (yl > -0.05 * H) & (yl < 1.05 * H)
    near = (near[:-2, 1:-1] & near[2:, 1:-1] & near[1:-1, :-2] & near[1:-1, 2:] & near[1:-1, 1:-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (e / step)[near]
    ratio = ratio[np.isfinite(ratio)]
    return float(n * ratio.max()) if ratio.size else 0.0


def _on_print(X0, Y0, C, shape):
    """Layout coordinates of the bent, scaled print along the rays through the board-plane
    points (X0, Y0, 0) (mm)."""
    if shape.flat:
        x, y = shape.to_layout_xy(X0, Y0)
        return x.astype(X0.dtype, copy=False), y.astype(X0.dtype, copy=False)
    Z = _bend_height(X0.astype(np.float64), Y0.astype(np.float64), C, shape)
    X = X0 + Z * (X0 - C[0]) * (-1.0 / C[2])
    Y = Y0 + Z * (Y0 - C[1]) * (-1.0 / C[2])
    x, y = shape.to_layout_xy(X, Y)
    return x.astype(X0.dtype, copy=False), y.astype(X0.dtype, copy=False)


def _bend_height(X0, Y0, C, shape):
    """Height Z (mm) of the bent print where each ray through the plane point (X0, Y0, 0)
    meets it: fixed-point iteration X = X0 + Z(layout(X, Y)) * (X0 - C_x) / -C_z (Y alike).
    Rays that meet no sensible point (far off the page, grazing) get Z = 0."""
    kx = (X0 - C[0]) * (-1.0 / C[2])
    ky = (Y0 - C[1]) * (-1.0 / C[2])
    W, H = shape.size_mm
    X, Y = X0, Y0
    Z = np.zeros_like(X0)
    for _ in range(_SHAPE_ITERATIONS):
        x, y = shape.to_layout_xy(X, Y)
        # far off the print (background) the height is held at the page's edge value
        Z = shape.height(np.clip(x, -0.25 * W, 1.25 * W), np.clip(y, -0.25 * H, 1.25 * H))
        X = X0 + Z * kx
        Y = Y0 + Z * ky
    bad = ~(np.isfinite(Z) & np.isfinite(X) & np.isfinite(Y)) | (np.abs(Z * kx) > 50) | (np.abs(Z * ky) > 50)
    Z = np.asarray(Z, dtype=float)
    Z[bad] = 0.0
    return Z


_LEVELS = np.array([BLACK_LEVEL, WHITE_LEVEL, BACKGROUND_LEVEL], dtype=np.float32)
_LEVELS_LUT = np.zeros((1, 256), np.float32)
_LEVELS_LUT[0] = np.append(_LEVELS, 0.0)[np.minimum(np.arange(256) & 3, 3)]   # code -> level


def _levels(layout: BoardLayout, X: np.ndarray, Y: np.ndarray, marks: bool, XY=None) -> np.ndarray:
    """Grey levels (float32) of the print at board points X, Y (mm; XY: both as (..., 2))."""
    return _LEVELS[_classes(layout, X, Y, marks, XY)]


def render_view(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, *,
                supersample: int = 4, blur_px: float = 0.0, noise_sigma: float = 0.0,
                vignetting: float = 0.0, exposure: float = 1.0, marks: bool = True,
                rng: np.random.Generator | None = None, print_shape=None) -> np.ndarray:
    """The board as ``camera`` sees it from ``T_board_cam``.

    Args:
        layout: the board.
        camera: intrinsics and distortion; the image has its image_size.
        T_board_cam: (4, 4) maps camera points (mm) to board points (mm); the camera looks
            along its +z, so a camera in front of the board has T[2, 3] < 0.
        supersample: samples per axis in pixels that straddle a mark or the page edge, or a
            square corner or edge with a footprint too large for the exact coverage (1..16);
            pixels that one straight square edge crosses, or that hold one square corner,
            get their exact area coverage instead.
        blur_px: sigma (px) of a Gaussian optical blur, 0 for none.
        noise_sigma: sigma of additive Gaussian sensor noise in grey levels, 0 for none.
        vignetting: fractional darkening at the image corners: gain 1 - vignetting * r^2, r
            the distance from the principal point over the half diagonal (0..1).
        exposure: gain on every grey level (1 = nominal).
        marks: False renders a plain checkerboard (for measuring the marks' effect on corners).
        rng: generator for the noise; None makes a fresh unseeded one.
        print_shape: a :class:`~armcal.calibration.vision.print_shape.PrintShape` (scaled,
            bent print), or None for the perfect print (the layout itself).
    Returns:
        (h, w) uint8 grayscale image: ``sensor_image(render_scene(...), ...)``.
    """
    _check_sensor(noise_sigma, exposure)
    scene = render_scene(layout, camera, T_board_cam, supersample=supersample, blur_px=blur_px,
                         vignetting=vignetting, marks=marks, print_shape=print_shape)
    return sensor_image(scene, noise_sigma=noise_sigma, exposure=exposure, rng=rng)


class RenderCancelled(Exception):
    """Raised by :func:`render_scene` when its ``cancelled`` callable said so."""


def render_scene(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, *,
                 supersample: int = 4, blur_px: float = 0.0, vignetting: float = 0.0,
                 marks: bool = True, print_shape=None, cancelled=None, workers=None,
                 bar=None) -> np.ndarray:
    """What reaches the sensor: (h, w) float32 grey levels at exposure 1, optically blurred
    and vignetted, before sensor noise and exposure (arguments as :func:`render_view`).

    A camera that does not move sees the same scene in every frame; only
    :func:`sensor_image` differs between them, so a caller may keep this and draw frames
    from it (the simulated camera does for an unchanged pose). ``cancelled``: a callable
    asked before each band; when it returns True the render stops with RenderCancelled (a
    frame rendered ahead for a pose the arm will not rest in).

    ``workers``: who renders the bands (default: this process, on up to one thread per
    core), e.g. worker processes (drivers/camera/render_workers.py). Its
    ``scene(T_board_cam, bands, out, cancelled, blur_px, vignetting, of=(layout, camera,
    supersample, marks, print_shape, bar))``, with the (r0, r1) rows of :func:`band_rows` and the
    (h, w) float32 ``out``, fills ``out`` with this scene exactly as :func:`render_band` then
    :func:`optics_band` do, band by band, with ``of`` (this call's arguments), and returns
    True; False when it cannot (or renders other arguments), and the scene is rendered here.

    ``bar``: a loose scale bar lying on the board (drivers/sim/scale_bar.py
    :class:`~.scale_bar.SimulatedScaleBar`), drawn over it; None: none.
    """
    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise VisionError(f"supersample must be an integer 1..16, got {supersample!r}")
    for name, value, lo, hi in (("blur_px", blur_px, 0, 50), ("vignetting", vignetting, 0, 1)):
        if not lo <= value <= hi:
            raise VisionError(f"{name} must be in [{lo}, {hi}], got {value!r}")
    T = _check_pose(T_board_cam)
    tables = _camera_tables(camera)
    h = camera.image_size[1]
    # band edges on multiples of the bent print's grid step (the last at the image's end)
    bands = _band_rows(h)
    img = np.empty((h, camera.image_size[0]), np.float32)
    if workers is not None and workers.scene(T, bands, img, cancelled, blur_px, vignetting,
                                             of=(layout, camera, supersample, marks, print_shape, bar)):
        if cancelled is not None and cancelled():
            raise RenderCancelled("render cancelled")
        return img
    _in_bands(_band_levels, [(layout, tables, T, print_shape, band, supersample, marks, img, cancelled, bar)
                             for band in bands])
    if cancelled is not None and cancelled():
        raise RenderCancelled("render cancelled")
    return _optics(img, tables.r2, blur_px, vignetting, bands)


def _in_bands(fn, work: list) -> list:
    """``[fn(w) for w in work]``, on up to _workers() threads (numpy and OpenCV release the
    GIL in the heavy loops). A pool per call (its threads cost well under a millisecond)
    leaves no thread behind."""
    from ...calibration.parallel import thread_map

    return thread_map(fn, work, workers=_workers(), name="render-band")


def band_rows(h: int) -> list[tuple[int, int]]:
    """The (r0, r1) pixel rows of the bands a frame of height h is rendered in (:func:`render_band`)."""
    return _band_rows(h)


def render_band(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, rows: tuple[int, int],
                out: np.ndarray, *, supersample: int = 4, marks: bool = True, print_shape=None,
                bar=None) -> None:
    """One band of :func:`render_scene` before its optics: the grey levels of pixel rows
    ``rows`` = (r0, r1), one of :func:`band_rows`, written into ``out[r0:r1]`` ((h, w)
    float32), bit for bit what render_scene computes there, in the calling thread."""
    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise VisionError(f"supersample must be an integer 1..16, got {supersample!r}")
    h = camera.image_size[1]
    if tuple(rows) not in _band_rows(h):
        raise VisionError(f"render_band: rows {tuple(rows)} are not a band of a {h}-row frame: "
                          f"expected one of {_band_rows(h)}")
    if out.shape != (h, camera.image_size[0]) or out.dtype != np.float32:
        raise VisionError(f"render_band: out must be a ({h}, {camera.image_size[0]}) float32 array, "
                          f"got {out.shape} {out.dtype}")
    _band_levels((layout, _camera_tables(camera), _check_pose(T_board_cam), print_shape, tuple(rows),
                  supersample, marks, out, None, bar))


def _band_rows(h: int) -> list[tuple[int, int]]:
    """The (r0, r1) pixel rows of the bands a frame of height h is rendered in: edges on
    multiples of the bent print's grid step, the last at the image's end."""
    edges = (np.linspace(0, h, _BANDS + 1) / _SHAPE_STEP).round().astype(int) * _SHAPE_STEP
    edges[-1] = h
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def render_board_points(camera: CameraModel, T_board_cam: np.ndarray, print_shape=None) -> np.ndarray:
    """(h+1, w+1, 2) float32 layout coordinates (mm) the renderer gives every pixel corner
    (OpenCV pixel (u, v) = (column - 0.5, row - 0.5)), band by band exactly as
    :func:`render_scene` computes them; inside a pixel its sampler places points bilinearly
    between the four. For tests of the renderer's geometry against the exact projection."""
    T = _check_pose(T_board_cam)
    tables = _camera_tables(camera)
    parts = [_board_xy(tables, T, print_shape, rows=(r0, r1 + 1)) for r0, r1 in _band_rows(camera.image_size[1])]
    return np.concatenate([parts[0]] + [p[1:] for p in parts[1:]], axis=0)


def _check_sensor(noise_sigma: float, exposure: float) -> None:
    for name, value, lo, hi in (("noise_sigma", noise_sigma, 0, 255), ("exposure", exposure, 0, 100)):
        if not lo <= value <= hi:
            raise VisionError(f"{name} must be in [{lo}, {hi}], got {value!r}")


_BANDS = 4
"""Horizontal bands a frame is rendered in. Fixed, so the image does not depend on how many
threads render it (a bent print's intersection grid is laid per band)."""


def _workers() -> int:
    """Threads for the bands (numpy and OpenCV release the GIL in the heavy loops): the
    machine's cores, at most _BANDS; 1 renders them in the calling thread."""
    import os

    return min(_BANDS, os.cpu_count() or 1)


def _band_levels(args) -> np.ndarray:
    """Grey levels (float32) of pixel rows r0..r1-1 before blur, exposure and noise, written
    into rows r0..r1-1 of ``out`` ((h, w) float32) and returned (that view)."""
    import cv2

    layout, tables, T, print_shape, (r0, r1), supersample, marks, out, cancelled, bar = args

    def check() -> None:                 # between the band's stages: a cancelled render stops soon
        if cancelled is not None and cancelled():
            raise RenderCancelled("render cancelled")

    check()
    XY = _board_xy(tables, T, print_shape, rows=(r0, r1 + 1))   # (r1-r0+1, w+1, 2)
    check()
    cls = _classes(layout, XY[..., 0], XY[..., 1], marks, XY, raw=True)   # (r1-r0+1, w+1) codes
    check()
    k00, k01, k10, k11 = cls[:-1, :-1], cls[:-1, 1:], cls[1:, :-1], cls[1:, 1:]
    img = out[r0:r1]
    cv2.LUT(k00, _LEVELS_LUT, dst=img)                           # _LEVELS[k00], several times faster
    mixed = k00 != k01
    mixed |= k00 != k10
    mixed |= k00 != k11
    flat = np.flatnonzero(mixed)
    if flat.size:
        img.reshape(-1)[flat] = _mixed_pixels(layout, XY, flat, supersample, marks)
    if bar is not None:
        from .scale_bar import overlay_bar

        check()
        rays = tables.rays32.reshape(tables.shape[0], tables.shape[1], 2)[r0:r1 + 1]
        overlay_bar(img, rays, T, bar, levels=(BLACK_LEVEL, WHITE_LEVEL), supersample=supersample)
    return img


def sample_pattern(k: int) -> tuple[np.ndarray, np.ndarray]:
    """k*k sample offsets (a along u, b along v) in the unit pixel, float32 (k*k,) each.

    The "n-rooks" arrangement of correlated multi-jittered sampling without the jitter: the
    k x k cells each hold one sample, and all k*k samples have distinct u and distinct v
    strata, so an edge parallel to a pixel axis is resolved to 1/k^2 px instead of 1/k.
    """
    return _sample_pattern(int(k))


@functools.lru_cache(maxsize=16)
def _sample_pattern(k: int) -> tuple[np.ndarray, np.ndarray]:
    # built once per k (read-only): the area sampler asks for it in every band of every frame
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    a = ((i + (j + 0.5) / k) / k).ravel().astype(np.float32)
    b = ((j + (i + 0.5) / k) / k).ravel().astype(np.float32)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def _mixed_pixels(layout, XY, flat, k, marks) -> np.ndarray:
    """Levels of the pixels (C-order indices ``flat`` of the (rows-1, cols-1) image whose
    pixel corners' board points are XY, (rows, cols, 2)) whose corners see different colours:
    exact coverage where one straight square edge crosses the pixel; k x k area samples where
    a square corner may lie inside (corners in two rows and two columns of squares);
    (k/2) x (k/2), at least 2 x 2, where only a mark's outline or the page edge does."""
    cols = XY.shape[1]
    iy, ix = np.divmod(flat, cols - 1)
    base = iy * cols + ix
    base *= 2
    P = XY.reshape(-1)
    # the corners' X and Y, (0, 0), (0, 1), (1, 0), (1, 1), as contiguous (N,) arrays
    offsets = (0, 2, 2 * cols, 2 * cols + 2)
    x = [np.take(P, base + o) for o in offsets]
    base += 1
    y = [np.take(P, base + o) for o in offsets]
    out = np.empty(flat.size, dtype=np.float32)
    edge, level, near_corner = _single_edge_pixels(layout, (x, y), marks)
    out[edge] = level
    rest = np.flatnonzero(~edge & ~near_corner)
    if marks and rest.size:
        on_mark, mark_level = _mark_outline_pixels(layout, [np.take(v, rest) for v in x],
                                                   [np.take(v, rest) for v in y])
        out[rest[on_mark]] = mark_level
        edge[rest[on_mark]] = True
    for sel, kk in ((~edge & near_corner, k), (~edge & ~near_corner, max(2, k // 2) if k > 1 else 1)):
        idx = np.flatnonzero(sel)
        if idx.size:
            out[idx] = _area_samples(layout, ([np.take(v, idx) for v in x], [np.take(v, idx) for v in y]),
                                     kk, marks)
    return out


def _mark_outline_pixels(layout, x, y):
    """Which of these mixed pixels (their corners' layout points x, y: four (N,) arrays each,
    order (0, 0), (0, 1), (1, 0), (1, 1)) lie on one half-disc mark's outline, away from its
    two ends, and their levels.

    All four corners in one marked square, with a footprint below :func:`_edge_footprint_mm`:
    - every corner inside the disc, the footprint crossing the diameter line: the exact
      coverage of that straight edge;
    - every corner on the disc's side of the diameter and the footprint clear of it: the
      coverage of the arc's tangent across the pixel (the line through the footprint's radial
      direction at the radius). The arc leaves its tangent by at most w^2 / (2 R) over a
      footprint of half-size w, radius R (0.004 mm, about 1 % of a pixel's width, for the
      default board's 6 mm marks at 300 mm), against the 1/4 steps of the 2 x 2 samples this
      replaces (tests/test_render.py measures both against 32 x 32 samples).
    The rest (where the arc meets the diameter) stay area sampled."""
    s_mm = float(layout.square_mm)
    inv = np.float32(1.0 / s_mm)
    col, row = np.floor(x[0] * inv), np.floor(y[0] * inv)
    one = (col >= 0) & (col < layout.cols) & (row >= 0) & (row < layout.rows)
    for k in (1, 2, 3):
        one &= (np.floor(x[k] * inv) == col) & (np.floor(y[k] * inv) == row)
    idx = np.flatnonzero(one)
    ci, ri = col[idx].astype(np.intp), row[idx].astype(np.intp)
    marked = np.asarray(layout.bits, np.uint8)[ri, ci] == 1
    idx, ci, ri = idx[marked], ci[marked], ri[marked]
    half = np.float32(0.5)
    mx = (ci.astype(np.float32) + half) * np.float32(s_mm)
    my = (ri.astype(np.float32) + half) * np.float32(s_mm)
    # relative to the mark's centre, float32 (mm)
    x0, x1, x2, x3 = (v[idx] - mx for v in x)
    y0, y1, y2, y3 = (v[idx] - my for v in y)
    radius = np.float32(float(layout.mark_radius) * s_mm)
    # the footprint's affine part: centre + (a - 1/2) U + (b - 1/2) V, (a, b) in [0, 1]^2
    cx, cy = np.float32(0.25) * (x0 + x1 + x2 + x3), np.float32(0.25) * (y0 + y1 + y2 + y3)
    ux, uy = half * ((x1 - x0) + (x3 - x2)), half * ((y1 - y0) + (y3 - y2))
    vx, vy = half * ((x2 - x0) + (x3 - x1)), half * ((y2 - y0) + (y3 - y1))
    limit = np.float32(_edge_footprint_mm(layout))
    small = ((np.maximum(np.maximum(x0, x1), np.maximum(x2, x3)) - np.minimum(np.minimum(x0, x1), np.minimum(x2, x3))
              < limit)
             & (np.maximum(np.maximum(y0, y1), np.maximum(y2, y3)) - np.minimum(np.minimum(y0, y1), np.minimum(y2, y3))
                < limit))
    r2 = radius * radius
    all_in = small & (x0 * x0 + y0 * y0 < r2) & (x1 * x1 + y1 * y1 < r2) & (x2 * x2 + y2 * y2 < r2) \
        & (x3 * x3 + y3 * y3 < r2)
    # clear of the diameter, on the disc's side of it
    above = small & (np.maximum(np.maximum(y0, y1), np.maximum(y2, y3)) < 0)
    rho = np.hypot(cx, cy)
    arc = np.flatnonzero(above & ~all_in & (rho > half * radius))
    diameter = np.flatnonzero(all_in)
    white = np.asarray(_cell_white(layout))[(ri + 1) * (layout.cols + 2) + (ci + 1)]
    f = np.zeros(idx.size, np.float32)
    # the diameter: the mark (y < the centre's) over the footprint
    f[diameter] = _edge_coverage(-cy[diameter], np.abs(uy[diameter]), np.abs(vy[diameter]))
    # the arc: the radial coordinate's tangent-line coverage (inside: radial < R); the arc at
    # tangential offset d is R - d^2 / (2 R) out, so the tangent moves in by that on average
    # over the footprint (d's variance is (U.t^2 + V.t^2) / 12, t the tangent)
    r, nx, ny = rho[arc], cx[arc] / rho[arc], cy[arc] / rho[arc]
    ua, va, ub, vb = ux[arc], uy[arc], vx[arc], vy[arc]
    ut, vt = va * nx - ua * ny, vb * nx - ub * ny
    sag = (ut * ut + vt * vt) / (np.float32(24.0) * radius)
    f[arc] = _edge_coverage(radius - sag - r, np.abs(ua * nx + va * ny), np.abs(ub * nx + vb * ny))
    done = np.concatenate([diameter, arc])
    level = f * _LEVELS[1 - white] + (np.float32(1.0) - f) * _LEVELS[white]
    mask = np.zeros(x[0].size, bool)
    mask[idx[done]] = True
    done.sort()
    return mask, level[done]


def _edge_coverage(s, p, q):
    """Fraction of a parallelogram footprint on the low side of a straight edge.

    The edge coordinate over the footprint is c + (a - 1/2) p + (b - 1/2) q for (a, b)
    uniform in the unit pixel, with p, q >= 0 the footprint's extents across the edge and s
    = edge - c; its distribution is the convolution of two uniform ones (a trapezoid), so the
    fraction below the edge is that trapezoid's CDF at s: exact for an affine footprint.
    """
    A = np.maximum(p, q)
    B = np.minimum(p, q)
    half = 0.5 * (A + B)
    lin = 0.5 + s / np.maximum(A, np.float32(1e-12))
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = (s + half) ** 2 / (2.0 * A * B)
        hi = 1.0 - (half - s) ** 2 / (2.0 * A * B)
    out = np.where(s < -0.5 * (A - B), lo, np.where(s > 0.5 * (A - B), hi, lin))
    out = np.where(s <= -half, 0.0, np.where(s >= half, 1.0, out))
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _edge_footprint_mm(layout) -> float:
    """Largest pixel footprint (mm) given the exact single-edge coverage: half the clearance
    between the half-disc marks and the square edges, so no mark reaches such a pixel."""
    return min(_EDGE_FOOTPRINT_MM, 0.5 * (0.5 - float(layout.mark_radius)) * float(layout.square_mm))


_CORNER_FOOTPRINT_MM = 4.0
"""Pixels holding one square corner get its exact quadrant areas only when their footprint
on the print is smaller than this (and than :func:`_corner_footprint_mm`); larger ones are
area sampled."""


def _corner_footprint_mm(layout) -> float:
    """Largest footprint (mm, per axis) given a square corner's exact coverage: every point of
    such a footprint is within sqrt(2) times it of the corner, which must stay clear of the
    marks (a half-disc of radius r s at a square's centre is (sqrt(1/2) - r) s from its corners)."""
    clear = (np.sqrt(0.5) - float(layout.mark_radius)) * float(layout.square_mm)
    return min(_CORNER_FOOTPRINT_MM, 0.99 * clear / np.sqrt(2.0))


def _single_edge_pixels(layout, corners, marks):
    """Which mixed pixels (their corners' board points: ``corners`` = (x, y), each four (N,)
    arrays in the order (0, 0), (0, 1), (1, 0), (1, 1)) one straight square edge crosses,
    their exact levels, and which pixels may hold a square corner (or are too large or off
    the grid to tell).

    Such a pixel has its corners in two edge-adjacent cells of the squares grid or its
    white ring, and a footprint below :func:`_edge_footprint_mm`, so no mark, square corner
    or page edge reaches into it (a straight line between its corners would separate them).
    """
    inv = np.float32(1.0 / layout.square_mm)
    x, y = corners
    n = x[0].size
    xmin = np.minimum(np.minimum(x[0], x[1]), np.minimum(x[2], x[3]))
    xmax = np.maximum(np.maximum(x[0], x[1]), np.maximum(x[2], x[3]))
    ymin = np.minimum(np.minimum(y[0], y[1]), np.minimum(y[2], y[3]))
    ymax = np.maximum(np.maximum(y[0], y[1]), np.maximum(y[2], y[3]))
    cmin, cmax = np.floor(xmin * inv), np.floor(xmax * inv)
    rmin, rmax = np.floor(ymin * inv), np.floor(ymax * inv)
    limit = np.float32(_edge_footprint_mm(layout))
    inside = ((cmin >= -1) & (cmax <= layout.cols) & (rmin >= -1) & (rmax <= layout.rows)
              & (xmax - xmin < limit) & (ymax - ymin < limit))
    same_row, same_col = rmin == rmax, cmin == cmax
    near_corner = ~(same_row | same_col) | ~inside
    mask = np.zeros(n, bool)
    levels = []
    white = _cell_white(layout)
    ncols = layout.cols + 2
    s_mm = np.float32(layout.square_mm)
    for g, step, sel in ((x, 1, inside & same_row & (cmax == cmin + 1)),
                         (y, ncols, inside & same_col & (rmax == rmin + 1))):
        idx = np.flatnonzero(sel)
        if idx.size == 0:
            continue
        low = (rmin[idx].astype(np.int64) + 1) * ncols + (cmin[idx].astype(np.int64) + 1)
        w_low, w_high = white[low], white[low + step]
        keep = w_low != w_high
        idx, w_low, w_high = idx[keep], w_low[keep], w_high[keep]
        g0, g1, g2, g3 = (v[idx] for v in g)
        # coordinate across the edge over the (affine) footprint: centre, extents along u and v
        edge = (cmax[idx] if step == 1 else rmax[idx]) * s_mm
        c = 0.25 * (g0 + g1 + g2 + g3)
        p = np.abs(0.5 * ((g1 - g0) + (g3 - g2)))
        q = np.abs(0.5 * ((g2 - g0) + (g3 - g1)))
        f = _edge_coverage(edge - c, p, q)
        mask[idx] = True
        levels.append((idx, f * _LEVELS[w_low] + (1.0 - f) * _LEVELS[w_high]))
    # one inner square corner and a footprint small enough that no mark reaches it (its points
    # are within the footprint's extent of the corner along both axes): the quadrants' exact areas
    climit = np.float32(_corner_footprint_mm(layout))
    sel = ((cmax == cmin + 1) & (rmax == rmin + 1) & (cmin >= 0) & (cmax <= layout.cols - 1)
           & (rmin >= 0) & (rmax <= layout.rows - 1) & (xmax - xmin < climit) & (ymax - ymin < climit))
    idx = np.flatnonzero(sel)
    if idx.size:
        x0, x1, x2, x3 = (v[idx].astype(np.float64) for v in x)
        y0, y1, y2, y3 = (v[idx].astype(np.float64) for v in y)
        xc, yc = cmax[idx].astype(np.float64) * float(s_mm), rmax[idx].astype(np.float64) * float(s_mm)
        # the footprint's affine part: point(a, b) = centre + (a - 1/2) u + (b - 1/2) v, (a, b) in [0, 1]^2
        fx = (0.25 * (x0 + x1 + x2 + x3) - xc, 0.5 * ((x1 - x0) + (x3 - x2)), 0.5 * ((x2 - x0) + (x3 - x1)))
        fy = (0.25 * (y0 + y1 + y2 + y3) - yc, 0.5 * ((y1 - y0) + (y3 - y2)), 0.5 * ((y2 - y0) + (y3 - y1)))
        a_x = _edge_coverage(-fx[0], np.abs(fx[1]), np.abs(fx[2])).astype(np.float64)   # x < xc
        a_y = _edge_coverage(-fy[0], np.abs(fy[1]), np.abs(fy[2])).astype(np.float64)   # y < yc
        a_xy = _footprint_fraction_below([fx, fy])                                       # both
        base = (rmin[idx].astype(np.int64) + 1) * ncols + (cmin[idx].astype(np.int64) + 1)
        lv = (a_xy * _LEVELS[white[base]] + (a_y - a_xy) * _LEVELS[white[base + 1]]
              + (a_x - a_xy) * _LEVELS[white[base + ncols]]
              + (1.0 - a_x - a_y + a_xy) * _LEVELS[white[base + ncols + 1]])
        mask[idx] = True
        near_corner[idx] = False
        levels.append((idx, lv.astype(np.float32)))
    out = np.empty(n, np.float32)
    for idx, lv in levels:
        out[idx] = lv
    return mask, out[mask], near_corner


def _footprint_fraction_below(lines) -> np.ndarray:
    """Exact fraction of the unit square (a, b) in [0, 1]^2 where every affine function
    f = f0 + (a - 1/2) fa + (b - 1/2) fb of ``lines`` (a list of (f0, fa, fb), each (N,)) is
    negative: the square clipped by each half-plane in turn, then the shoelace area; float64 (N,).

    Vectorised over the N footprints with a fixed vertex count: every edge of the polygon
    emits two vertices, its start (or, when the start is cut off, its start projected onto
    the clipping line) and its exit through the line (or the first again). The repeats and
    the projections add only collinear points along the cut, which enclose no area, so the
    shoelace sum is that of the clipped polygon without sorting or compacting its vertices."""
    P = np.broadcast_to(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
                        (lines[0][0].size, 4, 2))
    empty = np.zeros(lines[0][0].size, bool)
    for f0, fa, fb in lines:
        fa, fb = np.asarray(fa, float)[:, None], np.asarray(fb, float)[:, None]
        d = (np.asarray(f0, float) - 0.5 * (fa[:, 0] + fb[:, 0]))[:, None] + fa * P[..., 0] + fb * P[..., 1]
        Q = np.roll(P, -1, axis=1)
        dq = np.roll(d, -1, axis=1)
        inside = d < 0
        crosses = inside != (dq < 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(crosses, d / (d - dq), 0.0)
            g2 = fa * fa + fb * fb
            shift = np.where(g2 > 0, d / g2, 0.0)
        X = P + t[..., None] * (Q - P)                                  # where the edge crosses
        onto = P - shift[..., None] * np.stack([fa, fb], axis=-1)        # the start on the line
        first = np.where(inside[..., None], P, np.where(crosses[..., None], X, onto))
        second = np.where((inside & crosses)[..., None], X, first)
        P = np.stack([first, second], axis=2).reshape(P.shape[0], -1, 2)
        empty |= ~inside.any(axis=1)
    Q = np.roll(P, -1, axis=1)
    area = 0.5 * np.abs((P[..., 0] * Q[..., 1] - Q[..., 0] * P[..., 1]).sum(axis=1))
    return np.where(empty, 0.0, np.clip(area, 0.0, 1.0))


PARITY = 0x30
"""Bits of a _CellTable code that hold its square's row (16) and column (32) parity; the
colour class is ``code & 3``."""


class _CellTable:
    """The print's colour per cell of a fine grid (s / k, k = 16 per square if the margin is a
    whole number of cells, else 8 or 4), with the page's margin ring and one ring of OFF_PAGE
    around it: a lookup then classifies points exactly like ``layout.pattern.classes`` (square
    edges, the page edge and a half-disc's straight edge lie on the grid). Cells wholly inside
    a half-disc hold the mark's colour; only cells its arc crosses are flagged (8) and get the
    half-disc test point by point.

    The lookup is ``cv2.remap`` (nearest) of the table at the points' cell coordinates: it
    rounds (half to even) rather than floors, so the coordinates are shifted by half a cell;
    only a point exactly on a cell's edge (a tie, after float32 rounding of its coordinate,
    as in the exact classifier) may take the cell on the other side."""

    MARK = 8

    def __init__(self, layout):
        from ...calibration.vision.board import OFF_PAGE

        s = float(layout.square_mm)
        self.exact = False
        for k in (16, 8, 4):
            m = int(round(layout.margin_mm * k / s))
            if abs(m * s / k - float(layout.margin_mm)) < 1e-9:
                self.exact = float(layout.mark_radius) <= 0.5
                break
        self.k = k
        self.inv_c = np.float32(k / s)
        self.inv_s = np.float32(1.0 / s)
        self.r2 = np.float32(layout.mark_radius ** 2)
        self.off = m + 1
        rows, cols = k * layout.rows + 2 * self.off, k * layout.cols + 2 * self.off
        self.shape = (rows, cols)
        t = np.full((rows, cols), OFF_PAGE, dtype=np.uint8)
        t[1:-1, 1:-1] = 1                                                # margin: white
        gy, gx = np.mgrid[0:k * layout.rows, 0:k * layout.cols]
        r, c = gy // k, gx // k
        square = ((r + c) & 1).astype(np.uint8)
        # a cell's extent in the square's own units, relative to its centre: [x0, x1) x [y0, y1)
        x0, y0 = (gx % k) / k - 0.5, (gy % k) / k - 0.5
        x1, y1 = x0 + 1.0 / k, y0 + 1.0 / k
        r2 = float(layout.mark_radius) ** 2
        far2 = np.maximum(x0 * x0, x1 * x1) + np.maximum(y0 * y0, y1 * y1)     # farthest point
        nx = np.clip(0.0, x0, x1)
        ny = np.clip(0.0, y0, y1)
        near2 = nx * nx + ny * ny                                              # nearest point
        marked = layout.bits[r, c] == 1
        inside = marked & (y1 <= 0.0) & (far2 < r2)         # every point of the cell in the half-disc
        outside = (y0 > 0.0) | (near2 > r2)                 # no point of the cell in it
        square ^= inside.astype(np.uint8)
        square |= np.where(marked & ~inside & ~outside, self.MARK, 0).astype(np.uint8)
        # the square's row and column parity: a pixel whose corners see the same colour in two
        # diagonal squares (a square corner inside it) still differs in its codes
        square |= (((r & 1) << 4) | ((c & 1) << 5)).astype(np.uint8)
        t[self.off:self.off + k * layout.rows, self.off:self.off + k * layout.cols] = square
        self.table2d = t
        self.table = t.ravel()
        self.lo = np.float32(-self.off)
        self.hi_x = np.float32(cols - self.off - 0.5)
        self.hi_y = np.float32(rows - self.off - 0.5)

    def classes(self, X, Y, marks: bool, XY=None) -> np.ndarray:
        """Classes of the points X, Y (mm, one shape); XY: the same points as one (..., 2)
        float32 array when the caller has it (X and Y its planes): one remap map then."""
        import cv2

        from ...calibration.vision.board import OFF_PAGE

        X = np.asarray(X, np.float32)
        Y = np.asarray(Y, np.float32)
        shift = np.float32(self.off - 0.5)
        small = X.ndim == 2 and max(X.shape) < _REMAP_MAX        # remap's limit on its output
        if marks and small and XY is not None and XY.dtype == np.float32 and XY.ndim == 3 and XY.flags.c_contiguous:
            G = np.multiply(XY, self.inv_c)
            G += shift
            v = cv2.remap(self.table2d, G, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=OFF_PAGE)
        elif marks and small and X.shape == Y.shape:
            gx = np.multiply(X, self.inv_c)
            gx += shift
            gy = np.multiply(Y, self.inv_c)
            gy += shift
            v = cv2.remap(self.table2d, gx, gy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=OFF_PAGE)
        else:
            gx = np.multiply(X, self.inv_c)
            gx += np.float32(self.off)
            np.clip(gx, 0, self.hi_x + self.off, out=gx)
            gy = np.multiply(Y, self.inv_c)
            gy += np.float32(self.off)
            np.clip(gy, 0, self.hi_y + self.off, out=gy)
            idx = gy.astype(np.int32)
            idx *= self.shape[1]
            idx += gx.astype(np.int32)
            v = self.table[idx]
            if not marks:
                return self._plain(X, Y, v)
        flagged = np.flatnonzero(v & self.MARK)
        if flagged.size:
            flat = v.reshape(-1)
            base = flat[flagged] & ~np.uint8(self.MARK)
            if XY is not None and XY.flags.c_contiguous:
                pts = XY.reshape(-1, 2)[flagged]
                fc, fr = pts[:, 0] * self.inv_s, pts[:, 1] * self.inv_s
            else:
                fc = _gather(X, flagged) * self.inv_s
                fr = _gather(Y, flagged) * self.inv_s
            dx = fc - np.floor(fc) - np.float32(0.5)
            dy = fr - np.floor(fr) - np.float32(0.5)
            inside = (dy <= 0) & (dx * dx + dy * dy <= self.r2)
            base ^= inside.astype(np.uint8)
            flat[flagged] = base
        return v

    def _plain(self, X, Y, v) -> np.ndarray:
        """The plain checkerboard (no marks) from a lookup in the marked table: every on-page
        point inside the squares takes its square's colour again."""
        k = self.k
        gx = np.floor(np.multiply(X, self.inv_c)).astype(np.int64)
        gy = np.floor(np.multiply(Y, self.inv_c)).astype(np.int64)
        rows, cols = (self.shape[0] - 2 * self.off) // k, (self.shape[1] - 2 * self.off) // k
        on = (gx >= 0) & (gx < k * cols) & (gy >= 0) & (gy < k * rows)
        out = v & ~np.uint8(self.MARK)
        out[on] = (out[on] & PARITY) | ((gx[on] // k + gy[on] // k) & 1).astype(np.uint8)
        return out


def _gather(A: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """A's elements at C-order flat indices, without copying a strided A whole."""
    if A.flags.c_contiguous or A.ndim != 2:
        return A.reshape(-1)[flat]
    r, c = np.divmod(flat, A.shape[1])
    return A[r, c]


_REMAP_MAX = 32767
"""cv2.remap's output must be smaller than this in both dimensions (SHRT_MAX)."""


def _classes(layout, X, Y, marks: bool, XY=None, raw: bool = False) -> np.ndarray:
    """``layout.pattern.classes`` by a fine cell table (same result, about a quarter of the
    time); ``raw``: the table's codes (class in bits 0-1, the square's parities in PARITY),
    which differ between pixel corners in different squares even of one colour."""
    table = _layout_tables(layout).cells
    if not table.exact:
        return layout.pattern.classes(X, Y, marks)
    codes = table.classes(X, Y, marks, XY)
    return codes if raw else codes & np.uint8(3)


def _cell_white(layout) -> np.ndarray:
    """(rows+2)*(cols+2) uint8 colour (1 white) of every square, the margin ring white."""
    return _layout_tables(layout).white


class _LayoutTables:
    """What the renderer precomputes once per board layout (cached for the last few, like
    the per-camera tables): the fine cell table and every square's colour."""

    def __init__(self, layout):
        self.cells = _CellTable(layout)
        rr, cc = np.mgrid[0:layout.rows, 0:layout.cols]
        white = np.ones((layout.rows + 2, layout.cols + 2), dtype=np.uint8)
        white[1:-1, 1:-1] = (rr + cc) & 1
        self.white = white.ravel()


_layout_cache = _Cache(_CACHE_SIZE)


def _layout_tables(layout) -> _LayoutTables:
    """The cached :class:`_LayoutTables` of ``layout``, keyed by everything they depend on
    (so two equal layouts share them, and a changed one gets its own)."""
    key = (float(layout.square_mm), int(layout.rows), int(layout.cols), float(layout.margin_mm),
           float(layout.mark_radius), np.asarray(layout.bits, dtype=np.uint8).tobytes())
    return _layout_cache.get(key, lambda: _LayoutTables(layout))


def _area_samples(layout, corners, k, marks) -> np.ndarray:
    """Mean level over a k x k grid inside pixels whose corners' board points are ``corners``
    ((x, y) as :func:`_single_edge_pixels`), positions bilinear in the corners."""
    a, b = sample_pattern(k)
    a, b = a[None, :], b[None, :]
    ab = a * b
    n = corners[0][0].size
    out = np.empty(n, dtype=np.float32)
    for s in range(0, n, _CHUNK):
        samples = []
        for p00, p01, p10, p11 in corners:
            p00, p01, p10, p11 = (v[s:s + _CHUNK, None].astype(np.float32, copy=False) for v in (p00, p01, p10, p11))
            samples.append(p00 + a * (p01 - p00) + b * (p10 - p00) + ab * (p11 - p10 - p01 + p00))
        out[s:s + _CHUNK] = _levels(layout, samples[0], samples[1], marks).mean(axis=1)
    return out


_vignette_cache = _Cache(_CACHE_SIZE)


def _vignette(r2: np.ndarray, vignetting: float) -> np.ndarray:
    """(h, w) float32 gain 1 - vignetting * r2, cached per camera table and strength."""
    # keyed by the table's identity; the entry holds r2 itself, so that id stays r2's
    return _vignette_cache.get((id(r2), vignetting),
                               lambda: (r2, (1.0 - np.float32(vignetting) * r2).astype(np.float32)))[1]


def _optics(img, r2, blur_px, vignetting, bands) -> np.ndarray:
    """Blur, then vignetting: (h, w) float32, band by band in parallel. Each band is blurred
    with enough rows of its neighbours around it (the kernel's reach) to be exactly the
    band's part of the whole image's blur."""
    if not (blur_px > 0 or vignetting > 0):
        return img

    out = np.empty_like(img)
    gain = _vignette(r2, float(vignetting)) if vignetting > 0 else None
    _in_bands(lambda rows: _optics_band(img, out, rows, blur_px, gain), bands)
    return out


def _optics_band(img, out, rows, blur_px: float, gain) -> None:
    """Rows r0..r1-1 of :func:`_optics` (blur with enough neighbouring rows around the band
    to be exactly the whole image's blur there, then the vignetting ``gain``) into ``out``."""
    import cv2

    r0, r1 = rows
    h = img.shape[0]
    halo = int(np.ceil(4.0 * blur_px)) + 2      # >= OpenCV's float kernel radius, ~4 sigma
    if blur_px > 0:
        a, b = max(0, r0 - halo), min(h, r1 + halo)
        part = cv2.GaussianBlur(img[a:b], (0, 0), sigmaX=float(blur_px), sigmaY=float(blur_px),
                                borderType=cv2.BORDER_REPLICATE)[r0 - a:r1 - a]
    else:
        part = img[r0:r1]
    if gain is not None:
        np.multiply(part, gain[r0:r1], out=out[r0:r1])
    else:
        out[r0:r1] = part


def optics_band(levels: np.ndarray, camera: CameraModel, rows: tuple[int, int], out: np.ndarray, *,
                blur_px: float = 0.0, vignetting: float = 0.0) -> None:
    """One band of :func:`render_scene`'s optics: rows ``rows`` (one of :func:`band_rows`) of
    the blurred, vignetted scene, from the whole frame's grey levels ``levels`` ((h, w)
    float32, every band rendered), into ``out[r0:r1]``; bit for bit render_scene's."""
    gain = _vignette(_camera_tables(camera).r2, float(vignetting)) if vignetting > 0 else None
    _optics_band(levels, out, tuple(rows), float(blur_px), gain)


def sensor_image(scene: np.ndarray, *, noise_sigma: float = 0.0, exposure: float = 1.0,
                 rng: np.random.Generator | None = None, workers=None) -> np.ndarray:
    """One frame of the sensor from a :func:`render_scene` image: gain ``exposure``, additive
    Gaussian noise of ``noise_sigma`` grey levels drawn from ``rng``, rounded (half to even)
    and saturated to (h, w) uint8. ``scene`` is not modified. Done in _BANDS row bands in
    parallel, each with noise from its own seed drawn from ``rng``: a function of rng alone.

    ``workers``: as render_scene's; its ``sensor(scene, bands, seeds, noise_sigma, exposure,
    out)`` fills the (h, w) uint8 ``out`` as :func:`sensor_band` does band by band with
    ``seeds`` (one per band, or None for no noise) and returns True, or returns False and the
    frame is made here."""
    _check_sensor(noise_sigma, exposure)
    h = scene.shape[0]
    bands = _band_rows(h)
    out = np.empty(scene.shape, np.uint8)
    seeds = None
    if noise_sigma > 0:
        rng = np.random.default_rng() if rng is None else rng
        seeds = [int(v) for v in rng.integers(0, 2 ** 31 - 1, size=len(bands))]
    gain = float(exposure)
    if workers is not None and workers.sensor(scene, bands, seeds, float(noise_sigma), gain, out):
        return out
    _in_bands(lambda k: _sensor_band(scene, out, bands[k], gain, None if seeds is None else seeds[k],
                                     float(noise_sigma)), list(range(len(bands))))
    return out


def sensor_band(scene: np.ndarray, rows: tuple[int, int], out: np.ndarray, *, noise_sigma: float = 0.0,
                exposure: float = 1.0, seed: int | None = None) -> None:
    """One band of :func:`sensor_image`: rows ``rows`` (one of :func:`band_rows`) of the frame
    into ``out[r0:r1]`` ((h, w) uint8), the noise from ``seed`` (the band's, as sensor_image
    draws them; None: no noise); bit for bit sensor_image's."""
    _check_sensor(noise_sigma, exposure)
    _sensor_band(scene, out, tuple(rows), float(exposure), seed, float(noise_sigma))


def _sensor_band(scene, out, rows, gain: float, seed: int | None, noise_sigma: float) -> None:
    import cv2

    r0, r1 = rows
    img = scene[r0:r1]
    if gain != 1.0:
        img = img * np.float32(gain)
    if seed is None:
        out[r0:r1] = np.clip(np.rint(img), 0, 255)
        return
    # cv2.randn is ~4x faster than numpy's float32 normals; its generator (one per thread) is
    # seeded for every band, so the noise is a function of the frame's rng alone
    cv2.setRNGSeed(int(seed))
    noise = np.empty(img.shape, dtype=np.float32)
    cv2.randn(noise, np.float64(0.0), np.float64(noise_sigma))
    # one pass: the sum, rounded half to even and saturated (as np.clip(np.rint(.)))
    cv2.add(img, noise, dst=out[r0:r1], dtype=cv2.CV_8U)


def visible_corners(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, *,
                    border_px: float = 0.0, print_shape=None) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth: inner corners in front of the camera that project inside the image.

    Returns ids (K,) and uv (K, 2) pixels (OpenCV convention), keeping corners at least
    ``border_px`` from the image edge. Corners outside the lens' field of view (whose
    projection through the distortion polynomial would fold back into the image) are dropped.
    With ``print_shape`` the corners are where that print really has them
    (``print_shape.to_physical``), not the layout's nominal positions.
    """
    T = _check_pose(T_board_cam)
    max_radius = _camera_tables(camera).max_radius
    ids, pts = layout.inner_corners()
    if print_shape is not None:
        pts = print_shape.to_physical(pts)
    T_cam_board = np.linalg.inv(T)
    pc = pts @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    front = pc[:, 2] > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.hypot(pc[:, 0], pc[:, 1]) / pc[:, 2]
    keep = front & (radius <= max_radius * 1.001)
    ids, pts = ids[keep], pts[keep]
    if ids.size == 0:
        return ids, np.zeros((0, 2))
    uv = camera.project(T, pts)
    w, h = camera.image_size
    inside = ((uv[:, 0] >= -0.5 + border_px) & (uv[:, 0] <= w - 0.5 - border_px)
              & (uv[:, 1] >= -0.5 + border_px) & (uv[:, 1] <= h - 0.5 - border_px))
    return ids[inside], uv[inside]


def orbit_view(target_board_mm, distance_mm: float, tilt_deg: float = 0.0,
               azimuth_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """T_board_cam (4, 4) of a camera ``distance_mm`` from ``target_board_mm`` (3,), looking at
    it, its optical axis tilted ``tilt_deg`` from the board normal towards the board direction
    ``azimuth_deg`` (from +x towards +y), then rolled ``roll_deg`` about the optical axis."""
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    target = np.asarray(target_board_mm, dtype=np.float64)
    c = target + distance_mm * np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)])
    T = look_at(c, target)
    r = np.radians(roll_deg)
    roll = np.array([[np.cos(r), -np.sin(r), 0.0], [np.sin(r), np.cos(r), 0.0], [0.0, 0.0, 1.0]])
    T[:3, :3] = T[:3, :3] @ roll
    return T
