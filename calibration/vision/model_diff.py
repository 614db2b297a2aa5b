"""How far apart two camera models, or two board surfaces, are: for benchmarks against truth.

A camera model is judged by what it does, not by its coefficients (different focal and
distortion values can project almost identically). :func:`projection_difference` unprojects
a grid of pixels with one model to points at a fixed range, projects them with the other and
reports the pixel differences, after the rotation of the camera frame that lines the two up
best (an estimate's camera frame may be rotated slightly against the truth's and the
intrinsics absorb it: a principal point shift is nearly a rotation), as mrcal's
``projection_diff`` does::

    d = projection_difference(true_camera, estimated_camera, range_mm=300.0)
    d["rms_px"], d["max_px"], d["rotation_deg"]

:func:`surface_difference` compares two board surfaces z(x, y) (mm) after removing the best
plane of their difference (a tilt and an offset of the board are its pose, not its shape).

Neither says anything about sampling error (an estimate's spread over data sets): these are
one estimate's distance from one truth.
"""

from __future__ import annotations

import numpy as np

from ..poses import so3_exp
from .camera_model import CameraModel

VALID_REPROJECTION_PX = 1e-3
"""A grid pixel whose unprojection does not reproject through the same model to within this
is outside the model's invertible region and is left out."""


def pixel_grid(image_size: tuple[int, int], n: tuple[int, int] = (64, 36)) -> np.ndarray:
    """(nu * nv, 2) pixels of an nu x nv grid spanning the image, corner pixels included
    (OpenCV convention: pixel centres at integers)."""
    w, h = image_size
    uu, vv = np.meshgrid(np.linspace(0.0, w - 1.0, n[0]), np.linspace(0.0, h - 1.0, n[1]))
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def unproject(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """(N, 3) unit rays (camera frame) of pixels (N, 2) through ``camera``."""
    import cv2

    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    xy = cv2.undistortPointsIter(np.asarray(pixels, float).reshape(-1, 1, 2), camera.camera_matrix,
                                 camera.dist_coeffs, None, None, criteria).reshape(-1, 2)
    rays = np.c_[xy, np.ones(len(xy))]
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def project(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of camera-frame points (N, 3) through ``camera``."""
    import cv2

    uv, _ = cv2.projectPoints(np.asarray(points, float).reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                              camera.camera_matrix, camera.dist_coeffs)
    return uv.reshape(-1, 2)


def projection_difference(reference: CameraModel, other: CameraModel, range_mm: float = 300.0,
                          grid: tuple[int, int] = (64, 36), fit_rotation: bool = True) -> dict:
    """Pixel difference of ``other`` against ``reference`` over a grid of the image.

    Every grid pixel is unprojected through ``reference`` to the point at ``range_mm`` along
    its ray; that point, rotated by R, is projected through ``other``. R is the rotation
    (least squares over the grid, ``scipy.optimize.least_squares``) that minimises the
    differences, or the identity with ``fit_rotation=False``.

    Returns:
        dict: ``rms_px``, ``max_px`` (over the valid grid pixels), ``rotation_deg`` (angle of
        R), ``rotvec_rad`` (3,), ``pixels`` (M, 2) the valid grid pixels, ``diff_px`` (M,)
        their difference lengths, ``left_out`` (pixels outside ``reference``'s invertible
        region).
    """
    from scipy.optimize import least_squares

    if tuple(reference.image_size) != tuple(other.image_size):
        raise ValueError(f"image sizes differ: {reference.image_size} vs {other.image_size}")
    u = pixel_grid(reference.image_size, grid)
    rays = unproject(reference, u)
    ok = np.linalg.norm(project(reference, rays) - u, axis=1) < VALID_REPROJECTION_PX
    u, P = u[ok], float(range_mm) * rays[ok]

    def diff(w):
        return (project(other, P @ so3_exp(w).T) - u).ravel()

    w = np.zeros(3)
    if fit_rotation:
        w = least_squares(diff, w, x_scale=1e-3, xtol=1e-14, ftol=1e-14, gtol=1e-14).x
    d = np.linalg.norm(diff(w).reshape(-1, 2), axis=1)
    return {"rms_px": float(np.sqrt(np.mean(d * d))), "max_px": float(d.max()),
            "rotation_deg": float(np.rad2deg(np.linalg.norm(w))), "rotvec_rad": w,
            "pixels": u, "diff_px": d, "left_out": int(np.sum(~ok))}


def surface_difference(x: np.ndarray, y: np.ndarray, z_reference: np.ndarray,
                       z_other: np.ndarray) -> dict:
    """RMS and max of z_other - z_reference (mm) at points (x, y) after removing the
    least-squares plane a + b x + c y of the difference (the board's pose).

    Args:
        x, y, z_reference, z_other: arrays of one shape (mm).

    Returns:
        dict: ``rms_mm``, ``max_mm`` (largest absolute value), ``plane`` (a, b, c).
    """
    x, y = np.ravel(x).astype(float), np.ravel(y).astype(float)
    d = np.ravel(z_other).astype(float) - np.ravel(z_reference).astype(float)
    A = np.c_[np.ones_like(x), x - x.mean(), y - y.mean()]
    coef, *_ = np.linalg.lstsq(A, d, rcond=None)
    e = d - A @ coef
    return {"rms_mm": float(np.sqrt(np.mean(e * e))), "max_mm": float(np.abs(e).max()),
            "plane": coef}
