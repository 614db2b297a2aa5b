"""Projection and surface differences used by the peer benchmarks (calibration/vision/model_diff.py)."""

import numpy as np
import pytest

from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.model_diff import (
    pixel_grid,
    project,
    projection_difference,
    surface_difference,
    unproject,
)

SIZE = (1920, 1080)


def camera(fx=554.26, fy=554.26, cx=959.5, cy=539.5, dist=(-0.035, 0.0045, 0.0002, -0.0001, 0.0)):
    return CameraModel(SIZE, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], list(dist))


def test_unproject_then_project_is_the_identity():
    cam = camera()
    u = pixel_grid(SIZE, (17, 9))
    assert u.min(axis=0).tolist() == [0.0, 0.0] and u.max(axis=0).tolist() == [1919.0, 1079.0]
    rays = unproject(cam, u)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)
    assert np.abs(project(cam, 250.0 * rays) - u).max() < 1e-6


def test_identical_models_differ_by_nothing():
    d = projection_difference(camera(), camera())
    assert d["rms_px"] < 1e-6 and d["max_px"] < 1e-6 and d["rotation_deg"] < 1e-6
    assert d["left_out"] == 0 and len(d["diff_px"]) == 64 * 36


def test_a_focal_error_is_its_share_of_the_radius_without_rotation():
    # Pinhole: a focal error of 0.5 % moves pixel u by 0.005 (u - c), and no rotation can undo
    # a magnification, so the fitted rotation stays ~0 and the figures are exact.
    ref = camera(dist=(0, 0, 0, 0, 0))
    est = camera(fx=554.26 * 1.005, fy=554.26 * 1.005, dist=(0, 0, 0, 0, 0))
    u = pixel_grid(SIZE)
    expected = 0.005 * np.hypot(u[:, 0] - 959.5, u[:, 1] - 539.5)
    for fit in (False, True):
        d = projection_difference(ref, est, fit_rotation=fit)
        assert d["max_px"] == pytest.approx(expected.max(), rel=1e-3)
        assert d["rms_px"] == pytest.approx(np.sqrt(np.mean(expected**2)), rel=1e-3)


def test_a_principal_point_shift_is_mostly_a_rotation():
    # a narrow pinhole, where a rotation moves every pixel nearly alike
    ref = camera(fx=3000, fy=3000, dist=(0, 0, 0, 0, 0))
    est = camera(fx=3000, fy=3000, cx=961.5, dist=(0, 0, 0, 0, 0))
    plain = projection_difference(ref, est, fit_rotation=False)
    fitted = projection_difference(ref, est, fit_rotation=True)
    assert plain["rms_px"] == pytest.approx(2.0, rel=1e-6)
    # the rotation that moves the centre by 2 px: atan(2 / fx)
    assert fitted["rotation_deg"] == pytest.approx(np.rad2deg(np.arctan(2 / 3000)), rel=0.05)
    assert fitted["rms_px"] < 0.05 * plain["rms_px"]


def test_image_sizes_must_match():
    with pytest.raises(ValueError, match="image sizes"):
        projection_difference(camera(), CameraModel((640, 480), np.eye(3), np.zeros(5)))


def test_surface_difference_ignores_the_plane_and_sees_the_shape():
    x, y = np.meshgrid(np.linspace(0, 1140, 30), np.linspace(0, 740, 20))
    u, w = (x - 570) / 570, (y - 370) / 370
    bow = 0.8 * (1 - u**2)
    plane = 0.3 + 1e-3 * x - 2e-3 * y
    d = surface_difference(x, y, bow, bow + plane)
    assert d["rms_mm"] < 1e-12 and d["max_mm"] < 1e-12
    assert np.allclose(d["plane"][1:], [1e-3, -2e-3])
    twist = 0.3 * u * w                    # orthogonal to a plane on a symmetric grid
    d = surface_difference(x, y, bow, bow + twist)
    assert d["max_mm"] == pytest.approx(0.3, rel=1e-9)
    assert d["rms_mm"] == pytest.approx(np.sqrt(np.mean(twist**2)), rel=1e-9)
