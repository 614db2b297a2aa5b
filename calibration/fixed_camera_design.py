"""Poses for a fixed camera (eye-to-hand): the board on the flange carried through views of it.

The relative views are pose_design's (a camera pose ``T_board_cam`` wanted relative to the
board: step 0's tilted and rolled views, the varied sphere, the fresh verification ball); with
the camera fixed at ``T_base_cam`` and the board at ``T_flange_board`` on the flange, the flange
must be at::

    T_base_flange = T_base_cam @ inv(T_board_cam) @ inv(T_flange_board)

Each target is solved on the NOMINAL arm (the controller's joint limits, with a margin; a branch
jump refused) and its view predicted from the solution's nominal FK and checked with the camera
model (the board's outline, or the window under the optical axis, in the image with a margin),
exactly as :func:`armcal.calibration.pose_design.plan_camera_poses` checks a camera on the
flange. The diversity of joint configurations comes from the views: the sphere's 75 mm and 25
degrees of tilt and 40 of roll move the flange through all six joints.

::

    T_bc = estimate_T_base_cam(robot, q, T_board_cam_measured, T_flange_board)
    centre, sphere = fixed_camera_sphere_plan(robot, T_bc, T_fb, camera, aim, q_start, ...)

Units: mm, rad. ``T_a_b`` maps points from b to a. Arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .kinematics import fk_matrix
from .pose_design import (
    DEFAULT_LIMIT_MARGIN_DEG,
    DEFAULT_MARGIN_PX,
    INTRINSICS_VIEWS,
    Plan,
    _solve_wanted,
    _take,
    centre_pose,
    checked_plan,
    intrinsics_camera_poses,
    order_for_travel,
    sphere_camera_poses,
    verification_camera_poses,
)
from .poses import transform
from .robot_model import RobotModel


def flange_targets(T_base_cam: np.ndarray, T_flange_board: np.ndarray,
                   T_board_cam: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_base_flange that show the board to the fixed camera as ``T_board_cam``
    (N, 4, 4) says (mm)."""
    Tw = np.asarray(T_board_cam, float).reshape(-1, 4, 4)
    return np.asarray(T_base_cam, float) @ np.linalg.inv(Tw) @ np.linalg.inv(np.asarray(T_flange_board, float))


def predicted_views(robot: RobotModel, T_base_cam: np.ndarray, T_flange_board: np.ndarray,
                    q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_board_cam the nominal arm at joints ``q`` (N, 6) rad shows the camera."""
    T_cam_board = np.linalg.inv(T_base_cam) @ fk_matrix(robot.params, np.atleast_2d(q)) @ T_flange_board
    return np.linalg.inv(T_cam_board)


def plan_board_views(robot: RobotModel, T_base_cam: np.ndarray, T_flange_board: np.ndarray, camera,
                     T_board_cam_wanted: np.ndarray, q_seed: np.ndarray, *,
                     window_size_mm: tuple[float, float] | None = None,
                     window_board_mm: np.ndarray | None = None,
                     window_board_what: str = "central board window",
                     board_extent_mm: tuple[float, float, float, float] | None = None,
                     margin_px: float = DEFAULT_MARGIN_PX,
                     limit_margin_deg: float = DEFAULT_LIMIT_MARGIN_DEG,
                     max_joint_jump_deg: float = 120.0, labels: list[str] | None = None) -> Plan:
    """Solve and check wanted views of the board on the flange (order kept): the fixed
    camera's :func:`~armcal.calibration.pose_design.plan_camera_poses`, with its arguments.

    Returns a Plan whose ``T_board_cam`` are the views predicted on the nominal arm."""
    Tw = np.asarray(T_board_cam_wanted, float).reshape(-1, 4, 4)
    q, seeds, reasons = _solve_wanted(robot, flange_targets(T_base_cam, T_flange_board, Tw),
                                      np.asarray(q_seed, float), False)
    return checked_plan(robot, camera, q, seeds, reasons,
                        lambda q_ok: predicted_views(robot, T_base_cam, T_flange_board, q_ok),
                        window_size_mm=window_size_mm, window_board_mm=window_board_mm,
                        window_board_what=window_board_what, board_extent_mm=board_extent_mm,
                        margin_px=margin_px, limit_margin_deg=limit_margin_deg,
                        max_joint_jump_deg=max_joint_jump_deg, labels=labels)


def fixed_camera_intrinsics_plan(robot: RobotModel, T_base_cam: np.ndarray, T_flange_board: np.ndarray,
                                 camera_guess, aim_board_mm: np.ndarray, q_start: np.ndarray,
                                 views=INTRINSICS_VIEWS, min_views: int = 10, **check) -> Plan:
    """Step 0 with a fixed camera: pose_design's camera-calibration views (tilted, rolled,
    near and far) of the board on the flange, checked with a GUESSED camera, ordered for short
    travel. Raises KinematicsError if fewer than ``min_views`` remain."""
    wanted = intrinsics_camera_poses(aim_board_mm, views)
    labels = [f"intrinsics d={d} tilt=({tx},{ty}) roll={r}" for d, tx, ty, r in views]
    plan = plan_board_views(robot, T_base_cam, T_flange_board, camera_guess, wanted, q_start,
                            labels=labels, **check)
    if len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, np.asarray(q_start, float), robot.max_speed))
    return plan.require(min_views, "camera-intrinsics views")


def fixed_camera_sphere_plan(robot: RobotModel, T_base_cam: np.ndarray, T_flange_board: np.ndarray,
                             camera, aim_board_mm: np.ndarray, q_start: np.ndarray, *,
                             distance_mm: float = 350.0, radius_mm: float = 75.0, points: int = 94,
                             orientation: str = "varied", seed: int = 0, max_tilt_deg: float = 25.0,
                             max_roll_deg: float = 40.0, **check) -> tuple[Plan, Plan]:
    """The centre view (the board ``distance_mm`` in front of the camera, facing it) and the
    sphere about it: pose_design's sphere of camera poses relative to the board
    (:func:`~armcal.calibration.pose_design.sphere_camera_poses`), the board carried there.
    Ordered for short travel from the centre. Raises KinematicsError if the centre is not usable."""
    Tc = centre_pose(aim_board_mm, distance_mm)
    centre = plan_board_views(robot, T_base_cam, T_flange_board, camera, Tc[None], q_start,
                              labels=["centre"], **check).require(1, "fixed-camera centre view")
    wanted = sphere_camera_poses(Tc, points, radius_mm, orientation, aim_board_mm, max_tilt_deg,
                                 max_roll_deg, seed=seed)
    plan = plan_board_views(robot, T_base_cam, T_flange_board, camera, wanted, centre.q[0],
                            labels=[f"sphere {i + 1}/{points}" for i in range(points)], **check)
    if len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, centre.q[0], robot.max_speed))
    return centre, plan


def fixed_camera_verification_plan(robot: RobotModel, T_base_cam: np.ndarray, T_flange_board: np.ndarray,
                                   camera, T_board_cam_centre: np.ndarray, q_centre: np.ndarray, *,
                                   points: int = 20, radius_mm: float = 75.0,
                                   orientation: str = "varied", seed: int = 1, **check) -> Plan:
    """Fresh views (seeded uniform in the ball of ``radius_mm`` about the centre, never on the
    sphere's lattice), as pose_design's ``verification_plan``."""
    wanted = verification_camera_poses(T_board_cam_centre, points, radius_mm, orientation, seed)
    plan = plan_board_views(robot, T_base_cam, T_flange_board, camera, wanted, q_centre,
                            labels=[f"verify {i + 1}/{points}" for i in range(points)], **check)
    if len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, q_centre, robot.max_speed))
    return plan


def estimate_T_base_cam(robot: RobotModel, q: np.ndarray, T_board_cam: np.ndarray,
                        T_flange_board: np.ndarray) -> np.ndarray:
    """(4, 4) T_base_cam for PLANNING from measured views (N, 4, 4) at joint readings (N, 6)
    rad: ``T_base_flange(q) @ T_flange_board @ T_board_cam`` on the nominal arm, averaged
    (rotation mean, translation mean). Good to the nominal arm's and the board mount's error."""
    T = fk_matrix(robot.params, np.atleast_2d(q)) @ np.asarray(T_flange_board, float) \
        @ np.asarray(T_board_cam, float).reshape(-1, 4, 4)
    R = Rotation.from_matrix(T[:, :3, :3]).mean().as_matrix()
    return transform(R, T[:, :3, 3].mean(axis=0))
