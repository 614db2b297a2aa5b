"""Step 6, verification: fresh poses after the fit, never fitted, measure both models.

::

    verification = verify_models(run, state, hand_eye, board, sphere, staged, joint)
    verification.staged, verification.joint      # results.json "verification", "verification_joint"

The staged model is measured through the camera (end points, as the fit's); the joint
estimate from the fresh views' pixels
(:func:`armcal.calibration.joint.solve.view_position_errors`). Poses from
:func:`armcal.calibration.pose_design.verification_plan`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration.identification import error_stats
from armcal.cell_config.errors import RoutineError

from .identification_step import errors_before_after
from .joint_step import verification_views
from .observe import Observation, measured
from .sphere_step import end_points

if TYPE_CHECKING:
    from .board_frame_step import BoardFrameStage
    from .hand_eye_step import HandEyeStage
    from .identification_step import IdentificationStage
    from .joint_step import JointStage
    from .run_context import RunContext
    from .sphere_step import SphereStage
    from .state import RoutineState


@dataclass(frozen=True)
class VerificationStage:
    """staged: results.json ``verification`` (the staged model on the fresh poses, camera
    measured); joint: ``verification_joint`` (the joint estimate from their pixels, None with
    fewer than 3 views of decoded corners). Both None when the cell asks for no verification."""

    staged: dict | None = None
    joint: dict | None = None


def verify_models(run: RunContext, state: RoutineState, hand_eye: HandEyeStage, board: BoardFrameStage,
                  sphere: SphereStage, staged: IdentificationStage, joint: JointStage) -> VerificationStage:
    """Observe the fresh poses and score both models on them."""
    if not run.settings.verification_points:
        return VerificationStage()
    he = hand_eye.result
    vplan = run.planner(state.camera_model).verification(board.T_base_board, he.T_flange_cam, sphere.centre_plan)
    vobs = measured(run.observe_plan("verify", vplan, state.measure))
    if not vobs:
        raise RoutineError(f"verification: none of the {len(vplan)} fresh poses measured")
    verify = _staged_on_fresh_poses(run, staged, vobs, he.p_cam_end_mm, board.result.R_base_board)
    vdata = verification_views(vobs)
    if vdata is None:
        return VerificationStage(verify, None)
    from armcal.calibration.joint.solve import view_position_errors

    ve = view_position_errors(joint.result, vdata)
    ve = ve[np.isfinite(ve)]
    verify_joint = {"points": int(len(ve)), "after_mm": error_stats(ve),
                    "improved": bool(ve.mean() < verify["before_mm"]["mean"]),
                    "per_point_after_mm": ve.tolist(),
                    "what": "flange position error of the joint estimate at the "
                            "fresh poses, from their pixels (a 6-dof camera "
                            "displacement fitted to each view's residuals)"}
    run.progress.say(f"  joint estimate on the fresh poses: mean error "
                     f"{ve.mean():.4f} mm (from their pixels)")
    return VerificationStage(verify, verify_joint)


def _staged_on_fresh_poses(run: RunContext, staged: IdentificationStage, vobs: list[Observation],
                           p_cam_end_mm: np.ndarray, R_base_board: np.ndarray) -> dict:
    """The measured error of the nominal and the staged model at the fresh poses ``vobs``."""
    qv = np.deg2rad([o.q_read_deg for o in vobs])
    mv = end_points(vobs, p_cam_end_mm, R_base_board)
    before, after = errors_before_after(run.ctx.robot, staged.result, qv, mv)
    run.progress.say(f"  staged model on {len(vobs)} fresh poses: mean error "
                     f"{before.mean():.4f} mm nominal -> {after.mean():.4f} mm staged (camera-measured)")
    improved = bool(after.mean() < before.mean())
    if not improved:
        run.progress.say("  WARNING: the identified model is worse than the nominal one on fresh poses; "
                         "do not deploy it (see docs/routine.md, 'When verification fails')")
    return {"points": len(vobs), "improved": improved,
            "before_mm": error_stats(before), "after_mm": error_stats(after),
            "per_point_before_mm": before.tolist(), "per_point_after_mm": after.tolist()}
