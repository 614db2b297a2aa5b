"""Step 1, pre-flight and the start pose: the controller ready, the joints in limits, the board in view.

::

    q_now = preflight(run)                         # refuses a controller not ready to move
    state = start_pose(run, q_now, mount_guess)    # the RoutineState every later stage reads

:func:`start_pose` runs step 0 (tools/routine/intrinsics_step.py) when the cell has no camera
model, and measures the start pose with the camera model then in force.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from armcal.cell_config.errors import RoutineError

from .measure import pose_measure
from .run_context import ROUTINE_START
from .scale_references import bar_marks
from .state import RoutineState

if TYPE_CHECKING:
    from collections.abc import Callable

    from armcal.calibration.pose_design import Plan

    from .observe import Observation
    from .run_context import RunContext

START_TOL_DEG = 0.01
"""A start pose farther than this (any joint) from where the arm stands is moved back to."""
START = ("start", "start")
"""The start pose's (step, label) in the session's observations."""


def preflight(run: RunContext) -> np.ndarray:
    """Status, remote mode, joints in limits, camera delivering; returns the joints now (6,) rad."""
    run.progress.step("preflight")
    st = run.controller.status()
    problems = []
    if st.estop:
        problems.append("the emergency stop is active")
    if st.fault:
        problems.append(f"the controller reports fault {st.fault_code}")
    if not st.remote_mode:
        problems.append("the controller is not in remote mode")
    if not st.ready:
        problems.append("the controller is not ready")
    if problems:
        raise RoutineError("preflight: " + "; ".join(problems))
    q_now = run.controller.read_joints()
    lo, hi = run.controller.limits.joint_limits_rad.T
    outside = np.flatnonzero((q_now < lo) | (q_now > hi))
    if outside.size:
        j = int(outside[0])
        raise RoutineError(f"preflight: joint {j + 1} is at {np.rad2deg(q_now[j]):.2f} deg, "
                           f"outside the limits {np.rad2deg([lo[j], hi[j]]).round(2).tolist()}")
    settings = run.camera.settings_in_force
    run.progress.say(f"  controller ready, remote mode; joints {np.rad2deg(q_now).round(2).tolist()} deg")
    run.progress.say(f"  camera {settings.width}x{settings.height} {settings.pixel_format}")
    return q_now


def start_pose(run: RunContext, q_now: np.ndarray, mount_guess: np.ndarray,
               intrinsics_plan: Callable[[np.ndarray], Plan] | None = None) -> RoutineState:
    """Where the routine starts, its camera pose, and step 0 when the camera needs it.

    A resumed run takes the start pose (and its measurement) of the run that began the
    session. A fresh run starts where the arm stands (``q_now`` (6,) rad): the board must be
    in view there before anything moves (decoded only, when there are no intrinsics yet).
    Its moves are booked as the robot-time step "start and camera calibration".
    ``intrinsics_plan``: step 0's views from the start joints (6,) rad, for a fixed camera
    (tools/routine/fixed_camera_step.py); None plans them for a camera on the flange.
    """
    from .intrinsics_step import calibrate_intrinsics

    try:
        camera_model = run.ctx.camera_model
        started = run.prior_events_of(ROUTINE_START)
        start = None
        if started:
            q_start = np.deg2rad(started[0]["payload"]["q_start_deg"])
            run.progress.say(f"  resuming: start pose {np.rad2deg(q_start).round(3).tolist()} deg")
        else:
            q_start = q_now
            # A start that did not measure in an earlier run is measured again, here.
            run.observer.forget(START)
            if camera_model is None:
                _board_decodes_here(run)
            else:
                start = _measure_start(run, q_start, pose_measure(run.ctx.layout, camera_model,
                                                                  run.settings.measurement))
            run.event(ROUTINE_START, {"q_start_deg": np.rad2deg(q_start).tolist()})
        intrinsics = None
        if camera_model is None:
            intrinsics = calibrate_intrinsics(run, q_start, mount_guess,
                                              None if intrinsics_plan is None else intrinsics_plan(q_start))
            camera_model = intrinsics.calibration.camera
        measure = pose_measure(run.ctx.layout, camera_model, run.settings.measurement,
                               bar_marks(run.settings.scale_references))
        if start is None:
            start = _measure_start(run, q_start, measure)
    finally:
        run.close_robot_step("start and camera calibration")
    return RoutineState(q_start, start, camera_model, measure, mount_guess, intrinsics)


def _board_decodes_here(run: RunContext) -> None:
    from armcal.calibration.vision.grid_board import detect_grid

    frame = run.camera.capture(after_s=run.camera.now(), step="start/decode/0")
    det = detect_grid(frame.gray(), run.ctx.layout)
    if not det.ok:
        raise RoutineError(f"preflight: the board is not visible at the start pose ({det.reason})")


def _measure_start(run: RunContext, q_start: np.ndarray, measure: Callable) -> Observation:
    """The start pose's measurement; the arm goes back there first only if it is elsewhere
    (after step 0, or on a resumed run that never measured it)."""
    run.progress.step("start pose", 1)
    move = False
    if not run.observer.has_prior(START):
        here = run.controller.read_joints()
        move = bool(np.max(np.abs(np.rad2deg(here - q_start))) > START_TOL_DEG)
        if move:
            run.before_motion()
    start = run.observer.observe(*START, q_start, move=move, measure=measure)
    if not start.ok:
        raise RoutineError(f"preflight: the board is not visible at the start pose ({start.reason})")
    return start
