"""Pose design by information (calibration/optimal_design.py): the chosen views beat random
subsets of the same size on the criterion the design optimises, every chosen pose passed the
plan's checks, the design is a function of its inputs, and routine.pose_design is validated."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from armcal.calibration import optimal_design as od
from armcal.calibration import pose_design as pd
from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.vision.camera_model import CameraModel
from armcal.cell_config import ROOT, load_robot, load_yaml
from armcal.cell_config.errors import ConfigError

from .test_pose_design import T_BASE_BOARD, T_FLANGE_CAM, WINDOW

VIEWS = 12
CANDIDATES = 160
RANDOM_SUBSETS = 30
# The tests that read the module's `designed` designs (seconds each) share one xdist worker
# (docs/development.md, "Shared recorded runs").


@pytest.fixture(scope="module")
def geometry():
    """The simulated cell's board (the default 1140 x 740 mm coded board, origin at its first
    corner), arm, mount and camera, the sphere's aim and the plans' checks."""
    from armcal.calibration.vision.grid_board import routine_board

    robot = load_robot(ROOT / "robots" / "edv6007.yaml").chain_only()
    camera = CameraModel((1920, 1080), [[554.26, 0, 959.5], [0, 554.26, 539.5], [0, 0, 1]],
                         [-0.035, 0.0045, 0.0002, -0.0001, 0.0])
    layout = routine_board(load_yaml(ROOT / "boards" / "default.yaml"), "boards/default.yaml")
    ids, _ = layout.inner_corners()
    i, j = layout.inner_corner_ij(ids)
    board_ij = np.c_[np.ravel(i), np.ravel(j)].astype(int)
    w, h = layout.size_mm
    T_bb = T_BASE_BOARD.copy()          # the same board, its origin moved to the first corner
    T_bb[:3, 3] = T_BASE_BOARD[:3, :3] @ [-w / 2, -h / 2, 0.0] + T_BASE_BOARD[:3, 3]
    q_start = np.zeros(6)
    T0 = np.linalg.inv(T_bb) @ fk_matrix(robot.params, q_start)[0] @ T_FLANGE_CAM
    s = layout.square_mm
    check = {"window_size_mm": WINDOW, "board_extent_mm": (s, w - s, s, h - s), "margin_px": 40.0}
    return {"robot": robot, "camera": camera, "layout": layout, "board_ij": board_ij, "T_bb": T_bb,
            "q_start": q_start, "aim": pd.board_point_under(T0), "check": check}


def _design(g, criterion, **kw):
    L = g["layout"]
    return od.designed_sphere_plan(g["robot"], g["T_bb"], T_FLANGE_CAM, g["camera"], g["board_ij"], L.square_mm,
                                   L.size_mm, g["aim"], g["q_start"], criterion=criterion, views=VIEWS,
                                   candidates=CANDIDATES, seed=3, **g["check"], **kw)


def _problem(g, criterion):
    L = g["layout"]
    centre, pool, seen = od.candidate_pool(g["robot"], g["T_bb"], T_FLANGE_CAM, g["camera"], g["board_ij"],
                                           L.square_mm, g["aim"], g["q_start"], candidates=CANDIDATES, seed=3,
                                           **g["check"])
    info = od.InformationModel(g["robot"], g["camera"], L.square_mm, L.size_mm, T_FLANGE_CAM, g["T_bb"])
    return pool, od.design_problem(info, centre, pool, seen, g["board_ij"], criterion)


@pytest.fixture(scope="module", params=["a-optimal", "d-optimal"])
def designed(request, geometry):
    criterion = request.param
    centre, plan, design = _design(geometry, criterion)
    pool, problem = _problem(geometry, criterion)
    return {"criterion": criterion, "centre": centre, "plan": plan, "design": design, "pool": pool,
            "problem": problem}


@pytest.mark.xdist_group("optimal_design")
def test_the_design_beats_random_subsets_of_the_same_size(designed):
    design, problem, pool = designed["design"], designed["problem"], designed["pool"]
    assert len(design.chosen) == VIEWS and len(set(design.chosen.tolist())) == VIEWS
    assert problem.value(design.chosen) == pytest.approx(design.criterion, rel=1e-9, abs=1e-9)
    rng = np.random.default_rng(24)
    random = [problem.value(rng.choice(len(pool), VIEWS, replace=False)) for _ in range(RANDOM_SUBSETS)]
    assert design.criterion < min(random), (design.criterion, sorted(random)[:3])
    # and the views add information: the criterion fell from the base's with every greedy step
    assert design.criterion < design.base_criterion
    assert np.all(np.diff(design.history) < 0)


@pytest.mark.xdist_group("optimal_design")
def test_the_design_beats_the_fibonacci_sphere_of_the_same_size(geometry, designed):
    """Today's plan with as many points, weighed by the same criterion and base."""
    g, problem = geometry, designed["problem"]
    L = g["layout"]
    centre, sphere = pd.sphere_plan(g["robot"], g["T_bb"], T_FLANGE_CAM, g["camera"], g["aim"], g["q_start"],
                                    points=VIEWS, orientation="varied", **g["check"])
    seen = [od.visible_corners(g["camera"], T, g["board_ij"], L.square_mm) for T in sphere.T_board_cam]
    info = od.InformationModel(g["robot"], g["camera"], L.square_mm, L.size_mm, T_FLANGE_CAM, g["T_bb"])
    B = info.factors(od.ViewSet(sphere.q, seen))
    today = od.criterion_value(problem.H0 + np.einsum("cnr,cmr->nm", B, B), problem.arm, problem.Q,
                               designed["criterion"])
    assert designed["design"].criterion < today


@pytest.mark.xdist_group("optimal_design")
def test_every_designed_pose_passed_the_plans_checks(geometry, designed):
    g, plan, pool = geometry, designed["plan"], designed["pool"]
    robot = g["robot"]
    margin = np.deg2rad(pd.DEFAULT_LIMIT_MARGIN_DEG)
    assert np.all(plan.q >= robot.limits[:, 0] + margin) and np.all(plan.q <= robot.limits[:, 1] - margin)
    T = np.linalg.inv(g["T_bb"]) @ fk_matrix(robot.params, plan.q) @ T_FLANGE_CAM
    np.testing.assert_allclose(T, plan.T_board_cam, atol=1e-9)   # the predicted pose is the arm's
    for Ti in plan.T_board_cam:
        ok, why = pd.window_in_view(g["camera"], Ti, pd.window_corners(pd.board_point_under(Ti), WINDOW))
        assert ok, why
        # within the sphere's geometry: the ball around the centre, the tilt cap
        assert np.linalg.norm(Ti[:3, 3] - designed["centre"].T_board_cam[0][:3, 3]) <= 75.0 + 1e-6
        assert np.rad2deg(np.arccos(np.clip(Ti[2, 2], -1, 1))) <= 20.0 + 1e-6
    # every chosen pose is one of the checked candidates, none twice
    assert set(plan.index.tolist()) <= set(pool.index.tolist()) and len(set(plan.index.tolist())) == VIEWS


@pytest.mark.xdist_group("optimal_design")
def test_the_design_is_a_function_of_its_inputs(geometry, designed):
    """A resumed or replayed run designs the same plan."""
    _, again, design = _design(geometry, designed["criterion"])
    np.testing.assert_array_equal(again.q, designed["plan"].q)
    assert design.criterion == designed["design"].criterion


def test_views_made_before_count_in_the_base(geometry):
    """The base information counts: with hand-eye-like views around the start made, the same
    budget reaches a lower criterion than from the centre alone (the same prior)."""
    g = geometry
    L = g["layout"]
    pool, problem = _problem(g, "a-optimal")
    q = g["q_start"] + np.deg2rad([[0, 0, 0, 0, a, b] for a in (-20, 0, 20) for b in (-40, 0, 40)])
    T = np.linalg.inv(g["T_bb"]) @ fk_matrix(g["robot"].params, q) @ T_FLANGE_CAM
    seen = [od.visible_corners(g["camera"], Ti, g["board_ij"], L.square_mm) for Ti in T]
    info = od.InformationModel(g["robot"], g["camera"], L.square_mm, L.size_mm, T_FLANGE_CAM, g["T_bb"])
    B = info.factors(od.ViewSet(q, seen))
    H_more = problem.H0 + np.einsum("cnr,cmr->nm", B, B)
    alone = od.select_views(problem.B, problem.H0, problem.arm, VIEWS, "a-optimal", Q=problem.Q)
    more = od.select_views(problem.B, H_more, problem.arm, VIEWS, "a-optimal", Q=problem.Q)
    assert more.base_criterion < alone.base_criterion and more.criterion < alone.criterion


def test_too_few_usable_candidates_is_a_kinematics_error(geometry):
    from armcal.cell_config.errors import KinematicsError

    g = geometry
    L = g["layout"]
    with pytest.raises(KinematicsError, match="pose design: only .* usable"):
        od.designed_sphere_plan(g["robot"], g["T_bb"], T_FLANGE_CAM, g["camera"], g["board_ij"], L.square_mm,
                                L.size_mm, g["aim"], g["q_start"], views=30, candidates=20, **g["check"])


# --- the routine setting -----------------------------------------------------------------------


def _settings(tmp_path, pose_design):
    from armcal.drivers.cell import load_cell

    cell = load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml")
    cell["routine"]["pose_design"] = pose_design
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return load_cell(str(path)).require_routine()


def test_the_setting_defaults_to_todays_sphere(tmp_path):
    from armcal.tools.routine.settings import RoutineSettings

    assert RoutineSettings().pose_design == "sphere"
    st = _settings(tmp_path, {"method": "d-optimal", "views": 16, "candidates": 300})
    assert (st.pose_design, st.design_views, st.design_candidates) == ("d-optimal", 16, 300)


@pytest.mark.parametrize("value, words", [
    ({"method": "e-optimal"}, "routine.pose_design.method: expected one of sphere, d-optimal, a-optimal, got "),
    ({"method": "a-optimal", "views": 9}, "routine.pose_design.views: expected an integer >= 10, got 9"),
    ({"views": 50, "candidates": 40}, "routine.pose_design.candidates: expected at least routine.pose_design.views"),
    ({"budget": 10}, "routine.pose_design.budget: unknown key (expected one of candidates, max_roll_deg, "
                      "method, region, views)"),
    ("a-optimal", "routine.pose_design: expected a mapping"),
])
def test_a_bad_setting_is_one_line_naming_the_key(tmp_path, value, words):
    with pytest.raises(ConfigError) as exc:
        _settings(tmp_path, value)
    message = str(exc.value)
    assert words in message and "\n" not in message and "cell.yaml" in message


def test_a_bad_setting_stops_armcal_run_before_anything(tmp_path, capsys):
    from armcal.tools import run

    cell = load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml")
    cell["routine"]["pose_design"] = {"method": "optimal"}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    session = tmp_path / "s"
    assert run.main(["--cell", str(path), "--session", str(session), "--dry-run", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "routine.pose_design.method" in err[0] and "Traceback" not in err[0]
    assert not session.exists()


def test_the_dry_run_plans_the_designed_sphere(tmp_path, capsys):
    """routine.pose_design reaches the routine's sphere plan: the dry run lists the designed poses."""
    from armcal.tools import run

    cell = load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml")
    cell["routine"]["pose_design"] = {"method": "a-optimal", "views": 10, "candidates": 120}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    assert run.main(["--cell", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    sphere = out[out.index("== sphere:"):]
    sphere = sphere[:sphere.index("== verification")] if "== verification" in sphere else sphere
    assert sphere.count("designed ") == 10 and "pose design a-optimal: 10 of" in out


def test_the_summary_advises_twice_the_designed_views():
    """With a designed sphere, "more views" names routine.pose_design.views, not the sphere's points."""
    from armcal.tools.routine.settings import RoutineSettings
    from armcal.tools.routine.summary import summary_items

    from .test_run_summary import _budget, _data

    data = _data()
    data["joint"]["error_budget"] = _budget(print_scale=0.02, camera=0.0, corner_noise=0.8, arm_scatter=0.1)
    text = dict(summary_items(data, RoutineSettings(pose_design="a-optimal", design_views=16)))["limited by"]
    assert text.endswith("with twice the designed views (routine.pose_design.views: 32): expected 0.0133 mm")
    assert "routine.sphere.points" not in text


def test_the_designed_sphere_keeps_to_the_cells_narrower_joint_limits(tmp_path, capsys):
    """The cell's safety limits (narrower than the robot file's) bound every designed target,
    as they bound today's sphere (test_cli_run.py): the design plans on the controller's limits."""
    from armcal.tools import run

    cell = load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml")
    cell["safety"]["joint_limits_deg"] = [[-170, 170], [-90, 150], [-150, 150], [-180, 180], [-125, 125], [-8, 8]]
    cell["routine"]["hand_eye"] = {"joint6_deg": [-6, -3, 0, 3], "joint5_deg": [-45, -20, 0, 20, 45]}
    cell["routine"]["pose_design"] = {"method": "d-optimal", "views": 10, "candidates": 200}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    assert run.main(["--cell", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    sphere = out[out.index("== sphere:"):out.index("== verification")]
    q6 = [float(line.split("q = [")[1].split("]")[0].split(",")[5]) for line in sphere.splitlines()
          if "designed " in line and "q = [" in line]
    assert len(q6) == 10 and max(abs(v) for v in q6) <= 8 - 2 + 1e-9    # the limit less the planning margin
    assert "joint 6 would be at" in sphere       # candidates beyond it were dropped, with the reason
