"""The routine's unidirectional approach: every measurement pose reached with every joint
moving positive, so the simulated gearbox's play is taken up the same way at every pose."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from armcal.drivers.cell import load_cell, open_controller, parse_cell, read_cell_data
from armcal.drivers.sim.controller import start_sim_controller
from armcal.drivers.sim.world import SimulatedWorld
from armcal.tools.routine.observe import Observer


@pytest.fixture
def sim_cell():
    """The realistic cell with a fast simulated arm, no repeatability scatter (so that only the
    backlash separates two visits of the same pose) and a large play to see."""
    cell, source = read_cell_data("cells/sim-edv6007.yaml")
    cell = copy.deepcopy(cell)
    cell["simulation"]["time_scale"] = 500.0
    cell["simulation"]["arm"]["repeatability_deg"] = 0.0
    cell["simulation"]["arm"]["backlash_deg"] = 0.01
    return parse_cell(cell, source)


class _UntouchedCamera:
    """Stands in for the camera: moving the arm must not ask the camera anything (a simulated
    camera learns from the simulated arm which move a frame follows; nothing tells it)."""

    def __getattr__(self, name):
        raise AssertionError(f"the observer used camera.{name} while it only moved the arm")


def _visit(sim, ctrl, approach_deg, start_deg, pose_deg):
    """Move straight to ``start_deg``, then to ``pose_deg`` through the observer; the links
    (6,) rad where they end up, and the moves the arm received."""
    observer = Observer(ctrl, camera=_UntouchedCamera(), measure=None, sleep=lambda s: None,
                        approach_rad=np.deg2rad(approach_deg))
    observer.move_to(np.deg2rad(start_deg))
    n_before = len(sim.arm.command_log)
    observer.approach(np.deg2rad(pose_deg))
    moves = [np.array(args[0]) for kind, args in sim.arm.command_log[n_before:] if kind == "move"]
    return sim.arm.true_joints(), moves


def test_approach_from_below_takes_up_the_play_the_same_way_from_anywhere(sim_cell):
    cell = sim_cell
    pose = np.array([10.0, -20.0, 15.0, 5.0, 30.0, -10.0])
    above, below = pose + 4.0, pose - 4.0
    with start_sim_controller(cell) as sim:
        ctrl = open_controller(sim.controller_cell(cell), connect=False)
        try:
            ctrl.connect()
            from_above, moves_above = _visit(sim, ctrl, 0.5, above, pose)
            from_below, moves_below = _visit(sim, ctrl, 0.5, below, pose)
            straight_above, _ = _visit(sim, ctrl, 0.0, above, pose)
            straight_below, _ = _visit(sim, ctrl, 0.0, below, pose)
        finally:
            ctrl.close()
    # through pose - 0.5 deg, then the pose: the last move is positive in every joint
    for moves in (moves_above, moves_below):
        np.testing.assert_allclose(moves[-2], pose - 0.5, atol=1e-3)
        np.testing.assert_allclose(moves[-1], pose, atol=1e-3)
    # the links end at the same place whichever side the arm came from ...
    np.testing.assert_allclose(from_above, from_below, atol=1e-12)
    # ... at the motor angle minus half the play (gravity sag aside, the same at both)
    straight = straight_above - straight_below
    np.testing.assert_allclose(np.rad2deg(straight), 0.01, atol=1e-9)
    np.testing.assert_allclose(from_below, straight_below, atol=1e-12)


def test_the_approach_stays_inside_the_joint_limits(sim_cell):
    cell = sim_cell
    with start_sim_controller(cell) as sim:
        ctrl = open_controller(sim.controller_cell(cell), connect=False)
        try:
            ctrl.connect()
            lo_deg = np.rad2deg(ctrl.limits.joint_limits_rad[:, 0])
            pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            pose[0] = lo_deg[0] + 0.2          # closer to the limit than the approach distance
            _, moves = _visit(sim, ctrl, 0.5, np.zeros(6), pose)
        finally:
            ctrl.close()
    np.testing.assert_allclose(moves[-2][0], lo_deg[0], atol=1e-3)   # clipped to the limit
    np.testing.assert_allclose(moves[-2][1:], pose[1:] - 0.5, atol=1e-3)
    assert np.all(np.array(moves) >= lo_deg - 1e-9)


def test_mean_position_sample_leaves_out_the_scatter_only():
    """``sample(scatter=False)`` is the mean over repeated visits: the average of many
    scattered visits converges to it, and it keeps the backlash and the gravity sag."""
    world = SimulatedWorld.from_cell(load_cell("cells/sim-edv6007.yaml"))
    q = np.deg2rad(np.array([[10.0, -20.0, 15.0, 5.0, 30.0, -10.0]]))
    mean = world.sample(q, approach=1.0, scatter=False, rng=np.random.default_rng(0))
    visits = world.sample(np.repeat(q, 4000, axis=0), approach=1.0, rng=np.random.default_rng(1))
    sigma = np.deg2rad(world.arm_errors.repeatability_deg)
    assert sigma > 0
    np.testing.assert_allclose(visits.q_true_rad.mean(axis=0), mean.q_true_rad[0], atol=5 * sigma / np.sqrt(4000))
    assert visits.q_true_rad.std(axis=0) == pytest.approx(np.full(6, sigma), rel=0.05)
    expected = (q[0] - 0.5 * np.deg2rad(world.arm_errors.backlash_deg)
                + world.arm_errors.gravity_deflection(world.true_robot.params, q)[0])
    np.testing.assert_allclose(mean.q_true_rad[0], expected, atol=1e-15)
