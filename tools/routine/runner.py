"""The automated calibration routine: steps 0-6 on any controller and camera backend.

::

    cell, source = load_cell("cells/sim-edv6007.yaml")    # armcal.drivers.cell
    ctx = CellContext.from_cell(cell, source)
    routine = Routine(ctx, controller, camera, recorder=rec, prior=prior, progress=Progress())
    result = routine.run()            # RoutineResult; result.to_dict() is results.json

The routine sees the hardware only through :class:`armcal.drivers.controller.base.RobotController`
and :class:`armcal.drivers.camera.base.Camera`; the numerical work is done by
:mod:`armcal.calibration.handeye`, :mod:`~armcal.calibration.board_frame`,
:mod:`~armcal.calibration.pose_design`, :mod:`~armcal.calibration.identification` and the vision
package. Every step's numbers are a pure function of its observations, and every observation is
recorded, so a resumed run takes finished poses over instead of repeating them, and replay from
the recording computes the same numbers bit for bit.

Frames: ``T_a_b`` maps points from frame b to frame a. base = robot base, flange = frame 6
(the end point), cam = camera (OpenCV axes), board = the coded board (z into the board).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from armcal.calibration import pose_design as design
from armcal.calibration.board_frame import board_frame_from_moves, to_base_axes
from armcal.calibration.handeye import cross_check, end_points_in_board, single_axis_hand_eye
from armcal.calibration.identification import error_stats, identify
from armcal.calibration.kinematics import fk, fk_matrix
from armcal.cell_config.errors import ArmcalError, ConfigError, KinematicsError, RoutineError
from armcal.cell_config.fields import Fields

from .observe import Observation, Observer, prior_observations
from .progress import Progress
from .robot_time import StepLedger
from .settings import RoutineSettings

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.calibration.vision.grid_board import Board
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController

ROUTINE_START = "routine_start"
CONFIRMATION = "confirmation"
START_TOL_DEG = 0.01
"""A start pose farther than this (any joint) from where the arm stands is moved back to."""


@dataclass
class CellContext:
    """Everything the routine needs from a cell file, loaded and validated.

    cell, source: the parsed cell and its path. robot: NOMINAL model, as its chain from MDH
    frame 0 to frame 6 (``RobotModel.chain_only``): every step's frames are the chain's, so a
    robot file's fixed base and flange transforms never mix in. fixed_ends: those transforms
    (``T_base_frame0``, ``T_frame6_flange``; None = identity), put back on the corrected model.
    layout: the board; board_source: its file. camera_model: intrinsics, or None when the
    routine must calibrate them (step 0).
    """

    cell: dict[str, Any]
    source: str
    robot: RobotModel
    layout: Board
    camera_model: CameraModel | None
    settings: RoutineSettings
    simulated: bool
    fixed_ends: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    board_source: str = ""

    @classmethod
    def from_cell(cls, cell: dict[str, Any], source: str) -> CellContext:
        from armcal.calibration.vision.grid_board import routine_board
        from armcal.cell_config import load_robot, load_yaml
        from armcal.drivers.cell import load_camera_model

        from .scale_references import resolve_references

        top = Fields(cell, source)
        robot = load_robot(top.file("robot", Path(source).resolve().parent))
        board_path = top.file("board", Path(source).resolve().parent)
        layout = routine_board(load_yaml(board_path), str(board_path))
        settings = RoutineSettings.from_cell(cell, source)
        # the references' points checked on this board now, before a session exists
        resolve_references(settings.scale_references, layout, source)
        return cls(cell, source, robot.chain_only(), layout, load_camera_model(cell, source),
                   settings, top.has("simulation"),
                   (robot.T_base_frame0, robot.T_frame6_flange), str(board_path))


class PoseMeasurement(NamedTuple):
    """One frame measured: the camera pose and every decoded corner (the joint estimate's data).
    A tuple, so the observer's ``(ok, T, rms, n, reason, ...)`` reading of any measure function
    holds."""

    ok: bool
    T_board_cam: np.ndarray | None          # (4, 4) mm, None when not ok
    rms_px: float
    n_corners: int
    reason: str                             # why not ok ("" when ok)
    ids: np.ndarray                         # (K, 2) int inner-corner (i, j)
    pixels: np.ndarray                      # (K, 2) px


def _measure_function(layout, camera_model, method: str) -> Callable[[np.ndarray], PoseMeasurement]:
    """gray image -> :class:`PoseMeasurement` with the vision package."""
    from armcal.calibration.vision.pose import measure_pose

    def measure(gray: np.ndarray) -> PoseMeasurement:
        m = measure_pose(gray, layout, camera_model, method=method)
        det = m.detection
        ids = det.ids if (m.ok and det is not None) else np.zeros((0, 2), int)
        px = det.pixels if (m.ok and det is not None) else np.zeros((0, 2))
        return PoseMeasurement(m.ok, m.T_board_cam if m.ok else None, m.rms_px, m.n_corners, m.reason, ids, px)

    return measure


@dataclass
class RoutineResult:
    """The routine's numbers, JSON-able through :meth:`to_dict` (``results.json``)."""

    data: dict = field(default_factory=dict)
    identification: Any = None
    corrected_robot: Any = None
    per_point: dict = field(default_factory=dict)
    joint: Any = None
    """The joint estimate (calibration.joint.solve.JointResult): the final identification."""
    settings: RoutineSettings | None = None
    """The routine settings the run used (not in results.json; the summary reads the print's
    measurement from them)."""
    robot_time: dict | None = None
    """This run's robot time (tools/routine/robot_time.py): simulated seconds on a simulated
    cell, wall seconds on a real one, None in a replay of a real cell. Not in results.json: a
    session stopped and resumed moves more than one run straight through, and results.json
    must not depend on that (it is the same for both); it goes to robot_time.json, the report
    and the summary."""

    @property
    def contradicted(self) -> list[str]:
        """Why the joint estimate's residuals contradict its standard errors ([] when fine)."""
        return list(self.joint.problems) if self.joint is not None else []

    def to_dict(self) -> dict:
        return self.data


def _poses(obs: list[Observation]) -> np.ndarray:
    return np.array([o.T_board_cam for o in obs])


def _ok(obs: list[Observation]) -> list[Observation]:
    return [o for o in obs if o.ok]


class Routine:
    """One run of the routine on opened devices.

    ctx: the CellContext. controller, camera: opened backends (live or replay).
    recorder: SessionRecorder for the routine's own events, or None (replay).
    prior: the session's events from earlier runs (resume), or [] for a fresh session.
    progress: a Progress. sleep: injectable (replay passes a no-op).
    confirm: called once before the first motion with a summary of what will move (str);
        raises to refuse. Its answer is recorded
        (``confirmation`` event), so replay refuses where the live run was refused.
    """

    def __init__(self, ctx: CellContext, controller: RobotController, camera: Camera, *, recorder: Any = None,
                 prior: list[dict] | None = None, progress: Progress | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 confirm: Callable[[str], None] | None = None):
        self.ctx = ctx
        self.settings = ctx.settings
        self.robot = ctx.robot
        # Plans are checked against the limits the controller enforces (the cell's, which may
        # be narrower than the robot file's), so no planned target is refused at the arm.
        self.plan_robot = ctx.robot.with_params(ctx.robot.params)
        self.plan_robot.limits = np.array(controller.limits.joint_limits_rad, dtype=float)
        self.controller = controller
        self.camera = camera
        self.recorder = recorder
        self.prior_events = list(prior or [])
        self.progress = progress or Progress(quiet=True)
        self.sleep = sleep
        self.confirm = confirm
        self.camera_model = ctx.camera_model
        self.observer = Observer(controller, camera, self._measure, recorder=recorder,
                                 prior=prior_observations(self.prior_events),
                                 settle_s=self.settings.settle_s, retries=self.settings.retries, sleep=sleep,
                                 approach_rad=np.deg2rad(self.settings.approach_deg),
                                 on_observation=self._report_pose)
        self._measure_fn: Callable[[np.ndarray], Any] | None = None
        self.intrinsics_views: list[tuple[str, np.ndarray, Any]] = []   # step 0's views (joint estimate)
        self._confirmed = False
        self.timings: dict[str, float] = {}
        self.robot_steps = StepLedger()

    # --- plumbing -----------------------------------------------------------------------

    def adopt_camera_model(self, camera_model) -> None:
        """Measure with ``camera_model`` from now on (step 0's calibration)."""
        self.camera_model = camera_model
        self._measure_fn = None

    def _measure(self, gray: np.ndarray):
        if self._measure_fn is None:
            self._measure_fn = _measure_function(self.ctx.layout, self.camera_model, self.settings.measurement)
        return self._measure_fn(gray)

    def _report_pose(self, obs: Observation, reused: bool) -> None:
        detail = f"rms {obs.rms_px:.3f} px, {obs.n_corners} corners" if obs.ok else obs.reason
        self.progress.pose(obs.label, obs.ok, detail, reused)

    def _event(self, kind: str, payload: dict) -> None:
        if self.recorder is not None:
            self.recorder.record_event(kind, payload)

    def _before_motion(self) -> None:
        if self._confirmed:
            return
        if self.confirm is not None:
            try:
                self.confirm(self.motion_summary())
            except ArmcalError as exc:
                self._event(CONFIRMATION, {"given": False, "message": str(exc)})
                raise
            self._event(CONFIRMATION, {"given": True})
        self._confirmed = True

    def motion_summary(self) -> str:
        """What the arm is about to do, for the confirmation before the first motion."""
        st, lim = self.settings, self.controller.limits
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

    def _observe_plan(self, step: str, plan: design.Plan) -> list[Observation]:
        self.progress.step(step, len(plan))
        self._before_motion()
        t0 = time.monotonic()
        try:
            out = self.observer.observe_plan(step, plan.labels, plan.q)
        finally:
            self._close_robot_step(step)
        self.timings[step] = time.monotonic() - t0
        return out

    def _close_robot_step(self, step: str) -> None:
        """The moves and settle waits since the last step are ``step``'s (robot time)."""
        self.robot_steps.close(step, len(self.controller.moves_sent), self.observer.settle_waits)

    def robot_time(self) -> dict:
        """The run's robot time (tools/routine/robot_time.py): simulated seconds of the
        simulated arm on a simulated cell, wall seconds on the controller's clock otherwise."""
        from .robot_time import SIMULATED_CLOCK, WALL_CLOCK, robot_time

        moves = self.controller.moves_sent
        if self.ctx.simulated:
            from armcal.drivers.sim.world import SimulatedWorld

            world = SimulatedWorld.from_cell(self.ctx.cell, self.ctx.source, robot=self.ctx.robot,
                                             layout=self.ctx.layout)
            scale = float((self.ctx.cell.get("simulation") or {}).get("time_scale", 1.0))
            return robot_time(self.robot_steps, world.move_times_s(moves), self.settings.settle_s * scale,
                              SIMULATED_CLOCK)
        walls = np.array(self.controller.move_wall_s, float).reshape(-1, 2)
        if len(walls) != len(moves):        # a move not waited for (none in a completed run)
            walls = np.vstack([walls, np.zeros((len(moves) - len(walls), 2))])[:len(moves)]
        return robot_time(self.robot_steps, walls, self.settings.settle_s, WALL_CLOCK)

    def _check_field(self) -> dict:
        layout = self.ctx.layout
        s = layout.square_mm
        return {"window_size_mm": self.settings.window_size_mm, "margin_px": self.settings.margin_px,
                "board_extent_mm": (s, (layout.cols - 1) * s, s, (layout.rows - 1) * s),
                **self.whole_view_check()}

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

    # --- step 1: preflight ----------------------------------------------------------------

    def preflight(self) -> np.ndarray:
        """Status, remote mode, joints in limits, camera delivering; returns the joints now (rad)."""
        self.progress.step("preflight")
        st = self.controller.status()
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
        q_now = self.controller.read_joints()
        lo, hi = self.controller.limits.joint_limits_rad.T
        outside = np.flatnonzero((q_now < lo) | (q_now > hi))
        if outside.size:
            j = int(outside[0])
            raise RoutineError(f"preflight: joint {j + 1} is at {np.rad2deg(q_now[j]):.2f} deg, "
                               f"outside the limits {np.rad2deg([lo[j], hi[j]]).round(2).tolist()}")
        settings = self.camera.settings_in_force
        self.progress.say(f"  controller ready, remote mode; joints {np.rad2deg(q_now).round(2).tolist()} deg")
        self.progress.say(f"  camera {settings.width}x{settings.height} {settings.pixel_format}")
        return q_now

    def camera_check(self) -> None:
        """Before anything moves: refuse when the camera cannot support the calibration
        (blurred, clipped, board not decoded, camera model misfit); recorded in the session."""
        from .camera_check import preflight_camera_check

        preflight_camera_check(self)

    def start_pose(self, q_now: np.ndarray, mount: np.ndarray):
        """Where the routine starts, its camera pose, and step 0 when the camera needs it.

        A resumed run takes the start pose (and its measurement) of the run that began the
        session. A fresh run starts where the arm stands: the board must be in view there
        before anything moves (decoded only, when there are no intrinsics yet). Returns
        (q_start (6,) rad, start Observation, intrinsics result or None).
        """
        started = [e for e in self.prior_events if e.get("kind") == ROUTINE_START]
        start = None
        if started:
            q_start = np.deg2rad(started[0]["payload"]["q_start_deg"])
            self.progress.say(f"  resuming: start pose {np.rad2deg(q_start).round(3).tolist()} deg")
        else:
            q_start = q_now
            # A start that did not measure in an earlier run is measured again, here.
            self.observer.prior.pop(("start", "start"), None)
            if self.camera_model is None:
                self._board_decodes_here()
            else:
                start = self._measure_start(q_start)
            self._event(ROUTINE_START, {"q_start_deg": np.rad2deg(q_start).tolist()})
        calib = None
        if self.camera_model is None:
            from .intrinsics_step import calibrate_intrinsics

            outcome = calibrate_intrinsics(self, q_start, mount)
            self.intrinsics_views = outcome.views
            calib = outcome.calibration
        return q_start, start or self._measure_start(q_start), calib

    def _board_decodes_here(self) -> None:
        from armcal.calibration.vision.grid_board import detect_grid


        frame = self.camera.capture(after_s=self.camera.now(), step="start/decode/0")
        det = detect_grid(frame.gray(), self.ctx.layout)
        if not det.ok:
            raise RoutineError(f"preflight: the board is not visible at the start pose ({det.reason})")

    def _measure_start(self, q_start: np.ndarray) -> Observation:
        """The start pose's measurement; the arm goes back there first only if it is elsewhere
        (after step 0, or on a resumed run that never measured it)."""
        self.progress.step("start pose", 1)
        move = False
        if ("start", "start") not in self.observer.prior:
            here = self.controller.read_joints()
            move = bool(np.max(np.abs(np.rad2deg(here - q_start))) > START_TOL_DEG)
            if move:
                self._before_motion()
        start = self.observer.observe("start", "start", q_start, move=move)
        if not start.ok:
            raise RoutineError(f"preflight: the board is not visible at the start pose ({start.reason})")
        return start

    # --- step 2: hand-eye -----------------------------------------------------------------

    def plan_hand_eye(self, q_start, T_base_board, T_flange_cam):
        return self.planned(
            "hand-eye", "smaller angles in routine.hand_eye.joint5_deg and joint6_deg, or the start pose "
            "farther from the board", design.hand_eye_plan,
            self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            q_start, self.settings.joint6_deg, self.settings.joint5_deg,
            **{"window_size_mm": self.settings.window_size_mm, "margin_px": self.settings.margin_px,
               **self.whole_view_check()})

    def plan_board_moves(self, q_start, T_base_board, T_flange_cam):
        return self.planned(
            "board frame", "a shorter routine.board_frame.travel_mm, or the start pose farther from the board",
            design.board_moves_plan, self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            q_start, self.settings.board_travel_mm, self.settings.board_steps, **self._check_field())

    def plan_sphere(self, q_start, T_base_board, T_flange_cam, T_board_cam0):
        if self.settings.pose_design != "sphere":   # views chosen by their information
            from .designed_plan import designed_sphere

            return self.planned(
                "sphere", "a larger routine.sphere.distance_mm, a smaller radius_mm or fewer "
                "routine.pose_design.views", designed_sphere, self, q_start, T_base_board, T_flange_cam,
                design.board_point_under(T_board_cam0), self._check_field())
        return self.planned(
            "sphere", "a larger routine.sphere.distance_mm or a smaller radius_mm", design.sphere_plan,
            self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
            design.board_point_under(T_board_cam0), q_start,
            distance_mm=self.settings.sphere_distance_mm, radius_mm=self.settings.sphere_radius_mm,
            points=self.settings.sphere_points, orientation=self.settings.orientation, seed=self.settings.seed,
            **self._check_field())

    def plan_verification(self, T_base_board, T_flange_cam, centre_plan):
        try:
            return self.planned(
                "verification", "a larger routine.sphere.distance_mm or a smaller radius_mm",
                design.verification_plan,
                self.plan_robot, T_base_board, T_flange_cam, self.camera_model,
                centre_plan.T_board_cam[0], centre_plan.q[0], points=self.settings.verification_points,
                radius_mm=self.settings.sphere_radius_mm, orientation=self.settings.verification_orientation,
                seed=self.settings.seed + 1, **self._check_field())
        except KinematicsError as exc:
            raise RoutineError(f"verification: {exc}") from exc

    def plan_all(self) -> dict[str, design.Plan]:
        """Every plan from the current pose and the cell's mount guess, without moving (dry run)."""
        q_start = self.controller.read_joints()
        mount = self._mount_guess()
        if self.camera_model is None:
            raise RoutineError("dry run: the cell has no camera model yet; the intrinsics views "
                               "are planned only in a real run")
        frame = self.camera.capture(step="dry-run/start")

        m = self._measure(frame.gray())
        ok, T0, reason = m.ok, m.T_board_cam, m.reason
        if not ok:
            raise RoutineError(f"dry run: the board is not visible at the current pose ({reason})")
        T_base_board = fk_matrix(self.robot.params, q_start)[0] @ mount @ np.linalg.inv(T0)
        p6, p5 = self.plan_hand_eye(q_start, T_base_board, mount)
        px, _, py, _ = self.plan_board_moves(q_start, T_base_board, mount)
        centre, sphere = self.plan_sphere(q_start, T_base_board, mount, T0)
        plans = {"hand-eye joint 6": p6, "hand-eye joint 5": p5, "board frame X": px,
                 "board frame Y": py, "sphere centre": centre, "sphere": sphere}
        if self.settings.verification_points:
            plans["verification"] = self.plan_verification(T_base_board, mount, centre)
        return plans

    def _mount_guess(self) -> np.ndarray:
        if self.settings.mount_guess_T_flange_cam is None:  # only a programmatic RoutineSettings lacks it
            raise ConfigError(f"{self.ctx.source}: routine.mount_guess: missing")
        return self.settings.mount_guess_T_flange_cam

    def hand_eye(self, q_start: np.ndarray, T_base_board_guess: np.ndarray, mount: np.ndarray):
        p6, p5 = self.plan_hand_eye(q_start, T_base_board_guess, mount)
        o6 = _ok(self._observe_plan("hand_eye_joint6", p6))
        o5 = _ok(self._observe_plan("hand_eye_joint5", p5))
        if len(o6) < 4 or len(o5) < 4:
            raise RoutineError(f"hand-eye: only {len(o6)} joint-6 and {len(o5)} joint-5 poses measured (need 4 each)")
        q6 = np.deg2rad([o.q_commanded_deg for o in o6])
        q5 = np.deg2rad([o.q_commanded_deg for o in o5])
        he = single_axis_hand_eye(self.robot, q6, _poses(o6), q5, _poses(o5))
        T_all = np.concatenate([_poses(o6), _poses(o5)])
        T_base_flange = fk_matrix(self.robot.params, np.concatenate([q6, q5]))
        summary = he.summary()
        try:
            summary["classical"] = cross_check(T_base_flange, T_all, he.p_cam_end_mm)
        except ArmcalError as exc:
            summary["classical"] = {"error": str(exc)}
        tsai = summary["classical"].get("tsai", {}).get("distance_mm", float("nan"))
        self.progress.say(f"  end point in camera {np.round(he.p_cam_end_mm, 3).tolist()} mm "
                          f"(sigma {np.round(he.sigma_p_cam_end_mm, 3).tolist()}); Tsai differs by "
                          f"{tsai:.2f} mm")
        return he, summary

    # --- step 3: board frame --------------------------------------------------------------

    def board_frame(self, q_start, T_base_board, T_flange_cam, p_cam_end):
        """Step 3: straight moves along base X and Y; fitted lines of the measured end points
        (so orientation drift along a move, times the camera's lever arm, drops out)."""
        px, sx, py, sy = self.plan_board_moves(q_start, T_base_board, T_flange_cam)
        ox = self._observe_plan("board_x", px)
        oy = self._observe_plan("board_y", py)
        kx = np.array([o.ok for o in ox], bool)
        ky = np.array([o.ok for o in oy], bool)
        if kx.sum() < 3 or ky.sum() < 3:
            raise RoutineError(f"board frame: only {kx.sum()} X and {ky.sum()} Y poses measured (need 3 each)")
        ex = end_points_in_board(_poses(_ok(ox)), p_cam_end)
        ey = end_points_in_board(_poses(_ok(oy)), p_cam_end)
        bf = board_frame_from_moves(ex, np.asarray(sx)[kx], ey, np.asarray(sy)[ky])
        summary = bf.summary()
        self.progress.say(f"  board yaw {bf.yaw_deg:.4f} deg (sigma {bf.yaw_sigma_deg:.4f}), "
                          f"departure from level {bf.level_departure_deg:.4f} deg")
        return bf, summary

    # --- steps 4-6: sphere, identification, verification ----------------------------------

    @staticmethod
    def _end_points(obs: list[Observation], p_cam_end: np.ndarray, R_base_board: np.ndarray):
        """(N, 3) measured end points, axes parallel to the base (origin: the board's)."""
        return to_base_axes(end_points_in_board(_poses(obs), p_cam_end), R_base_board)

    def run(self) -> RoutineResult:
        t_run = time.monotonic()
        q_now = self.preflight()
        self.camera_check()
        mount = self._mount_guess()
        try:
            q_start, start, calib = self.start_pose(q_now, mount)
        finally:
            self._close_robot_step("start and camera calibration")
        T_board_cam0 = start.T_board_cam
        guess = design.estimate_T_base_board(self.robot, q_start, T_board_cam0, mount)
        he, he_summary = self.hand_eye(q_start, guess, mount)
        T_base_board = design.estimate_T_base_board(self.robot, q_start, T_board_cam0, he.T_flange_cam)
        bf, bf_summary = self.board_frame(q_start, T_base_board, he.T_flange_cam, he.p_cam_end_mm)
        # Rotation from the level-aligned fit; the translation only places the plans.
        T_base_board = design.estimate_T_base_board(self.robot, q_start, T_board_cam0, he.T_flange_cam,
                                                    R_base_board=bf.R_base_board)

        centre_plan, sphere_plan = self.plan_sphere(q_start, T_base_board, he.T_flange_cam, T_board_cam0)
        centre = self._observe_plan("centre", centre_plan)[0]
        if not centre.ok:
            raise RoutineError(f"sphere: the centre pose did not measure ({centre.reason})")
        sphere = _ok(self._observe_plan("sphere", sphere_plan))
        rows = [centre] + sphere
        R_base_board = bf.R_base_board  # the measurement axes are the base's
        m = self._end_points(rows, he.p_cam_end_mm, R_base_board)
        q = np.deg2rad([o.q_read_deg for o in rows])

        self.progress.step("identification")
        t0 = time.monotonic()
        try:
            # the board is level-aligned: the routine states its frame model explicitly
            result = identify(self.robot, q, m, centre=0, method=self.settings.method,
                              frame_rotation=self.settings.frame_rotation,
                              holdout=self.settings.holdout_fraction, seed=self.settings.seed)
        finally:
            self.timings["identification"] = time.monotonic() - t0
        ident = result.to_report()
        # Wall time is not a result: kept out of results.json so replay compares byte for byte.
        self.timings["identification_solver"] = ident["solver"].pop("time_s", float("nan"))

        from .joint_step import camera_fit

        cam_fit = camera_fit(rows, self.settings.corner_noise_px)
        joint, joint_data, joint_labels = self.joint_estimate(result, he, rows, cam_fit)
        verify, verify_joint = self.verify(result, joint, q, m, T_base_board, he, centre_plan,
                                           R_base_board)
        per_point = self._per_point(result, q, m)
        self.timings["total"] = time.monotonic() - t_run
        data = {
            "cell": self.ctx.cell.get("name", self.ctx.source),
            "q_start_deg": np.rad2deg(q_start).tolist(),
            "camera_calibration": None if calib is None else {
                "camera": calib.camera.to_dict(), **calib.provenance()},
            "hand_eye": he_summary,
            "board_frame": bf_summary,
            "poses": {
                "sphere_planned": len(sphere_plan), "sphere_measured": len(sphere),
                "sphere_dropped_at_planning": [[int(i), r] for i, r in sphere_plan.dropped],
                "skipped": [[o.step, o.label, o.reason] for o in self.observer.made if not o.ok],
            },
            "identification": ident,
            "verification": verify,
            "camera_model_fit": cam_fit,
            "joint": joint_data,
            "verification_joint": verify_joint,
        }
        corrected = joint.robot.with_params(joint.robot.params, name=self.robot.name)
        corrected.description = (f"armcal run on cell {data['cell']}: joint estimate from "
                                 f"{len(joint_labels)} views; flange as the nominal last link "
                                 f"defines it")
        if self.ctx.simulated:  # the TRUE error of the corrected model (tools/routine/truth.py)
            from .truth import simulated_truth

            # the deployed model is the joint estimate's; the staged one is its cross-check
            data["truth"] = simulated_truth(self.ctx, corrected, q[result.fit_index])
            data["truth_staged"] = simulated_truth(self.ctx, result.robot, q[result.fit_index])
        self._close_robot_step("other")
        rt = self.robot_time()
        corrected = corrected.with_fixed_ends(*self.ctx.fixed_ends)
        return RoutineResult(data=data, identification=result, corrected_robot=corrected,
                             per_point=per_point, joint=joint, settings=self.settings,
                             # a replay has no wall clock: a real cell's times are not the arm's there
                             robot_time=None if not self.ctx.simulated and self.controller.backend == "replay"
                             else rt)

    # --- step 6b: the joint estimate, and the verification of both models -------------------

    def joint_estimate(self, result, he, rows: list[Observation], cam_fit: dict):
        """The final identification from every fitted view's pixels (tools/routine/joint_step.py).
        Returns (JointResult, its results.json section, the labels of the views used)."""
        from .joint_step import joint_estimate

        if not cam_fit["fits"]:
            self.progress.say(
                f"  WARNING: the camera model does not fit these images (median reprojection "
                f"{cam_fit['median_view_rms_px']:.3f} px, far above the corner noise; limit "
                f"{cam_fit['limit_px']:.2g} px): the staged steps above are biased by it. The "
                f"joint estimate refines the model instead of fitting on.")
        self.progress.step("joint estimate")
        t0 = time.monotonic()
        try:
            joint, joint_labels = joint_estimate(self, result, he, rows, self.camera_model)
        finally:
            self.timings["joint_estimate"] = time.monotonic() - t0
        joint_data = joint.to_dict()
        self.timings["joint_solver"] = joint_data["solver"].pop("time_s", float("nan"))
        joint_data["views"] = joint_labels
        self.progress.say(
            f"  {len(joint_labels)} views, {int(joint.inliers.sum())} corners: reprojection RMS "
            f"{joint.rms_px:.4f} px, predicted position error {joint.predicted['mean_mm']:.4f} mm "
            f"(p95 {joint.predicted['p95_mm']:.4f}), fx {joint.value('fx'):.3f} px, print scale "
            f"{joint.value('scale_x') * 100:+.3f} / {joint.value('scale_y') * 100:+.3f} %")
        for problem in joint.problems:
            self.progress.say(f"  ERROR: {problem}")
        return joint, joint_data, joint_labels

    def verify(self, result, joint, q, m, T_base_board, he, centre_plan, R_base_board):
        """Fresh poses after the fit: the staged model measured through the camera
        (``verification``) and the joint estimate from their pixels (``verification_joint``);
        (None, None) without verification poses."""
        from .joint_step import verification_views

        if not self.settings.verification_points:
            return None, None
        vplan = self.plan_verification(T_base_board, he.T_flange_cam, centre_plan)
        vobs = _ok(self._observe_plan("verify", vplan))
        if not vobs:
            raise RoutineError(f"verification: none of the {len(vplan)} fresh poses measured")
        verify = self._verification(result, q, m, vobs, he.p_cam_end_mm, R_base_board)
        vdata = verification_views(vobs)
        if vdata is None:
            return verify, None
        from armcal.calibration.joint.solve import view_position_errors

        ve = view_position_errors(joint, vdata)
        ve = ve[np.isfinite(ve)]
        verify_joint = {"points": int(len(ve)), "after_mm": error_stats(ve),
                        "improved": bool(ve.mean() < verify["before_mm"]["mean"]),
                        "per_point_after_mm": ve.tolist(),
                        "what": "flange position error of the joint estimate at the "
                                "fresh poses, from their pixels (a 6-dof camera "
                                "displacement fitted to each view's residuals)"}
        self.progress.say(f"  joint estimate on the fresh poses: mean error "
                          f"{ve.mean():.4f} mm (from their pixels)")
        return verify, verify_joint

    @staticmethod
    def _nominal_frame(result):
        """(R, t) of the measurement frame for the NOMINAL model, fitted on the fit rows with the
        same freedom the identification had: the one fit its statistics' "before" uses."""
        return result.nominal_frame

    def _per_point(self, result, q, m) -> dict:
        _, p_nom = fk(self.robot.params, q)
        R_nom, t_nom = self._nominal_frame(result)
        before = np.linalg.norm(m - (p_nom @ R_nom.T + t_nom), axis=1)
        after = np.linalg.norm(m - result.predict_measurements(q), axis=1)
        role = np.array(["fit"] * len(q), dtype=object)
        role[result.holdout_index] = "held_out"
        return {"before_mm": before, "after_mm": after, "role": role}

    def _verification(self, result, q, m, vobs, p_cam_end, R_base_board) -> dict:
        """Fresh poses not used in the fit: measured error of the nominal and corrected models."""
        qv = np.deg2rad([o.q_read_deg for o in vobs])
        mv = self._end_points(vobs, p_cam_end, R_base_board)
        _, p_nom = fk(self.robot.params, qv)
        R_nom, t_nom = self._nominal_frame(result)
        before = np.linalg.norm(mv - (p_nom @ R_nom.T + t_nom), axis=1)
        after = np.linalg.norm(mv - result.predict_measurements(qv), axis=1)
        self.progress.say(f"  staged model on {len(vobs)} fresh poses: mean error "
                          f"{before.mean():.4f} mm nominal -> {after.mean():.4f} mm staged (camera-measured)")
        improved = bool(after.mean() < before.mean())
        if not improved:
            self.progress.say("  WARNING: the identified model is worse than the nominal one on fresh poses; "
                              "do not deploy it (see docs/routine.md, 'When verification fails')")
        return {"points": len(vobs), "improved": improved,
                "before_mm": error_stats(before), "after_mm": error_stats(after),
                "per_point_before_mm": before.tolist(), "per_point_after_mm": after.tolist()}
