"""The simulated arm (motion, settling, faults, e-stop, noise) and the simulated world's frames."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.joint.synthetic import level_board
from armcal.calibration.kinematics import fk_matrix
from armcal.cell_config.errors import ConfigError
from armcal.drivers.cell import parse_cell
from armcal.drivers.controller.base import CommandResult
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.world import SimulatedWorld


class ManualClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def arm(edv6007, clock):
    return SimulatedArm(edv6007.limits, clock=clock, settle_time_s=0.2)


def test_synchronous_move_at_limited_speed_then_settles(arm, clock):
    assert arm.command_move([20.0, -10.0, 0, 0, 0, 5.0], 10.0) == CommandResult.OK   # 2 s
    clock.t = 1.0
    assert np.allclose(arm.read_joints_deg(), [10.0, -5.0, 0, 0, 0, 2.5])
    st = arm.status()
    assert st.moving and not st.in_position
    clock.t = 2.1                        # arrived, still settling
    st = arm.status()
    assert not st.moving and not st.in_position
    assert np.allclose(arm.read_joints_deg(), [20.0, -10.0, 0, 0, 0, 5.0])
    clock.t = 2.25
    assert arm.status().in_position


def test_controller_rules(arm, clock, edv6007):
    assert arm.command_move([0, 170.0, 0, 0, 0, 0], 10.0) == CommandResult.OUT_OF_RANGE
    assert arm.command_move([0, 0, 0, 0, 0, 0], 0.0) == CommandResult.BAD_VALUE
    arm.sim_set_remote_mode(False)
    assert arm.command_move([1, 0, 0, 0, 0, 0], 10.0) == CommandResult.NOT_REMOTE
    assert not arm.status().ready
    arm.sim_set_remote_mode(True)
    arm.command_move([10.0, 0, 0, 0, 0, 0], 10.0)
    clock.t = 0.5
    arm.sim_press_estop()
    clock.t = 5.0
    assert np.allclose(arm.read_joints_deg(), [5.0, 0, 0, 0, 0, 0])     # halted where it was
    st = arm.status()
    assert st.estop and not st.ready and not st.in_position
    assert arm.command_move([6.0, 0, 0, 0, 0, 0], 10.0) == CommandResult.ESTOP
    arm.sim_release_estop()
    arm.sim_inject_fault(77)
    assert arm.status().fault_code == 77
    assert arm.command_move([6.0, 0, 0, 0, 0, 0], 10.0) == CommandResult.FAULT
    assert arm.command_reset_fault() == CommandResult.OK
    assert arm.command_move([6.0, 0, 0, 0, 0, 0], 10.0) == CommandResult.OK


def test_stop_halts_mid_move(arm, clock):
    arm.command_move([0, 0, 40.0, 0, 0, 0], 20.0)
    clock.t = 1.0
    arm.command_stop()
    clock.t = 3.0
    assert np.allclose(arm.read_joints_deg(), [0, 0, 20.0, 0, 0, 0])


def test_reading_noise_is_seeded_and_has_the_configured_size(edv6007, clock):
    """One noise draw per move, of the configured size: every reading between two moves is the
    same, so the readings do not depend on how often the controller is polled."""
    a = SimulatedArm(edv6007.limits, clock=clock, joint_noise_deg=0.01, seed=3)
    b = SimulatedArm(edv6007.limits, clock=clock, joint_noise_deg=0.01, seed=3)
    readings = []
    for arm in (a, b):
        at_rest = []
        for m in range(400):
            arm.command_move([0.0, 0.0, 0.0, 0.0, 0.0, 1.0 if m % 2 else -1.0], 50.0)
            clock.t += 1.0
            at_rest.append(arm.read_joints_deg() - [0, 0, 0, 0, 0, 1.0 if m % 2 else -1.0])
            assert np.array_equal(arm.read_joints_deg(), arm.read_joints_deg())   # polled again: the same
        readings.append(np.array(at_rest))
    assert np.array_equal(readings[0], readings[1])
    assert 0.009 < readings[0].std() < 0.011
    assert np.allclose(a.true_joints()[:5], 0.0)


def _arm_with_every_draw(edv6007, clock, seed=11):
    from armcal.drivers.sim.arm import ArmErrors

    return SimulatedArm(edv6007.limits, clock=clock, joint_noise_deg=0.01, seed=seed, settle_time_s=0.05,
                        errors=ArmErrors(repeatability_deg=0.002, backlash_deg=0.006))


MOVES_DEG = ([2.0, -3.0, 1.0, 4.0, -2.0, 5.0], [-1.0, 2.0, 3.0, -4.0, 1.0, -2.0], [3.0, 1.0, -2.0, 2.0, 4.0, 1.0])


def _draws_after_each_move(arm, clock, between=lambda: None):
    """(moves, 2, 6): the link's offset from the motor (scatter and backlash, rad) and the
    reading's from the command (deg), after each move of MOVES_DEG has settled."""
    out = []
    for q in MOVES_DEG:
        between()
        assert arm.command_move(q, 30.0) == CommandResult.OK
        clock.t += 1.0
        out.append([arm.true_joints() - arm.motor_joints(), arm.read_joints_deg() - q])
    return np.array(out)


def test_every_draw_of_the_arm_is_a_function_of_the_seed_and_the_move(edv6007, clock):
    """The repeatability scatter and the reading noise of move m are the same whatever was
    asked of the arm before it: status polls and readings (as many as a controller under load
    makes while it waits), a refused move, readings taken in another order. A regression test
    of issue 24: the reading noise was drawn per reading, so the readings depended on how many
    status polls the run's timing made."""
    plain = _draws_after_each_move(_arm_with_every_draw(edv6007, clock), clock)
    busy_arm = _arm_with_every_draw(edv6007, clock)

    def poll_a_lot():
        for _ in range(37):
            busy_arm.status()
            busy_arm.read_joints_deg()
            clock.t += 0.01
        assert busy_arm.command_move([0, 170.0, 0, 0, 0, 0], 10.0) == CommandResult.OUT_OF_RANGE

    busy = _draws_after_each_move(busy_arm, clock, poll_a_lot)
    assert np.array_equal(plain, busy)
    assert np.abs(plain[:, 0]).max() > 0 and np.abs(plain[:, 1]).max() > 0     # there are draws to compare
    assert not np.array_equal(plain[0], plain[1])                              # a new draw per move
    other_seed = _draws_after_each_move(_arm_with_every_draw(edv6007, clock, seed=12), clock)
    assert not np.array_equal(plain, other_seed)


class Layout:                       # what the world needs of a BoardLayout
    square_mm, rows, cols = 10.0, 20, 30

    @property
    def size_mm(self):
        return self.cols * self.square_mm, self.rows * self.square_mm


def sim_cell():
    return {"robot": "robots/edv6007.yaml", "simulation": {
        "seed": 5, "error_set": {"length_sigma_mm": 0.5, "angle_sigma_deg": 0.05},
        "board_centre_base_mm": [500.0, 0.0, 496.0], "board_yaw_deg": 1.5, "board_tilt_deg": 0.02,
        "flange_cam": {"translation_mm": [40.0, 0.0, -50.0], "rotation_deg": [180.0, 0.0, 0.0]},
        "time_scale": 10.0}}


def test_world_frames(edv6007):
    world = SimulatedWorld.from_cell(parse_cell(sim_cell(), "sim.yaml"), robot=edv6007, layout=Layout())
    # the error set is there, seeded, with beta only where the robot has one
    err = world.error_set
    assert np.all(err[~edv6007.has_beta, 4] == 0) and np.any(err[:, 1:3] != 0)
    again = SimulatedWorld.from_cell(parse_cell(sim_cell(), "sim.yaml"), robot=edv6007, layout=Layout())
    assert np.array_equal(err, again.error_set)
    # board: centre of the squares at the configured point, z pointing down
    T = world.T_base_board
    centre = T @ np.array([150.0, 100.0, 0.0, 1.0])
    assert np.allclose(centre[:3], [500.0, 0.0, 496.0])
    assert T[2, 2] < -0.9999
    yaw = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    assert yaw == pytest.approx(1.5)
    # camera at q = 0: above the board looking down its z axis, about 846-50-496 = 300 mm away
    T_bc = world.T_board_cam_at(np.zeros(6))
    assert T_bc[2, 3] == pytest.approx(-300.0, abs=3.0)
    assert T_bc[:3, 2] @ np.array([0, 0, 1.0]) > 0.999          # camera z along board z
    expected = np.linalg.inv(T) @ fk_matrix(world.true_robot.params, np.zeros((1, 6)))[0] @ world.T_flange_cam
    assert np.allclose(T_bc, expected)
    assert np.allclose(world.T_board_cam(), T_bc)             # the arm is at zero


def test_world_config_errors(edv6007):
    cell = sim_cell()
    cell["simulation"]["board_yaw"] = 1
    with pytest.raises(ConfigError, match="sim.yaml: simulation.board_yaw: unknown key"):
        SimulatedWorld.from_cell(parse_cell(cell, "sim.yaml"), robot=edv6007, layout=Layout())
    cell = sim_cell()
    cell["simulation"]["board_centre_base_mm"] = [1, 2]
    with pytest.raises(ConfigError, match="board_centre_base_mm: expected a list of 3"):
        SimulatedWorld.from_cell(parse_cell(cell, "sim.yaml"), robot=edv6007, layout=Layout())


def test_level_board_pose_tilt():
    T = level_board([0, 0, 0], 0.0, 1.0, (100.0, 100.0))
    assert np.degrees(np.arccos(-T[2, 2])) == pytest.approx(1.0)
