"""Step 3, board frame: straight moves along base X and Y give the board's level-aligned axes.

::

    board = measure_board_frame(run, state, hand_eye)      # BoardFrameStage
    board.result.R_base_board, board.T_base_board

The fitted lines of the measured end points (so orientation drift along a move, times the
camera's lever arm, drops out) are :func:`armcal.calibration.board_frame.board_frame_from_moves`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration import pose_design as design
from armcal.calibration.board_frame import BoardFrameResult, board_frame_from_moves
from armcal.calibration.handeye import end_points_in_board
from armcal.cell_config.errors import RoutineError

from .observe import measured, poses

if TYPE_CHECKING:
    from .hand_eye_step import HandEyeStage
    from .run_context import RunContext
    from .state import RoutineState

MIN_POSES = 3
"""Measured poses each line needs."""


@dataclass(frozen=True)
class BoardFrameStage:
    """result: the level-aligned board frame (``R_base_board`` (3, 3), yaw, ...). summary: its
    results.json section ``board_frame``. T_base_board: (4, 4) mm, the board in the base
    frame with that rotation: its translation only places the later plans."""

    result: BoardFrameResult
    summary: dict
    T_base_board: np.ndarray


def measure_board_frame(run: RunContext, state: RoutineState, hand_eye: HandEyeStage) -> BoardFrameStage:
    """Plan the moves with the measured mount, observe them, fit the two lines."""
    robot, q_start, he = run.ctx.robot, state.q_start_rad, hand_eye.result
    T_base_board = design.estimate_T_base_board(robot, q_start, state.T_board_cam0, he.T_flange_cam)
    px, sx, py, sy = run.planner(state.camera_model).board_moves(q_start, T_base_board, he.T_flange_cam)
    ox = run.observe_plan("board_x", px, state.measure)
    oy = run.observe_plan("board_y", py, state.measure)
    kx = np.array([o.ok for o in ox], bool)
    ky = np.array([o.ok for o in oy], bool)
    if kx.sum() < MIN_POSES or ky.sum() < MIN_POSES:
        raise RoutineError(f"board frame: only {kx.sum()} X and {ky.sum()} Y poses measured "
                           f"(need {MIN_POSES} each)")
    ex = end_points_in_board(poses(measured(ox)), he.p_cam_end_mm)
    ey = end_points_in_board(poses(measured(oy)), he.p_cam_end_mm)
    bf = board_frame_from_moves(ex, np.asarray(sx)[kx], ey, np.asarray(sy)[ky])
    summary = bf.summary()
    run.progress.say(f"  board yaw {bf.yaw_deg:.4f} deg (sigma {bf.yaw_sigma_deg:.4f}), "
                     f"departure from level {bf.level_departure_deg:.4f} deg")
    # Rotation from the level-aligned fit; the translation only places the plans.
    level = design.estimate_T_base_board(robot, q_start, state.T_board_cam0, he.T_flange_cam,
                                         R_base_board=bf.R_base_board)
    return BoardFrameStage(bf, summary, level)
