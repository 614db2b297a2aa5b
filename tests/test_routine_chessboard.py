"""`armcal run` end to end on the realistic simulated cell with a chessboard
(cells/sim-edv6007-chessboard.yaml, boards/chessboard-14x9-s20.yaml): every plan keeps the whole
board in view (GridBoard.view_outline_mm), the simulated camera draws it
(drivers/sim/target_scene.py), the routine measures every view with all 126 corners; and a
routine whose views cannot keep the board whole stops at planning, before anything moves,
naming the board and what to change."""

from __future__ import annotations

import contextlib
import io
import json

import pytest
import yaml

from armcal.cell_config import load_yaml
from armcal.cell_config.errors import RoutineError
from armcal.drivers.session.reader import SessionReader
from armcal.tools import run
from armcal.tools.routine.live import LiveSession
from armcal.tools.routine.progress import Progress
from armcal.tools.routine.report import RESULTS

CELL = "sim-edv6007-chessboard.yaml"
BOARD = "chessboard-14x9-s20.yaml"
HAND_EYE = {"joint6_deg": [-60, -30, 0, 30, 60], "joint5_deg": [-20, -10, 0, 10, 20]}
"""small_cell's hand-eye sweeps with joint 5 within the cell's +-20 deg (at +-45 deg, small_cell's
own, the whole board leaves the view: test_a_routine_whose_views_lose_the_board...)."""


@pytest.fixture(scope="module")
def chessboard_run(tmp_path_factory, small_cell, recorded_run):
    """ONE ``armcal run --yes`` of the chessboard cell with the end-to-end tests' reduced routine
    (conftest.py's small_cell: 5 + 5 hand-eye, 5 + 5 board frame, 36 sphere, 8 verification
    poses; joint 5 as HAND_EYE); step 0 calibrates the camera (the cell gives no model)."""
    tmp = tmp_path_factory.mktemp("chessboard")
    return recorded_run(tmp, small_cell(tmp, CELL, hand_eye=HAND_EYE))


@pytest.mark.xdist_group("chessboard_run")
def test_the_chessboard_cell_calibrates_end_to_end_and_its_true_error_falls_well_below_nominal(
        chessboard_run, completed_with_step0, true_error_is_well_below_nominal):
    truth = completed_with_step0(chessboard_run)["truth"]
    # any flange point, approached as the routine approaches, on 200 fresh poses; measured once
    # 0.2506 -> 0.0171 mm (calibrated region), 0.489 -> 0.0383 mm (twice the region)
    true_error_is_well_below_nominal(truth, ratio=0.2, limit_mm=0.04)


@pytest.mark.xdist_group("chessboard_run")
def test_every_view_the_chessboard_routine_planned_saw_the_whole_board(chessboard_run):
    """The plans kept the board whole: every observation and every intrinsics view measured
    all 14 x 9 corners, and the poses dropped at planning say why."""
    assert chessboard_run["code"] == 0, chessboard_run["out"][-5:]
    events = SessionReader(chessboard_run["session"]).events
    obs = [e["payload"] for e in events if e["kind"] == "observation"]
    views = [e["payload"] for e in events if e["kind"] == "intrinsics_view"]
    assert len(obs) >= 60 and all(o["ok"] and o["n_corners"] == 126 for o in obs), \
        sorted({(o["ok"], o["n_corners"]) for o in obs})
    assert len(views) >= 10 and all(v["ok"] and len(v["ids"]) == 126 for v in views)
    data = json.loads((chessboard_run["session"] / "results" / RESULTS).read_text())
    dropped = data["poses"]["sphere_dropped_at_planning"]
    assert data["poses"]["sphere_planned"] >= 33 and len(dropped) <= 3
    assert all("whole 300 x 200 mm board leaves the image" in why for _, why in dropped), dropped


def _model_cell(tmp_path, small_cell):
    """The chessboard cell with a camera model (so the start pose measures without moving) and
    small_cell's hand-eye sweeps, joint 5 to +-45 deg: more than the whole board survives."""
    path = small_cell(tmp_path, CELL)
    cell = load_yaml(path)
    cell["camera"]["model"] = "cameras/sim-1080p-120.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def test_a_routine_whose_views_lose_the_board_stops_at_planning_before_anything_moves(tmp_path, small_cell):
    asked: list[str] = []
    with LiveSession.open(str(_model_cell(tmp_path, small_cell)), str(tmp_path / "session"),
                          progress=Progress(quiet=True)) as live:
        with pytest.raises(RoutineError) as err:
            live.run(confirm=asked.append)
        moves = live.sim.arm.move_count
    msg = str(err.value)
    assert moves == 0 and asked == []          # refused before the confirmation, nothing moved
    assert msg.startswith("hand-eye: hand-eye joint-5 sweep: only 3 of 5 planned poses"), msg
    assert "whole 300 x 200 mm board leaves the image" in msg and BOARD in msg and "chessboard" in msg
    assert "smaller board" in msg and "routine.hand_eye.joint5_deg" in msg and "\n" not in msg


def test_the_planning_refusal_is_one_line_with_a_non_zero_exit_and_no_traceback(tmp_path, small_cell, capsys):
    code = run.main(["--cell", str(_model_cell(tmp_path, small_cell)), "--session", str(tmp_path / "s"), "--yes"])
    stderr = capsys.readouterr().err
    err = [line for line in stderr.splitlines() if "error" in line]
    assert code != 0 and len(err) == 1, stderr
    assert err[0].startswith("armcal run: error: hand-eye: ") and BOARD in err[0], stderr
    assert "Traceback" not in stderr


@pytest.mark.xdist_group("chessboard_run")
def test_the_chessboard_session_replays_to_the_same_results(chessboard_run, tmp_path):
    from armcal.tools import replay

    assert chessboard_run["code"] == 0, chessboard_run["out"][-5:]
    out = tmp_path / "replay"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = replay.main([str(chessboard_run["session"]), "--out", str(out), "--quiet"])
    assert code == 0, printed.getvalue().splitlines()[-5:]
    assert (out / RESULTS).read_bytes() == (chessboard_run["session"] / "results" / RESULTS).read_bytes()
