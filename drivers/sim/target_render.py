"""Synthetic pinhole views of a printed target image (tests and benchmarks of the standard
targets; the coded board's physically exact renderer is render.py).

The print (board.png of any target, ``px_per_mm``, the target origin at ``origin_px`` in
continuous pixels) is mapped into the camera by the homography of the plane z = 0, sampled
``supersample`` times finer than the camera's pixels with bilinear interpolation
(cv2.warpPerspective) and averaged down (cv2.resize, INTER_AREA), so each camera pixel is
the mean of the print over its area; then Gaussian blur, additive Gaussian noise and 8-bit
rounding::

    img = render_print_view(png, ppm, origin_px, K, T_target_cam, (1920, 1080),
                            blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(1))
    uv = project_points(K, T_target_cam, target.object_points())      # the exact corners

No lens distortion (a pinhole K); grey levels: print black 30, white 220, beyond the page
``background``. Accuracy: a print edge is placed to well under 0.01 px when one print pixel
spans about one supersample or more (choose ``px_per_mm`` near or above supersample x the
camera's px per mm on the target).
"""

from __future__ import annotations

import cv2
import numpy as np

BLACK_LEVEL, WHITE_LEVEL = 30.0, 220.0
_STRIP = 64     # camera rows per warp


def plane_homography(camera_matrix: np.ndarray, T_target_cam: np.ndarray) -> np.ndarray:
    """(3, 3) homography from target-plane (x, y, 1) mm to camera px (OpenCV convention),
    for ``T_target_cam`` (4, 4) mapping camera points to target points (mm)."""
    T_cam_target = np.linalg.inv(np.asarray(T_target_cam, np.float64))
    R, t = T_cam_target[:3, :3], T_cam_target[:3, 3]
    return np.asarray(camera_matrix, np.float64) @ np.column_stack([R[:, 0], R[:, 1], t])


def project_points(camera_matrix: np.ndarray, T_target_cam: np.ndarray, points_mm: np.ndarray) -> np.ndarray:
    """(N, 2) px of target points (N, 3) mm (z ignored: on the plane) through the pinhole."""
    p = np.asarray(points_mm, np.float64)
    h = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))]) @ plane_homography(camera_matrix, T_target_cam).T
    return h[:, :2] / h[:, 2:]


def render_print_view(print_img: np.ndarray, px_per_mm: float, origin_px: tuple[float, float],
                      camera_matrix: np.ndarray, T_target_cam: np.ndarray, image_size: tuple[int, int], *,
                      supersample: int = 4, blur_px: float = 0.0, noise_sigma: float = 0.0,
                      rng: np.random.Generator | None = None, background: float = 128.0) -> np.ndarray:
    """(h, w) uint8 view of ``print_img`` (H, W) uint8 (0 black, 255 white) for the camera
    ``camera_matrix`` (3, 3) at ``T_target_cam`` (4, 4, mm); ``image_size`` (w, h) px."""
    k = int(supersample)
    ppm = float(px_per_mm)
    # print pixel index i has its centre at continuous i + 0.5, target x = (i + 0.5 - u0) / ppm
    A = np.array([[1 / ppm, 0, (0.5 - origin_px[0]) / ppm], [0, 1 / ppm, (0.5 - origin_px[1]) / ppm], [0, 0, 1]])
    # camera px x (pixel centres at integers) is supersampled index k (x + 0.5) - 0.5
    S = np.array([[k, 0, 0.5 * k - 0.5], [0, k, 0.5 * k - 0.5], [0, 0, 1]])
    H = S @ plane_homography(camera_matrix, T_target_cam) @ A
    levels = print_img.astype(np.float32) * np.float32((WHITE_LEVEL - BLACK_LEVEL) / 255.0) + np.float32(BLACK_LEVEL)
    w, h = int(image_size[0]), int(image_size[1])
    out = np.empty((h, w), np.float32)
    for y0 in range(0, h, _STRIP):            # strips: the supersampled image never exists whole
        y1 = min(h, y0 + _STRIP)
        shift = np.array([[1.0, 0, 0], [0, 1.0, -k * y0], [0, 0, 1.0]])
        big = cv2.warpPerspective(levels, shift @ H, (w * k, (y1 - y0) * k), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
        out[y0:y1] = cv2.resize(big, (w, y1 - y0), interpolation=cv2.INTER_AREA) if k > 1 else big
    if blur_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), float(blur_px))
    if noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng()
        out = out + rng.normal(0.0, float(noise_sigma), out.shape).astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
