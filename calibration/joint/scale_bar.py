"""A loose scale bar's two marks placed by the images, as one scale reference of the joint estimate.

The bar lies anywhere the camera sees it (on the board, beside it); its marks are found in
some views (calibration/vision/marks.py). Each view's camera pose relative to the print comes
from that view's own corners: PnP on the print as the joint estimate fitted it (intrinsics,
scale, bows and twist). Each mark is then triangulated from every view that saw it, and the
distance between the two marks, in layout units, becomes a row like a caliper's
(:class:`~.references.ScaleReference` with ``on_print=False``)::

    poses = view_poses(camera, data, geometry, square_mm, half_w, half_h)   # (V, 4, 4) T_cam_board
    a = triangulate(pixels_a, poses[views_a], camera)     # MarkPoint: the views that saw mark a
    b = triangulate(pixels_b, poses[views_b], camera)
    ref = bar_reference("scale bar 3-7", a, b, geometry, 480.003, 0.005)

Why this is a scale measurement: every image is unchanged when the whole scene (print, bar,
camera positions) is scaled, so the triangulated distance is the bar's length in the units
the print's fitted scale gives; the certified length then says what that scale is. The row's
sigma is the certificate's and the triangulation's (from the marks' reprojection scatter) in
quadrature. The poses' own errors (the print's unmodelled waviness) are part of that scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .references import ScaleReference, print_points

MIN_VIEWS = 3
"""A mark seen in fewer views is not triangulated."""
MIN_SIGMA_PX = 0.01
"""Floor of the marks' reprojection sigma (a handful of views can fit their own noise)."""


@dataclass(frozen=True)
class MarkPoint:
    """A triangulated mark: position (3,) mm in the fitted board frame, its covariance (3, 3)
    mm^2, the views used and the reprojection RMS (px)."""

    position_mm: np.ndarray
    covariance: np.ndarray
    views: int
    rms_px: float


def view_poses(camera, data, geometry, square_mm: float, half_w: float, half_h: float,
               views=None) -> np.ndarray:
    """(V, 4, 4) T_cam_board of the views of ``data`` (CornerData), each by PnP of its own
    corners on the print of ``geometry`` (5,) (scale_x, scale_y, bow_x_mm, bow_y_mm,
    twist_mm); NaN for a view with fewer than 6 corners. views: only these view indices
    (others NaN); None: all."""
    import cv2

    K, D = camera.camera_matrix, camera.dist_coeffs
    bounds = data.bounds()
    out = np.full((data.n_views, 4, 4), np.nan)
    for v in range(data.n_views) if views is None else views:
        a, b = bounds[v], bounds[v + 1]
        if b - a < 6:
            continue
        ij = data.ij[a:b]
        P = print_points(np.stack([ij[:, 1], ij[:, 0]], axis=1) * square_mm, geometry, half_w, half_h)
        ok, rvec, tvec = cv2.solvePnP(P, data.pixels[a:b], K, D, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(P, data.pixels[a:b], K, D, rvec, tvec)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        out[v] = T
    return out


def triangulate(pixels: np.ndarray, poses: np.ndarray, camera) -> MarkPoint:
    """The point (board frame, mm) that ``pixels`` (M, 2) show in views of camera poses
    ``poses`` (M, 4, 4) T_cam_board: the linear solution of the undistorted rays, then
    least squares on the pixels. Raises ValueError with fewer than :data:`MIN_VIEWS`."""
    import cv2
    from scipy.optimize import least_squares

    if len(pixels) < MIN_VIEWS:
        raise ValueError(f"a mark needs {MIN_VIEWS} views, got {len(pixels)}")
    K, D = camera.camera_matrix, camera.dist_coeffs
    n = cv2.undistortPoints(np.asarray(pixels, np.float64).reshape(-1, 1, 2), K, D).reshape(-1, 2)
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    A = np.concatenate([n[:, 0:1, None] * R[:, 2:3, :] - R[:, 0:1, :],
                        n[:, 1:2, None] * R[:, 2:3, :] - R[:, 1:2, :]], axis=1).reshape(-1, 3)
    rhs = np.concatenate([t[:, 0:1] - n[:, 0:1] * t[:, 2:3], t[:, 1:2] - n[:, 1:2] * t[:, 2:3]],
                         axis=1).reshape(-1)
    p0 = np.linalg.lstsq(A, rhs, rcond=None)[0]
    rvecs = [cv2.Rodrigues(Rk)[0] for Rk in R]

    def residual(p):
        return np.concatenate([
            cv2.projectPoints(p.reshape(1, 3), rv, tk, K, D)[0].reshape(2)
            for rv, tk in zip(rvecs, t, strict=True)]) - np.asarray(pixels, float).reshape(-1)

    fit = least_squares(residual, p0, method="lm")
    m = len(pixels)
    rms = float(np.sqrt(np.mean(fit.fun ** 2) * 2))
    dof = max(2 * m - 3, 1)
    sigma = max(float(np.sqrt(np.sum(fit.fun ** 2) / dof)), MIN_SIGMA_PX)
    JtJ = fit.jac.T @ fit.jac
    return MarkPoint(fit.x, sigma ** 2 * np.linalg.inv(JtJ), m, rms)


def bar_reference(label: str, a: MarkPoint, b: MarkPoint, geometry, distance_mm: float,
                  sigma_mm: float) -> ScaleReference:
    """The scale reference of a bar whose marks the images placed at ``a`` and ``b`` (in the
    board frame of the print ``geometry`` (5,)), certified ``distance_mm`` apart with
    ``sigma_mm``: its points in layout units and its sigma with the triangulation's."""
    g = np.asarray(geometry, float)
    f = 1 + (g[0] + g[1]) / 2          # the scene's scale: the print's mean (references.py)
    delta = b.position_mm - a.position_mm
    u = delta / np.linalg.norm(delta)
    var_tri = float(u @ (a.covariance + b.covariance) @ u)
    return ScaleReference("scale_bar", label, tuple(a.position_mm / f), tuple(b.position_mm / f),
                          float(distance_mm), float(np.sqrt(sigma_mm ** 2 + var_tri)), on_print=False)
