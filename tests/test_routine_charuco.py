"""`armcal run` end to end on the realistic simulated cell with a ChArUco board
(cells/sim-edv6007-charuco.yaml): the simulated camera draws the board (drivers/sim/target_scene.py),
the routine measures with OpenCV's ChArUco detector through the GridBoard seam; and a cell with
a circle grid (no squares grid) is refused at load. The chessboard cell: test_routine_chessboard.py."""

from __future__ import annotations

import pytest
import yaml

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.cell_config import load_yaml
from armcal.drivers.session.reader import SessionReader
from armcal.tools import run

# Shorter than conftest.py's small_cell (5 + 5 hand-eye, 5 + 5 board frame, 36 sphere, 8
# verification poses): a ChArUco view costs about 1.8 CPU s (the board drawn in this process,
# OpenCV's detector on ~1000 markers), so the test's run was 157 of the suite's 823 CPU s.
# With these 4 + 4, 3 + 3, 24 and 6 poses (and step 0's 20 views) it measured 123 CPU s and
# 0.2489 -> 0.0144 mm (0.058 x nominal; twice the region 0.4825 -> 0.0292 mm); with COARSE_BOARD
# below, 26 CPU s and 0.2490 -> 0.0127 mm (twice the region 0.4831 -> 0.0271 mm), well inside
# what the test asserts (docs/benchmarks.md, "The test suite's time").
FEWER_POSES = {"hand_eye": {"joint6_deg": [-60, -20, 20, 60], "joint5_deg": [-45, -15, 15, 45]},
               "board_frame": {"travel_mm": 100, "steps": 3}, "verification_points": 6}
SPHERE_POINTS = 24


# The shipped cell's board (boards/charuco-57x35-s20.yaml) has 997 markers of DICT_5X5_1000:
# OpenCV's marker search takes 0.4-1.4 CPU s a 1080p view on it, almost all of the run. The test
# runs the same cell with the same kind of board at twice the square (28 x 17 squares of 40 mm,
# 238 markers of 20 mm from DICT_5X5_250, 1120 x 680 mm), which OpenCV reads in a quarter of the time.
COARSE_BOARD = {"type": "charuco", "name": "charuco-28x17-s40", "squares_x": 28, "squares_y": 17,
                "square_mm": 40, "marker_mm": 20, "dictionary": "DICT_5X5_250", "legacy_pattern": False,
                "margin_mm": 25, "px_per_mm": 2}
COARSE_READING_MM = [1123.0, 679.0]
"""The steel rule's reading of COARSE_BOARD's squares area on the cell's print (true 1122.8 x
678.98 mm: +0.25 % / -0.15 %), as the shipped cell's [1143, 699] is of its board."""


@pytest.fixture(scope="module")
def charuco_run(tmp_path_factory, small_cell, recorded_run, at_half_resolution):
    """ONE ``armcal run --yes`` of the ChArUco cell with COARSE_BOARD, a reduced routine
    (FEWER_POSES, SPHERE_POINTS) and the camera at half resolution (conftest.py; 24 -> 16 CPU s,
    0.2490 -> 0.0127 mm at 1080p, 0.2492 -> 0.0126 mm at 960 x 540); step 0 calibrates the
    camera (the cell gives no model)."""
    tmp = tmp_path_factory.mktemp("charuco")
    path = small_cell(tmp, "sim-edv6007-charuco.yaml", **FEWER_POSES)
    (tmp / "board.yaml").write_text(yaml.safe_dump(COARSE_BOARD, sort_keys=False))
    cell = load_yaml(path)
    cell["board"] = str(tmp / "board.yaml")
    cell["routine"]["joint"]["board_measured_mm"] = COARSE_READING_MM
    cell["routine"]["sphere"]["points"] = SPHERE_POINTS
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return recorded_run(tmp, at_half_resolution(path))


@pytest.mark.long_run
@pytest.mark.xdist_group("charuco_run")
def test_the_charuco_cell_calibrates_end_to_end_and_its_true_error_falls_well_below_nominal(
        charuco_run, completed_with_step0, true_error_is_well_below_nominal):
    session = charuco_run["session"]
    truth = completed_with_step0(charuco_run)["truth"]
    # the headline figure (docs/simulation.md): any flange point, approached as the routine
    # approaches, on 200 fresh poses; measured once 0.255 -> 0.0115 mm (calibrated region) with
    # small_cell's routine, 0.2489 -> 0.0144 mm with this shorter one, 0.2490 -> 0.0127 mm on
    # COARSE_BOARD
    true_error_is_well_below_nominal(truth, ratio=0.2, limit_mm=0.04)
    # every observation was measured with ChArUco ids: hundreds of corners per view, none of
    # the coded board's decoding diagnostics
    obs = [e["payload"] for e in SessionReader(session).events if e["kind"] == "observation"]
    ok = [o for o in obs if o["ok"]]
    assert len(ok) >= 0.95 * len(obs) and min(o["n_corners"] for o in ok) > 100


def test_a_circle_grid_cell_is_refused_at_load_in_one_line_before_anything_moves(tmp_path, capsys):
    cell = load_yaml(CELL_CONFIG_ROOT / "cells" / "sim-edv6007-charuco.yaml")
    cell["board"] = str(CELL_CONFIG_ROOT / "boards" / "circles-4x11.yaml")
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    code = run.main(["--cell", str(path), "--session", str(tmp_path / "session"), "--yes"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert len(err) == 1 and "circles-4x11.yaml" in err[0] and "type" in err[0] and "no squares grid" in err[0], err
    assert "Traceback" not in err[0]
    assert not (tmp_path / "session" / "events.jsonl").exists()
