"""Simulate any arm: the start pose, the board and the camera mount derived from the arm's reach
(drivers/sim/placement.py), for every shipped robot file, and the whole routine on sim-ur10e.yaml,
whose simulation section names none of them."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from armcal.calibration.kinematics import fk_robot
from armcal.calibration.pose_design import board_point_under, sphere_plan
from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.cell_config import load_robot, load_yaml
from armcal.drivers.cell import parse_cell
from armcal.drivers.sim.placement import CHECK_VIEWS, derive_placement, flange_outward_sign
from armcal.drivers.sim.world import SimulatedWorld

ROBOTS = sorted(p.name for p in (CELL_CONFIG_ROOT / "robots").glob("*.yaml"))


@pytest.mark.parametrize("name", ROBOTS)
def test_the_derived_start_pose_looks_down_at_the_board_with_the_sphere_in_reach(name):
    robot = load_robot(f"robots/{name}")
    p = derive_placement(robot, distance_mm=300.0, radius_mm=75.0)
    assert robot.within_limits(p.q_start_rad)
    assert p.reachable_views == CHECK_VIEWS
    R, t = fk_robot(robot, p.q_start_rad[None])
    T_base_cam = np.eye(4)
    T_base_cam[:3, :3], T_base_cam[:3, 3] = R[0], t[0]
    T_base_cam = T_base_cam @ p.T_flange_cam
    np.testing.assert_allclose(T_base_cam[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)       # straight down
    np.testing.assert_allclose(T_base_cam[:3, 3] - [0.0, 0.0, 300.0], p.board_centre_base_mm, atol=1e-3)
    # the camera looks out of the flange, away from the wrist
    assert flange_outward_sign(robot) * p.T_flange_cam[2, 2] > 0
    assert 0.3 * p.reach_mm < np.hypot(*p.board_centre_base_mm[:2]) < 0.7 * p.reach_mm


def _cell_for(robot_file: str) -> dict:
    cell = load_yaml(CELL_CONFIG_ROOT / "cells" / "sim-ur10e.yaml")
    cell["robot"] = f"robots/{robot_file}"
    return cell


@pytest.mark.parametrize("name", ["edv6007.yaml", "kuka_kr16_2.yaml", "abb_irb2600_12_165.yaml",
                                  "fanuc_lrmate200id.yaml", "ur3e.yaml", "yaskawa_gp7.yaml"])
def test_the_routines_sphere_plan_is_reachable_in_the_derived_world(name):
    """The world the cell builds (chain frames: a robot file's base and flange transforms are
    dropped there) puts the board under the camera, and the routine's own plan of the 94
    tilted and rolled sphere views reaches nearly all of them."""
    source = str(CELL_CONFIG_ROOT / "cells" / "sim-ur10e.yaml")
    world = SimulatedWorld.from_cell(parse_cell(_cell_for(name), source))
    q0 = world.arm.true_joints()
    T_board_cam = world.T_board_cam_at(q0)
    assert T_board_cam[2, 3] == pytest.approx(-300.0, abs=10.0)   # 300 mm in front (the true arm: its errors)
    aim = board_point_under(T_board_cam)
    w, h = world.layout.size_mm
    assert 0.4 * w < aim[0] < 0.6 * w and 0.4 * h < aim[1] < 0.6 * h          # over its centre
    _, plan = sphere_plan(world.robot, world.T_base_board, world.T_flange_cam, world.render_camera,
                          aim, q0, orientation="varied")
    assert len(plan) >= 90, plan.dropped[:5]


def test_a_given_key_is_kept_and_the_others_derived():
    cell = _cell_for("ur10e.yaml")
    cell["simulation"]["flange_cam"] = {"translation_mm": [0.0, 30.0, 60.0], "rotation_deg": [0.0, 0.0, 0.0]}
    world = SimulatedWorld.from_cell(parse_cell(cell, str(CELL_CONFIG_ROOT / "cells" / "sim-ur10e.yaml")))
    np.testing.assert_allclose(world.T_flange_cam[:3, 3], [0.0, 30.0, 60.0])
    assert world.T_board_cam_at(world.arm.true_joints())[2, 3] == pytest.approx(-300.0, abs=10.0)


@pytest.mark.long_run
def test_the_whole_routine_on_sim_ur10e(tmp_path, small_cell, at_half_resolution, recorded_run,
                                       true_error_is_well_below_nominal):
    """``armcal run`` end to end on the UR10e cell whose layout is derived (reduced routine, the
    camera at half resolution): the TRUE error at any flange point falls from the nominal's to
    at most 0.05 mm (issue 21's target), and to under a fifth of nominal over twice the region."""
    run = recorded_run(tmp_path, at_half_resolution(small_cell(tmp_path, "sim-ur10e.yaml")))
    assert run["code"] == 0, run["out"][-5:]
    data = json.loads((run["session"] / "results" / "results.json").read_text())
    # measured at half resolution: 0.4554 -> 0.0113 mm (twice the region 0.9101 -> 0.0330 mm)
    true_error_is_well_below_nominal(data["truth"], ratio=0.2, limit_mm=0.05)


def test_the_shipped_ur10e_cell_names_no_layout():
    sim = yaml.safe_load(Path(CELL_CONFIG_ROOT / "cells" / "sim-ur10e.yaml").read_text())["simulation"]
    assert not {"start_joints_deg", "board_centre_base_mm", "flange_cam"} & set(sim)
