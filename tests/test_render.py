"""The synthetic renderer and the camera model: geometry against cv2.projectPoints, marks, effects."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcal.calibration.vision.board import BoardSpec, build_layout
from armcal.calibration.vision.camera_model import CameraModel
from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import ConfigError, VisionError
from armcal.drivers.sim.render import (
    BACKGROUND_LEVEL,
    BLACK_LEVEL,
    WHITE_LEVEL,
    look_at,
    pixel_corner_rays,
    render_view,
    visible_corners,
)


@pytest.fixture(scope="module")
def layout():
    path = ROOT / "boards" / "default.yaml"
    return build_layout(BoardSpec.from_dict(load_yaml(path), str(path)))


@pytest.fixture(scope="module")
def sim_camera():
    path = ROOT / "cameras" / "sim-1080p-120.yaml"
    return CameraModel.from_dict(load_yaml(path), str(path))


def small_camera(dist=(0.0, 0.0, 0.0, 0.0, 0.0)):
    """A 640x400 camera with the sim camera's 120 deg field of view (fast to render)."""
    f = 320 / np.tan(np.radians(60))
    return CameraModel((640, 400), [[f, 0, 319.5], [0, f, 199.5], [0, 0, 1]], dist)


def tilted_pose(layout, distance=300.0, tilt_deg=25.0, roll_deg=10.0, seed=0):
    rng = np.random.default_rng(seed)
    centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0]) + rng.uniform(-40, 40, 3) * [1, 1, 0]
    t = np.radians(tilt_deg)
    eye = centre + distance * np.array([np.sin(t), 0.0, -np.cos(t)])
    T = look_at(eye, centre)
    roll = cv2.Rodrigues(np.array([0, 0, np.radians(roll_deg)]))[0]
    T[:3, :3] = T[:3, :3] @ roll
    return T


def refine(img, uv):
    pts = uv.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    return cv2.cornerSubPix(img, pts, (5, 5), (-1, -1), crit).reshape(-1, 2).astype(float)


@pytest.mark.parametrize("distorted", [False, True])
def test_rendered_corners_sit_where_projectpoints_puts_them(layout, sim_camera, distorted):
    dist = sim_camera.dist_coeffs if distorted else np.zeros(5)
    cam = CameraModel(sim_camera.image_size, sim_camera.camera_matrix, dist)
    T = tilted_pose(layout, distance=250.0)
    img = render_view(layout, cam, T, supersample=8, marks=False)
    ids, uv = visible_corners(layout, cam, T, border_px=12)
    # keep corners whose squares span >= 25 px, so cornerSubPix's window sees one corner only
    p = layout.inner_corner_points(ids)
    du = np.linalg.norm(cam.project(T, p + [layout.square_mm, 0, 0]) - uv, axis=1)
    dv = np.linalg.norm(cam.project(T, p + [0, layout.square_mm, 0]) - uv, axis=1)
    uv = uv[np.minimum(du, dv) > 25]
    assert len(uv) > 300
    start = uv + np.random.default_rng(1).uniform(-0.7, 0.7, uv.shape)
    found = refine(img, start)
    err = np.linalg.norm(found - uv, axis=1)
    assert np.abs((found - uv).mean(axis=0)).max() < 0.01       # no systematic offset
    assert np.median(err) < 0.06 and err.max() < 0.25            # cornerSubPix's own scatter
    # a wrong convention (half a pixel off) would not pass
    assert np.median(np.linalg.norm(found - (uv + 0.5), axis=1)) > 0.4


def test_corner_quadrants_have_the_board_colours(layout):
    cam = small_camera()
    T = look_at([200.0, 150.0, -120.0], [200.0, 150.0, 0.0])   # fronto-parallel, upright
    img = render_view(layout, cam, T, marks=False).astype(float)
    ids, uv = visible_corners(layout, cam, T, border_px=10)
    i, j = layout.inner_corner_ij(ids)
    d = 4                                           # pixels into each neighbouring square
    for (u, v), ii, jj in zip(uv[::7], i[::7], j[::7], strict=True):
        u, v = int(round(u)), int(round(v))
        top_left_black = ((ii - 1) + (jj - 1)) % 2 == 0   # square (i-1, j-1)
        expect = BLACK_LEVEL if top_left_black else WHITE_LEVEL
        assert img[v - d, u - d] == pytest.approx(expect, abs=1)
        assert img[v + d, u + d] == pytest.approx(expect, abs=1)
        assert img[v - d, u + d] == pytest.approx(BLACK_LEVEL + WHITE_LEVEL - expect, abs=1)


def test_mark_is_in_the_upper_half_of_a_one_square(layout):
    cam = small_camera()
    s = layout.square_mm
    r, c = [(r, c) for r, c in np.argwhere(layout.bits == 1) if 3 < r < 30 and 3 < c < 50][0]
    centre = np.array([(c + 0.5) * s, (r + 0.5) * s, 0.0])
    T = look_at(centre + [0, 0, -100.0], centre)
    img = render_view(layout, cam, T).astype(float)
    uv = cam.project(T, [centre + [0, -0.15 * s, 0], centre + [0, 0.15 * s, 0]])
    (u_up, v_up), (u_lo, v_lo) = np.rint(uv).astype(int)
    square = WHITE_LEVEL if (r + c) % 2 else BLACK_LEVEL
    assert img[v_lo, u_lo] == pytest.approx(square, abs=1)
    assert img[v_up, u_up] == pytest.approx(BLACK_LEVEL + WHITE_LEVEL - square, abs=1)
    plain = render_view(layout, cam, T, marks=False).astype(float)
    assert plain[v_up, u_up] == pytest.approx(square, abs=1)
    # upside down (camera rolled 180 deg) the mark appears in the lower half of the image square
    T_flip = T.copy()
    T_flip[:3, :2] *= -1
    flipped = render_view(layout, cam, T_flip).astype(float)
    uv_f = np.rint(cam.project(T_flip, [centre + [0, -0.15 * s, 0]])).astype(int)[0]
    assert uv_f[1] > 200 and flipped[uv_f[1], uv_f[0]] == pytest.approx(BLACK_LEVEL + WHITE_LEVEL - square, abs=1)


def test_pixel_rays_invert_the_distortion_exactly(sim_camera):
    rays = pixel_corner_rays(sim_camera)
    w, h = sim_camera.image_size
    assert rays.shape == (h + 1, w + 1, 2)
    sel = rays[::97, ::131].reshape(-1, 2)
    xyz = np.concatenate([sel, np.ones((sel.shape[0], 1))], axis=1)
    uv, _ = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), sim_camera.camera_matrix, sim_camera.dist_coeffs)
    u, v = np.meshgrid(np.arange(w + 1)[::131] - 0.5, np.arange(h + 1)[::97] - 0.5)
    assert np.abs(uv.reshape(-1, 2) - np.stack([u.ravel(), v.ravel()], 1)).max() < 1e-6


def test_full_size_render_background_and_effects(layout, sim_camera):
    T = look_at([570.0, 370.0, -300.0], [570.0, 370.0, 0.0])
    full = render_view(layout, sim_camera, T)
    assert full.shape == (1080, 1920) and full.dtype == np.uint8
    assert {int(BLACK_LEVEL), int(WHITE_LEVEL)} <= set(np.unique(full).tolist())
    cam = small_camera(sim_camera.dist_coeffs)
    img = render_view(layout, cam, T)
    away = look_at([570.0, 370.0, -300.0], [570.0, 370.0, -600.0])      # looking away
    assert np.all(render_view(layout, cam, away) == BACKGROUND_LEVEL)
    behind = look_at([570.0, 370.0, 300.0], [570.0, 370.0, 600.0])      # behind the board, looking away
    assert np.all(render_view(layout, cam, behind) == BACKGROUND_LEVEL)
    edge_on = look_at([570.0, 370.0, 0.0], [570.0, 900.0, 0.0], up=(0.0, 0.0, -1.0))
    assert np.all(render_view(layout, cam, edge_on) == BACKGROUND_LEVEL)   # in the plane
    dark = render_view(layout, cam, T, exposure=0.5).astype(float)
    assert np.abs(dark - 0.5 * img).max() <= 1.0
    vig = render_view(layout, cam, T, vignetting=0.3).astype(float)
    assert np.abs(vig[200, 320] - img[200, 320]) <= 1
    assert vig[:20, :20].mean() == pytest.approx(0.7 * img[:20, :20].mean(), rel=0.05)
    noisy1 = render_view(layout, cam, T, noise_sigma=3.0, rng=np.random.default_rng(5))
    noisy2 = render_view(layout, cam, T, noise_sigma=3.0, rng=np.random.default_rng(5))
    assert np.array_equal(noisy1, noisy2)
    diff = noisy1.astype(float) - img
    assert 2.85 < diff.std() < 3.15 and abs(diff.mean()) < 0.05       # no clipping at 30..220
    blurred = render_view(layout, cam, T, blur_px=1.5).astype(float)
    assert np.abs(np.diff(blurred, axis=1)).max() < 0.6 * np.abs(np.diff(img.astype(float), axis=1)).max()
    assert blurred.mean() == pytest.approx(img.mean(), abs=1.0)


def test_bad_render_arguments_are_refused(layout):
    cam = small_camera()
    with pytest.raises(VisionError, match="4x4"):
        render_view(layout, cam, np.eye(3))
    with pytest.raises(VisionError, match="rotation"):
        render_view(layout, cam, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(VisionError, match="supersample"):
        render_view(layout, cam, np.eye(4), supersample=0)


def test_camera_model_yaml_round_trip_and_errors(sim_camera):
    assert sim_camera.image_size == (1920, 1080)
    assert sim_camera.horizontal_fov_deg() == pytest.approx(120.0, abs=0.5)
    again = CameraModel.from_dict(sim_camera.to_dict(), "again.yaml")
    assert again.key() == sim_camera.key()
    data = sim_camera.to_dict()
    with pytest.raises(ConfigError, match="c.yaml: dist_coeffs: expected 4, 5, 8, 12, 14"):
        CameraModel.from_dict(dict(data, dist_coeffs=[0.1, 0.2, 0.3]), "c.yaml")
    with pytest.raises(ConfigError, match="c.yaml: camera_matrix: row 1"):
        CameraModel.from_dict(dict(data, camera_matrix=[[1, 0, 0], [0, "x", 0], [0, 0, 1]]), "c.yaml")
    with pytest.raises(ConfigError, match="c.yaml: image_size"):
        CameraModel.from_dict(dict(data, image_size=[1920]), "c.yaml")


def test_marks_do_not_move_refined_corners(layout, sim_camera):
    """The half-discs stay 0.41 s from every corner: cornerSubPix finds the same corners with
    and without them (C2's benchmark measures the RMS against truth; this guards the geometry)."""
    T = look_at([560.0, 380.0, -260.0], [580.0, 370.0, 0.0])
    ids, uv = visible_corners(layout, sim_camera, T, border_px=40)
    centre = np.linalg.norm(uv - [960, 540], axis=1) < 350            # squares >= 40 px there
    uv = uv[centre]
    with_marks = refine(render_view(layout, sim_camera, T, supersample=8), uv)
    without = refine(render_view(layout, sim_camera, T, supersample=8, marks=False), uv)
    shift = np.linalg.norm(with_marks - without, axis=1)
    assert len(uv) > 100
    assert np.sqrt(np.mean(shift ** 2)) < 0.01 and shift.max() < 0.03


@pytest.mark.parametrize("frac", [0.3, 0.55, 0.9])
def test_edge_pixels_get_their_area_coverage(layout, frac):
    """Fronto-parallel, 0.1 mm per pixel: the pixel a vertical edge crosses is the area mix."""
    cam = CameraModel((200, 100), [[1000.0, 0, 99.5], [0, 1000.0, 49.5], [0, 0, 1]], np.zeros(5))
    s = layout.square_mm
    x0 = s + (1 - frac) * 0.1            # edge x = s falls `frac` of the way into pixel u = 99
    T = look_at([x0, 1.5 * s, -100.0], [x0, 1.5 * s, 0.0])   # square (1, 0) white, (1, 1) black
    k = 4
    img = render_view(layout, cam, T, supersample=k, marks=False).astype(float)
    left, right = WHITE_LEVEL, BLACK_LEVEL
    assert np.all(img[:, :99] == left) and np.all(img[:, 100:] == right)
    expect = frac * left + (1 - frac) * right
    assert np.all(np.abs(img[:, 99] - expect) <= (left - right) / (2 * k * k) + 0.5)


def test_exact_edge_coverage_matches_brute_force_area():
    """The single-edge sampler's trapezoid CDF is the exact area of a parallelogram footprint
    below a straight edge (checked against a 400 x 400 sample grid)."""
    from armcal.drivers.sim.render import _edge_coverage

    rng = np.random.default_rng(7)
    a, b = np.meshgrid((np.arange(400) + 0.5) / 400, (np.arange(400) + 0.5) / 400)
    for _ in range(30):
        p, q = rng.uniform(0.0, 1.5, 2) * rng.choice([1.0, -1.0], 2)
        s = rng.uniform(-1.2, 1.2) * (abs(p) + abs(q)) / 2
        area = np.mean((a - 0.5) * p + (b - 0.5) * q < s)
        got = _edge_coverage(np.float32([s]), np.float32([abs(p)]), np.float32([abs(q)]))[0]
        assert got == pytest.approx(area, abs=3e-3)


def test_bent_print_grid_matches_the_exact_intersection(layout, sim_camera):
    """The bent print's ray intersection, solved on a coarse grid and interpolated, agrees
    with solving it at every pixel corner to far below a pixel's footprint."""
    from armcal.calibration.vision.print_shape import PrintShape
    from armcal.drivers.sim.render import _board_points, _camera_tables

    shape = PrintShape(layout.size_mm, 0.003, -0.002, 0.5, -0.4, 0.5, 0.1, 150.0, (0.2, 0.9))
    T = tilted_pose(layout, distance=280.0, tilt_deg=35.0)
    tables = _camera_tables(sim_camera)
    Xc, Yc = _board_points(tables, T, shape, rows=(0, 273))          # grid path (273 = 68*4 + 1)
    Xe, Ye = _board_points(tables.rays[:273], T, shape)               # every corner, float64
    on = (Xe > 0) & (Xe < layout.size_mm[0]) & (Ye > 0) & (Ye < layout.size_mm[1])
    assert on.sum() > 100000
    # error in pixels: over the local footprint (mm per pixel) of each corner
    foot = np.hypot(np.gradient(Xe, axis=1), np.gradient(Ye, axis=1))[on]
    err = np.hypot(Xc - Xe, Yc - Ye)[on] / foot
    assert err.max() < 5e-3 and np.percentile(err, 99) < 1e-3
    flat_X, _ = _board_points(tables.rays[:273], T, None)
    assert np.abs(flat_X - Xe)[on].max() > 0.3                        # the bend is not nothing


def _map_at(XY, uv):
    """The renderer's board point at image positions uv (N, 2): bilinear between the pixel
    corners' points (as its sampler places points inside a pixel), and the local Jacobian
    d(board)/d(pixel) (N, 2, 2)."""
    g = uv + 0.5                                 # pixel corner (row, column) = (v + 0.5, u + 0.5)
    j0, i0 = np.floor(g[:, 0]).astype(int), np.floor(g[:, 1]).astype(int)
    fu, fv = (g[:, 0] - j0)[:, None], (g[:, 1] - i0)[:, None]
    p00, p01 = XY[i0, j0].astype(float), XY[i0, j0 + 1].astype(float)
    p10, p11 = XY[i0 + 1, j0].astype(float), XY[i0 + 1, j0 + 1].astype(float)
    at = p00 * (1 - fu) * (1 - fv) + p01 * fu * (1 - fv) + p10 * (1 - fu) * fv + p11 * fu * fv
    J = np.stack([(p01 - p00) * (1 - fv) + (p11 - p10) * fv, (p10 - p00) * (1 - fu) + (p11 - p01) * fu], axis=-1)
    return at, J


@pytest.mark.parametrize("bent", [False, True])
def test_fast_renderer_is_exact_at_the_corners(layout, sim_camera, bent):
    """Where the renderer puts every visible board corner, against the exact projection
    (cv2.projectPoints of the print's true 3-D corners, with the realistic cell's scaled, bowed,
    twisted, wavy print): the precomputed per-camera rays, the homography, the interpolated
    bend and the sampler's bilinear placement inside a pixel together are within 0.005 px
    (docs/simulation.md) at every corner, over near, far, tilted and rolled views."""
    from armcal.calibration.vision.print_shape import PrintShape
    from armcal.drivers.sim.render import orbit_view, render_board_points

    shape = (PrintShape(layout.size_mm, 0.0025, -0.0015, 0.3, -0.2, 0.25, 0.03, 250.0, (0.4, 1.3))
             if bent else None)
    centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0.0])
    worst, n = 0.0, 0
    for k, (d, tilt, az, roll) in enumerate(((200, 0, 0, 0), (300, 25, 30, 10), (260, 40, 120, -25),
                                            (450, 15, 250, 40), (320, 35, 300, 90))):
        T = orbit_view(centre + [60.0 * k - 120, 30.0 * k - 60, 0], d, tilt, az, roll)
        ids, uv = visible_corners(layout, sim_camera, T, border_px=2, print_shape=shape)
        XY = render_board_points(sim_camera, T, shape)
        at, J = _map_at(XY, uv)
        err_px = np.linalg.solve(J, (at - layout.inner_corner_points(ids)[:, :2])[..., None])[..., 0]
        e = np.linalg.norm(err_px, axis=1)
        assert len(ids) > 300
        worst, n = max(worst, float(e.max())), n + len(ids)
        if bent and k == 1:   # the test can fail: the flat print's map misses the bent one's corners
            flat_at, _ = _map_at(render_board_points(sim_camera, T, None), uv)
            assert np.abs(flat_at - layout.inner_corner_points(ids)[:, :2]).max() > 0.2
    assert n > 3000 and worst < 0.005, worst


def test_scene_and_sensor_bands_equal_whole_image_operations(layout, sim_camera):
    """render_view = sensor_image(render_scene): blur and vignetting done band by band equal
    them done on the whole image bit for bit, and the sensor's bands are exactly gain, noise
    from each band's seed, round half to even and saturate."""
    from armcal.drivers.sim import render

    T = look_at([570.0, 370.0, -300.0], [560.0, 380.0, 0.0])
    raw = render.render_scene(layout, sim_camera, T)
    scene = render.render_scene(layout, sim_camera, T, blur_px=1.3, vignetting=0.2)
    whole = cv2.GaussianBlur(raw, (0, 0), 1.3, sigmaY=1.3, borderType=cv2.BORDER_REPLICATE)
    assert np.array_equal(scene, whole * render._vignette(render._camera_tables(sim_camera).r2, 0.2))
    frame = render.sensor_image(scene, noise_sigma=2.5, exposure=1.3, rng=np.random.default_rng(4))
    seeds = np.random.default_rng(4).integers(0, 2 ** 31 - 1, size=len(render._band_rows(1080)))
    for (r0, r1), seed in zip(render._band_rows(1080), seeds, strict=True):
        cv2.setRNGSeed(int(seed))
        noise = np.empty((r1 - r0, 1920), np.float32)
        cv2.randn(noise, 0.0, 2.5)
        expect = np.clip(np.rint(scene[r0:r1] * np.float32(1.3) + noise), 0, 255).astype(np.uint8)
        assert np.array_equal(frame[r0:r1], expect)
    assert np.array_equal(render.render_view(layout, sim_camera, T, blur_px=1.3, vignetting=0.2, noise_sigma=2.5,
                                             exposure=1.3, rng=np.random.default_rng(4)), frame)


def test_square_corner_pixels_get_their_exact_area(layout, sim_camera):
    """A pixel that holds one square corner is the corner's four quadrants' exact areas over
    its footprint: against 64 x 64 samples placed bilinearly in the pixel (the footprint the
    renderer models; their own resolution is about a grey level), within 2 grey levels, 0.15
    on average (the 4 x 4 sampler it replaces erred by 10 on average, up to 38, and a pixel
    whose corners fell in two diagonal squares of one colour was missed altogether). Also the
    clipping area itself against a brute-force grid."""
    from armcal.drivers.sim import render

    rng = np.random.default_rng(3)
    a, b = np.meshgrid((np.arange(400) + 0.5) / 400, (np.arange(400) + 0.5) / 400)
    for _ in range(40):
        lines = [tuple(np.array([v]) for v in (rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-2, 2)))
                 for _ in range(2)]
        below = [L[0][0] + (a - 0.5) * L[1][0] + (b - 0.5) * L[2][0] < 0 for L in lines]
        assert render._footprint_fraction_below(lines)[0] == pytest.approx(np.mean(below[0] & below[1]), abs=3e-3)
    T = tilted_pose(layout, distance=280.0, tilt_deg=30.0, roll_deg=20.0)
    XY = render.render_board_points(sim_camera, T).astype(np.float64)
    img = render.render_scene(layout, sim_camera, T)
    ids, uv = visible_corners(layout, sim_camera, T, border_px=3)
    g = np.floor(uv + 0.5).astype(int)                     # the pixel each corner lies in
    v, u = g[:, 1], g[:, 0]
    k = 64
    A, B = np.meshgrid((np.arange(k) + 0.5) / k, (np.arange(k) + 0.5) / k)
    A, B = A.ravel()[None, :, None], B.ravel()[None, :, None]
    p00, p01, p10, p11 = (XY[v + dv, u + du][:, None, :] for dv, du in ((0, 0), (0, 1), (1, 0), (1, 1)))
    S = p00 + A * (p01 - p00) + B * (p10 - p00) + A * B * (p11 - p10 - p01 + p00)
    truth = render._LEVELS[layout.pattern.classes(S[..., 0], S[..., 1], True)].mean(axis=1)
    err = np.abs(img[v, u] - truth)
    assert len(ids) > 500 and err.max() < 2.0 and err.mean() < 0.15, (err.max(), err.mean())
    assert np.ptp(truth) > 100                              # the pixels are mixed, not uniform


def test_layout_tables_follow_the_layout_not_the_object(layout):
    """The renderer's per-layout tables are shared by equal layouts and never reused for a
    layout whose marks differ (same shape, other bits): each renders its own print."""
    import copy
    import dataclasses

    from armcal.drivers.sim import render

    same = copy.deepcopy(layout)
    other = dataclasses.replace(layout, bits=1 - layout.bits)
    assert render._layout_tables(same) is render._layout_tables(layout)
    assert render._layout_tables(other) is not render._layout_tables(layout)
    cam = small_camera()
    T = tilted_pose(layout, tilt_deg=0.0, roll_deg=0.0)
    a = render.render_scene(layout, cam, T, blur_px=0.0)
    b = render.render_scene(other, cam, T, blur_px=0.0)
    assert np.array_equal(a, render.render_scene(same, cam, T, blur_px=0.0))
    assert not np.array_equal(a, b)
    # the marks moved, the squares did not: the two differ only near mark positions
    assert 0.001 < np.mean(a != b) < 0.5


@pytest.mark.parametrize("distance", [200.0, 300.0, 500.0])
def test_mark_outline_pixels_get_their_tangent_coverage(layout, sim_camera, distance):
    """Pixels on a half-disc's outline get the coverage of the outline's tangent (the
    diameter exactly): against 64 x 64 samples placed bilinearly in each pixel, within 4 grey
    levels and 1 on average (measured: 2.5 and 0.35, mostly the reference's own steps), where
    the 2 x 2 samples they replace erred by 14 on average; at near, middle and far views."""
    from armcal.drivers.sim import render

    T = tilted_pose(layout, distance=distance, tilt_deg=20.0, roll_deg=15.0)
    XY = render.render_board_points(sim_camera, T)
    codes = render._classes(layout, XY[..., 0], XY[..., 1], True, XY, raw=True)
    k00, k01, k10, k11 = codes[:-1, :-1], codes[:-1, 1:], codes[1:, :-1], codes[1:, 1:]
    flat = np.flatnonzero((k00 != k01) | (k00 != k10) | (k00 != k11))
    cols = XY.shape[1]
    iy, ix = np.divmod(flat, cols - 1)
    P = XY.reshape(-1, 2)
    base = iy * cols + ix
    corners = [P[base + o] for o in (0, 1, cols, cols + 1)]
    x, y = [c[:, 0] for c in corners], [c[:, 1] for c in corners]
    on_mark, level = render._mark_outline_pixels(layout, x, y)
    picked = np.flatnonzero(on_mark)
    assert picked.size > 1000                                   # the marks' outlines are there
    rng = np.random.default_rng(0)
    pick = rng.choice(picked.size, size=min(1000, picked.size), replace=False)
    sub = ([v[picked[pick]] for v in x], [v[picked[pick]] for v in y])
    reference = render._area_samples(layout, sub, 64, True)
    coarse = render._area_samples(layout, sub, 2, True)
    tangent = level[pick]
    err, err_coarse = np.abs(tangent - reference), np.abs(coarse - reference)
    assert err.max() < 4.0 and err.mean() < 1.0
    assert err.mean() < 0.1 * err_coarse.mean()
