"""Step 2, hand-eye: joint 6 and joint 5 swept about the start pose, the mount from the two axes.

::

    hand_eye = measure_hand_eye(run, state)        # HandEyeStage
    hand_eye.result.T_flange_cam, hand_eye.summary

The numbers are :func:`armcal.calibration.handeye.single_axis_hand_eye` (the paper's
single-axis rotation method), cross-checked against the classical methods
(:func:`~armcal.calibration.handeye.cross_check`; docs/routine-math.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration import pose_design as design
from armcal.calibration.handeye import HandEyeResult, cross_check, single_axis_hand_eye
from armcal.calibration.kinematics import fk_matrix
from armcal.cell_config.errors import ArmcalError, RoutineError

from .observe import measured, poses

if TYPE_CHECKING:
    from .run_context import RunContext
    from .state import RoutineState

MIN_POSES = 4
"""Measured poses each sweep needs (a circle fit per axis)."""


@dataclass(frozen=True)
class HandEyeStage:
    """result: the single-axis hand-eye (``T_flange_cam`` (4, 4) mm, ``p_cam_end_mm`` (3,) mm,
    ...). summary: its results.json section ``hand_eye``, with the classical cross-check."""

    result: HandEyeResult
    summary: dict


def measure_hand_eye(run: RunContext, state: RoutineState) -> HandEyeStage:
    """Plan both sweeps from the mount guess, observe them, fit the mount."""
    robot, q_start = run.ctx.robot, state.q_start_rad
    guess = design.estimate_T_base_board(robot, q_start, state.T_board_cam0, state.mount_guess_T_flange_cam)
    p6, p5 = run.planner(state.camera_model).hand_eye(q_start, guess, state.mount_guess_T_flange_cam)
    o6 = measured(run.observe_plan("hand_eye_joint6", p6, state.measure))
    o5 = measured(run.observe_plan("hand_eye_joint5", p5, state.measure))
    if len(o6) < MIN_POSES or len(o5) < MIN_POSES:
        raise RoutineError(f"hand-eye: only {len(o6)} joint-6 and {len(o5)} joint-5 poses measured "
                           f"(need {MIN_POSES} each)")
    q6 = np.deg2rad([o.q_commanded_deg for o in o6])
    q5 = np.deg2rad([o.q_commanded_deg for o in o5])
    he = single_axis_hand_eye(robot, q6, poses(o6), q5, poses(o5))
    T_all = np.concatenate([poses(o6), poses(o5)])
    T_base_flange = fk_matrix(robot.params, np.concatenate([q6, q5]))
    summary = he.summary()
    try:
        summary["classical"] = cross_check(T_base_flange, T_all, he.p_cam_end_mm)
    except ArmcalError as exc:
        summary["classical"] = {"error": str(exc)}
    tsai = summary["classical"].get("tsai", {}).get("distance_mm", float("nan"))
    run.progress.say(f"  end point in camera {np.round(he.p_cam_end_mm, 3).tolist()} mm "
                     f"(sigma {np.round(he.sigma_p_cam_end_mm, 3).tolist()}); Tsai differs by "
                     f"{tsai:.2f} mm")
    return HandEyeStage(he, summary)
