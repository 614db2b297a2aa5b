"""Is a misfit the print or the lens? The check's view poses and the print's shape fitted
with the camera model held.

Synopsis::

    fit = fit_print([(xy, px, T_board_cam)], camera, layout.size_mm, corner_noise_px=0.016,
                    scale_prior=((0.0026, -0.0014), (0.00026, 0.0004)))
    fit.rms_rigid_px, fit.rms_print_px      # reprojection RMS without / with the print terms
    fit.scale_x, fit.scale_y, fit.bow_x_mm, fit.bow_y_mm, fit.twist_mm, fit.std_error

Per view the camera pose (6), shared by all views the print's terms of
:class:`~armcal.calibration.vision.print_shape.PrintShape` (scale_x, scale_y, bow_x_mm,
bow_y_mm, twist_mm): the corners' pixel residuals whitened by the corner noise, and the
priors as residuals -- the scales around the cell's print measurement (or 0 with an office
print's 0.3 % spread), the shape around flat with ``SHAPE_SIGMA_MM``. Gauss-Newton
(scipy least_squares, Levenberg-Marquardt on finite-difference Jacobians: 6V + 5 unknowns).

What the views can tell (docs/camera-check.md, "The print or the lens"):

- the common scale (scale_x + scale_y) / 2 is seen by no number of views with the camera
  held: a board 0.2 % larger 0.2 % further away makes the same image. The prior alone sets
  it: the measurement, or 0 for an unmeasured print;
- the difference scale_x - scale_y, the bows and the twist change the image of any single
  oblique view differently from the pose: one view fits them;
- a wrong lens model against the print: one view's bow can take up part of a radial
  distortion error or a focal error (both bend the board's image), so one view cannot prove
  the lens right; what it can tell is whether the model fits once the print is free. Views
  from other directions see one print through different parts of the lens and separate them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .print_shape import PrintShape

OFFICE_PRINT_SCALE_SIGMA = 0.003
"""Prior sigma of scale_x and scale_y without a measurement (an office print: 0.1-0.5 %;
calibration/joint/solve.py uses the same)."""
SHAPE_SIGMA_MM = 3.0
"""Prior sigma of bow_x, bow_y and twist (mm): loose, a print on a backing bows 0.1-2 mm."""
TERMS = ("scale_x", "scale_y", "bow_x_mm", "bow_y_mm", "twist_mm")


@dataclass
class PrintFit:
    """The fit of :func:`fit_print`. RMS are vector RMS over every corner of every view (px);
    scales are fractions (0.0025 = +0.25 %), bows and twist mm; ``std_error`` {term: 1-sigma}
    from the Gauss-Newton covariance; ``poses`` (V, 4, 4) T_board_cam with the print fitted."""

    rms_rigid_px: float
    rms_print_px: float
    scale_x: float
    scale_y: float
    bow_x_mm: float
    bow_y_mm: float
    twist_mm: float
    std_error: dict[str, float]
    views: int
    corners: int
    poses: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 4, 4)))

    def shape(self, size_mm) -> PrintShape:
        return PrintShape(tuple(size_mm), self.scale_x, self.scale_y, self.bow_x_mm, self.bow_y_mm, self.twist_mm)

    def describe(self, scale_measured: bool = True) -> str:
        """"scale x +0.25 %, y -0.15 %, bow 0.30 / -0.20 mm, twist 0.25 mm"; without a
        measurement of the print only the scales' difference is seen ("scale x - y +0.40 %")."""
        scale = (f"scale x {self.scale_x * 100:+.2f} %, y {self.scale_y * 100:+.2f} %" if scale_measured
                 else f"scale x - y {(self.scale_x - self.scale_y) * 100:+.2f} %")
        return f"{scale}, bow {self.bow_x_mm:.2f} / {self.bow_y_mm:.2f} mm, twist {self.twist_mm:.2f} mm"

    def plausible(self, max_bow_mm: float, max_scale: float) -> bool:
        """Bows and twist within ``max_bow_mm`` and scales within ``max_scale``: a print, not a lens."""
        return (max(abs(self.bow_x_mm), abs(self.bow_y_mm), abs(self.twist_mm)) <= max_bow_mm
                and max(abs(self.scale_x), abs(self.scale_y)) <= max_scale)

    def to_dict(self) -> dict:
        return {"rms_rigid_px": self.rms_rigid_px, "rms_print_px": self.rms_print_px,
                **{t: float(getattr(self, t)) for t in TERMS},
                "std_error": {k: float(v) for k, v in self.std_error.items()},
                "views": self.views, "corners": self.corners}


def _pose_vector(T_board_cam: np.ndarray) -> np.ndarray:
    T_cam_board = np.linalg.inv(T_board_cam)
    return np.concatenate([cv2.Rodrigues(T_cam_board[:3, :3])[0].ravel(), T_cam_board[:3, 3]])


def _pose_matrix(v: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(v[:3])[0]
    T[:3, 3] = v[3:]
    return np.linalg.inv(T)


def fit_print(views, camera, size_mm, *, corner_noise_px: float,
              scale_prior: tuple[tuple[float, float], tuple[float, float]] | None = None) -> PrintFit:
    """Fit every view's pose and the print's terms with ``camera`` held (module docstring).

    views: [(xy (N, 2) layout points mm, px (N, 2) detected corners, T_board_cam (4, 4) a
    start, e.g. the PnP of the flat layout)]. camera: CameraModel. size_mm: (W, H) of the
    squares area. corner_noise_px: the corners' noise (vector RMS px) the residuals are
    whitened by. scale_prior: ((scale_x, scale_y), (sigma_x, sigma_y)) from a measurement of
    the print; default an unmeasured office print.
    """
    from scipy.optimize import least_squares

    K, D = camera.camera_matrix, camera.dist_coeffs
    mean, sigma = scale_prior or ((0.0, 0.0), (OFFICE_PRINT_SCALE_SIGMA, OFFICE_PRINT_SCALE_SIGMA))
    prior_mean = np.array([*mean, 0.0, 0.0, 0.0])
    prior_sigma = np.array([*sigma, SHAPE_SIGMA_MM, SHAPE_SIGMA_MM, SHAPE_SIGMA_MM])
    noise = max(float(corner_noise_px), 1e-3) / np.sqrt(2.0)     # per coordinate
    n_v = len(views)

    def project(z, with_print=True):
        terms = z[6 * n_v:] if with_print else np.zeros(5)
        shape = PrintShape(tuple(size_mm), *terms)
        out = []
        for k, (xy, _, _) in enumerate(views):
            P = shape.to_physical(xy)
            pv = z[6 * k:6 * k + 6]
            out.append(cv2.projectPoints(P, pv[:3], pv[3:], K, D)[0].reshape(-1, 2))
        return out

    px_all = np.concatenate([v[1] for v in views])

    def residuals(z, with_print=True):
        r = (np.concatenate(project(z, with_print)) - px_all).ravel() / noise
        if not with_print:
            return r
        return np.concatenate([r, (z[6 * n_v:] - prior_mean) / prior_sigma])

    z0 = np.concatenate([np.concatenate([_pose_vector(T) for _, _, T in views]), prior_mean])
    rigid = least_squares(lambda p: residuals(np.concatenate([p, prior_mean]), False), z0[:6 * n_v],
                          method="lm", x_scale="jac")
    z_rigid = np.concatenate([rigid.x, prior_mean])
    full = least_squares(residuals, z_rigid, method="lm", x_scale="jac")
    z = full.x

    def rms(zz, with_print):
        d = np.concatenate(project(zz, with_print)) - px_all
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    J = full.jac
    d = 1.0 / np.maximum(np.linalg.norm(J, axis=0), 1e-300)     # Jacobi scaling for the inverse
    cov = np.linalg.pinv((J * d).T @ (J * d), rcond=1e-12, hermitian=True) * np.outer(d, d)
    se = np.sqrt(np.maximum(np.diag(cov)[6 * n_v:], 0.0))
    sx, sy, bx, by, tw = (float(t) for t in z[6 * n_v:])
    return PrintFit(rms(z_rigid, False), rms(z, True), sx, sy, bx, by, tw,
                    std_error={t: float(s) for t, s in zip(TERMS, se, strict=True)},
                    views=n_v, corners=len(px_all),
                    poses=np.array([_pose_matrix(z[6 * k:6 * k + 6]) for k in range(n_v)]))
