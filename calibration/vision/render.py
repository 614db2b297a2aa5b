"""Synthetic camera images of the coded board, for tests, benchmarks and the simulated cell.

The board is evaluated analytically (no texture): every pixel corner's ray is undistorted
once per camera (``cv2.undistortPointsIter`` to 1e-10 px, cached), intersected with the board
plane z = 0 for the pose at hand, and the printed pattern is read there. Pixels whose four
corners see the same colour take it; the others (edges, corners, mark outlines) are area
sampled on a ``supersample`` x ``supersample`` grid bilinearly placed between their corners::

    img = render_view(layout, camera, T_board_cam, blur_px=0.6, noise_sigma=2.0,
                      rng=np.random.default_rng(1))          # (h, w) uint8
    ids, uv = visible_corners(layout, camera, T_board_cam)   # ground truth for detectors

Pixel convention: OpenCV's (pixel centres at integers), so ``uv`` from ``cv2.projectPoints``
lands exactly on the rendered corners. Grey levels before exposure and vignetting: black
print ``BLACK_LEVEL``, white print and margin ``WHITE_LEVEL``, beyond the page
``BACKGROUND_LEVEL`` (mid grey); rays that miss the board plane or meet it behind the camera
are background.

Differences from a real camera: no motion blur, no rolling shutter, no lens flare, no defocus
varying with depth (blur is one Gaussian), the print is perfectly flat and matte.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from armcal.cell_config.errors import VisionError
from .board import BoardLayout
from .camera_model import CameraModel

BLACK_LEVEL = 30.0
WHITE_LEVEL = 220.0
BACKGROUND_LEVEL = 128.0
_UNDISTORT_EPS_PX = 1e-10
_CHUNK = 1 << 16
_CACHE_SIZE = 3
_ray_cache: "OrderedDict[bytes, tuple[np.ndarray, np.ndarray, float]]" = OrderedDict()
_ray_cache_lock = threading.Lock()


def pixel_corner_rays(camera: CameraModel) -> np.ndarray:
    """(h+1, w+1, 2) float64 undistorted normalised coordinates (x/z, y/z) of every pixel
    corner (u, v) = (-0.5 .. w-0.5, -0.5 .. h-0.5). Cached for the last few cameras."""
    return _camera_tables(camera)[0]


def _camera_tables(camera: CameraModel) -> tuple[np.ndarray, np.ndarray, float]:
    key = camera.key()
    with _ray_cache_lock:
        hit = _ray_cache.get(key)
        if hit is not None:
            _ray_cache.move_to_end(key)
            return hit
    import cv2

    w, h = camera.image_size
    u = np.arange(w + 1, dtype=np.float64) - 0.5
    v = np.arange(h + 1, dtype=np.float64) - 0.5
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu, vv], axis=-1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, _UNDISTORT_EPS_PX)
    rays = cv2.undistortPointsIter(pts, camera.camera_matrix, camera.dist_coeffs, None, None,
                                   criteria).reshape(h + 1, w + 1, 2)
    cx, cy = camera.principal_point
    pu, pv = np.meshgrid(np.arange(w) - cx, np.arange(h) - cy)
    r2 = (pu * pu + pv * pv) / (0.25 * (w * w + h * h))
    max_radius = float(np.sqrt((rays ** 2).sum(axis=-1)).max())
    entry = (rays, r2.astype(np.float32), max_radius)
    with _ray_cache_lock:
        _ray_cache[key] = entry
        while len(_ray_cache) > _CACHE_SIZE:
            _ray_cache.popitem(last=False)
    return entry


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


def _board_points(rays: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersect rays (..., 2) of the camera at T_board_cam with z = 0 -> X, Y mm.

    The map from normalised image coordinates d = (x, y, 1) to the plane is the homography
    rows (C_x r3 - C_z r1, C_y r3 - C_z r2, r3) with r_i the rows of R_board_cam; the ray
    meets the plane in front of the camera when -C_z * (r3 . d) > 0, else X = Y = _MISS_MM.
    """
    import cv2

    R, C = T[:3, :3], T[:3, 3]
    H = np.stack([C[0] * R[2] - C[2] * R[0], C[1] * R[2] - C[2] * R[1], R[2]])
    shape = rays.shape[:-1]
    XY = cv2.perspectiveTransform(rays.reshape(-1, 1, 2), H).reshape(*shape, 2)
    w = rays[..., 0] * R[2, 0]
    w += rays[..., 1] * R[2, 1]
    w += R[2, 2]
    miss = (-C[2] * w) <= 0
    X, Y = XY[..., 0], XY[..., 1]
    X[miss] = _MISS_MM
    Y[miss] = _MISS_MM
    return X, Y


_LEVELS = np.array([BLACK_LEVEL, WHITE_LEVEL, BACKGROUND_LEVEL], dtype=np.float32)


def _levels(layout: BoardLayout, X: np.ndarray, Y: np.ndarray, marks: bool) -> np.ndarray:
    """Grey levels (float32) of the print at board points X, Y (mm)."""
    return _LEVELS[layout.pattern.classes(X, Y, marks)]


def render_view(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, *,
                supersample: int = 4, blur_px: float = 0.0, noise_sigma: float = 0.0,
                vignetting: float = 0.0, exposure: float = 1.0, marks: bool = True,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """The board as ``camera`` sees it from ``T_board_cam``.

    Args:
        layout: the board.
        camera: intrinsics and distortion; the image has its image_size.
        T_board_cam: (4, 4) maps camera points (mm) to board points (mm); the camera looks
            along its +z, so a camera in front of the board has T[2, 3] < 0.
        supersample: samples per axis in pixels that straddle an edge (1..16).
        blur_px: sigma (px) of a Gaussian optical blur, 0 for none.
        noise_sigma: sigma of additive Gaussian sensor noise in grey levels, 0 for none.
        vignetting: fractional darkening at the image corners: gain 1 - vignetting * r^2, r
            the distance from the principal point over the half diagonal (0..1).
        exposure: gain on every grey level (1 = nominal).
        marks: False renders a plain checkerboard (for measuring the marks' effect on corners).
        rng: generator for the noise; None makes a fresh unseeded one.
    Returns:
        (h, w) uint8 grayscale image.
    """
    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise VisionError(f"supersample must be an integer 1..16, got {supersample!r}")
    for name, value, lo, hi in (("blur_px", blur_px, 0, 50), ("noise_sigma", noise_sigma, 0, 255),
                                ("vignetting", vignetting, 0, 1), ("exposure", exposure, 0, 100)):
        if not lo <= value <= hi:
            raise VisionError(f"{name} must be in [{lo}, {hi}], got {value!r}")
    T = _check_pose(T_board_cam)
    rays, r2, _ = _camera_tables(camera)
    X, Y = _board_points(rays, T)
    corner = _levels(layout, X, Y, marks)                       # (h+1, w+1)
    c00, c01, c10, c11 = corner[:-1, :-1], corner[:-1, 1:], corner[1:, :-1], corner[1:, 1:]
    img = c00.copy()
    mixed = (c00 != c01) | (c00 != c10) | (c00 != c11)
    iy, ix = np.nonzero(mixed)
    if iy.size:
        img[iy, ix] = _area_samples(layout, X, Y, iy, ix, supersample, marks)
    return _finish(img, r2, blur_px, noise_sigma, vignetting, exposure, rng)


def sample_pattern(k: int) -> tuple[np.ndarray, np.ndarray]:
    """k*k sample offsets (a along u, b along v) in the unit pixel, float32 (k*k,) each.

    The "n-rooks" arrangement of correlated multi-jittered sampling without the jitter: the
    k x k cells each hold one sample, and all k*k samples have distinct u and distinct v
    strata, so an edge parallel to a pixel axis is resolved to 1/k^2 px instead of 1/k.
    """
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    a = (i + (j + 0.5) / k) / k
    b = (j + (i + 0.5) / k) / k
    return a.ravel().astype(np.float32), b.ravel().astype(np.float32)


def _area_samples(layout, X, Y, iy, ix, k, marks) -> np.ndarray:
    """Mean level over a k x k grid inside pixels (iy, ix), positions bilinear in the corners."""
    a, b = sample_pattern(k)
    a, b = a[None, :], b[None, :]
    ab = a * b
    out = np.empty(iy.size, dtype=np.float32)
    for s in range(0, iy.size, _CHUNK):
        y0, x0 = iy[s:s + _CHUNK], ix[s:s + _CHUNK]
        samples = []
        for grid in (X, Y):
            p00, p01 = grid[y0, x0], grid[y0, x0 + 1]
            p10, p11 = grid[y0 + 1, x0], grid[y0 + 1, x0 + 1]
            c0 = p00.astype(np.float32)[:, None]
            c1 = (p01 - p00).astype(np.float32)[:, None]
            c2 = (p10 - p00).astype(np.float32)[:, None]
            c3 = (p11 - p10 - p01 + p00).astype(np.float32)[:, None]
            samples.append(c0 + a * c1 + b * c2 + ab * c3)
        out[s:s + _CHUNK] = _levels(layout, samples[0], samples[1], marks).mean(axis=1)
    return out


def _finish(img, r2, blur_px, noise_sigma, vignetting, exposure, rng) -> np.ndarray:
    import cv2

    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=float(blur_px), sigmaY=float(blur_px),
                               borderType=cv2.BORDER_REPLICATE)
    gain = float(exposure)
    if vignetting > 0:
        img = img * (gain * (1.0 - float(vignetting) * r2))
    elif gain != 1.0:
        img = img * gain
    if noise_sigma > 0:
        rng = np.random.default_rng() if rng is None else rng
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        noise *= np.float32(noise_sigma)
        img = img + noise
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def visible_corners(layout: BoardLayout, camera: CameraModel, T_board_cam: np.ndarray, *,
                    border_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth: inner corners in front of the camera that project inside the image.

    Returns ids (K,) and uv (K, 2) pixels (OpenCV convention), keeping corners at least
    ``border_px`` from the image edge. Corners outside the lens' field of view (whose
    projection through the distortion polynomial would fold back into the image) are dropped.
    """
    T = _check_pose(T_board_cam)
    _, _, max_radius = _camera_tables(camera)
    ids, pts = layout.inner_corners()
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


def look_at(camera_board_mm, target_board_mm, up_board=(0.0, -1.0, 0.0)) -> np.ndarray:
    """T_board_cam (4, 4) of a camera at ``camera_board_mm`` looking at ``target_board_mm``.

    The image's "up" (-y of the camera) is as close as possible to ``up_board`` (default the
    board's -y, so the board appears upright: its row 0 at the top of the image).
    """
    c = np.asarray(camera_board_mm, dtype=np.float64)
    z = np.asarray(target_board_mm, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    down = -np.asarray(up_board, dtype=np.float64)
    y = down - z * (down @ z)
    if np.linalg.norm(y) < 1e-9:
        raise VisionError("look_at: up direction is parallel to the viewing direction")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, c
    return T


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
