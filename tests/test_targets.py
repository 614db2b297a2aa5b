"""The target interface (calibration/vision/targets.py): every type printed by `armcal board
generate`, viewed through a known pose, written and read as a real PNG, detected to its true
corners; partial ChArUco views, legacy vs current ChArUco, orientation, spec errors, files."""

from __future__ import annotations

import hashlib
import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import yaml

from armcal.calibration.vision.board import BoardSpec, build_layout
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import detect_board
from armcal.calibration.vision.target_files import target_print_items
from armcal.calibration.vision.targets import (
    CharucoTarget,
    ChessboardTarget,
    CirclesTarget,
    CodedTarget,
    TargetDetection,
    target_from_dict,
)
from armcal.cell_config import load_yaml
from armcal.cell_config.errors import ConfigError, VisionError
from armcal.drivers.sim.render import look_at, render_view
from armcal.drivers.sim.target_render import project_points, render_print_view
from armcal.tools.board import main as board_main
from armcal.tools.measure import load_board, load_target

K = np.array([[1400.0, 0.0, 959.5], [0.0, 1400.0, 539.5], [0.0, 0.0, 1.0]])      # 1920 x 1080 pinhole
SIZE = (1920, 1080)
TOL_PX = 0.1            # every detected point within this of its true projection
SPECS = {
    "chessboard": {"type": "chessboard", "name": "t", "cols": 9, "rows": 6, "square_mm": 25, "px_per_mm": 12},
    "charuco": {"type": "charuco", "name": "t", "squares_x": 5, "squares_y": 7, "square_mm": 35, "marker_mm": 26,
                "dictionary": "DICT_5X5_100", "legacy_pattern": False, "px_per_mm": 12},
    "charuco-legacy": {"type": "charuco", "squares_x": 6, "squares_y": 8, "square_mm": 30, "marker_mm": 22,
                       "dictionary": "DICT_4X4_50", "legacy_pattern": True, "px_per_mm": 12},
    "circles": {"type": "circles", "name": "t", "cols": 4, "rows": 11, "spacing_mm": 20, "diameter_mm": 10,
                "px_per_mm": 12},
    # robot_cal_tools' "modified circle grid": square, the disc at (0, 0) larger
    "circles-origin": {"type": "circles", "name": "o", "cols": 6, "rows": 6, "spacing_mm": 20, "diameter_mm": 8,
                       "origin_diameter_mm": 18, "px_per_mm": 12},
}
# the coded board of test_cli_board.py and the hashes of its four files before the target
# interface existed (PNG: the decoded pixels; layout.yaml: below its header line)
CODED_SPEC = {"name": "test", "square_mm": 15, "rows": 12, "cols": 20, "window": [3, 6],
              "polynomial": [6, 1, 0], "margin_mm": 20, "px_per_mm": 2}
CODED_SHA256 = {"png": "7c3bee6286c4684e8c39fd3757710495484b687d3d06627916b59fb0fe98f496",
                "svg": "5fdb70a1bb28191c7cefc0c703e603cb471ee932b6421a2963e14cb31e23bf25",
                "pdf": "d32b3ffaf854520a407f0e050236cc9a6db4b9589d4fb5a5dce30a625088d7d4",
                "layout": "7b6f1fbc33e86d06d1e7e6393dcf129bb5be583c42899844346d5ff55b9c0e8b"}


@pytest.fixture(scope="module")
def printed(tmp_path_factory):
    """{name: (target, board.png, layout mapping, folder)} from `armcal board generate`."""
    root = tmp_path_factory.mktemp("targets")
    out = {}
    for name, spec in SPECS.items():
        (root / f"{name}.yaml").write_text(yaml.safe_dump(spec))
        folder = root / name
        assert board_main(["generate", "--spec", str(root / f"{name}.yaml"), "--out", str(folder)]) == 0
        layout = load_yaml(folder / "layout.yaml")
        png = cv2.imread(str(folder / "board.png"), cv2.IMREAD_GRAYSCALE)
        out[name] = (target_from_dict(layout, "layout.yaml"), png, layout, folder)
    return out


def _pose(target, offset_mm, roll_deg=0.0):
    """T_target_cam looking at the target's centre from centre + offset, rolled about the view."""
    c = np.array([0.5 * target.size_mm[0], 0.5 * target.size_mm[1], 0.0])
    T = look_at(c + np.asarray(offset_mm, float), c)
    a = np.radians(roll_deg)
    T[:3, :3] = T[:3, :3] @ np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return T


def _view(printed_entry, T, tmp_path, seed, blur=0.6, noise=2.0):
    """Render the print, write it as a PNG and read it back through OpenCV."""
    _, png, layout, _ = printed_entry
    img = render_print_view(png, layout["px_per_mm"], layout["origin_px"], K, T, SIZE, blur_px=blur,
                            noise_sigma=noise, rng=np.random.default_rng(seed))
    path = tmp_path / f"view{seed}.png"
    assert cv2.imwrite(str(path), img)
    back = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(back, img)
    return back


def _errors(target, det: TargetDetection, T) -> np.ndarray:
    return np.linalg.norm(det.pixels - project_points(K, T, target.object_points(det.ids)), axis=1)


@pytest.mark.parametrize("name, offset, roll", [
    ("chessboard", (40, -30, -380), 0), ("chessboard", (-120, 50, -300), 200),
    ("charuco", (40, -30, -420), 15), ("charuco", (120, 80, -330), 190),
    ("circles", (30, -20, -420), 5), ("circles", (150, 40, -300), -30),
])
def test_every_point_is_found_at_its_true_projection(printed, tmp_path, name, offset, roll):
    target = printed[name][0]
    T = _pose(target, offset, roll)
    det = target.detect(_view(printed[name], T, tmp_path, seed=len(name) + abs(roll)))
    assert det.ok, det.reason
    assert det.ids.dtype.kind == "i" and det.pixels.shape == (target.n_points, 2) and det.pixels.dtype == np.float64
    assert np.array_equal(det.ids, target.all_ids())
    err = _errors(target, det, T)
    assert err.max() < TOL_PX and np.sqrt(np.mean(err ** 2)) < 0.04, (err.max(), np.sqrt(np.mean(err ** 2)))
    assert det.step_px is not None and det.step_px.min() > 20


@pytest.mark.parametrize("path", ["saddle", "opencv", "opencv reversed"])
def test_chessboard_ids_do_not_depend_on_the_path_or_opencvs_order(printed, tmp_path, monkeypatch, path):
    """armcal's saddle grid (first choice), cv2.findChessboardCorners when the saddle grid
    fails, and the same returning its corners in the reverse order (as
    findChessboardCornersSB does for this board): the same ids."""
    from armcal.calibration.vision import targets

    target = printed["chessboard"][0]
    T = _pose(target, (60, 20, -350), 100)
    img = _view(printed["chessboard"], T, tmp_path, seed=7)
    real = cv2.findChessboardCorners

    def reversed_order(*args, **kwargs):
        found, corners = real(*args, **kwargs)
        return found, corners[::-1].copy()

    if path != "saddle":
        monkeypatch.setattr(targets, "_chessboard_saddle", lambda *a: None)
    if path == "opencv reversed":
        monkeypatch.setattr(cv2, "findChessboardCorners", reversed_order)
    det = target.detect(img)
    assert det.ok and det.diagnostics["orientation"] == "colour"
    assert det.diagnostics["path"] == ("armcal saddle grid" if path == "saddle" else "findChessboardCorners at 1/2")
    assert np.array_equal(det.ids, target.all_ids()) and _errors(target, det, T).max() < TOL_PX


def test_a_partial_charuco_view_detects_with_the_right_ids(printed, tmp_path):
    target = printed["charuco"][0]
    w, h = target.size_mm
    # square on from 340 mm, the image's left edge on the board's middle: the left half is out of view
    z = 340.0
    c = np.array([0.5 * w + 0.5 * SIZE[0] * z / K[0, 0], 0.5 * h, 0.0])
    T = look_at(c + np.array([0.0, 0.0, -z]), c)
    true_uv = project_points(K, T, target.object_points())
    square_px = target.square_mm * K[0, 0] / z
    in_image = ((true_uv >= 0) & (true_uv < np.array(SIZE))).all(1)
    # a corner needs its two markers in view (OpenCV), so those a square inside the image must be found
    well_inside = ((true_uv >= square_px) & (true_uv < np.array(SIZE) - square_px)).all(1)
    assert 0.3 < in_image.mean() < 0.7 and well_inside.sum() >= 6
    det = target.detect(_view(printed["charuco"], T, tmp_path, seed=3))
    assert det.ok, det.reason
    assert set(np.flatnonzero(well_inside)) <= set(det.ids) <= set(np.flatnonzero(in_image))
    assert _errors(target, det, T).max() < TOL_PX


def test_legacy_and_current_charuco_layouts_are_not_confused(printed, tmp_path):
    legacy = printed["charuco-legacy"][0]
    assert isinstance(legacy, CharucoTarget) and legacy.legacy_pattern and legacy.squares_y % 2 == 0
    current = CharucoTarget(**{**_fields(legacy), "legacy_pattern": False})
    T = _pose(legacy, (30, -20, -450), 10)
    img = _view(printed["charuco-legacy"], T, tmp_path, seed=11)
    det = legacy.detect(img)
    assert det.ok and len(det.ids) == legacy.n_points and _errors(legacy, det, T).max() < TOL_PX
    wrong = current.detect(img)
    assert not wrong.ok and "no ChArUco board found" in wrong.reason
    # and the other way round: the current layout's print is not read by the legacy target
    cur_png, cur_origin, cur_ppm = _print_of(current)
    img2 = render_print_view(cur_png, cur_ppm, cur_origin, K, T, SIZE, blur_px=0.6, noise_sigma=2.0,
                             rng=np.random.default_rng(12))
    assert current.detect(img2).ok and not legacy.detect(img2).ok


def _fields(t):
    import dataclasses

    return {f.name: getattr(t, f.name) for f in dataclasses.fields(t)}


def _print_of(target):
    from armcal.calibration.vision.target_files import target_png

    return target_png(target)


def test_orientation_chessboard_by_colour_circles_canonical(printed, tmp_path):
    chess = printed["chessboard"][0]
    assert isinstance(chess, ChessboardTarget) and chess.colour_oriented
    T = _pose(chess, (20, 10, -400), 180)                                # upside down
    det = chess.detect(_view(printed["chessboard"], T, tmp_path, seed=21))
    assert det.ok and det.diagnostics["orientation"] == "colour" and _errors(chess, det, T).max() < TOL_PX
    # the circle grid looks the same turned by 180 deg: upside down, the ids are turned too
    # (id k is seen where id n-1-k is), documented in targets.py and docs/board.md
    circles = printed["circles"][0]
    T = _pose(circles, (20, 10, -420), 180)
    det = circles.detect(_view(printed["circles"], T, tmp_path, seed=22))
    assert det.ok and det.diagnostics["orientation"].startswith("canonical")
    turned = project_points(K, T, circles.object_points(circles.n_points - 1 - det.ids))
    assert np.abs(det.pixels - turned).max() < TOL_PX


@pytest.mark.parametrize("offset, roll", [((30, -20, -380), 0), ((140, 60, -300), 90), ((-60, 130, -320), 180),
                                          ((-120, -90, -330), -90), ((20, 40, -360), 135)])
def test_a_square_circle_grid_is_oriented_by_its_origin_disc_at_any_roll(printed, tmp_path, offset, roll):
    target = printed["circles-origin"][0]
    assert target.cols == target.rows and target.origin_diameter_mm == 18
    T = _pose(target, offset, roll)
    det = target.detect(_view(printed["circles-origin"], T, tmp_path, seed=40 + abs(roll)))
    assert det.ok, det.reason
    assert det.diagnostics["orientation"].startswith("origin disc")
    assert np.array_equal(det.ids, target.all_ids())
    err = _errors(target, det, T)                     # the origin disc too: its own radius unbiases it
    assert err.max() < TOL_PX and np.sqrt(np.mean(err ** 2)) < 0.04, (err.max(), np.sqrt(np.mean(err ** 2)))


def test_a_non_square_grid_with_an_origin_disc_keeps_its_ids_upside_down(printed, tmp_path):
    # the plain 4 x 11 grid turned by 180 deg reads its ids turned (canonical order); with the
    # origin disc it reads them where they are
    plain = printed["circles"][0]
    target = CirclesTarget(**{**_fields(plain), "origin_diameter_mm": 18.0})
    png, origin_px, ppm = _print_of(target)
    T = _pose(target, (20, 10, -420), 180)
    img = render_print_view(png, ppm, origin_px, K, T, SIZE, blur_px=0.6, noise_sigma=2.0,
                            rng=np.random.default_rng(61))
    det = target.detect(img)
    assert det.ok and det.diagnostics["orientation"].startswith("origin disc"), det.reason
    assert np.array_equal(det.ids, target.all_ids()) and _errors(target, det, T).max() < TOL_PX


def _turned_about_centre(target, T, deg):
    """The pose of the same camera when the print is turned by ``deg`` about its own centre
    (in its plane): T_target_cam of the turned print, and the map (P,) id -> the id whose
    place id takes."""
    c = np.array([0.5 * target.size_mm[0], 0.5 * target.size_mm[1], 0.0])
    a = np.radians(deg)
    M = np.eye(4)
    M[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    M[:3, 3] = c - M[:3, :3] @ c                      # T_old_new: turned about c
    obj = target.object_points()
    moved = obj @ M[:3, :3].T + M[:3, 3]
    took = np.linalg.norm(moved[:, None, :] - obj[None], axis=2).argmin(1)
    assert np.allclose(obj[took], moved, atol=1e-9)  # a square grid lands on itself
    return np.linalg.inv(M) @ T, took


def test_the_ids_turn_with_the_print_and_its_origin_disc(printed, tmp_path):
    target = printed["circles-origin"][0]
    T = _pose(target, (40, -30, -360), 10)
    before = target.detect(_view(printed["circles-origin"], T, tmp_path, seed=50))
    T_turned, took = _turned_about_centre(target, T, 90)
    after = target.detect(_view(printed["circles-origin"], T_turned, tmp_path, seed=51))
    assert before.ok and after.ok, (before.reason, after.reason)
    assert not np.array_equal(took, target.all_ids())
    # disc k of the turned print is seen where disc took[k] was: the ids moved with the print
    assert np.abs(after.pixels - before.pixels[took]).max() < 2 * TOL_PX
    assert _errors(target, after, T_turned).max() < TOL_PX
    # a corner disc at (0, 0) of the unturned view is no longer id 0: id 0 went with the large disc
    assert np.linalg.norm(after.pixels[0] - before.pixels[0]) > 100


def test_a_square_grid_without_a_clearly_largest_corner_disc_is_refused(printed, tmp_path):
    # the origin print read as if its origin disc were printed at the others' size: a grid of
    # equal discs (the plain 4 x 11 print turned into a square spec is refused by the spec)
    equal = CirclesTarget(**{**_fields(printed["circles-origin"][0]), "origin_diameter_mm": 8.0})
    png, origin_px, ppm = _print_of(equal)
    T = _pose(equal, (30, -20, -380), 0)
    img = render_print_view(png, ppm, origin_px, K, T, SIZE, blur_px=0.6, noise_sigma=2.0,
                            rng=np.random.default_rng(60))
    det = equal.detect(img)
    assert not det.ok and det.reason.startswith("no corner disc clearly the largest") and "\n" not in det.reason


def test_the_coded_target_wraps_the_coded_detector(tmp_path):
    spec = BoardSpec.from_dict(CODED_SPEC, "coded.yaml")
    target = target_from_dict(CODED_SPEC, "coded.yaml")
    assert isinstance(target, CodedTarget) and target.kind == "coded" and target.partial_views
    assert target.size_mm == (300.0, 180.0) and target.n_points == 11 * 19
    cam = CameraModel((1280, 720), np.array([[700.0, 0, 639.5], [0, 700.0, 359.5], [0, 0, 1]]), np.zeros(5))
    T = look_at([150.0, 90.0, -260.0], [150.0, 90.0, 0.0])
    img = render_view(build_layout(spec), cam, T, blur_px=0.5, noise_sigma=1.0, rng=np.random.default_rng(0))
    det = target.detect(img)
    ref = detect_board(img, target.layout)
    assert det.ok and ref.ok
    assert np.array_equal(det.ids, target.layout.inner_corner_id(ref.ids[:, 0], ref.ids[:, 1]))
    assert np.array_equal(det.pixels, ref.pixels)
    uv = cam.project(T, target.object_points(det.ids))
    assert np.abs(det.pixels - uv).max() < TOL_PX


def test_object_points_ids_and_sizes():
    chess, charuco, circles = (target_from_dict(SPECS[k], "s.yaml") for k in ("chessboard", "charuco", "circles"))
    assert chess.object_points([0, 1, 9]).tolist() == [[25, 25, 0], [50, 25, 0], [25, 50, 0]]
    assert chess.size_mm == (250.0, 175.0) and not chess.partial_views
    board_pts = np.asarray(charuco.opencv_board().getChessboardCorners(), float)
    assert np.array_equal(charuco.object_points(), board_pts)             # OpenCV's own frame and ids
    assert charuco.size_mm == (175.0, 245.0) and charuco.partial_views and charuco.n_points == 24
    assert circles.object_points([0, 5]).tolist() == [[0, 0, 0], [20, 20, 0]]
    assert circles.size_mm == (60.0, 200.0) and not circles.partial_views
    for t in (chess, charuco, circles):
        assert t.object_points().shape == (t.n_points, 3) and np.array_equal(t.all_ids(), np.arange(t.n_points))
        with pytest.raises(VisionError, match="out of range"):
            t.object_points([t.n_points])


def test_specs_round_trip_and_shipped_examples_load(printed):
    for name, spec in SPECS.items():
        t = target_from_dict(spec, f"{name}.yaml")
        assert target_from_dict(t.to_dict(), "again") == t
        assert printed[name][0] == t                                      # layout.yaml reads back to it
    coded = target_from_dict(CODED_SPEC, "c.yaml")
    assert target_from_dict(coded.to_dict(), "again").to_dict() == coded.to_dict()
    layout_dict = coded.layout.to_dict()
    assert target_from_dict(layout_dict, "layout.yaml").layout == coded.layout
    assert target_from_dict({**CODED_SPEC, "type": "coded"}, "c.yaml").to_dict() == coded.to_dict()
    kinds = {load_target(f"boards/{n}.yaml").kind for n in ("default", "chessboard-9x6", "charuco-5x7", "circles-4x11")}
    assert kinds == {"coded", "chessboard", "charuco", "circles"}


DROP = object()


@pytest.mark.parametrize("base, change, message", [
    ("chessboard", {"type": "chessbord"}, r"type: expected one of coded, chessboard, charuco, circles"),
    ("chessboard", {"cols": 2}, r"cols: too few inner corners"),
    ("chessboard", {"rows": 9}, r"rows: cols = rows = 9: a square grid"),
    ("chessboard", {"square_mm": 0}, r"square_mm: expected a number >= 0.1"),
    ("chessboard", {"colour": "red"}, r"colour: unknown key"),
    ("charuco", {"dictionary": "DICT_5X5_99"}, r"dictionary: unknown ArUco dictionary 'DICT_5X5_99'"),
    ("charuco", {"marker_mm": 35}, r"marker_mm: 35 mm must be smaller than square_mm \(35 mm\)"),
    ("charuco", {"squares_x": 20, "squares_y": 12, "dictionary": "DICT_4X4_50"},
     r"dictionary: a 20 x 12 ChArUco board needs 120 markers, DICT_4X4_50 has only 50"),
    ("charuco", {"squares_y": 2}, r"squares_y: too few squares"),
    ("charuco", {"legacy_pattern": "yes"}, r"legacy_pattern: expected true or false"),
    ("charuco", {"marker_mm": DROP}, r"marker_mm: missing"),
    ("circles", {"diameter_mm": 18}, r"diameter_mm: expected 2 to 16 mm"),
    ("circles", {"margin_mm": 5}, r"margin_mm: expected a number >= 12"),
    ("circles", {"rows": 4}, r"rows: cols = rows = 4"),
    ("circles", {"rows": 4, "name": "x"}, r"rows: cols = rows = 4: a square grid of discs .* or a larger origin disc"),
    ("circles-origin", {"origin_diameter_mm": 10}, r"origin_diameter_mm: expected 12 to 20 mm \(1.5 x diameter_mm"),
    ("circles-origin", {"origin_diameter_mm": 21}, r"origin_diameter_mm: expected 12 to 20 mm"),
    ("circles-origin", {"origin_diameter_mm": "big"}, r"origin_diameter_mm: expected a finite number, got .big."),
    ("circles-origin", {"origin_diameter_mm": DROP}, r"rows: cols = rows = 6"),
])
def test_bad_specs_give_one_line_errors_naming_the_key(base, change, message):
    spec = {k: v for k, v in {**SPECS[base], **change}.items() if v is not DROP}
    with pytest.raises(ConfigError, match=rf"^b\.yaml: {message}") as info:
        target_from_dict(spec, "b.yaml")
    assert "\n" not in str(info.value)


def test_bad_specs_through_the_commands(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**SPECS["charuco"], "dictionary": "DICT_9X9_1"}))
    assert board_main(["generate", "--spec", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.yaml: dictionary: unknown ArUco dictionary" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ConfigError, match=r"type: charuco is not the coded board"):
        load_board("boards/charuco-5x7.yaml")                          # a coded-only command's reader
    with pytest.raises(ConfigError, match=r"^t\.yaml: expected a mapping"):
        target_from_dict([1, 2], "t.yaml")


def sharp_chessboard_view(cols: int, rows: int, H: np.ndarray, size: tuple[int, int], dark: float = 85.0,
                          light: float = 220.0, ss: int = 4) -> np.ndarray:
    """(h, w) uint8: a chessboard of (cols + 1) x (rows + 1) unit squares, square (0, 0) dark,
    on white, mapped into the image by ``H`` (3, 3: board units -> px, OpenCV pixel centres);
    each pixel the mean of ss x ss samples over its area: a perfectly sharp print and lens
    (no renderer's blur), the grey levels of the real chessboard sets."""
    w, h = size
    Hi = np.linalg.inv(H).astype(np.float32)
    o = (np.arange(ss, dtype=np.float32) + 0.5) / ss - 0.5
    xs = (np.arange(w, dtype=np.float32)[:, None] + o).ravel()
    out = np.empty((h, w))
    for y0 in range(0, h, 64):
        y1 = min(h, y0 + 64)
        X, Y = np.meshgrid(xs, (np.arange(y0, y1, dtype=np.float32)[:, None] + o).ravel())
        d = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
        u = np.floor((Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / d)
        v = np.floor((Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / d)
        dark_here = (u >= 0) & (u <= cols) & (v >= 0) & (v <= rows) & ((u + v) % 2 == 0)
        out[y0:y1] = np.where(dark_here, dark, light).reshape(y1 - y0, ss, w, ss).mean((1, 3))
    return np.round(out).astype(np.uint8)


def test_a_sharp_chessboard_gives_every_corner_at_its_true_position():
    """Issue 20's real chessboards lost one corner each to a saddle refinement that had not
    settled (tests/test_detect_refine.py has the cause). This sharp view (squares of 27.6 px,
    turned 10 deg, a little perspective) lost two of its 260 corners the same way; now every
    corner comes back, each within a few hundredths of a pixel of its true position."""
    cols, rows, sq, size = 20, 13, 27.57, (1280, 800)
    a = np.radians(10.02)
    H = (np.array([[1, 0, (size[0] - 1) / 2], [0, 1, (size[1] - 1) / 2], [0, 0, 1]])
         @ np.array([[1, 0, 0], [0, 1, 0], [1.42e-4, -6.05e-5, 1]])
         @ np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
         @ np.array([[sq, 0, -(cols + 1) / 2 * sq], [0, sq, -(rows + 1) / 2 * sq], [0, 0, 1]]))
    target = ChessboardTarget(cols, rows, 20.0)
    det = target.detect(sharp_chessboard_view(cols, rows, H, size))
    assert det.ok, det.reason
    assert det.diagnostics["not_refined"] == 0
    assert np.array_equal(det.ids, target.all_ids())
    r, c = np.divmod(det.ids, cols)
    uv = np.column_stack([c + 1, r + 1, np.ones(len(r))]) @ H.T
    err = np.linalg.norm(det.pixels - uv[:, :2] / uv[:, 2:], axis=1)
    assert err.max() < 0.05


def tilted_board_homography(square_px: float, cols: int, rows: int, size: tuple[int, int]) -> np.ndarray:
    """(3, 3) H mapping board units (squares; inner corner (r, c) at (c + 1, r + 1)) to px of
    an image of ``size`` (w, h): the board's centre at the image's, squares of ``square_px``,
    turned 8 deg, a little perspective."""
    a = np.radians(8.0)
    return (np.array([[1, 0, (size[0] - 1) / 2], [0, 1, (size[1] - 1) / 2], [0, 0, 1]])
            @ np.array([[1, 0, 0], [0, 1, 0], [2.0e-4, -1.0e-4, 1]])
            @ np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
            @ np.array([[square_px, 0, -(cols + 1) / 2 * square_px], [0, square_px, -(rows + 1) / 2 * square_px],
                        [0, 0, 1]]))


def glared_chessboard_view(square_px: float, glare: float) -> tuple[np.ndarray, np.ndarray]:
    """(480, 640) uint8 view of a 9 x 6 chessboard (squares of ``square_px``, turned 8 deg, a
    little perspective) under the glare of a glossy print: the specular highlight of the
    toner lifts the DARK squares by up to ``glare`` grey levels in a Gaussian spot right of
    the centre, the matte paper stays at its grey (as on ViSP's real Franka set,
    docs/vision.md, "Glare"); blur 0.7 px. Returns the image and H (board units -> px)."""
    cols, rows, size = 9, 6, (640, 480)
    H = tilted_board_homography(square_px, cols, rows, size)
    dark = sharp_chessboard_view(cols, rows, H, size, dark=255.0, light=0.0) / 255.0    # dark fraction
    v, u = np.mgrid[0:size[1], 0:size[0]]
    spot = glare * np.exp(-((u - 320 - 1.5 * square_px) ** 2 + (v - 240 - 0.5 * square_px) ** 2)
                          / (2 * (1.2 * square_px) ** 2))
    img = dark * (35.0 + spot) + (1 - dark) * 175.0
    return np.round(cv2.GaussianBlur(img, (0, 0), 0.7)).astype(np.uint8), H


@pytest.mark.parametrize("square_px, glare", [(44.0, 80.0), (20.0, 100.0)])
def test_glare_on_the_dark_squares_loses_no_corner(square_px, glare):
    """ViSP's real Franka set lost 64 of its 432 corners (one whole image) to glare that
    lifts the dark squares of a patch: the saddle response grows with the square of the
    contrast, so the corners in the patch answered at a fifth of their neighbours' and the
    strength tests cut them off the grid (37 and 36 of 54 here, or the board left to
    findChessboardCorners). With the strength taken over the local contrast squared the
    saddle grid spans the board: every corner, each within a fifth of a pixel of its true
    position (0.11 and 0.20 px measured; the glare's uneven dark squares bias a saddle a
    little)."""
    img, H = glared_chessboard_view(square_px, glare)
    target = ChessboardTarget(9, 6, 20.0)
    det = target.detect(img)
    assert det.ok, det.reason
    assert det.diagnostics["path"] == "armcal saddle grid"
    assert np.array_equal(det.ids, target.all_ids())
    r, c = np.divmod(det.ids, 9)
    uv = np.column_stack([c + 1, r + 1, np.ones(len(r))]) @ H.T
    err = np.linalg.norm(det.pixels - uv[:, :2] / uv[:, 2:], axis=1)
    assert err.max() < 0.25, err.max()


def one_glared_square_view(scatter_px: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(480, 640) uint8 view of a 9 x 6 chessboard (squares of 44 px, turned 8 deg, a little
    perspective, blur 0.7 px) in which ONE dark square, board square (4, 2), is lifted from 35
    to 95 grey levels: the glare of a glossy print on one square, as beside the corner of ViSP's
    `franka_image-3.png` (docs/vision.md, "A corner whose saddle does not settle"). The print's
    corners scatter by ``scatter_px`` (normal, each axis) about the grid, as a real print and
    lens do (ViSP's corners reproject at 0.18-0.34 px RMS); the squares' edges follow them
    (bilinear between the corners). Returns the image and every corner's true position (54, 2),
    id order."""
    cols, rows, size, square_px, ss = 9, 6, (640, 480), 44.0, 4
    H = tilted_board_homography(square_px, cols, rows, size)
    shift = np.random.default_rng(seed).normal(0.0, scatter_px / square_px, (rows + 2, cols + 2, 2))  # squares
    Hi = np.linalg.inv(H)
    o = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(size[0])[:, None] + o).ravel()
    out = np.empty((size[1], size[0]))
    for y0 in range(0, size[1], 64):
        y1 = min(size[1], y0 + 64)
        X, Y = np.meshgrid(xs, (np.arange(y0, y1)[:, None] + o).ravel())
        d = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
        u, v = (Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / d, (Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / d
        iu, iv = np.clip(np.floor(u), 0, cols).astype(int), np.clip(np.floor(v), 0, rows).astype(int)
        fu, fv = np.clip(u - iu, 0, 1)[..., None], np.clip(v - iv, 0, 1)[..., None]
        at = ((1 - fu) * (1 - fv) * shift[iv, iu] + fu * (1 - fv) * shift[iv, iu + 1]
              + (1 - fu) * fv * shift[iv + 1, iu] + fu * fv * shift[iv + 1, iu + 1])
        pu, pv = np.floor(u - at[..., 0]), np.floor(v - at[..., 1])      # the printed square
        dark = (pu >= 0) & (pu <= cols) & (pv >= 0) & (pv <= rows) & ((pu + pv) % 2 == 0)
        grey = np.where(dark, 35.0, 175.0) + 60.0 * (dark & (pu == 4) & (pv == 2))
        out[y0:y1] = grey.reshape(y1 - y0, ss, size[0], ss).mean((1, 3))
    r, c = np.divmod(np.arange(cols * rows), cols)
    uv = np.column_stack([c + 1 + shift[r + 1, c + 1, 0], r + 1 + shift[r + 1, c + 1, 1], np.ones(len(r))]) @ H.T
    return np.round(cv2.GaussianBlur(out, (0, 0), 0.7)).astype(np.uint8), uv[:, :2] / uv[:, 2:]


GLARED_SQUARE_CORNERS = [12, 13, 21, 22]
"""The ids of board square (4, 2)'s corners: corner (r, c) is at board (c + 1, r + 1)."""


def test_a_corner_beside_one_glared_dark_square_is_kept_at_its_second_estimate():
    """Each corner of the glared square lies between a dark square of 95 and one of 35 grey
    levels. That breaks the point symmetry the saddle refinement tests (0.2 at most), and the
    four were dropped, as the one corner of ViSP's real set was. cv2.cornerSubPix from the grid
    estimate keeps them: each fits its neighbours no worse than the view's own corners do (their
    95th percentile, in a print whose corners scatter by 0.2 px), and each lies within 0.15 px
    of its true position (0.06-0.13 measured)."""
    img, truth = one_glared_square_view(0.2)
    target = ChessboardTarget(9, 6, 20.0)
    det = target.detect(img)
    assert det.ok, det.reason
    assert np.array_equal(det.ids, target.all_ids())
    assert det.diagnostics["not_refined"] == 4
    assert det.diagnostics["second_estimate"] == 4
    err = np.linalg.norm(det.pixels - truth[det.ids], axis=1)
    assert err[GLARED_SQUARE_CORNERS].max() < 0.15, err[GLARED_SQUARE_CORNERS]
    assert err.max() < 0.15


def test_a_second_estimate_worse_than_the_views_own_corners_is_dropped():
    """The same glared square on a print without scatter: the saddle puts every other corner
    within 0.03 px of the grid, while cornerSubPix under the glare lands 0.1-0.2 px off. Such
    a second estimate is worse than its view's corners, and the four are dropped."""
    img, truth = one_glared_square_view(0.0)
    target = ChessboardTarget(9, 6, 20.0)
    det = target.detect(img)
    assert det.ok, det.reason
    assert np.array_equal(det.ids, np.setdiff1d(target.all_ids(), GLARED_SQUARE_CORNERS))
    assert det.diagnostics["not_refined"] == 4
    assert det.diagnostics.get("second_estimate", 0) == 0
    assert np.linalg.norm(det.pixels - truth[det.ids], axis=1).max() < 0.05


def test_the_neighbour_fit_measures_how_far_a_point_lies_off_its_neighbours_grid():
    """On the exact image of a grid under a homography every point's residual is 0; a point
    moved by (0.3, -0.4) px reads 0.5 px (its own fit leaves it out), and its neighbours, whose
    fits include it, less. A point with fewer than 6 fitting neighbours gives NaN."""
    from armcal.calibration.vision.neighbour_fit import neighbour_residuals

    H = np.array([[30.0, 4.0, 100.0], [-3.0, 28.0, 80.0], [2e-3, -1e-3, 1.0]])
    r, c = np.divmod(np.arange(54), 9)
    uv = np.column_stack([c, r, np.ones(54)]) @ H.T
    px = uv[:, :2] / uv[:, 2:]
    every, step = np.ones(54, bool), np.full(54, 30.0)
    assert np.abs(neighbour_residuals(np.column_stack([r, c]), px, np.arange(54), every, step)).max() < 1e-6
    moved = px.copy()
    moved[22] += [0.3, -0.4]
    res = neighbour_residuals(np.column_stack([r, c]), moved, np.arange(54), every, step)
    assert abs(res[22] - 0.5) < 1e-6
    assert np.delete(res, 22).max() < 0.5
    few = np.zeros(54, bool)
    few[[0, 1, 2, 9, 10]] = True
    assert np.isnan(neighbour_residuals(np.column_stack([r, c]), px, np.array([11]), few, step[:1]))[0]


def test_detect_refuses_what_is_not_a_view_of_the_target(printed):
    for target, *_ in printed.values():
        assert target.detect(np.zeros((10, 10, 3), np.uint8)).reason == "image is not a 2-D uint8 gray image"
        det = target.detect(np.full((480, 640), 128, np.uint8))
        assert not det.ok and det.reason and "\n" not in det.reason
        assert det.ids.shape == (0,) and det.pixels.shape == (0, 2)


def test_generate_writes_the_four_files_at_true_scale(printed):
    mm_to_pt = 72 / 25.4
    for target, png, layout, folder in printed.values():
        assert sorted(p.name for p in folder.iterdir()) == ["board.pdf", "board.png", "board.svg", "layout.yaml"]
        items = target_print_items(target)
        pw, ph = layout["page_mm"]
        assert (pw, ph) == pytest.approx(items.page_mm)
        ppm = layout["px_per_mm"]
        assert png.shape == (round(ph * ppm), round(pw * ppm))
        # a few pattern points where the target frame says they are (origin_px, px_per_mm)
        u0, v0 = layout["origin_px"]
        if isinstance(target, ChessboardTarget):
            s = target.square_mm
            for r, c in [(0, 0), (0, 1), (3, 4), (target.rows, target.cols)]:
                colour = 0 if (r + c) % 2 == 0 else 255
                assert png[int(v0 + (r + 0.5) * s * ppm), int(u0 + (c + 0.5) * s * ppm)] == colour
        if isinstance(target, CirclesTarget):
            for x, y in target.object_points([0, 7, target.n_points - 1])[:, :2]:
                assert png[int(v0 + y * ppm), int(u0 + x * ppm)] == 0
                assert png[int(v0 + (y + 0.5 * target.spacing_mm) * ppm), int(u0 + x * ppm)] == 255
        svg = ET.fromstring((folder / "board.svg").read_text())
        assert svg.get("width") == f"{pw:g}mm" and svg.get("height") == f"{ph:g}mm"
        ns = "{http://www.w3.org/2000/svg}"
        n_rects = 1 + len(items.black) + len(items.white) + len(items.ruler)
        assert len(svg.findall(f".//{ns}rect")) == n_rects and len(svg.findall(f".//{ns}circle")) == len(items.discs)
        pdf = (folder / "board.pdf").read_bytes()
        box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", pdf).group(1).split()]
        assert box == pytest.approx([0, 0, pw * mm_to_pt, ph * mm_to_pt], abs=1e-3)
        rects = re.findall(rb"([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+) re", pdf)
        assert np.allclose(np.array(rects, float), items.black + items.white + items.ruler, atol=1e-4)
        assert pdf.count(b" c h") == len(items.discs)


def test_the_origin_disc_is_printed_larger_in_every_file(printed):
    target, png, layout, folder = printed["circles-origin"]
    radii = [r for _, _, r in target_print_items(target).discs]
    assert radii[0] == 9.0 and set(radii[1:]) == {4.0}
    ns = "{http://www.w3.org/2000/svg}"
    svg_r = [float(c.get("r")) for c in ET.fromstring((folder / "board.svg").read_text()).iter(f"{ns}circle")]
    assert svg_r == radii
    pdf = (folder / "board.pdf").read_bytes()
    starts = re.findall(rb"([-\d.]+) [-\d.]+ m [-\d.]+ [-\d.]+ [-\d.]+ [-\d.]+ ([-\d.]+) [-\d.]+ c", pdf)
    assert np.allclose([float(x) - float(cx) for x, cx in starts], radii, atol=1e-4)   # (cx + r) - cx
    ppm, (u0, v0) = layout["px_per_mm"], layout["origin_px"]
    for x, y in target.object_points([0, 1, target.cols])[:, :2]:
        inside = png[int(v0 + (y + 6.5) * ppm), int(u0 + x * ppm)]     # 6.5 mm below the centre
        assert inside == (0 if (x, y) == (0, 0) else 255)


def test_charuco_vector_geometry_is_opencvs_board():
    """The SVG/PDF shapes, rasterised at whole pixels per marker cell, are generateImage's image."""
    t = target_from_dict({**SPECS["charuco-legacy"], "square_mm": 36, "marker_mm": 24, "legacy_pattern": True}, "c")
    for legacy in (True, False):
        t2 = CharucoTarget(**{**_fields(t), "legacy_pattern": legacy})
        ppm = 2.0                                                        # 4 mm cells = 8 px, offsets 6 mm
        items = target_print_items(t2)
        ox, oy = items.origin_mm
        img = np.full((round(t2.size_mm[1] * ppm), round(t2.size_mm[0] * ppm)), 255, np.uint8)
        for colour, rects in ((0, items.black), (255, items.white)):
            for x, y, w, h in rects:
                a, b = round((x - ox) * ppm), round((y - oy) * ppm)
                img[b:b + round(h * ppm), a:a + round(w * ppm)] = colour
        ref = t2.opencv_board().generateImage((img.shape[1], img.shape[0]), marginSize=0, borderBits=1)
        assert np.array_equal(img, ref)


def test_the_coded_files_are_unchanged(tmp_path, monkeypatch):
    """Byte for byte as before the target interface, once the caliper crosses (issue 24, drawn
    and listed only when a board has room; tests/test_scale_references.py) are left out."""
    from armcal.calibration.vision import board_files, scale_marks

    monkeypatch.setattr(board_files, "caliper_marks", lambda layout: {})
    monkeypatch.setattr(scale_marks, "caliper_marks", lambda layout: {})
    monkeypatch.setattr(scale_marks, "marks_to_dict", lambda layout: {})
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(CODED_SPEC))
    assert board_main(["generate", "--spec", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")]) == 0
    o = tmp_path / "o"
    png = cv2.imread(str(o / "board.png"), cv2.IMREAD_UNCHANGED)
    got = {"png": hashlib.sha256(png.tobytes()).hexdigest(),
           "svg": hashlib.sha256((o / "board.svg").read_bytes()).hexdigest(),
           "pdf": hashlib.sha256((o / "board.pdf").read_bytes()).hexdigest(),
           "layout": hashlib.sha256(b"".join((o / "layout.yaml").read_bytes().splitlines(True)[1:])).hexdigest()}
    assert got == CODED_SHA256


def test_a_second_copy_of_a_marker_does_not_lose_the_charuco_board(printed, tmp_path):
    """OpenCV rejects a whole ChArUco board when one detected marker is out of place (its
    CharucoParameters.checkMarkers): here a copy of marker 0 stuck on the background, as a
    false marker read from clutter would be. armcal leaves that marker out and still finds
    every corner at its true projection."""
    from armcal.calibration.vision.targets import _charuco_detector

    target = printed["charuco"][0]
    T = _pose(target, (40, -30, -420), 15)
    img = _view(printed["charuco"], T, tmp_path, seed=5).copy()
    board = target.opencv_board()
    _, _, quads, ids = _charuco_detector(board).detectBoard(img)
    quad = quads[int(np.flatnonzero(ids.ravel() == 0)[0])].reshape(4, 2)
    (x0, y0), (x1, y1) = np.floor(quad.min(0)).astype(int) - 12, np.ceil(quad.max(0)).astype(int) + 12
    patch = img[y0:y1, x0:x1].copy()
    assert img[40:40 + patch.shape[0], 40:40 + patch.shape[1]].std() < 10       # off the print there
    img[40:40 + patch.shape[0], 40:40 + patch.shape[1]] = patch
    corners, _, _, seen = _charuco_detector(board).detectBoard(img)
    assert (seen.ravel() == 0).sum() == 2 and corners is None                 # OpenCV alone: no board
    det = target.detect(img)
    assert det.ok, det.reason
    assert det.diagnostics["markers_left_out"] == 1
    assert len(det.ids) == (target.squares_x - 1) * (target.squares_y - 1)
    assert _errors(target, det, T).max() < TOL_PX
