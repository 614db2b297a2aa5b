"""Camera pose from one image: accuracy on renders, the planar ambiguity, bad images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcal.calibration.vision.pose import centre_window, measure_pose, solve_pose
from armcal.drivers.sim.render import orbit_view, render_view

CENTRE_MM = np.array([570.0, 370.0, 0.0])


def view(dist_mm, tilt_deg, azimuth_deg, roll_deg, target=CENTRE_MM):
    return orbit_view(target, dist_mm, tilt_deg, azimuth_deg, roll_deg)


def rot_err_deg(T, T_true):
    R = T[:3, :3].T @ T_true[:3, :3]
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


POSES = [(300, 0, 0, 10), (250, 30, 60, 100), (350, 40, 210, 230), (200, 15, 300, 300)]


@pytest.fixture(scope="module")
def views(layout, camera):
    return [(view(*p), render_view(layout, camera, view(*p), blur_px=0.6, noise_sigma=2.0,
                                   vignetting=0.15, rng=np.random.default_rng(k)))
            for k, p in enumerate(POSES)]


@pytest.mark.parametrize("k", range(len(POSES)))
def test_pose_accuracy_on_renders(views, layout, camera, k):
    """All corners: within 0.01 mm and 0.002 deg; centre window: within 0.3 mm, 0.05 deg."""
    T_true, img = views[k]
    every = measure_pose(img, layout, camera, method="all")
    assert every.ok, every.reason
    assert np.linalg.norm(every.camera_centre_mm - T_true[:3, 3]) < 0.01
    assert rot_err_deg(every.T_board_cam, T_true) < 0.002
    assert every.n_corners > 300 and every.rms_px < 0.1
    win = measure_pose(img, layout, camera, method="window")
    assert win.ok, win.reason
    m, n = layout.window
    assert win.n_corners == (m + 1) * (n + 1)
    assert np.linalg.norm(win.camera_centre_mm - T_true[:3, 3]) < 0.3
    assert rot_err_deg(win.T_board_cam, T_true) < 0.05
    assert win.ambiguity_ratio > 1.2
    # the window used is the one nearest the principal point
    r, c = win.window
    centre = np.mean(win.pixels, axis=0)
    assert np.linalg.norm(centre - camera.principal_point) < 3 * layout.square_mm * camera.fx / 200


def test_rotation_vector_round_trip(views, layout, camera):
    T_true, img = views[1]
    m = measure_pose(img, layout, camera, method="all")
    R = cv2.Rodrigues(m.rotation_vector)[0]
    assert np.allclose(R, m.T_board_cam[:3, :3], atol=1e-12)
    assert np.allclose(R, T_true[:3, :3], atol=1e-4)


def _synthetic(camera, T_board_cam, ids, noise_px, rng):
    s = 20.0
    pts = np.c_[ids[:, 1] * s, ids[:, 0] * s, np.zeros(len(ids))]
    uv = camera.project(T_board_cam, pts) + rng.normal(0, noise_px, (len(ids), 2))
    return pts, uv


def test_two_fold_ambiguity_resolved_when_the_view_tells(camera):
    """A tilted patch: both IPPE solutions are found, the true one wins by far."""
    rng = np.random.default_rng(1)
    ii, jj = np.meshgrid(np.arange(15, 20), np.arange(24, 34), indexing="ij")
    ids = np.c_[ii.ravel(), jj.ravel()]
    T = view(300, 35, 20, 40)
    pts, uv = _synthetic(camera, T, ids, 0.05, rng)
    sol = solve_pose(pts, uv, camera.camera_matrix, camera.dist_coeffs)
    assert sol.ok
    assert sol.ambiguity_ratio > 5
    assert np.linalg.norm(sol.T_board_cam[:3, 3] - T[:3, 3]) < 0.5
    # the runner-up is a real, different pose (the mirror about the line of sight)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(pts, uv, camera.camera_matrix, camera.dist_coeffs,
                                                flags=cv2.SOLVEPNP_IPPE)
    assert n == 2
    R0, R1 = (cv2.Rodrigues(r)[0] for r in rvecs)
    assert np.degrees(np.arccos(np.clip((np.trace(R0.T @ R1) - 1) / 2, -1, 1))) > 1


def test_two_fold_ambiguity_refused_when_the_view_cannot_tell(camera):
    """A tiny, far, frontal patch with noise: the mirror pose fits as well; refuse it."""
    rng = np.random.default_rng(2)
    ii, jj = np.meshgrid(np.arange(18, 20), np.arange(28, 30), indexing="ij")
    ids = np.c_[ii.ravel(), jj.ravel()]
    T = view(2500, 3, 0, 0, target=np.array([590.0, 390.0, 0.0]))
    pts, uv = _synthetic(camera, T, ids, 0.3, rng)
    sol = solve_pose(pts, uv, camera.camera_matrix, camera.dist_coeffs)
    assert not sol.ok
    assert "ambiguous" in sol.reason
    assert sol.ambiguity_ratio < 1.2


def test_too_few_points(camera):
    sol = solve_pose(np.zeros((3, 3)), np.zeros((3, 2)), camera.camera_matrix, camera.dist_coeffs)
    assert not sol.ok and "at least 4" in sol.reason


def test_centre_window_prefers_complete_interior_windows(layout):
    m, n = layout.window
    ii, jj = np.meshgrid(np.arange(1, 12), np.arange(1, 20), indexing="ij")
    ids = np.c_[ii.ravel(), jj.ravel()]
    pixels = np.c_[jj.ravel() * 30.0, ii.ravel() * 30.0]
    r, c = centre_window(ids, pixels, layout, (30.0 * 10, 30.0 * 6))
    assert (r, c) == (4, 6) or (r, c) == (4, 5) or (r, c) == (3, 6)
    # drop one corner of that window: another complete window is chosen
    drop = (ids[:, 0] == r + 1) & (ids[:, 1] == c + 1)
    r2, c2 = centre_window(ids[~drop], pixels[~drop], layout, (300.0, 180.0))
    assert not (r2 <= r + 1 <= r2 + m and c2 <= c + 1 <= c2 + n)


@pytest.mark.parametrize("image, reason", [
    (None, "no image"),
    (np.zeros((1080, 1920), np.uint8), "no checkerboard"),
    (np.full((480, 640), 200, np.uint8), "640x480"),
    (np.zeros((1080, 1920), np.float32), "dtype"),
])
def test_bad_images_give_a_reason(layout, camera, image, reason):
    for method in ("window", "all"):
        m = measure_pose(image, layout, camera, method=method)
        assert not m.ok
        assert reason in m.reason
        assert np.all(np.isnan(m.T_board_cam))


def test_colour_image_is_accepted(views, layout, camera):
    T_true, img = views[0]
    m = measure_pose(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), layout, camera, method="window")
    assert m.ok
    assert np.linalg.norm(m.camera_centre_mm - T_true[:3, 3]) < 0.3


def test_reuses_a_detection(views, layout, camera):
    T_true, img = views[2]
    a = measure_pose(img, layout, camera, method="all")
    b = measure_pose(None, layout, camera, method="window", detection=a.detection)
    assert b.ok and b.n_corners < a.n_corners
    assert np.linalg.norm(b.camera_centre_mm - T_true[:3, 3]) < 0.3


def test_unknown_method(views, layout, camera):
    with pytest.raises(ValueError):
        measure_pose(views[0][1], layout, camera, method="best")


def test_window_is_picked_from_the_whole_decoded_board(views, layout, camera):
    """The paper's window method decodes from every detected corner first (the same
    detection as "all"), then uses the complete window nearest the image centre."""
    img = views[0][1]
    win = measure_pose(img, layout, camera, method="window")
    every = measure_pose(img, layout, camera, method="all")
    assert win.ok and every.ok
    assert np.array_equal(win.detection.ids, every.detection.ids)
    m, n = layout.window
    assert win.n_corners == (m + 1) * (n + 1) and every.n_corners > 5 * win.n_corners
    r, c = win.window
    assert np.all((win.ids[:, 0] >= r) & (win.ids[:, 0] <= r + m) & (win.ids[:, 1] >= c) & (win.ids[:, 1] <= c + n))
