"""``routine.plan: designed`` (cell_config/routine.py ``DESIGNED_PLAN``): the whole routine in a
quarter of today's robot time. The preset changes only defaults (a key the cell gives wins),
today's ``standard`` plan is unchanged, bad values are one line naming the key, and the
a-optimal ``box`` region weighs the flange error where the TRUE score draws it."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from armcal.calibration import optimal_design as od
from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import ConfigError, InputDataError
from armcal.cell_config.routine import DESIGNED_INTRINSICS_VIEWS, DESIGNED_PLAN

from .test_optimal_design import _problem, geometry  # noqa: F401  (the module fixture)


def _settings(tmp_path, **routine):
    """The realistic cell (no camera model: step 0 runs) with ``routine`` keys replaced, parsed."""
    from armcal.drivers.cell import load_cell

    cell = load_yaml(ROOT / "cells" / "sim-edv6007.yaml")
    for key in ("hand_eye", "board_frame", "verification_points"):   # the shipped cell spells today's
        cell["routine"].pop(key, None)
    cell["routine"].update(routine)
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return load_cell(str(path)).require_routine()


def test_the_designed_plan_changes_the_defaults_of_every_step(tmp_path):
    st = _settings(tmp_path, plan="designed")
    assert st.plan == "designed"
    assert st.intrinsics_views == DESIGNED_INTRINSICS_VIEWS and len(st.intrinsics_views) == 9
    assert st.joint6_deg == DESIGNED_PLAN["joint6_deg"] and st.joint5_deg == DESIGNED_PLAN["joint5_deg"]
    assert (st.board_travel_mm, st.board_steps) == (DESIGNED_PLAN["board_travel_mm"], 3)
    assert (st.pose_design, st.design_views, st.design_region) == ("a-optimal", DESIGNED_PLAN["design_views"], "box")
    assert st.design_max_roll_deg == DESIGNED_PLAN["design_max_roll_deg"] < 30.0
    assert st.verification_points == DESIGNED_PLAN["verification_points"] < 20


def test_todays_plan_is_unchanged_without_the_setting(tmp_path):
    st = _settings(tmp_path)
    assert st.plan == "standard" and st.intrinsics_views is None
    assert (st.pose_design, st.design_views, st.design_region, st.design_max_roll_deg) == ("sphere", 16, "sphere", 30.0)
    assert (len(st.joint6_deg), len(st.joint5_deg), st.board_steps, st.verification_points) == (7, 7, 7, 20)


def test_a_key_the_cell_gives_wins_over_the_designed_default(tmp_path):
    st = _settings(tmp_path, plan="designed", verification_points=8,
                   hand_eye={"joint6_deg": [-20, -10, 10, 20]}, pose_design={"views": 14},
                   intrinsics={"views": [[300, 0, 0, 0]] * 4 + [[250, 10, 0, 0]] * 4})
    assert st.verification_points == 8 and st.joint6_deg == (-20.0, -10.0, 10.0, 20.0)
    assert st.joint5_deg == DESIGNED_PLAN["joint5_deg"]                 # the one not given keeps the preset's
    assert (st.pose_design, st.design_views) == ("a-optimal", 14)
    assert st.intrinsics_views == ((300.0, 0.0, 0.0, 0.0),) * 4 + ((250.0, 10.0, 0.0, 0.0),) * 4


@pytest.mark.parametrize("routine, words", [
    ({"plan": "quick"}, "routine.plan: expected one of standard, designed, got 'quick'"),
    ({"intrinsics": {"views": [[300, 0, 0, 0]] * 7}}, "routine.intrinsics.views: expected 8 to 5000 views, got 7"),
    ({"intrinsics": {"views": [[300, 0, 0, 0]] * 8 + [[300, 0, 0]]}},
     "routine.intrinsics.views: item 8: expected [distance_mm, tilt_x_deg, tilt_y_deg, roll_deg]"),
    ({"intrinsics": {"views": [[300, 0, 0, 0]] * 8 + [[30, 0, 0, 0]]}},
     "routine.intrinsics.views: item 8: expected a distance in [50, 5000] mm"),
    ({"pose_design": {"region": "workspace"}}, "routine.pose_design.region: expected one of sphere, box"),
    ({"pose_design": {"max_roll_deg": 45}}, "routine.pose_design.max_roll_deg: expected a number <= 30.0, got 45"),
])
def test_a_bad_value_is_one_line_naming_the_file_and_key(tmp_path, routine, words):
    with pytest.raises(ConfigError) as exc:
        _settings(tmp_path, **routine)
    message = str(exc.value)
    assert words in message and "\n" not in message and "cell.yaml" in message


def test_the_box_region_weighs_the_corners_of_the_fitted_box(geometry):  # noqa: F811
    """``box`` draws the a-optimal region uniform in the joint box of the made views and the
    pool: another weight than the pool's own configurations, larger (the box's corners reach
    farther than the sphere's poses), and a function of its inputs."""
    g = geometry
    L = g["layout"]
    centre, pool, seen = od.candidate_pool(g["robot"], g["T_bb"], _flange_cam(), g["camera"], g["board_ij"],
                                           L.square_mm, g["aim"], g["q_start"], candidates=120, seed=3,
                                           **g["check"])
    info = od.InformationModel(g["robot"], g["camera"], L.square_mm, L.size_mm, _flange_cam(), g["T_bb"])
    sphere = od.design_problem(info, centre, pool, seen, g["board_ij"], "a-optimal")
    box = od.design_problem(info, centre, pool, seen, g["board_ij"], "a-optimal", region="box")
    again = od.design_problem(info, centre, pool, seen, g["board_ij"], "a-optimal", region="box")
    assert sphere.Q is not None and box.Q is not None
    np.testing.assert_array_equal(box.Q, again.Q)
    assert np.trace(box.Q) > np.trace(sphere.Q)
    np.testing.assert_array_equal(box.H0, sphere.H0)               # only the weight differs
    with pytest.raises(InputDataError, match="pose design: region must be one of sphere, box"):
        od.design_problem(info, centre, pool, seen, g["board_ij"], "a-optimal", region="workspace")


def _flange_cam():
    from .test_pose_design import T_FLANGE_CAM

    return T_FLANGE_CAM


@pytest.mark.long_run
def test_a_designed_run_books_every_step_resumes_and_replays_byte_identically(tmp_path, at_half_resolution):
    """The whole designed routine on the ideal simulated cell without a camera model (so step 0
    runs on its 9 compact views), stopped by Ctrl-C in step 0 and resumed: no finished view is
    visited again, every step visits the preset's poses, the robot-time ledger books each step
    and adds up, the arm gets better, and the replay of the resumed session (which re-measures
    the recorded frames, so calibrates and designs again from them) writes the same
    results.json."""
    import json

    from armcal.drivers.session.reader import SessionReader
    from armcal.tools import replay
    from armcal.tools.routine.progress import Progress

    from .conftest import _cli, no_leaks
    from .test_routine_e2e import Hook, ctrl_c, during_next_move, run_live

    cell = load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml")
    del cell["camera"]["model"]
    for key in ("hand_eye", "board_frame", "verification_points"):
        cell["routine"].pop(key)
    cell["routine"]["plan"] = "designed"
    cell["routine"]["pose_design"] = {"candidates": 150}      # the plan's 400, fewer: planning seconds
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    at_half_resolution(path)                                  # a quarter of the pixels: CPU seconds
    session = tmp_path / "session"
    with no_leaks():
        _, result, stop = run_live(path, session, Hook("intrinsics", 4, during_next_move(ctrl_c)))
        assert stop is KeyboardInterrupt and result is None
        _, result, stop = run_live(path, session, Progress(quiet=True), resume=True)
    assert stop is None
    events = SessionReader(session).events
    views = [e["payload"]["label"] for e in events if e["kind"] == "intrinsics_view"]
    assert len(views) == len(set(views)) == len(DESIGNED_INTRINSICS_VIEWS), "a step-0 view was visited twice"
    data = json.loads((session / "results" / "results.json").read_text())
    assert data["camera_calibration"]["views"] == len(DESIGNED_INTRINSICS_VIEWS)
    assert data["poses"]["sphere_planned"] == data["poses"]["sphere_measured"] == DESIGNED_PLAN["design_views"]
    assert data["verification_joint"]["points"] == DESIGNED_PLAN["verification_points"]
    labels = data["joint"]["views"]
    count = {step: sum(1 for v in labels if v.startswith(step + "/"))
             for step in ("intrinsics", "hand_eye_joint6", "hand_eye_joint5", "board_x", "board_y", "sphere")}
    assert count == {"intrinsics": 9, "hand_eye_joint6": 4, "hand_eye_joint5": 4, "board_x": 3, "board_y": 3,
                     "sphere": DESIGNED_PLAN["design_views"]}
    rt = json.loads((session / "results" / "robot_time.json").read_text())
    steps = rt["steps"]         # the resumed run's own moves (docs/routine.md, "Robot time")
    assert {"hand_eye_joint6", "hand_eye_joint5", "board_x", "board_y", "centre", "sphere", "verify"} <= set(steps)
    assert rt["total_s"] == pytest.approx(sum(s["motion_s"] + s["settling_s"] for s in steps.values()), rel=1e-12)
    # two moves per pose (the approach from below and the pose), one settled frame each
    assert steps["sphere"]["moves"] == 2 * DESIGNED_PLAN["design_views"]
    assert steps["verify"]["frames_settled"] == DESIGNED_PLAN["verification_points"]
    truth = data["truth"]["calibrated_region"]["unidirectional"]
    assert truth["corrected"]["any_flange_point"]["mean_mm"] < 0.2 * truth["nominal"]["any_flange_point"]["mean_mm"]
    with no_leaks():
        code, printed = _cli(replay.main, [str(session), "--out", str(tmp_path / "replay")])
    assert code == 0 and any("results.json is byte-identical to the live run's" in line for line in printed)
