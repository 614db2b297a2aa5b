"""Scale references (calibration/joint/references.py, tools/routine/scale_references.py): the
residual and its Jacobian, the print's scale recovered from caliper readings on a synthetic
world, the cell keys and their one-line errors, the simulated readings of the shipped cell."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from armcal.calibration.joint.references import ScaleReference, print_points, reference_rows
from armcal.calibration.joint.solve import JointPriors, solve_joint
from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, earlier_calibration, synthetic_views
from armcal.calibration.poses import transform_from_rotvec_deg
from armcal.calibration.vision.scale_marks import caliper_marks, mark_points_mm
from armcal.cell_config import ROOT, load_robot
from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields
from armcal.cell_config.scale_references import parse_references
from armcal.tools.routine.scale_references import resolve_references

MOUNT_GUESS = transform_from_rotvec_deg([35, 5, -45], [180, 0, 0])
GEOMETRY = (0.0025, -0.0015, 0.35, -0.2, 0.12)


@pytest.fixture(scope="module")
def cell(layout, camera):
    """The shipped EDV6007, default board and simulated camera (conftest.py's layout, camera)."""
    return load_robot(ROOT / "robots" / "edv6007.yaml"), layout, camera


def _refs(layout, geometry, sigma_mm, rng, pairs=(("A", "B"), ("A", "C"))):
    """Caliper readings between the board's crosses on the print ``geometry``, with N(0, sigma)."""
    pts = mark_points_mm(layout)
    half_w, half_h = layout.size_mm[0] / 2, layout.size_mm[1] / 2
    out = []
    for a, b in pairs:
        P = print_points([pts[a], pts[b]], geometry, half_w, half_h)
        d = float(np.linalg.norm(P[1] - P[0])) + sigma_mm * rng.normal()
        out.append(ScaleReference("caliper", f"caliper {a}-{b}", pts[a], pts[b], d, sigma_mm))
    return tuple(out)


def test_the_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    refs = [ScaleReference("caliper", "r", tuple(rng.uniform(0, 700, 2)), tuple(rng.uniform(0, 700, 2)),
                           300.0, 0.02) for _ in range(4)]
    refs.append(ScaleReference("steel_rule", "x", (0.0, 370.0), (1140.0, 370.0), 1142.0, 0.3))
    g = np.array([0.002, -0.001, 0.4, -0.3, 0.2])
    r, J = reference_rows(refs, g, 570.0, 370.0)
    assert r.shape == (5,) and J.shape == (5, 5)
    num = np.empty_like(J)
    steps = np.array([1e-7, 1e-7, 1e-4, 1e-4, 1e-4])
    for k in range(5):
        e = np.zeros(5)
        e[k] = steps[k]
        num[:, k] = (reference_rows(refs, g + e, 570.0, 370.0)[0]
                     - reference_rows(refs, g - e, 570.0, 370.0)[0]) / (2 * steps[k])
    np.testing.assert_allclose(J, num, rtol=1e-6, atol=1e-9 * np.abs(J).max())
    # the bow and twist columns are not zero here (points off the symmetric lines)
    assert np.all(np.abs(J[:4, 2:]).max(axis=1) > 1e-6)


def test_the_print_points_are_the_joint_models(cell):
    """The references' points on the print are the joint model's board points (one model)."""
    from armcal.calibration.joint.model import CornerData, JointModel

    robot, layout, _ = cell
    ij = np.array([[13, 23], [13, 33], [23, 23], [1, 1], [36, 56]])
    data = CornerData(np.zeros((1, 6)), np.zeros(len(ij), int), ij, np.zeros((len(ij), 2)))
    m = JointModel(robot, np.arange(3), 5, 0.0, layout.square_mm, layout.size_mm, data, np.eye(3), np.eye(3))
    x = np.zeros(m.n)
    x[m.s_geom] = GEOMETRY
    xy = np.c_[ij[:, 1], ij[:, 0]] * layout.square_mm
    np.testing.assert_allclose(print_points(xy, GEOMETRY, m.half_w, m.half_h), m.board_points(x), atol=1e-12)


def test_a_steel_rule_reference_is_the_measurement_prior():
    """Along the middle line the bow and twist cancel: the residual is the linear prior of
    board_measured_mm, (scale_x - (W_measured / W - 1)) / (sigma / W)."""
    ref = ScaleReference("steel_rule", "x", (0.0, 370.0), (1140.0, 370.0), 1142.85, 0.3)
    g = np.array([0.0021, -0.001, 0.4, -0.3, 0.2])
    r, J = reference_rows([ref], g, 570.0, 370.0)
    assert r[0] == pytest.approx((g[0] - (1142.85 / 1140 - 1)) / (0.3 / 1140), rel=1e-9)
    np.testing.assert_allclose(J[0], [1140 / 0.3, 0, 0, 0, 0], atol=1e-9)


def _world(cell, seed=11, n_views=40):
    robot, layout, cam = cell
    rng = np.random.default_rng(seed)
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=GEOMETRY)
    q = design_joints(truth, layout, n_views, rng)
    return truth, synthetic_views(truth, layout, q, rng, noise_px=0.03, joint_noise_deg=0.001,
                                  max_corners=300)


def _solve(cell, data, priors):
    robot, layout, cam = cell
    return solve_joint(robot, earlier_calibration(cam), layout, data, mount_guess=MOUNT_GUESS, priors=priors)


def test_caliper_readings_recover_the_print_scale(cell):
    """Synthetic truth: with two 200 mm caliper readings (0.02 mm) the print's scale is found to
    its predicted 1e-4, where the office-print prior leaves it at 0.3 %; the predicted arm error
    falls accordingly and the print's scale no longer dominates the budget."""
    truth, data = _world(cell)
    refs = _refs(cell[1], truth.geometry, 0.02, np.random.default_rng(5))
    office = _solve(cell, data, JointPriors())
    caliper = _solve(cell, data, JointPriors(references=refs))
    for k, name in enumerate(("scale_x", "scale_y")):
        se = caliper.sigma(name)
        assert se == pytest.approx(0.02 / 200, rel=0.3), (name, se)
        assert abs(caliper.value(name) - truth.geometry[k]) < 3 * se, (name, caliper.value(name))
        assert office.sigma(name) > 10 * se
    assert caliper.predicted["mean_mm"] < 0.3 * office.predicted["mean_mm"]
    assert office.error_budget["dominant"] == "print_scale"
    assert caliper.error_budget["sources"]["print_scale"]["share_of_mean_square_error"] < 0.5
    out = caliper.to_dict()["scale_references"]
    assert [r["label"] for r in out] == ["caliper A-B", "caliper A-C"]
    assert all(abs(r["residual_sigmas"]) < 3 for r in out)


def test_two_readings_combine_as_independent_measurements(cell):
    """The same span measured twice with sigma s is one reading of sigma s / sqrt(2)."""
    truth, data = _world(cell, seed=12, n_views=25)
    rng = np.random.default_rng(8)
    one = _refs(cell[1], truth.geometry, 0.02, rng, pairs=(("A", "B"),))
    twice = (one[0], one[0])
    halved = (ScaleReference("caliper", "AB", one[0].a_mm, one[0].b_mm, one[0].distance_mm,
                             0.02 / np.sqrt(2)),)
    a = _solve(cell, data, JointPriors(references=twice))
    b = _solve(cell, data, JointPriors(references=halved))
    assert a.sigma("scale_x") == pytest.approx(b.sigma("scale_x"), rel=1e-3)
    assert a.value("scale_x") == pytest.approx(b.value("scale_x"), abs=1e-3 * b.sigma("scale_x"))


# --- the cell keys ----------------------------------------------------------------------


def _parse(items, layout):
    jt = Fields({"scale_references": items}, "c.yaml", "routine.joint")
    return resolve_references(parse_references(jt), layout, "c.yaml")


def test_the_cell_keys_place_the_points(cell):
    layout = cell[1]
    refs = _parse([{"kind": "caliper", "between": ["A", "B"], "distance_mm": 200.5, "sigma_mm": 0.02},
                   {"kind": "scale_bar", "between": [[13, 23], [23, 23]], "distance_mm": 199.7, "sigma_mm": 0.005},
                   {"kind": "steel_rule", "along": "y", "distance_mm": 739.0, "sigma_mm": 0.3}], layout)
    assert caliper_marks(layout) == {"A": (13, 23), "B": (13, 33), "C": (23, 23)}
    assert [r.a_mm for r in refs] == [(460.0, 260.0), (460.0, 260.0), (570.0, 0.0)]
    assert [r.b_mm for r in refs] == [(660.0, 260.0), (460.0, 460.0), (570.0, 740.0)]
    assert [r.label for r in refs] == ["caliper A-B", "scale bar [13, 23]-[23, 23]", "steel rule along y"]


@pytest.mark.parametrize("item, message", [
    ({"kind": "calliper", "between": ["A", "B"], "distance_mm": 200, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].kind: expected one of caliper, scale_bar, steel_rule, got 'calliper'"),
    ({"kind": "caliper", "between": ["A", "D"], "distance_mm": 200, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].between: no caliper cross 'D' on this board: its crosses are A, B, C"),
    ({"kind": "caliper", "between": [[13, 23], [13, 60]], "distance_mm": 200, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].between: inner corner [13, 60] is off the board: "
     "expected i in 1..36, j in 1..56"),
    ({"kind": "caliper", "between": ["A", "B"], "distance_mm": 210, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].distance_mm: 210 mm is +5.00 % off the layout's 200 mm "
     "for the caliper A-B: expected within 2 % (another pair of points?)"),
    ({"kind": "caliper", "between": ["A", "B"], "distance_mm": 200},
     "c.yaml: routine.joint.scale_references[0].sigma_mm: missing"),
    ({"kind": "caliper", "between": ["A", "B"], "distance_mm": 200, "sigma_mm": 0},
     "c.yaml: routine.joint.scale_references[0].sigma_mm: expected a number >= 1e-06, got 0"),
    ({"kind": "caliper", "between": ["A"], "distance_mm": 200, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].between: expected a list of 2 items, got 1"),
    ({"kind": "caliper", "between": ["A", [1.5, 2]], "distance_mm": 200, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].between: item 1: expected a caliper cross (A, B or C) "
     "or an inner corner [i, j] of two integers, got [1.5, 2]"),
    ({"kind": "caliper", "along": "x", "distance_mm": 1140, "sigma_mm": 0.02},
     "c.yaml: routine.joint.scale_references[0].along: only a steel_rule reads along a whole side; "
     "a caliper gives between: [A, B]"),
    ({"kind": "caliper", "between": ["A", "B"], "distance_mm": 200, "sigma_mm": 0.02, "sigma": 1},
     "c.yaml: routine.joint.scale_references[0].sigma: unknown key (expected one of along, between"),
])
def test_bad_references_are_one_line_errors(cell, item, message):
    with pytest.raises(ConfigError) as exc:
        _parse([item], cell[1])
    assert str(exc.value).startswith(message), str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_bad_reference_stops_armcal_run_before_a_session_exists(tmp_path):
    """The whole command: exit 2, one line naming the cell and the item, no session written."""
    text = (ROOT / "cells" / "sim-edv6007-caliper.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("between: [A, C], distance_mm: 199.698", "between: [A, C], distance_mm: 19.9698"))
    session = tmp_path / "session"
    p = subprocess.run([sys.executable, "-m", "armcal.tools.cli", "run", "--cell", str(bad), "--session",
                        str(session), "--yes"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "bad.yaml: routine.joint.scale_references[1].distance_mm: 19.9698 mm" in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not session.exists()


# --- the simulated readings ---------------------------------------------------------------


def test_the_shipped_caliper_cells_readings_are_drawn_from_its_true_print():
    """sim-edv6007-caliper.yaml's numbers are what drivers/sim/scale_readings.py draws from the
    cell's TRUE print with its seed: the chord on the scaled, bent print plus N(0, sigma)."""
    from armcal.drivers.cell import load_cell
    from armcal.drivers.sim.scale_readings import simulated_reading, true_distance_mm
    from armcal.drivers.sim.world import SimulatedWorld

    source = str(ROOT / "cells" / "sim-edv6007-caliper.yaml")
    cell = load_cell(source)
    world = SimulatedWorld.from_cell(cell)
    refs = resolve_references(cell.require_routine().scale_references, world.layout, source)
    seed = cell.simulation.seed
    assert [r.distance_mm for r in refs] == [simulated_reading(world.print_shape, r, seed, k)
                                             for k, r in enumerate(refs)]
    # the true print is 0.25 % long in x and 0.15 % short in y; the chords say so
    assert true_distance_mm(world.print_shape, refs[0]) == pytest.approx(200.5, abs=1e-4)
    assert true_distance_mm(world.print_shape, refs[1]) == pytest.approx(199.7, abs=1e-4)
    assert [abs(r.distance_mm - true_distance_mm(world.print_shape, r)) < 4 * r.sigma_mm for r in refs] == [True, True]


# --- the printed crosses ------------------------------------------------------------------


def test_the_printed_crosses_leave_the_corners_and_the_code_readable(cell):
    """board.png (what the PDF prints, at 2.5 px/mm: a 20 mm square is 50 px, as the camera
    sees it at about 200 mm), cut around the crosses: their L bars are dark where they should
    be, the board decodes, and A, B, C are found where the layout has them, as exactly as
    the unmarked corners around them."""
    import cv2

    from armcal.calibration.vision.board_files import CROSS_FROM, board_png
    from armcal.calibration.vision.detect import detect_board

    layout = cell[1]
    ppm = 2.5
    png = board_png(layout, px_per_mm=ppm)
    s, mg = layout.square_mm, layout.margin_mm
    marks = caliper_marks(layout)
    # a bar of A's cross: in the white square at A's upper right, CROSS_FROM s above the corner
    i, j = marks["A"]
    assert (i - 1 + j) % 2 == 1                                   # that square is white
    u = int((mg + (j + 0.27) * s) * ppm)
    v = int((mg + (i - CROSS_FROM) * s) * ppm)
    assert png[v - 1:v + 2, u].min() < 160 and png[v - 6, u] > 240
    x0, y0 = int((mg + 380) * ppm), int((mg + 180) * ppm)
    crop = cv2.GaussianBlur(png[y0:y0 + 850, x0:x0 + 900], (0, 0), 0.8)
    det = detect_board(np.ascontiguousarray(crop), layout)
    assert det.ok, det.reason if hasattr(det, "reason") else det
    ij = np.asarray(det.ids).reshape(-1, 2)
    truth = np.c_[(mg + ij[:, 1] * s) * ppm - x0 - 0.5, (mg + ij[:, 0] * s) * ppm - y0 - 0.5]
    err = np.hypot(*(np.asarray(det.pixels) - truth).T)
    found = {tuple(r): e for r, e in zip(ij.tolist(), err, strict=True)}
    for name in ("A", "B", "C"):
        assert marks[name] in found, name
    marked = np.array([found[marks[n]] for n in ("A", "B", "C")])
    assert len(found) > 100 and np.median(err) < 0.05
    assert marked.max() < max(0.05, 3 * np.percentile(err, 95)), (marked, np.percentile(err, 95))


def test_the_routine_hands_the_cells_references_to_the_joint_estimate():
    """tools/routine/joint_step.py: the caliper cell's two readings and its steel rule reach
    the joint estimate's priors, placed on the cell's board."""
    from armcal.drivers.cell import load_cell
    from armcal.tools.routine.joint_step import joint_priors
    from armcal.tools.routine.runner import CellContext

    source = str(ROOT / "cells" / "sim-edv6007-caliper.yaml")
    ctx = CellContext.from_cell(load_cell(source))
    priors = joint_priors(ctx.settings, ctx.layout, source)
    assert [(r.label, r.a_mm, r.b_mm, r.distance_mm, r.sigma_mm) for r in priors.references] == [
        ("caliper A-B", (460.0, 260.0), (660.0, 260.0), 200.497, 0.02),
        ("caliper A-C", (460.0, 260.0), (460.0, 460.0), 199.698, 0.02)]
    assert priors.board_scale == pytest.approx((1143.0 / 1140 - 1, 739.0 / 740 - 1))
