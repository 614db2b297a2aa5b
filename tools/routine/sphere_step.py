"""Step 4, the sphere: the centre pose and the poses on a sphere about it, measured as end points.

::

    sphere = measure_sphere(run, state, hand_eye, board)     # SphereStage
    sphere.q_rad, sphere.m_mm                                 # identification's data

Poses from :func:`armcal.calibration.pose_design.sphere_plan`; each measured camera pose
becomes the end point (the flange origin) through the hand-eye's ``p_cam_end_mm``, in axes
parallel to the base (:func:`armcal.calibration.board_frame.to_base_axes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration.board_frame import to_base_axes
from armcal.calibration.handeye import end_points_in_board
from armcal.cell_config.errors import RoutineError

from .observe import Observation, measured, poses

if TYPE_CHECKING:
    from armcal.calibration import pose_design as design

    from .board_frame_step import BoardFrameStage
    from .hand_eye_step import HandEyeStage
    from .run_context import RunContext
    from .state import RoutineState


@dataclass(frozen=True)
class SphereStage:
    """centre_plan, sphere_plan: the plans (the verification plans about the same centre).
    rows: the centre's and every measured sphere pose's Observation, in that order.
    q_rad: (N, 6) their joints as read; m_mm: (N, 3) their end points (mm, axes parallel to
    the base, origin the board's). sphere_measured: how many sphere poses measured."""

    centre_plan: design.Plan
    sphere_plan: design.Plan
    rows: tuple[Observation, ...]
    q_rad: np.ndarray
    m_mm: np.ndarray
    sphere_measured: int


def end_points(obs: list[Observation], p_cam_end_mm: np.ndarray, R_base_board: np.ndarray) -> np.ndarray:
    """(N, 3) measured end points, axes parallel to the base (origin: the board's)."""
    return to_base_axes(end_points_in_board(poses(obs), p_cam_end_mm), R_base_board)


def measure_sphere(run: RunContext, state: RoutineState, hand_eye: HandEyeStage,
                   board: BoardFrameStage) -> SphereStage:
    """Plan and observe the centre and the sphere; refuses a centre that did not measure."""
    he = hand_eye.result
    base_views = None
    if run.ctx.settings.pose_design != "sphere":       # the design builds on the views made so far
        from .designed_plan import views_made

        base_views = views_made(state.intrinsics.views if state.intrinsics is not None else (),
                                run.observer.made)
    centre_plan, sphere_plan = run.planner(state.camera_model).sphere(
        state.q_start_rad, board.T_base_board, he.T_flange_cam, state.T_board_cam0, base_views,
        run.progress.say)
    centre = run.observe_plan("centre", centre_plan, state.measure)[0]
    if not centre.ok:
        raise RoutineError(f"sphere: the centre pose did not measure ({centre.reason})")
    sphere = measured(run.observe_plan("sphere", sphere_plan, state.measure))
    rows = [centre] + sphere
    m = end_points(rows, he.p_cam_end_mm, board.result.R_base_board)  # the measurement axes are the base's
    q = np.deg2rad([o.q_read_deg for o in rows])
    return SphereStage(centre_plan, sphere_plan, tuple(rows), q, m, len(sphere))
