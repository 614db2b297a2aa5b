"""A loose scale bar (issue 24 item 1): its marks found in rendered frames read back from image
files, triangulated from camera poses, the scale reference it makes and its Jacobian, the cell
keys and their one-line errors, the simulated bar and its certificate."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcal.calibration.joint.references import ScaleReference, reference_rows
from armcal.calibration.joint.scale_bar import MarkPoint, bar_reference, triangulate, view_poses
from armcal.calibration.poses import look_at
from armcal.calibration.vision.marks import MarkGeometry, detect_marks
from armcal.cell_config import ROOT
from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields
from armcal.cell_config.scale_references import parse_references

BAR_CELL = ROOT / "cells" / "sim-edv6007-scale-bar.yaml"


@pytest.fixture(scope="module")
def world():
    from armcal.drivers.sim.world import SimulatedWorld

    return SimulatedWorld.from_cell_file(BAR_CELL)


def _views(world, n: int, seed: int) -> list[np.ndarray]:
    """n T_board_cam looking at points near the board's middle from 300 mm, tilted up to 25 deg."""
    from armcal.drivers.sim.render import orbit_view

    rng = np.random.default_rng(seed)
    W, H = world.layout.size_mm
    return [orbit_view((W / 2 + rng.uniform(-75, 75), H / 2 + rng.uniform(-75, 75), 0.0), 300.0,
                       rng.uniform(0, 25), rng.uniform(0, 360), rng.uniform(-30, 30)) for _ in range(n)]


def _project(world, T_board_cam, points) -> np.ndarray:
    cam = world.render_camera
    T = np.linalg.inv(T_board_cam)
    uv, _ = cv2.projectPoints(np.asarray(points, float), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3],
                              cam.camera_matrix, cam.dist_coeffs)
    return uv.reshape(-1, 2)


def _frame(world, T, k: int, path) -> np.ndarray:
    """The simulated camera's frame at T (blur, vignetting, noise, JPEG 90) written to ``path``
    as a PNG and read back through OpenCV."""
    from armcal.drivers.sim.render import render_scene, sensor_image

    scene = render_scene(world.layout, world.render_camera, T, blur_px=0.6, vignetting=0.15,
                         print_shape=world.print_shape, bar=world.scale_bar)
    img = sensor_image(scene, noise_sigma=2.0, rng=np.random.default_rng(k))
    img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_GRAYSCALE)
    assert cv2.imwrite(str(path), img)
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def test_the_marks_are_found_to_hundredths_of_a_pixel_in_rendered_frames(world, tmp_path):
    bar = world.scale_bar
    geometry = bar.mark
    errors, seen = [], 0
    for k, T in enumerate(_views(world, 4, seed=21)):
        gray = _frame(world, T, k, tmp_path / f"frame{k}.png")
        found = detect_marks(gray, bar.ids, geometry)
        truth = _project(world, T, bar.mark_points_board())
        seen += len(found)
        errors += [found[i] - truth[m] for m, i in enumerate(bar.ids) if i in found]
        assert detect_marks(gray, (11,), geometry) == {}          # a mark the cell does not name
    assert seen >= 7                                               # of 8: both marks in nearly every view
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 0.03, rms                                         # the marker's own corners: ~1 px


def test_triangulation_recovers_a_point_and_its_uncertainty():
    """Synthetic truth: a point seen from 20 poses with N(0, 0.02 px) noise, 200 seeded trials:
    every estimate within 5 of its own sigmas, the normalised errors' spread near 1."""
    from armcal.calibration.vision.camera_model import CameraModel

    K = np.array([[554.26, 0, 959.5], [0, 554.26, 539.5], [0, 0, 1]])
    cam = CameraModel((1920, 1080), K, np.array([-0.035, 0.0045, 0.0002, -0.0001, 0.0]))
    rng = np.random.default_rng(7)
    P = np.array([330.0, 440.0, -12.0])
    z2 = []
    for _ in range(200):
        poses, pix = [], []
        for _ in range(20):
            c = np.array([570.0, 370.0, -300.0]) + rng.uniform(-75, 75, 3)
            T_cam_board = np.linalg.inv(look_at(c, np.array([570.0, 370.0, 0.0]) + rng.uniform(-50, 50, 3)))
            uv, _ = cv2.projectPoints(P[None], cv2.Rodrigues(T_cam_board[:3, :3])[0], T_cam_board[:3, 3], K,
                                      cam.dist_coeffs)
            poses.append(T_cam_board)
            pix.append(uv.reshape(2) + rng.normal(0, 0.02, 2))
        m = triangulate(np.array(pix), np.array(poses), cam)
        e = m.position_mm - P
        z2.append(float(e @ np.linalg.solve(m.covariance, e)) / 3)
        assert m.views == 20 and z2[-1] < 25
    assert 0.8 < np.mean(z2) < 1.25, np.mean(z2)
    with pytest.raises(ValueError, match="needs 3 views"):
        triangulate(np.array(pix[:2]), np.array(poses[:2]), cam)


def test_the_bar_row_and_its_jacobian():
    """An off-print reference: zero at the print scale that makes the marks' layout distance
    the certified one, and its Jacobian against central differences (bows: no effect)."""
    g0 = np.array([0.001, -0.002, 0.3, -0.2, 0.1])
    truth = np.array([[330.0, 440.0, -12.0], [809.7, 456.8, -14.5]])
    s_true = np.array([0.0025, -0.0015])
    # the images place the marks in the fitted scene: the truth in layout units, scaled by the
    # fitted print's mean scale (the scene's)
    fitted = [MarkPoint(p / (1 + s_true.mean()) * (1 + g0[:2].mean()), np.eye(3) * 1e-6, 30, 0.02) for p in truth]
    certified = float(np.linalg.norm(truth[1] - truth[0]))
    ref = bar_reference("bar", *fitted, g0, certified, 0.005)
    assert not ref.on_print and ref.sigma_mm == pytest.approx(np.sqrt(0.005 ** 2 + 2e-6), rel=1e-6)
    assert ref.to_dict()["on_print"] is False
    assert "on_print" not in ScaleReference("caliper", "c", (0.0, 0.0), (200.0, 0.0), 200.0, 0.02).to_dict()
    r, J = reference_rows([ref], np.r_[s_true, 0.0, 0.0, 0.0], 570.0, 370.0)
    assert abs(r[0]) < 1e-9
    g = np.array([0.002, -0.001, 0.4, -0.3, 0.2])
    refs = [ref, ScaleReference("caliper", "c", (460.0, 260.0), (660.0, 280.0), 201.0, 0.02)]
    r, J = reference_rows(refs, g, 570.0, 370.0)
    num = np.empty_like(J)
    for k in range(5):
        e = np.zeros(5)
        e[k] = 1e-7 if k < 2 else 1e-4
        num[:, k] = (reference_rows(refs, g + e, 570.0, 370.0)[0]
                     - reference_rows(refs, g - e, 570.0, 370.0)[0]) / (2 * e[k])
    np.testing.assert_allclose(J, num, rtol=1e-6, atol=1e-9 * np.abs(J).max())
    assert np.all(J[0, 2:] == 0) and np.abs(J[1, 2:]).max() > 0


def test_poses_from_exact_corners_place_the_simulated_marks(world):
    """view_poses + triangulate on exact corner and mark pixels of the shipped world's TRUE
    print: the marks' distance is the bar's TRUE one to a micrometre."""
    from armcal.calibration.joint.model import CornerData

    bar, lay, ps = world.scale_bar, world.layout, world.print_shape
    Ts = _views(world, 12, seed=5)
    ids, xy = lay.inner_corners()
    ij = np.stack([np.rint(xy[:, 1] / lay.square_mm), np.rint(xy[:, 0] / lay.square_mm)], axis=1).astype(int)
    view, pix, corners = [], [], []
    for k, T in enumerate(Ts):
        uv = _project(world, T, ps.to_physical(xy))
        n = cv2.undistortPoints(uv.reshape(-1, 1, 2), world.render_camera.camera_matrix,
                                world.render_camera.dist_coeffs).reshape(-1, 2)
        keep = (uv[:, 0] > 0) & (uv[:, 0] < 1919) & (uv[:, 1] > 0) & (uv[:, 1] < 1079) & (np.hypot(*n.T) < 1.5)
        view.append(np.full(keep.sum(), k))
        corners.append(ij[keep])
        pix.append(uv[keep])
    data = CornerData(np.zeros((len(Ts), 6)), np.concatenate(view), np.concatenate(corners), np.concatenate(pix))
    geometry = np.array([ps.scale_x, ps.scale_y, ps.bow_x_mm, ps.bow_y_mm, ps.twist_mm])
    W, H = lay.size_mm
    poses = view_poses(world.render_camera, data, geometry, lay.square_mm, W / 2, H / 2)
    marks = np.array([_project(world, T, bar.mark_points_board()) for T in Ts])      # (V, 2, 2)
    a, b = (triangulate(marks[:, m], poses, world.render_camera) for m in (0, 1))
    assert np.linalg.norm(b.position_mm - a.position_mm) == pytest.approx(bar.mark_distance_mm, abs=0.002)
    # the bar's length in layout units does not depend on which scale the poses were made
    # with: each scale alone off by 0.1 % moves it by a hundredth of what it moves the bar
    true_layout = bar_reference("bar", a, b, geometry, 480.0, 0.005).nominal_mm
    for dg in ((1e-3, 0, 0, 0, 0), (0, 1e-3, 0, 0, 0)):
        off = geometry + np.array(dg)
        poses = view_poses(world.render_camera, data, off, lay.square_mm, W / 2, H / 2)
        a, b = (triangulate(marks[:, m], poses, world.render_camera) for m in (0, 1))
        assert abs(bar_reference("bar", a, b, off, 480.0, 0.005).nominal_mm - true_layout) < 0.03


def _parse(items):
    return parse_references(Fields({"scale_references": items}, "c.yaml", "routine.joint"))


def test_a_bar_item_parses_with_its_marks():
    (spec,) = _parse([{"kind": "scale_bar", "marks": [3, 7], "distance_mm": 480.0, "sigma_mm": 0.005,
                       "marker_mm": 25, "offset_mm": 25}])
    assert spec.marks == (3, 7) and spec.ends is None and spec.mark == MarkGeometry(25.0, 8.0, 25.0)


@pytest.mark.parametrize("item, message", [
    ({"kind": "caliper", "marks": [3, 7], "distance_mm": 480, "sigma_mm": 0.005},
     "c.yaml: routine.joint.scale_references[0].marks: only a scale_bar has coded marks"),
    ({"kind": "scale_bar", "marks": [3, 7], "between": ["A", "B"], "distance_mm": 480, "sigma_mm": 0.005},
     "c.yaml: routine.joint.scale_references[0].marks: give marks or between, not both"),
    ({"kind": "scale_bar", "marks": [3, 3], "distance_mm": 480, "sigma_mm": 0.005},
     "c.yaml: routine.joint.scale_references[0].marks: expected two different ArUco ids 0..49 (DICT_4X4_50), "
     "got [3, 3]"),
    ({"kind": "scale_bar", "marks": [3, 70], "distance_mm": 480, "sigma_mm": 0.005},
     "c.yaml: routine.joint.scale_references[0].marks: expected two different ArUco ids 0..49"),
    ({"kind": "scale_bar", "marks": [3], "distance_mm": 480, "sigma_mm": 0.005},
     "c.yaml: routine.joint.scale_references[0].marks: expected a list of 2 items, got 1"),
    ({"kind": "scale_bar", "marks": [3, 7], "distance_mm": 480, "sigma_mm": 0.005, "offset_mm": 5},
     "c.yaml: routine.joint.scale_references[0].offset_mm: 5 mm puts the cross on its marker: expected at "
     "least 18 mm (half the marker and the cross)"),
])

def test_bad_bar_items_are_one_line_errors(item, message):
    with pytest.raises(ConfigError) as exc:
        _parse([item])
    assert str(exc.value).startswith(message), str(exc.value)
    assert "\n" not in str(exc.value)

@pytest.mark.parametrize("bar, message", [
    ({"width_mm": 10}, "c.yaml: simulation.scale_bar.width_mm: the marks do not fit on a 10 mm wide bar: "
                       "expected at least 20 mm"),
    ({"length_mm": 400}, "c.yaml: simulation.scale_bar.length_mm: the marks do not fit on a 400 mm bar"),
    ({"offset_mm": -10}, "c.yaml: simulation.scale_bar.offset_mm: -10 mm puts the cross on its marker"),
])
def test_bad_simulated_bars_are_one_line_errors(bar, message):
    from armcal.cell_config.simulation import ScaleBarSection

    with pytest.raises(ConfigError) as exc:
        ScaleBarSection.from_section(Fields(bar, "c.yaml", "simulation.scale_bar"))
    assert str(exc.value).startswith(message), str(exc.value)
    assert "\n" not in str(exc.value)


def test_the_simulated_bar_lies_on_the_print_and_hides_only_its_own_pixels(world):
    from armcal.drivers.sim.render import render_scene

    bar = world.scale_bar
    assert 0.0 <= bar.lift_mm <= 1.0               # on the print's highest point under it
    (T,) = _views(world, 1, seed=3)
    with_bar = render_scene(world.layout, world.render_camera, T, print_shape=world.print_shape, bar=bar)
    without = render_scene(world.layout, world.render_camera, T, print_shape=world.print_shape)
    changed = np.argwhere(with_bar != without)
    assert len(changed) > 10000                     # the bar covers part of the view
    x = np.array([-1, 1]) * bar.length_mm / 2
    y = np.array([-1, 1]) * bar.width_mm / 2
    box = np.array(np.meshgrid(x, y, [bar.top_z_mm, -bar.lift_mm])).reshape(3, -1).T
    edges = np.concatenate([a + np.linspace(0, 1, 50)[:, None] * (b - a) for a in box for b in box])
    Tb = bar.T_board_bar()       # the outline through the lens: its straight edges bend
    hull = cv2.convexHull(_project(world, T, edges @ Tb[:3, :3].T + Tb[:3, 3]).astype(np.float32))
    outside = [cv2.pointPolygonTest(hull, (float(c), float(r)), True) for r, c in changed[::50]]
    assert min(outside) > -1.5                      # every changed pixel is within the bar's outline


def test_the_shipped_bar_cells_certificate_is_drawn_from_its_true_bar(world):
    from armcal.drivers.cell import load_cell
    from armcal.drivers.sim.scale_readings import simulated_certificate
    from armcal.tools.routine.scale_references import bar_specs

    cell = load_cell(BAR_CELL)
    (spec,) = bar_specs(cell.require_routine().scale_references)
    assert spec.distance_mm == simulated_certificate(world.scale_bar.mark_distance_mm, spec.sigma_mm,
                                                     cell.simulation.seed, 0)
    assert spec.marks == world.scale_bar.ids


def test_a_scale_bar_on_a_standard_target_is_refused():
    import yaml

    from armcal.drivers.cell import parse_cell
    from armcal.drivers.sim.world import SimulatedWorld

    data = yaml.safe_load((ROOT / "cells" / "sim-edv6007-chessboard.yaml").read_text())
    data["simulation"]["scale_bar"] = {}
    with pytest.raises(ConfigError, match="simulation.scale_bar: the simulated camera draws a scale bar on the "
                                          "coded board only"):
        SimulatedWorld.from_cell(parse_cell(data, str(ROOT / "cells" / "x.yaml")))


def test_board_marks_writes_marks_the_detector_finds(tmp_path):
    """``armcal board marks``: two PNGs at true scale; read back through OpenCV, each shows its
    cross where the geometry puts it. Bad ids: exit 2, one line, nothing written."""
    from armcal.tools.board import main

    assert main(["marks", "--ids", "3", "7", "--out", str(tmp_path / "m"), "--px-per-mm", "4"]) == 0
    for i in (3, 7):
        img = cv2.imread(str(tmp_path / "m" / f"mark-{i}.png"), cv2.IMREAD_GRAYSCALE)
        assert img.shape == (120, 192)                   # 30 x 48 mm at 4 px/mm
        page = np.full((400, 600), 255, np.uint8)
        page[100:220, 200:392] = img
        found = detect_marks(cv2.GaussianBlur(page, (0, 0), 0.8), (3, 7))
        assert list(found) == [i]
        np.testing.assert_allclose(found[i], (200 + 35 * 4 - 0.5, 100 + 60 - 0.5), atol=0.05)
    assert main(["marks", "--ids", "3", "3", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_the_routine_calibrates_with_a_loose_bar_and_replays_it(small_cell, half_resolution, tmp_path):
    """The whole routine on the scale-bar cell (a reduced routine, the camera at half
    resolution and the marks printed twice as large, as the cell's keys say): every frame
    searched for the marks, the session keeps them, the joint estimate takes the bar as one
    more reference (its residual small, the print's scale pinned to a fraction of the rule's
    sigma), and the replay of the recorded frames finds the same marks and the same model."""
    import json

    import yaml

    from armcal.drivers.session.reader import SessionReader
    from armcal.tools import replay, run

    cell = small_cell(tmp_path, "sim-edv6007-scale-bar.yaml")
    data = yaml.safe_load(cell.read_text())
    bigger = {"marker_mm": 40.0, "cross_mm": 16.0, "offset_mm": 40.0}
    data["simulation"]["scale_bar"].update(bigger, length_mm=640.0, width_mm=44.0)
    data["routine"]["joint"]["scale_references"][0].update(bigger)
    cell.write_text(yaml.safe_dump(data, sort_keys=False))
    cell = half_resolution(cell)
    session = tmp_path / "session"
    assert run.main(["--cell", str(cell), "--session", str(session), "--yes", "--quiet"]) == 0
    observed = [e["payload"] for e in SessionReader(session).events if e["kind"] == "observation"]
    sphere = [o for o in observed if o["step"] == "sphere"]
    assert sum(1 for o in sphere if set(o["marks"]) == {"3", "7"}) >= 0.8 * len(sphere)
    data = json.loads((session / "results" / "results.json").read_text())
    joint = data["joint"]
    (bar,) = [r for r in joint["scale_references"] if r["kind"] == "scale_bar"]
    assert bar["on_print"] is False and abs(bar["residual_sigmas"]) < 3
    assert bar["distance_mm"] == 479.999 and 0.005 < bar["sigma_mm"] < 0.02
    scale = joint["board"]["scale_x"]
    assert abs(scale["value"] - 0.0025) < 3 * scale["std_error"] and scale["std_error"] < 0.25 * 0.3 / 1140
    assert replay.main([str(session), "--out", str(tmp_path / "replay"), "--quiet"]) == 0
    again = json.loads((tmp_path / "replay" / "results.json").read_text())
    assert again["joint"]["scale_references"] == joint["scale_references"]


def test_a_loose_bar_with_a_fixed_camera_is_refused_before_a_session_exists():
    import yaml

    from armcal.drivers.cell import parse_cell
    from armcal.tools.routine.runner import CellContext

    data = yaml.safe_load((ROOT / "cells" / "sim-edv6007-eye-to-hand.yaml").read_text())
    data["routine"].setdefault("joint", {})["scale_references"] = [
        {"kind": "scale_bar", "marks": [3, 7], "distance_mm": 480.0, "sigma_mm": 0.005}]
    with pytest.raises(ConfigError) as exc:
        CellContext.from_cell(parse_cell(data, str(ROOT / "cells" / "e2h.yaml")))
    assert ("e2h.yaml: routine.joint.scale_references[0].marks: a loose scale bar is placed from the flange "
            "camera's views" in str(exc.value)), str(exc.value)
    assert "\n" not in str(exc.value)


def test_an_observation_keeps_its_marks_and_one_without_adds_no_key():
    """The session's observation event: the marks round-trip; with none, the event is what
    sessions recorded before marks existed hold, so they replay unchanged."""
    from armcal.tools.routine.observe import Observation

    q = np.zeros(6)
    plain = Observation("sphere", "p1", q, q, True, np.eye(4), 0.02, 100, "", [3])
    assert "marks" not in plain.to_event() and Observation.from_event(plain.to_event()).marks == {}
    seen = Observation("sphere", "p2", q, q, True, np.eye(4), 0.02, 100, "", [4],
                       marks={3: np.array([812.25, 640.5]), 7: np.array([1501.0, 655.125])})
    again = Observation.from_event(seen.to_event())
    assert set(again.marks) == {3, 7} and np.array_equal(again.marks[7], [1501.0, 655.125])


def test_a_malformed_marks_field_is_a_session_format_error():
    from armcal.cell_config.errors import SessionFormatError
    from armcal.tools.routine.observe import Observation, prior_observations

    q = np.zeros(6)
    event = Observation("sphere", "p1", q, q, True, np.eye(4), 0.02, 100, "", [3]).to_event()
    event["marks"] = [[1.0, 2.0]]
    with pytest.raises(SessionFormatError, match="observation event seq 5: malformed payload"):
        prior_observations([{"kind": "observation", "seq": 5, "payload": event}])
