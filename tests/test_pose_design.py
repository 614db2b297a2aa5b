"""Pose design on the simulated cell's geometry: every plan within limits, the window predicted
in view, the sphere where it should be, travel order shorter than the lattice order."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armcal.calibration import pose_design as pd
from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.vision.camera_model import CameraModel
from armcal.cell_config.errors import KinematicsError

T_FLANGE_CAM = np.eye(4)
T_FLANGE_CAM[:3, :3] = np.diag([1.0, -1.0, -1.0])      # rotation vector (180, 0, 0) deg
T_FLANGE_CAM[:3, 3] = [40.0, 0.0, -50.0]
T_BASE_BOARD = np.eye(4)
T_BASE_BOARD[:3, :3] = Rotation.from_euler("z", 1.5, degrees=True).as_matrix() @ np.diag(
    [1.0, -1.0, -1.0])
T_BASE_BOARD[:3, 3] = [500.0, 0.0, 496.0]              # board origin at its centre here
BOARD_EXTENT = (-570.0, 570.0, -370.0, 370.0)          # the default 1140 x 740 mm board
WINDOW = (200.0, 100.0)                                 # a 4 x 9 window of 20 mm + 1 square
Q_START = np.zeros(6)


@pytest.fixture(scope="module")
def camera():
    return CameraModel((1920, 1080), [[554.26, 0, 959.5], [0, 554.26, 539.5], [0, 0, 1]],
                       [-0.035, 0.0045, 0.0002, -0.0001, 0.0])


@pytest.fixture(scope="module")
def robot():
    from armcal.cell_config import ROOT, load_robot

    return load_robot(ROOT / "robots" / "edv6007.yaml")


def aim(robot):
    """The board point under the camera's optical axis at the start configuration."""
    T0 = np.linalg.inv(T_BASE_BOARD) @ fk_matrix(robot.params, Q_START)[0] @ T_FLANGE_CAM
    return pd.board_point_under(T0)


def check_plan(robot, camera, plan):
    """The invariants of every plan: inside the limits, and the predicted pose is what the
    nominal arm really gives, with the window under the optical axis in view."""
    assert robot.within_limits(plan.q).all()
    T = np.linalg.inv(T_BASE_BOARD) @ fk_matrix(robot.params, plan.q) @ T_FLANGE_CAM
    np.testing.assert_allclose(T, plan.T_board_cam, atol=1e-9)
    for Ti in plan.T_board_cam:
        under = pd.board_point_under(Ti)
        ok, why = pd.window_in_view(camera, Ti, pd.window_corners(under, WINDOW))
        assert ok, why


@pytest.mark.parametrize("orientation", ["fixed", "varied"])
def test_sphere_plan(robot, camera, orientation):
    centre, plan = pd.sphere_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, aim(robot), Q_START,
                                  orientation=orientation, window_size_mm=WINDOW,
                                  board_extent_mm=BOARD_EXTENT)
    assert len(centre) == 1 and len(plan) == 94 and not plan.dropped
    check_plan(robot, camera, centre)
    check_plan(robot, camera, plan)
    Tc = centre.T_board_cam[0]
    assert -Tc[2, 3] == pytest.approx(300.0, abs=1e-5)           # 300 mm above the board
    assert Tc[:3, 2] @ [0, 0, 1.0] == pytest.approx(1.0, abs=1e-9)  # looking along board +z
    p = plan.T_board_cam[:, :3, 3]
    r = np.linalg.norm(p - Tc[:3, 3], axis=1)
    np.testing.assert_allclose(r, 75.0, atol=1e-4)              # on the 75 mm sphere
    assert np.all((-p[:, 2] > 224.9) & (-p[:, 2] < 375.1))
    assert np.linalg.norm(p.mean(axis=0) - Tc[:3, 3]) < 2.0      # spread evenly around it
    assert sorted(plan.index) == list(range(94))
    tilt = np.rad2deg(np.arccos(np.clip(plan.T_board_cam[:, 2, 2], -1, 1)))
    if orientation == "fixed":
        assert tilt.max() < 1e-6
    else:
        assert tilt.max() <= 20.0 + 1e-6 and tilt.std() > 3.0
    lattice = np.argsort(plan.index)
    assert pd.path_length(plan.q, centre.q[0], robot.max_speed) < 0.5 * pd.path_length(
        plan.q[lattice], centre.q[0], robot.max_speed)


def test_order_for_travel_is_a_permutation_that_shortens(robot):
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (40, 6))
    order = pd.order_for_travel(q, np.zeros(6))
    assert sorted(order) == list(range(40))
    assert pd.path_length(q[order], np.zeros(6)) < 0.7 * pd.path_length(q, np.zeros(6))


def test_unreachable_and_invisible_poses_are_dropped_with_reasons(robot, camera):
    tight = robot.with_params(robot.params)
    tight.limits = robot.limits.copy()
    tight.limits[0] = np.deg2rad([-3.0, 3.0])                    # joint 1 nearly locked
    centre, plan = pd.sphere_plan(tight, T_BASE_BOARD, T_FLANGE_CAM, camera, aim(robot), Q_START,
                                  window_size_mm=WINDOW, radius_mm=150.0, points=30)
    assert 0 < len(plan) < 30
    assert all("joint 1 would be at" in why for _, why in plan.dropped)
    assert tight.within_limits(plan.q).all()
    # An aim point near the board edge: the window would fall off the board.
    edge = np.array([40.0, 340.0, 0.0])
    T = pd.centre_pose(edge, 300.0)[None]
    kept = pd.plan_camera_poses(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, T, Q_START,
                                window_size_mm=WINDOW, board_extent_mm=BOARD_EXTENT)
    assert len(kept) == 0 and "board edge" in kept.dropped[0][1]
    with pytest.raises(KinematicsError, match="only 0 of 1"):
        kept.require(1, "test")
    # A window too large for the image is refused before any motion.
    big = pd.plan_camera_poses(robot, T_BASE_BOARD, T_FLANGE_CAM, camera,
                               pd.centre_pose(aim(robot), 300.0)[None], Q_START,
                               window_size_mm=(900.0, 900.0))
    assert len(big) == 0 and "leaves the image" in big.dropped[0][1]
    # Far beyond the arm's reach.
    far = pd.plan_camera_poses(robot, T_BASE_BOARD, T_FLANGE_CAM, camera,
                               pd.centre_pose(aim(robot), 3000.0)[None], Q_START)
    assert len(far) == 0 and "out of reach" in far.dropped[0][1]


def test_hand_eye_plan(robot, camera):
    p6, p5 = pd.hand_eye_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, Q_START)
    assert len(p6) == 7 and len(p5) == 7
    check_plan(robot, camera, p6)
    check_plan(robot, camera, p5)
    np.testing.assert_allclose(np.rad2deg(p6.q[:, 5]), [-60, -40, -20, 0, 20, 40, 60])
    assert np.ptp(p6.q[:, :5], axis=0).max() == 0 and np.ptp(p5.q[:, [0, 1, 2, 3, 5]],
                                                              axis=0).max() == 0
    with pytest.raises(KinematicsError, match="joint-5 sweep"):
        pd.hand_eye_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, Q_START,
                         joint5_deg=(100, 110, 120, 130, 140))


def test_board_moves_plan_is_straight_in_base(robot, camera):
    px, sx, py, sy = pd.board_moves_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, Q_START,
                                         travel_mm=120.0, steps=7, window_size_mm=WINDOW)
    for plan, s, axis in ((px, sx, 0), (py, sy, 1)):
        assert len(plan) == 7
        check_plan(robot, camera, plan)
        T = fk_matrix(robot.params, plan.q)
        expected = np.tile([500.0, 0.0, 846.0], (7, 1))
        expected[:, axis] += s
        np.testing.assert_allclose(T[:, :3, 3], expected, atol=1e-5)
        np.testing.assert_allclose(T[:, :3, :3], np.broadcast_to(np.eye(3), (7, 3, 3)),
                                   atol=1e-8)
    np.testing.assert_allclose(sx, np.linspace(-60, 60, 7))


def test_verification_plan_is_fresh(robot, camera):
    centre, sphere = pd.sphere_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, aim(robot), Q_START,
                                    window_size_mm=WINDOW)
    ver = pd.verification_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, centre.T_board_cam[0],
                               centre.q[0], points=20, window_size_mm=WINDOW)
    assert len(ver) == 20
    check_plan(robot, camera, ver)
    pv, ps = ver.T_board_cam[:, :3, 3], sphere.T_board_cam[:, :3, 3]
    gap = np.min(np.linalg.norm(pv[:, None] - ps[None], axis=2), axis=1)
    assert gap.min() > 0.5                                        # none repeats a fit pose
    r = np.linalg.norm(pv - centre.T_board_cam[0, :3, 3], axis=1)
    assert r.max() <= 75.0 + 1e-4 and r.min() < 60.0             # inside the ball too


def test_intrinsics_plan(robot, camera):
    guess = pd.guess_camera((1920, 1080), 120.0)
    assert guess.camera_matrix[0, 0] == pytest.approx(554.26, abs=0.01)
    plan = pd.intrinsics_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, guess, aim(robot), Q_START,
                              window_size_mm=WINDOW, board_extent_mm=BOARD_EXTENT)
    assert 15 <= len(plan) <= 25
    check_plan(robot, camera, plan)
    z = plan.T_board_cam[:, :3, 2]
    tilt = np.rad2deg(np.arccos(np.clip(z[:, 2], -1, 1)))
    depth = np.array([np.linalg.norm(pd.board_point_under(T) - T[:3, 3])
                      for T in plan.T_board_cam])
    assert tilt.max() > 30.0 and depth.min() < 200.0 and depth.max() > 390.0
    roll = np.rad2deg(np.arctan2(plan.T_board_cam[:, 1, 0], plan.T_board_cam[:, 0, 0]))
    assert np.ptp(roll) > 60.0


def test_fibonacci_sphere_is_even():
    u = pd.fibonacci_sphere(94)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0)
    assert np.linalg.norm(u.mean(axis=0)) < 0.02
    d = np.linalg.norm(u[:, None] - u[None], axis=2) + 10 * np.eye(94)
    nearest = d.min(axis=1)
    assert nearest.min() / nearest.max() > 0.6


def test_board_pose_estimate_for_planning(robot):
    p6, _ = pd.hand_eye_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, pd.guess_camera((1920, 1080),
                                                                                120.0), Q_START)
    rng = np.random.default_rng(0)
    T_meas = p6.T_board_cam.copy()
    T_meas[:, :3, 3] += rng.normal(0, 0.02, (len(p6), 3))
    T = pd.estimate_T_base_board(robot, p6.q, T_meas, T_FLANGE_CAM)
    assert np.abs(T[:3, 3] - T_BASE_BOARD[:3, 3]).max() < 0.05
    assert np.rad2deg(Rotation.from_matrix(T[:3, :3].T @ T_BASE_BOARD[:3, :3]).magnitude()) < 1e-3
    R_other = Rotation.from_euler("z", 2.0, degrees=True).as_matrix() @ T_BASE_BOARD[:3, :3]
    T2 = pd.estimate_T_base_board(robot, p6.q, T_meas, T_FLANGE_CAM, R_base_board=R_other)
    np.testing.assert_allclose(T2[:3, :3], R_other)
    # The given rotation is kept and the translation re-derived: camera centres still agree.
    p_base = (fk_matrix(robot.params, p6.q) @ T_FLANGE_CAM)[:, :3, 3]
    p_pred = T_meas[:, :3, 3] @ R_other.T + T2[:3, 3]
    assert np.abs(p_pred - p_base).max() < 15.0


def test_a_board_that_must_stay_whole_drops_every_pose_whose_view_loses_any_of_it(robot, camera):
    """window_board_mm: fixed board points (a chessboard's outline) in view in every pose, in
    the hand-eye sweeps as in the IK plans; a pose that loses one corner of it is dropped,
    naming the points."""
    centre = aim(robot)
    outline = pd.window_corners(centre, (320.0, 220.0))       # a 300 x 200 mm board, 10 mm around
    joint5 = (-45, -30, -20, -10, 0, 10, 20, 30, 45)
    p6, p5 = pd.hand_eye_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, Q_START, joint5_deg=joint5,
                              window_size_mm=None, window_board_mm=outline, window_board_what="whole board")
    kept = [int(round(v)) for v in np.rad2deg(p5.q[:, 4])]
    assert 0 in kept and -45 not in kept and 45 not in kept and len(kept) < len(joint5)
    assert all(why.startswith("whole board leaves the image") for _, why in p5.dropped), p5.dropped
    for Ti in [*p5.T_board_cam, *p6.T_board_cam]:      # what is kept holds the whole outline
        assert pd.window_in_view(camera, Ti, outline)[0]
    # the same tilts without the outline: every one is kept (the window under the axis suffices)
    _, p5_window = pd.hand_eye_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, Q_START, joint5_deg=joint5,
                                    window_size_mm=WINDOW)
    assert len(p5_window) == len(joint5)
    # the IK plans: a sphere too close for the outline keeps fewer poses than one far enough
    near = pd.sphere_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, centre, Q_START, distance_mm=150.0,
                          points=20, orientation="varied", window_size_mm=None, window_board_mm=outline,
                          window_board_what="whole board")[1]
    far = pd.sphere_plan(robot, T_BASE_BOARD, T_FLANGE_CAM, camera, centre, Q_START, distance_mm=300.0,
                         points=20, orientation="varied", window_size_mm=None, window_board_mm=outline,
                         window_board_what="whole board")[1]
    assert len(near) < len(far) and any("whole board leaves the image" in why for _, why in near.dropped)
