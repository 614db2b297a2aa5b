"""The routine's plans for one cell: every step's poses, checked against the controller's limits.

::

    planner = Planner(ctx, plan_robot, camera_model)         # RunContext.planner(camera_model)
    p6, p5 = planner.hand_eye(q_start, T_base_board, T_flange_cam)

The poses themselves are :mod:`armcal.calibration.pose_design`'s; this module passes each plan
the cell's settings and visibility check, and turns a plan that keeps too few poses on a board
detected only whole into an error that says what to change. :func:`dry_run_plans` is
``armcal run --dry-run``: every plan from where the arm stands, nothing moved.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration import pose_design as design
from armcal.calibration.kinematics import fk_matrix
from armcal.cell_config.errors import ConfigError, KinematicsError, RoutineError

from .measure import pose_measure

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel

    from .run_context import RunContext
    from .runner import CellContext


def mount_guess(ctx: CellContext) -> np.ndarray:
    """(4, 4) the cell's ``routine.mount_guess`` T_flange_cam (mm), for planning before the
    hand-eye step has measured the mount."""
    if ctx.settings.mount_guess_T_flange_cam is None:  # only a programmatic RoutineSettings lacks it
        raise ConfigError(f"{ctx.source}: routine.mount_guess: missing")
    return ctx.settings.mount_guess_T_flange_cam


@dataclass(frozen=True)
class Planner:
    """The plans of one cell. plan_robot: the nominal chain with the controller's joint limits
    (which may be narrower than the robot file's), so no planned target is refused at the arm.
    camera_model: the model in force (None before step 0 has calibrated one)."""

    ctx: CellContext
    plan_robot: RobotModel
    camera_model: object | None

    def whole_view_check(self) -> dict:
        """The plans' visibility check for a board that detects only whole (``view_outline_mm``):
        its outline in view in every pose, in place of the window under the optical axis (a
        whole board in view has every corner in view); {} for a board a partial view detects."""
        outline = self.ctx.layout.view_outline_mm
        if outline is None:
            return {}
        w, h = self.ctx.layout.size_mm
        return {"window_size_mm": None, "window_board_mm": outline,
                "window_board_what": f"whole {w:g} x {h:g} mm board"}

    def _check_field(self) -> dict:
        layout, st = self.ctx.layout, self.ctx.settings
        s = layout.square_mm
        return {"window_size_mm": st.window_size_mm, "margin_px": st.margin_px,
                "board_extent_mm": (s, (layout.cols - 1) * s, s, (layout.rows - 1) * s),
                **self.whole_view_check()}

    def planned(self, step: str, change: str, plan_fn: Callable, *args, **kwargs):
        """``plan_fn(*args, **kwargs)``; when it keeps too few poses (KinematicsError) for a
        board that detects only whole, a RoutineError that names the board and what to
        change (``change``: this step's settings), before the step moves. Other boards'
        errors pass unchanged."""
        try:
            return plan_fn(*args, **kwargs)
        except KinematicsError as exc:
            if self.ctx.layout.view_outline_mm is None:
                raise
            w, h = self.ctx.layout.size_mm
            raise RoutineError(
                f"{step}: {exc}. The {self.ctx.layout.kind} {self.ctx.board_source} ({w:g} x {h:g} mm) is "
                f"detected only when wholly in view: use a smaller board, or {change}") from exc

    def intrinsics(self, T_base_board: np.ndarray, T_flange_cam: np.ndarray, guess, aim_board_mm: np.ndarray,
                   q_start: np.ndarray, min_views: int) -> design.Plan:
        """Step 0's views of the board for a camera with no model yet (``guess``: a pinhole from
        the image size and the configured field of view)."""
        views = self.ctx.settings.intrinsics_views
        return self.planned("intrinsics", "give camera.model (a calibrated camera skips this step)",
                            design.intrinsics_plan,
                            self.plan_robot, T_base_board, T_flange_cam, guess, aim_board_mm, q_start,
                            views=design.INTRINSICS_VIEWS if views is None else views,
                            min_views=min_views, margin_px=self.ctx.settings.margin_px,
                            **self.whole_view_check())

    def hand_eye(self, q_start, T_base_board, T_flange_cam) -> tuple[design.Plan, design.Plan]:
        """The joint-6 and joint-5 sweeps about the start pose."""
        st = self.ctx.settings
        return self.planned(
            "hand-eye", "smaller angles in routine.hand_eye.joint5_deg and joint6_deg, or the start pose "
            "farther from the board", design.hand_eye_plan,
            self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            q_start, st.joint6_deg, st.joint5_deg,
            **{"window_size_mm": st.window_size_mm, "margin_px": st.margin_px,
               **self.whole_view_check()})

    def board_moves(self, q_start, T_base_board, T_flange_cam):
        """(plan X, travel X mm, plan Y, travel Y mm): the straight moves along base X and Y."""
        st = self.ctx.settings
        return self.planned(
            "board frame", "a shorter routine.board_frame.travel_mm, or the start pose farther from the board",
            design.board_moves_plan, self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            q_start, st.board_travel_mm, st.board_steps, **self._check_field())

    def sphere(self, q_start, T_base_board, T_flange_cam, T_board_cam0, base_views=None,
               say: Callable[[str], None] | None = None) -> tuple[design.Plan, design.Plan]:
        """(the centre pose, the sphere about it) above the board point under the start pose.

        With ``routine.pose_design`` d-optimal or a-optimal the sphere's poses are chosen by
        their information (tools/routine/designed_plan.py) given ``base_views``, the fitted
        views made so far (an ``optimal_design.ViewSet``; None: none yet, as in a dry run);
        ``say`` gets the design's one-line summary."""
        st = self.ctx.settings
        if st.pose_design != "sphere":
            from .designed_plan import designed_sphere

            return self.planned(
                "sphere", "a larger routine.sphere.distance_mm, a smaller radius_mm or fewer "
                "routine.pose_design.views", designed_sphere, self, q_start, T_base_board, T_flange_cam,
                design.board_point_under(T_board_cam0), base_views, say, self._check_field())
        return self.planned(
            "sphere", "a larger routine.sphere.distance_mm or a smaller radius_mm", design.sphere_plan,
            self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            design.board_point_under(T_board_cam0), q_start,
            distance_mm=st.sphere_distance_mm, radius_mm=st.sphere_radius_mm,
            points=st.sphere_points, orientation=st.orientation, seed=st.seed,
            **self._check_field())

    def verification(self, T_base_board, T_flange_cam, centre_plan: design.Plan) -> design.Plan:
        """Fresh poses about the sphere's centre (another seed: none is a fitted pose)."""
        st = self.ctx.settings
        try:
            return self.planned(
                "verification", "a larger routine.sphere.distance_mm or a smaller radius_mm",
                design.verification_plan,
                self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
                centre_plan.T_board_cam[0], centre_plan.q[0], points=st.verification_points,
                radius_mm=st.sphere_radius_mm, orientation=st.verification_orientation,
                seed=st.seed + 1, **self._check_field())
        except KinematicsError as exc:
            raise RoutineError(f"verification: {exc}") from exc


def dry_run_plans(run: RunContext) -> dict[str, design.Plan]:
    """Every plan from the current pose and the cell's mount guess, without moving (dry run)."""
    ctx = run.ctx
    q_start = run.controller.read_joints()
    mount = mount_guess(ctx)
    if ctx.camera_model is None:
        raise RoutineError("dry run: the cell has no camera model yet; the intrinsics views "
                           "are planned only in a real run")
    frame = run.camera.capture(step="dry-run/start")
    m = pose_measure(ctx.layout, ctx.camera_model, ctx.settings.measurement)(frame.gray())
    if not m.ok or m.T_board_cam is None:
        raise RoutineError(f"dry run: the board is not visible at the current pose ({m.reason})")
    T_base_board = fk_matrix(ctx.robot.params, q_start)[0] @ mount @ np.linalg.inv(m.T_board_cam)
    planner = run.planner(ctx.camera_model)
    p6, p5 = planner.hand_eye(q_start, T_base_board, mount)
    px, _, py, _ = planner.board_moves(q_start, T_base_board, mount)
    centre, sphere = planner.sphere(q_start, T_base_board, mount, m.T_board_cam, None, run.progress.say)
    plans = {"hand-eye joint 6": p6, "hand-eye joint 5": p5, "board frame X": px,
             "board frame Y": py, "sphere centre": centre, "sphere": sphere}
    if ctx.settings.verification_points:
        plans["verification"] = planner.verification(T_base_board, mount, centre)
    return plans
