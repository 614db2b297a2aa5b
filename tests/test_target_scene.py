"""The routine's standard targets: the GridBoard seam (calibration/vision/grid_board.py) and the
simulated camera's renderer of their print (drivers/sim/target_scene.py)."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import detect_board
from armcal.calibration.vision.grid_board import GridBoard, detect_grid, routine_board
from armcal.calibration.vision.print_shape import PrintShape
from armcal.calibration.vision.target_files import target_png
from armcal.calibration.vision.targets import target_from_dict
from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.cell_config import load_yaml
from armcal.cell_config.errors import ConfigError
from armcal.drivers.sim.render import look_at, render_view, sensor_image, visible_corners
from armcal.drivers.sim.target_scene import BLACK, OFF_PAGE, WHITE, render_target_scene, target_print

BOARDS = CELL_CONFIG_ROOT / "boards"


def _board(name: str) -> GridBoard:
    data = load_yaml(BOARDS / name)
    return GridBoard.of(target_from_dict(data, name))


@pytest.fixture(scope="module")
def camera() -> CameraModel:
    """The shipped 1080p 120-degree model (k1 -0.035: a strongly distorted lens)."""
    return CameraModel.from_dict(load_yaml(CELL_CONFIG_ROOT / "cameras" / "sim-1080p-120.yaml"), "camera")


@pytest.mark.parametrize("name", ["charuco-5x7.yaml", "chessboard-9x6.yaml", "charuco-57x35-s20.yaml"])
def test_grid_board_ids_and_points_are_the_targets_own(name):
    board = _board(name)
    assert isinstance(board, GridBoard)
    target = board.target
    ids = target.all_ids()
    assert board.n_inner_corners == len(ids)
    i, j = board.inner_corner_ij(ids)
    assert np.array_equal(board.inner_corner_id(i, j), ids)
    # corner (i, j) is board point (j s, i s): the coded board's convention, the target's point
    assert np.allclose(board.inner_corner_points(ids), target.object_points(ids))
    assert np.allclose(np.c_[j * board.square_mm, i * board.square_mm], target.object_points(ids)[:, :2])
    assert board.size_mm == pytest.approx(target.size_mm)


def test_the_coded_board_stays_the_coded_board():
    data = load_yaml(BOARDS / "default.yaml")
    assert routine_board(data, "default.yaml") == board_from_dict(data, "default.yaml")


def test_a_circle_grid_is_refused_for_the_routine_in_one_line_naming_the_file_and_type():
    name = "circles-4x11.yaml"
    with pytest.raises(ConfigError) as err:
        routine_board(load_yaml(BOARDS / name), str(BOARDS / name))
    msg = str(err.value)
    assert name in msg and "type" in msg and "circles" in msg and "no squares grid" in msg and "\n" not in msg
    assert isinstance(routine_board(load_yaml(BOARDS / "charuco-5x7.yaml"), "c.yaml"), GridBoard)


@pytest.mark.parametrize("name", ["chessboard-9x6.yaml", "chessboard-14x9-s20.yaml"])
def test_a_chessboard_is_a_routine_board_whose_whole_outline_must_stay_in_view(name):
    board = routine_board(load_yaml(BOARDS / name), str(BOARDS / name))
    assert isinstance(board, GridBoard) and board.kind == "chessboard"
    w, h = board.size_mm
    m = 0.5 * board.square_mm
    outline = board.view_outline_mm
    assert outline.shape == (4, 3) and np.allclose(outline[:, 2], 0.0)
    assert np.allclose(outline[:, :2].min(0), [-m, -m]) and np.allclose(outline[:, :2].max(0), [w + m, h + m])
    # every inner corner lies inside the outline: whole outline in view = every corner in view
    pts = board.inner_corner_points()
    assert np.all(pts[:, :2] > outline[:, :2].min(0)) and np.all(pts[:, :2] < outline[:, :2].max(0))


def test_boards_a_partial_view_detects_need_no_outline_in_view():
    assert routine_board(load_yaml(BOARDS / "default.yaml"), "default.yaml").view_outline_mm is None
    assert routine_board(load_yaml(BOARDS / "charuco-57x35-s20.yaml"), "c.yaml").view_outline_mm is None


def test_a_chessboard_that_looks_the_same_turned_by_180_degrees_is_refused_for_the_routine():
    data = {**load_yaml(BOARDS / "chessboard-9x6.yaml"), "cols": 8}
    with pytest.raises(ConfigError) as err:
        routine_board(data, "even.yaml")
    msg = str(err.value)
    assert msg.startswith("even.yaml: cols + rows: 8 + 6 is even") and "180" in msg and "\n" not in msg


@pytest.mark.parametrize("name", ["charuco-5x7.yaml", "chessboard-9x6.yaml"])
def test_the_drawn_print_is_the_print_armcal_board_generate_writes(name):
    """Every print pixel of board.png (OpenCV's own ChArUco image, armcal's chessboard) whose
    3 x 3 neighbourhood is one colour has that colour in the renderer's print."""
    board = _board(name)
    png, origin, ppm = target_png(board.target)
    v, u = np.mgrid[0:png.shape[0], 0:png.shape[1]]
    X = (u + 0.5 - origin[0]) / ppm
    Y = (v + 0.5 - origin[1]) / ppm
    cls = target_print(board).classes(X, Y)
    black = png < 128
    pad = np.pad(black, 1, mode="edge")
    uniform = np.ones_like(black)
    for dv in range(3):
        for du in range(3):
            uniform &= pad[dv:dv + black.shape[0], du:du + black.shape[1]] == black
    w, h = board.size_mm
    pattern = uniform & (X > 0.2) & (X < w - 0.2) & (Y > 0.2) & (Y < h - 0.2)
    assert pattern.sum() > 0.8 * ((w * ppm) * (h * ppm))
    assert np.array_equal(cls[pattern] == BLACK, black[pattern])
    # the margin is white, and beyond the page is off it
    assert np.all(cls[(X < -1) & (X > -board.target.margin_mm + 1)] == WHITE)
    assert target_print(board).classes(np.array([-board.target.margin_mm - 1.0]), np.array([1.0]))[0] == OFF_PAGE


def _views(board):
    w, h = board.size_mm
    return [look_at((0.5 * w, 0.5 * h, -300.0), (0.5 * w, 0.5 * h, 0.0)),
            look_at((0.5 * w + 60, 0.5 * h - 40, -250.0), (0.5 * w - 30, 0.5 * h + 20, 0.0)),
            look_at((0.5 * w - 150, 0.5 * h, -350.0), (0.5 * w, 0.5 * h + 30, 0.0), up=(0.3, -1.0, 0.0))]


@pytest.mark.parametrize("name", ["chessboard-9x6.yaml", "charuco-5x7.yaml"])
def test_corners_land_on_the_exact_projection_of_the_bent_print_through_the_distorted_lens(camera, name):
    """Noise-free frames of a scaled, bowed, twisted print through the distorted model: the
    detected corners are unbiased to 0.005 px against the true corners' projection (the print's
    3-D corners through the same model), RMS within 0.03 px (detector included)."""
    board = _board(name)
    shape = PrintShape(board.size_mm, scale_x=0.0025, scale_y=-0.0015, bow_x_mm=0.3, bow_y_mm=-0.2, twist_mm=0.25)
    errors = []
    for T in _views(board):
        scene = render_target_scene(board, camera, T, blur_px=0.6, vignetting=0.15, print_shape=shape)
        det = detect_grid(sensor_image(scene), board)
        ids, uv = visible_corners(board, camera, T, print_shape=shape)
        assert det.ok and len(det.ids) == len(ids) == board.n_inner_corners
        found = board.inner_corner_id(det.ids[:, 0], det.ids[:, 1])
        truth = dict(zip(ids.tolist(), uv, strict=True))
        e = det.pixels - np.array([truth[int(k)] for k in found])
        assert np.abs(e.mean(axis=0)).max() < 0.005
        errors.append(e)
    e = np.concatenate(errors)
    assert np.sqrt((e ** 2).sum(axis=1).mean()) < 0.03
    # the print's shape matters: against the flat print's corners the same frames are off by more
    T = _views(board)[2]
    scene = render_target_scene(board, camera, T, blur_px=0.6, print_shape=shape)
    det = detect_grid(sensor_image(scene), board)
    ids, uv_flat = visible_corners(board, camera, T)
    found = board.inner_corner_id(det.ids[:, 0], det.ids[:, 1])
    flat = dict(zip(ids.tolist(), uv_flat, strict=True))
    assert np.abs(det.pixels - np.array([flat[int(k)] for k in found])).max() > 0.3


def test_a_partial_view_of_the_large_charuco_board_detects_with_its_ids(camera):
    board = _board("charuco-57x35-s20.yaml")
    w, h = board.size_mm
    T = look_at((200.0, 150.0, -300.0), (210.0, 160.0, 0.0))
    det = detect_grid(sensor_image(render_target_scene(board, camera, T, blur_px=0.6), noise_sigma=2.0,
                                   rng=np.random.default_rng(3)), board)
    ids, uv = visible_corners(board, camera, T, border_px=5.0)
    assert det.ok and 0.8 * len(ids) < len(det.ids) < board.n_inner_corners / 2
    found = board.inner_corner_id(det.ids[:, 0], det.ids[:, 1])
    truth = dict(zip(ids.tolist(), uv, strict=True))
    e = np.array([det.pixels[n] - truth[int(k)] for n, k in enumerate(found) if int(k) in truth])
    assert len(e) > 0.9 * len(found) and np.median(np.hypot(e[:, 0], e[:, 1])) < 0.1


def test_detect_grid_on_the_coded_board_is_detect_board(camera):
    layout = board_from_dict(load_yaml(BOARDS / "default.yaml"), "default.yaml")
    w, h = layout.size_mm
    img = render_view(layout, camera, look_at((0.5 * w, 0.5 * h, -300.0), (0.5 * w, 0.5 * h, 0.0)), blur_px=0.6)
    a, b = detect_grid(img, layout), detect_board(img, layout)
    assert a.ok and np.array_equal(a.ids, b.ids) and np.array_equal(a.pixels, b.pixels)
