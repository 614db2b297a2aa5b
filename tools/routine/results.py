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


@dataclass
class RoutineResult:
    """The routine's numbers, JSON-able through :meth:`to_dict` (``results.json``)."""

    data: dict
    identification: IdentificationResult
    """The staged identification (the report's comparison)."""
    corrected_robot: RobotModel
    """The corrected model to deploy: the joint estimate's, with the robot file's fixed ends."""
    per_point: dict
    """The staged fit's per-point errors (identification_step.per_point)."""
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
    calib = s.state.intrinsics.calibration if s.state.intrinsics is not None else None
    plan = s.sphere.sphere_plan
    return {
        "cell": run.ctx.cell.name if run.ctx.cell.name is not None else run.ctx.source,
        "q_start_deg": np.rad2deg(s.state.q_start_rad).tolist(),
        "camera_calibration": None if calib is None else {
            "camera": calib.camera.to_dict(), **calib.provenance()},
        "hand_eye": s.hand_eye.summary,
        "board_frame": s.board.summary,
        "poses": {
            "sphere_planned": len(plan), "sphere_measured": s.sphere.sphere_measured,
            "sphere_dropped_at_planning": [[int(i), r] for i, r in plan.dropped],
            "skipped": [[o.step, o.label, o.reason] for o in run.observer.made if not o.ok],
        },
        "identification": s.staged.report,
        "verification": s.verification.staged,
        "camera_model_fit": s.joint.camera_fit,
        "joint": s.joint.data,
        "verification_joint": s.verification.joint,
    }


def routine_result(run: RunContext, s: StageResults, started_s: float) -> RoutineResult:
    """The RoutineResult of a completed run; ``started_s``: time.monotonic() at its start.
    On a simulated cell results.json gets the TRUE error of both models (tools/routine/truth.py)."""
    import time

    ctx, staged = run.ctx, s.staged.result
    data = results_data(run, s)
    per = per_point(ctx.robot, s.staged, s.sphere)
    run.record_time("total", time.monotonic() - started_s)
    joint = s.joint.result
    corrected = dataclasses.replace(
        joint.robot.with_params(joint.robot.params, name=ctx.robot.name),
        description=f"armcal run on cell {data['cell']}: joint estimate from {len(s.joint.labels)} "
                    f"views; flange as the nominal last link defines it")
    if ctx.simulated:
        from .truth import simulated_truth

        q_fit = s.sphere.q_rad[staged.fit_index]
        # the deployed model is the joint estimate's; the staged one is its cross-check
        data["truth"] = simulated_truth(ctx, corrected, q_fit)
        data["truth_staged"] = simulated_truth(ctx, staged.robot, q_fit)
    run.close_robot_step("other")
    rt = run_robot_time(ctx, run.controller, run.robot_steps)
    return RoutineResult(data=data, identification=staged,
                         corrected_robot=corrected.with_fixed_ends(*ctx.fixed_ends),
                         per_point=per, joint=joint, settings=ctx.settings,
                         # a replay has no wall clock: a real cell's times are not the arm's there
                         robot_time=None if not ctx.simulated and run.controller.backend == "replay" else rt,
                         timings=dict(run.timings))
