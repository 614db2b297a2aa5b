"""The simulated cell: the arm, its true geometry, the board and the camera mount.

Frames (``T_a_b`` maps points from b to a; mm)::

    T_base_flange(q)  = fk(true params, q)                 the arm with its error set
    T_base_board      board lying nearly level below the camera (from ``simulation``)
    T_flange_cam      the camera mount on the flange
    T_board_cam(q)    = inv(T_base_board) @ T_base_flange(q) @ T_flange_cam

Board frame (calibration/vision/board.py): origin at the outer top-left corner of the
squares, x along the columns, y along the rows, z into the board, i.e. pointing down and
away from the camera, which looks down. ``board_centre_base_mm`` is where the centre of the
squares area lies; the origin follows from the layout's ``size_mm``. The level board's
rotation is ``Rz(board_yaw_deg) @ Rx(board_tilt_deg) @ diag(1, -1, -1)``.

Synopsis::

    world = SimulatedWorld.from_cell(cell, "cells/sim-edv6007.yaml", layout=layout)
    world.arm.command_move(q_deg, 30.0)      # what the simulated controller's servers do
    T = world.T_board_cam()                  # (4, 4) true camera pose now (the sim camera)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.robot_model import RobotModel
from armcal.calibration.synthetic import random_error_set
from armcal.cell_config.fields import Fields

from .arm import SimulatedArm

SIMULATION_KEYS = {"seed", "serve", "error_set", "board_centre_base_mm", "board_yaw_deg",
                   "board_tilt_deg", "flange_cam", "joint_noise_deg", "settle_time_s", "image",
                   "time_scale", "start_joints_deg", "max_speed_deg_s", "watchdog_s"}
"""Keys of a cell's ``simulation`` section (``image`` belongs to the simulated camera)."""


def board_size_mm(layout) -> tuple[float, float]:
    """(width along x, height along y) of the board's squares area, mm."""
    if hasattr(layout, "size_mm"):
        w, h = layout.size_mm
        return float(w), float(h)
    return float(layout.cols * layout.square_mm), float(layout.rows * layout.square_mm)


def level_board_pose(centre_base_mm, yaw_deg: float, tilt_deg: float, size_mm) -> np.ndarray:
    """(4, 4) T_base_board of a board lying face up, centre at ``centre_base_mm``, z down."""
    R = (Rotation.from_euler("z", yaw_deg, degrees=True)
         * Rotation.from_euler("x", tilt_deg, degrees=True)).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    w, h = size_mm
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre_base_mm, float) - R @ np.array([w / 2.0, h / 2.0, 0.0])
    return T


def pose_matrix(translation_mm, rotvec_deg) -> np.ndarray:
    """(4, 4) from a translation (mm) and a rotation vector (deg)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.deg2rad(np.asarray(rotvec_deg, float))).as_matrix()
    T[:3, 3] = translation_mm
    return T


class SimulatedWorld:
    """The true state of a simulated cell.

    Attributes:
        arm: the :class:`SimulatedArm` (joint state; the servers drive it).
        robot: the nominal RobotModel (what the solver starts from).
        true_robot: nominal + error set (what the arm really is; unknown to the solver).
        T_base_board: (4, 4) board frame in the base frame, mm.
        T_flange_cam: (4, 4) camera frame in the flange frame, mm (OpenCV camera axes).
        layout: the board layout given (or None).
    """

    def __init__(self, arm: SimulatedArm, robot: RobotModel, true_robot: RobotModel,
                 T_base_board: np.ndarray, T_flange_cam: np.ndarray, layout=None,
                 settings: dict[str, Any] | None = None):
        self.arm = arm
        self.robot = robot
        self.true_robot = true_robot
        self.T_base_board = np.asarray(T_base_board, float)
        self.T_flange_cam = np.asarray(T_flange_cam, float)
        self.layout = layout
        self.settings = dict(settings or {})

    @property
    def error_set(self) -> np.ndarray:
        """(6, 5) true minus nominal parameters (mm, rad)."""
        return self.true_robot.params - self.robot.params

    def T_base_flange_at(self, q_rad) -> np.ndarray:
        """(4, 4) true flange pose for joint readings ``q_rad`` (6,)."""
        return fk_matrix(self.true_robot.params, np.asarray(q_rad, float)[None])[0]

    def T_board_cam_at(self, q_rad) -> np.ndarray:
        """(4, 4) true camera pose in the board frame at joints ``q_rad`` (6,) rad."""
        return np.linalg.inv(self.T_base_board) @ self.T_base_flange_at(q_rad) @ self.T_flange_cam

    def T_board_cam(self) -> np.ndarray:
        """(4, 4) true camera pose in the board frame now (where the arm really is)."""
        return self.T_board_cam_at(self.arm.true_joints())

    @classmethod
    def from_cell(cls, cell: dict, source: str, *, robot: RobotModel | None = None, layout=None,
                  base_dir: str | Path | None = None, clock=None) -> SimulatedWorld:
        """Build the world from a parsed cell's ``simulation`` section.

        robot: the nominal model (default: the cell's ``robot`` file). layout: the board
        layout (default: the cell's ``board`` file through calibration.vision.board).
        clock: simulated-time clock for the arm (default: wall time x ``time_scale``).
        """
        top = Fields(cell, source)
        base = Path(base_dir) if base_dir is not None else Path(source).resolve().parent
        if robot is None:
            from armcal.cell_config import load_robot, resolve

            robot = load_robot(resolve(top.str("robot"), base))
        if layout is None:
            from armcal.calibration.vision.board import board_from_dict
            from armcal.cell_config import load_yaml, resolve

            path = resolve(top.str("board"), base)
            layout = board_from_dict(load_yaml(path), str(path))
        f = top.sub("simulation")
        f.unknown_keys(SIMULATION_KEYS)
        seed = f.integer("seed", 0)
        rng = np.random.default_rng(seed)
        if f.has("error_set"):
            e = f.sub("error_set")
            e.unknown_keys({"length_sigma_mm", "angle_sigma_deg"})
            true_params = random_error_set(robot, rng, e.number("length_sigma_mm", 0.0, min=0.0),
                                           e.number("angle_sigma_deg", 0.0, min=0.0))
        else:
            true_params = robot.params.copy()
        true_robot = robot.with_params(true_params, name=f"{robot.name} (simulated truth)")
        centre = f.numbers("board_centre_base_mm", length=3)
        T_base_board = level_board_pose(centre, f.number("board_yaw_deg", 0.0),
                                        f.number("board_tilt_deg", 0.0), board_size_mm(layout))
        fc = f.sub("flange_cam")
        fc.unknown_keys({"translation_mm", "rotation_deg"})
        T_flange_cam = pose_matrix(fc.numbers("translation_mm", length=3),
                                   fc.numbers("rotation_deg", length=3))
        home = np.zeros(robot.n_joints) if robot.home is None else robot.home
        q0 = np.deg2rad(f.numbers("start_joints_deg", np.rad2deg(home).tolist(), length=6))
        if not robot.within_limits(q0):
            raise f.error("start_joints_deg", "outside the robot's joint limits")
        arm = SimulatedArm(robot.limits, q0_rad=q0, clock=clock,
                           time_scale=f.number("time_scale", 1.0, min=1e-3),
                           settle_time_s=f.number("settle_time_s", 0.05, min=0.0),
                           joint_noise_deg=f.number("joint_noise_deg", 0.0, min=0.0),
                           max_speed_deg_s=f.number("max_speed_deg_s", 250.0, min=1e-3),
                           seed=seed + 1)
        settings = {"serve": f.str("serve", "modbus", choices=("modbus", "serial", "both")),
                    "watchdog_s": f.number("watchdog_s", 0.0, min=0.0), "seed": seed}
        return cls(arm, robot, true_robot, T_base_board, T_flange_cam, layout, settings)
