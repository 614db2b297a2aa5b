"""The routine's result: ``results.json`` and the models, assembled from the stages' typed results.

::

    result = routine_result(run, stages, wall_s)     # RoutineResult; result.to_dict() is results.json

Every number in ``results.json`` is a function of the observations, so a resumed run and a
replay write the same bytes; wall times and this run's robot time ride beside it
(``timings``, ``robot_time``), never in it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .identification_step import per_point
from .robot_time import run_robot_time

if TYPE_CHECKING:
    from armcal.calibration.identification import IdentificationResult
    from armcal.calibration.joint.solve import JointResult
    from armcal.calibration.pose_design import Plan
    from armcal.calibration.robot_model import RobotModel

    from .board_frame_step import BoardFrameStage
    from .hand_eye_step import HandEyeStage
    from .identification_step import IdentificationStage
    from .joint_step import JointStage
    from .run_context import RunContext
    from .settings import RoutineSettings
    from .sphere_step import SphereStage
    from .state import RoutineState
    from .verify_step import VerificationStage


@dataclass(kw_only=True)
class RunResult:
    """A completed run's numbers as the commands read them, either camera mount (the report,
    the summary, replay): JSON-able through :meth:`to_dict` (``results.json``)."""

    data: dict
    """results.json."""
    corrected_robot: RobotModel
    """The corrected model to deploy: the joint estimate's, with the robot file's fixed ends."""
    joint: JointResult
    """The joint estimate (calibration.joint.solve.JointResult): the final identification."""
    settings: RoutineSettings
    """The routine settings the run used (not in results.json; the summary reads the print's
    measurement from them)."""
    robot_time: dict | None = None
    """This run's robot time (tools/routine/robot_time.py): simulated seconds on a simulated
    cell, wall seconds on a real one, None in a replay of a real cell. Not in results.json: a
    session stopped and resumed moves more than one run straight through, and results.json
    must not depend on that (it is the same for both); it goes to robot_time.json, the report
    and the summary."""
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per step of this run (the report's Time section; not in results.json)."""

    @property
    def contradicted(self) -> list[str]:
        """Why the joint estimate's residuals contradict its standard errors ([] when fine)."""
        return list(self.joint.problems)

    def to_dict(self) -> dict:
        return self.data


@dataclass(kw_only=True)
class RoutineResult(RunResult):
    """The result of a run with the camera on the flange: the shared numbers and the paper's
    staged path beside them."""

    identification: IdentificationResult
    """The staged identification (the report's comparison)."""
    per_point: dict
    """The staged fit's per-point errors (identification_step.per_point)."""


@dataclass(frozen=True)
class StageResults:
    """Every stage's typed result of one completed run, in the order they ran."""

    state: RoutineState
    hand_eye: HandEyeStage
    board: BoardFrameStage
    sphere: SphereStage
    staged: IdentificationStage
    joint: JointStage
    verification: VerificationStage


def results_data(run: RunContext, s: StageResults) -> dict[str, Any]:
    """``results.json`` without the simulated cell's truth (its keys in the file's order)."""
    return {
        "cell": cell_label(run),
        "q_start_deg": np.rad2deg(s.state.q_start_rad).tolist(),
        "camera_calibration": camera_calibration(s.state),
        "hand_eye": s.hand_eye.summary,
        "board_frame": s.board.summary,
        "poses": poses_section(run, s.sphere.sphere_plan, s.sphere.sphere_measured),
        "identification": s.staged.report,
        **joint_sections(s.joint, s.verification),
    }


def cell_label(run: RunContext) -> str:
    """results.json ``cell``: the cell's name, else its file."""
    return run.ctx.cell.name if run.ctx.cell.name is not None else run.ctx.source


def camera_calibration(state: RoutineState) -> dict | None:
    """results.json ``camera_calibration``: step 0's camera and its provenance, None when the
    cell gave the camera model."""
    calib = state.intrinsics.calibration if state.intrinsics is not None else None
    return None if calib is None else {"camera": calib.camera.to_dict(), **calib.provenance()}


def poses_section(run: RunContext, sphere_plan: Plan, sphere_measured: int) -> dict:
    """results.json ``poses``: the sphere planned, measured and dropped at planning, and every
    observation the run skipped ([step, label, why])."""
    return {
        "sphere_planned": len(sphere_plan), "sphere_measured": sphere_measured,
        "sphere_dropped_at_planning": [[int(i), r] for i, r in sphere_plan.dropped],
        "skipped": [[o.step, o.label, o.reason] for o in run.observer.made if not o.ok],
    }


def joint_sections(joint: JointStage, verification: VerificationStage) -> dict[str, Any]:
    """results.json's sections on the final model, in the file's order: the nominal arm's
    ``verification``, ``camera_model_fit``, the joint estimate and its ``verification_joint``."""
    return {
        "verification": verification.staged,
        "camera_model_fit": joint.camera_fit,
        "joint": joint.data,
        "verification_joint": verification.joint,
    }


def joint_estimate_robot(run: RunContext, joint: JointStage, cell: str, mount_note: str = "") -> RobotModel:
    """The deployed model: the joint estimate's arm under the robot file's name, described as
    armcal run's on ``cell`` (``mount_note`` after it, e.g. " (fixed camera)"), without the
    robot file's fixed ends (:meth:`RobotModel.with_fixed_ends` adds them)."""
    robot = joint.result.robot
    return dataclasses.replace(
        robot.with_params(robot.params, name=run.ctx.robot.name),
        description=f"armcal run on cell {cell}{mount_note}: joint estimate from {len(joint.labels)} "
                    f"views; flange as the nominal last link defines it")


def this_run_robot_time(run: RunContext) -> dict | None:
    """The run's robot time (tools/routine/robot_time.py), its last step closed; None in a
    replay of a real cell, which has no wall clock of the arm's there."""
    ctx = run.ctx
    run.close_robot_step("other")
    rt = run_robot_time(ctx, run.controller, run.robot_steps)
    return None if not ctx.simulated and run.controller.backend == "replay" else rt


def routine_result(run: RunContext, s: StageResults, started_s: float) -> RoutineResult:
    """The RoutineResult of a completed run; ``started_s``: time.monotonic() at its start.
    On a simulated cell results.json gets the TRUE error of both models (tools/routine/truth.py)."""
    import time

    ctx, staged = run.ctx, s.staged.result
    data = results_data(run, s)
    per = per_point(ctx.robot, s.staged, s.sphere)
    run.record_time("total", time.monotonic() - started_s)
    corrected = joint_estimate_robot(run, s.joint, data["cell"])
    if ctx.simulated:
        from .truth import simulated_truth

        q_fit = s.sphere.q_rad[staged.fit_index]
        # the deployed model is the joint estimate's; the staged one is its cross-check
        data["truth"] = simulated_truth(ctx, corrected, q_fit)
        data["truth_staged"] = simulated_truth(ctx, staged.robot, q_fit)
    robot_time = this_run_robot_time(run)
    return RoutineResult(data=data, identification=staged,
                         corrected_robot=corrected.with_fixed_ends(*ctx.fixed_ends),
                         per_point=per, joint=s.joint.result, settings=ctx.settings,
                         robot_time=robot_time, timings=dict(run.timings))
