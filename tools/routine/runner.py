"""The automated calibration routine: steps 0-6 on any controller and camera backend, as a list of stages.

::

    ctx = CellContext.from_cell(load_cell("cells/sim-edv6007.yaml"))    # armcal.drivers.cell
    routine = Routine(ctx, controller, camera, recorder=rec, prior=prior, progress=Progress())
    result = routine.run()            # RoutineResult; result.to_dict() is results.json

:meth:`Routine.run` calls the stages in order. Each stage is a function in its own module that
takes the RunContext (the devices, the observer, the recorder: tools/routine/run_context.py),
the RoutineState (where the run started, the camera model in force: tools/routine/state.py)
and the typed results of the stages it builds on, and returns its own frozen result;
docs/architecture.md lists where each one lives and which calibration function does its
numbers.

The routine sees the hardware only through :class:`armcal.drivers.controller.base.RobotController`
and :class:`armcal.drivers.camera.base.Camera`. Every step's numbers are a pure function of
its observations, and every observation is recorded, so a resumed run takes finished poses
over instead of repeating them, and replay from the recording computes the same numbers bit
for bit.

Frames: ``T_a_b`` maps points from frame b to frame a. base = robot base, flange = frame 6
(the end point), cam = camera (OpenCV axes), board = the coded board (z into the board).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from armcal.cell_config.cell import Cell

from .board_frame_step import measure_board_frame
from .camera_check import preflight_camera_check
from .hand_eye_step import measure_hand_eye
from .identification_step import identify_staged
from .joint_step import estimate_joint
from .planning import dry_run_plans, mount_guess
from .progress import Progress
from .results import RoutineResult, StageResults, routine_result
from .run_context import CONFIRMATION, ROUTINE_START, RunContext
from .settings import RoutineSettings
from .sphere_step import measure_sphere
from .start_step import preflight, start_pose
from .verify_step import verify_models

if TYPE_CHECKING:
    from armcal.calibration import pose_design as design
    from armcal.calibration.robot_model import RobotModel
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.calibration.vision.grid_board import Board
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController

    from .fixed_camera_result import FixedCameraResult

__all__ = ["CONFIRMATION", "ROUTINE_START", "CellContext", "Routine", "RoutineResult"]


@dataclass
class CellContext:
    """Everything the routine needs from a cell, taken from the parsed :class:`Cell`.

    cell: the parsed cell (``cell.source``: its path). robot: NOMINAL model, as its chain from
    MDH frame 0 to frame 6 (``RobotModel.chain_only``): every step's frames are the chain's, so
    a robot file's fixed base and flange transforms never mix in. fixed_ends: those transforms
    (``T_base_frame0``, ``T_frame6_flange``; None = identity), put back on the corrected model.
    layout: the board; board_source: its file. camera_model: intrinsics, or None when the
    routine must calibrate them (step 0).
    """

    cell: Cell
    robot: RobotModel
    layout: Board
    camera_model: CameraModel | None
    settings: RoutineSettings
    simulated: bool
    fixed_ends: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    board_source: str = ""

    @property
    def source(self) -> str:
        return self.cell.source

    @classmethod
    def from_cell(cls, cell: Cell) -> CellContext:
        from .scale_references import resolve_references

        robot = cell.require_robot()
        layout = cell.require_board()
        settings = cell.require_routine()
        # the references' points checked on this board now, before a session exists
        resolve_references(settings.scale_references, layout, cell.source)
        bars = [spec for spec in settings.scale_references if spec.marks is not None]
        if bars and cell.fixed_camera:
            from armcal.cell_config.fields import Fields

            raise Fields({}, cell.source, f"routine.joint.scale_references[{bars[0].index}]").error(
                "marks", "a loose scale bar is placed from the flange camera's views: with "
                         "camera.mount: fixed, lay its marks on two board corners (between: [...]) instead")
        camera_model = cell.camera.model if cell.camera is not None else None
        return cls(cell, robot.chain_only(), layout, camera_model, settings, cell.simulated,
                   (robot.T_base_frame0, robot.T_frame6_flange), str(cell.board_file))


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
        self.context = RunContext(ctx, controller, camera, recorder=recorder, prior=prior,
                                  progress=progress, sleep=sleep, confirm=confirm)

    def run(self) -> RoutineResult | FixedCameraResult:
        """Every stage in order (docs/routine.md, the steps); the completed run's result."""
        run, started_s = self.context, time.monotonic()
        # the step numbers are docs/routine.md's ("Steps")
        q_now = preflight(run)                                  # 1: controller ready, joints in limits
        preflight_camera_check(run)                             # 1: the camera, before anything moves
        if self.ctx.cell.fixed_camera:                          # the board on the flange (eye-to-hand)
            from .fixed_camera_result import fixed_camera_result
            from .fixed_camera_step import run_fixed_camera

            return fixed_camera_result(run, run_fixed_camera(run, q_now), started_s)
        state = start_pose(run, q_now, mount_guess(self.ctx))   # 1: the start pose; 0: intrinsics if needed
        hand_eye = measure_hand_eye(run, state)                 # 2: the camera mount
        board = measure_board_frame(run, state, hand_eye)       # 3: the level-aligned board frame
        sphere = measure_sphere(run, state, hand_eye, board)    # 4: the sphere's end points
        staged = identify_staged(run, sphere)                   # 6: the paper's staged identification
        joint = estimate_joint(run, state, hand_eye, sphere, staged)   # 6b: the joint estimate, the final model
        verification = verify_models(run, state, hand_eye, board, sphere, staged, joint)  # 6: fresh poses
        return routine_result(run, StageResults(state, hand_eye, board, sphere, staged, joint, verification),
                              started_s)

    def plan_all(self) -> dict[str, design.Plan]:
        """Every plan from the current pose and the cell's mount guess, without moving (dry run)."""
        if self.ctx.cell.fixed_camera:
            from .fixed_camera_step import dry_run_plans as fixed_camera_plans

            return fixed_camera_plans(self.context)
        return dry_run_plans(self.context)
