"""What every stage of ``armcal run`` works through: the cell, the devices, the observer and the recorder.

::

    run = RunContext(ctx, controller, camera, recorder=rec, prior=events, progress=Progress())
    obs = run.observe_plan("sphere", plan, measure)    # confirmation first, timed, robot time closed
    run.event("routine_start", {...})                  # a routine event in the session

A stage (tools/routine/*_step.py) takes the RunContext, the RoutineState and the typed results
of the stages before it, and returns its own typed result; the RunContext is the only thing
stages share that changes while they run: the observer's list of observations, the
confirmation given once, the step timings and the robot-time ledger. Each of them is changed
only through this class's methods.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from armcal.cell_config.errors import ArmcalError

from .observe import Observation, Observer, prior_observations
from .planning import Planner
from .progress import Progress
from .robot_time import StepLedger

if TYPE_CHECKING:
    from armcal.calibration import pose_design as design
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController, SafetyLimits

    from .runner import CellContext
    from .settings import RoutineSettings

ROUTINE_START = "routine_start"
"""Session event: where a fresh session's routine started (payload ``q_start_deg``)."""
CONFIRMATION = "confirmation"
"""Session event: the answer to the confirmation before the first motion (payload ``given``)."""


class RunContext:
    """One run's devices and ledgers (see the module docstring).

    ctx: the CellContext. controller, camera: opened backends (live or replay).
    recorder: SessionRecorder for the routine's own events, or None (replay, dry run).
    prior: the session's events from earlier runs (resume), or [] for a fresh session.
    progress: a Progress. sleep: injectable (replay passes a no-op).
    confirm: called once before the first motion with a summary of what will move (str);
        raises to refuse. Its answer is recorded (``confirmation`` event), so replay refuses
        where the live run was refused.
    """

    def __init__(self, ctx: CellContext, controller: RobotController, camera: Camera, *,
                 recorder: Any = None, prior: list[dict] | None = None, progress: Progress | None = None,
                 sleep: Callable[[float], None] = time.sleep, confirm: Callable[[str], None] | None = None):
        settings = ctx.settings
        self.ctx = ctx
        self.settings: RoutineSettings = settings
        self.controller = controller
        self.camera = camera
        self.recorder = recorder
        self.prior_events: tuple[dict, ...] = tuple(prior or ())
        self.progress = progress or Progress(quiet=True)
        # Plans are checked against the limits the controller enforces (the cell's, which may
        # be narrower than the robot file's), so no planned target is refused at the arm.
        self.plan_robot = dataclasses.replace(ctx.robot.with_params(ctx.robot.params),
                                              limits=np.array(controller.limits.joint_limits_rad, dtype=float))
        self.observer = Observer(controller, camera, None, recorder=recorder,
                                 prior=prior_observations(list(self.prior_events)),
                                 settle_s=settings.settle_s, retries=settings.retries, sleep=sleep,
                                 approach_rad=np.deg2rad(settings.approach_deg),
                                 on_observation=self._report_pose)
        self.timings: dict[str, float] = {}
        """Wall seconds per step, for the report's Time section (never in results.json)."""
        self.robot_steps = StepLedger()
        self._confirm = confirm
        self._confirmed = False

    def planner(self, camera_model) -> Planner:
        """The plans of this cell and controller for ``camera_model`` (None: step 0's guess)."""
        return Planner(self.ctx, self.plan_robot, camera_model)

    def prior_events_of(self, kind: str) -> list[dict]:
        """The earlier runs' events of one kind, in order."""
        return [e for e in self.prior_events if e.get("kind") == kind]

    def event(self, kind: str, payload: dict) -> None:
        """Record a routine event in the session (nothing without a recorder)."""
        if self.recorder is not None:
            self.recorder.record_event(kind, payload)

    def before_motion(self) -> None:
        """Ask for the confirmation once, before the first motion; its answer is recorded."""
        if self._confirmed:
            return
        if self._confirm is not None:
            try:
                self._confirm(motion_summary(self.settings, self.controller.limits))
            except ArmcalError as exc:
                self.event(CONFIRMATION, {"given": False, "message": str(exc)})
                raise
            self.event(CONFIRMATION, {"given": True})
        self._confirmed = True

    def observe_plan(self, step: str, plan: design.Plan, measure: Callable) -> list[Observation]:
        """Every pose of ``plan`` observed (tools/routine/observe.py), measured by ``measure``;
        the step's wall time and robot time are booked under ``step``."""
        self.progress.step(step, len(plan))
        self.before_motion()
        t0 = time.monotonic()
        try:
            out = self.observer.observe_plan(step, plan.labels, plan.q, measure=measure)
        finally:
            self.close_robot_step(step)
        self.timings[step] = time.monotonic() - t0
        return out

    def close_robot_step(self, step: str) -> None:
        """The moves and settle waits since the last step are ``step``'s (robot time)."""
        self.robot_steps.close(step, len(self.controller.moves_sent), self.observer.settle_waits)

    @contextlib.contextmanager
    def timed(self, name: str) -> Iterator[None]:
        """Book the block's wall seconds as ``name`` in the step timings, even when it fails."""
        t0 = time.monotonic()
        try:
            yield
        finally:
            self.timings[name] = time.monotonic() - t0

    def record_time(self, name: str, seconds: float) -> None:
        """Book a time a solver measured itself (kept out of results.json: replay compares bytes)."""
        self.timings[name] = seconds

    def _report_pose(self, obs: Observation, reused: bool) -> None:
        detail = f"rms {obs.rms_px:.3f} px, {obs.n_corners} corners" if obs.ok else obs.reason
        self.progress.pose(obs.label, obs.ok, detail, reused)


def motion_summary(settings: RoutineSettings, limits: SafetyLimits) -> str:
    """What the arm is about to do, for the confirmation before the first motion."""
    st, lim = settings, limits
    lo, hi = np.rad2deg(lim.joint_limits_rad).T
    return "\n".join([
        f"  hand-eye: joint 6 through {len(st.joint6_deg)} and joint 5 through {len(st.joint5_deg)} "
        f"angles around the start pose (up to {max(map(abs, st.joint6_deg)):g} and "
        f"{max(map(abs, st.joint5_deg)):g} deg)",
        f"  board frame: straight moves of {st.board_travel_mm:g} mm along base X and Y",
        (f"  sphere: {st.design_views} poses chosen ({st.pose_design}) from {st.design_candidates} "
         f"candidates in a {st.sphere_radius_mm:g} mm sphere " if st.pose_design != "sphere" else
         f"  sphere: {st.sphere_points} poses on a {st.sphere_radius_mm:g} mm sphere ")
        + f"{st.sphere_distance_mm:g} mm from the board ({st.orientation} orientation), "
        f"then {st.verification_points} verification poses",
        *([f"  each pose reached through the point {st.approach_deg:g} deg below it in every joint"]
          if st.approach_deg > 0 else []),
        f"  every move at most {lim.max_speed_deg_s:g} deg/s"
        + (f", at most {lim.max_step_deg:g} deg per joint per move" if lim.max_step_deg else "")
        + ", joint limits " + ", ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi, strict=True)) + " deg"])
