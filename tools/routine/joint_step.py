"""The routine's final identification: the joint estimate over every fitted view's corners.

Views used: step 0's intrinsics views (their commanded joints: that step records no
read-back), the start pose, both hand-eye sweeps, the board-frame moves, the centre and the
sphere (all of it: the held-out split is the staged identification's). Verification views
stay out and are predicted afterwards. The staged results (hand-eye, board frame,
identification) are the start point and the report's cross-checks.

::

    joint = estimate_joint(run, state, hand_eye, sphere, staged)     # JointStage
    joint.result.robot, joint.data                                    # the final model, results.json "joint"

The numbers are :func:`armcal.calibration.joint.solve.solve_joint` (docs/solve.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from armcal.calibration.joint.model import CornerData
from armcal.cell_config.errors import IdentificationError

from .observe import Observation

if TYPE_CHECKING:
    from armcal.calibration.handeye import HandEyeResult
    from armcal.calibration.identification import IdentificationResult
    from armcal.calibration.joint.solve import JointInit, JointResult

    from .hand_eye_step import HandEyeStage
    from .identification_step import IdentificationStage
    from .run_context import RunContext
    from .runner import CellContext
    from .sphere_step import SphereStage
    from .state import RoutineState

JOINT_STEPS = ("start", "hand_eye_joint6", "hand_eye_joint5", "board_x", "board_y", "centre",
               "sphere")
MIN_CORNERS = 6


def _corner_data(views) -> CornerData:
    """CornerData from [(q (6,) rad, ids (K, 2), pixels (K, 2))]."""
    from armcal.cell_config.errors import RoutineError

    if len(views) < 3:
        raise RoutineError(f"joint estimate: only {len(views)} views carry decoded corners (need "
                           f"3); a session recorded before observations kept their corners "
                           f"cannot be resumed into the joint estimate: start a new session "
                           f"(armcal replay re-measures its frames and is not affected)")
    q, vi, ij, px = [], [], [], []
    for k, (qk, ids, pix) in enumerate(views):
        q.append(qk)
        vi.append(np.full(len(ids), k))
        ij.append(np.asarray(ids, int).reshape(-1, 2))
        px.append(np.asarray(pix, float).reshape(-1, 2))
    return CornerData(np.array(q), np.concatenate(vi), np.concatenate(ij), np.concatenate(px))


@dataclass(frozen=True)
class JointStage:
    """result: the joint estimate (the final model: ``robot``, ``problems``, ``predicted``, ...).
    data: its results.json section ``joint`` (the views' labels in ``views``; the solver's wall
    time taken out). labels: the views fitted, ``step/label``. camera_fit: results.json
    ``camera_model_fit``, whether the given camera model fitted the sphere's images."""

    result: JointResult
    data: dict
    labels: tuple[str, ...]
    camera_fit: dict


def fitted_views(intrinsics_views: Iterable[tuple[str, np.ndarray, Any]],
                 observations: Iterable[Observation]) -> tuple[CornerData, list[str]]:
    """Every fitted view with decoded corners, in the order they were made, and their labels.
    intrinsics_views: step 0's (label, q (6,) rad, detection); observations: the run's, in order
    (those of the fitted steps, ``JOINT_STEPS``, are used)."""
    views, labels, seen = [], [], set()
    for label, q, det in intrinsics_views:
        if det.ok and len(det.ids) >= MIN_CORNERS:
            views.append((q, det.ids, det.pixels))
            labels.append(f"intrinsics/{label}")
    for o in observations:
        if o.ok and o.step in JOINT_STEPS and o.key not in seen and len(o.ids) >= MIN_CORNERS:
            seen.add(o.key)
            views.append((np.deg2rad(o.q_read_deg), o.ids, o.pixels))
            labels.append(f"{o.step}/{o.label}")
    return _corner_data(views), labels


def verification_views(obs) -> CornerData | None:
    views = [(np.deg2rad(o.q_read_deg), o.ids, o.pixels) for o in obs
             if o.ok and len(o.ids) >= MIN_CORNERS]
    return _corner_data(views) if len(views) >= 3 else None


def camera_fit(obs: Iterable[Observation], corner_noise_px: float) -> dict:
    """Whether the given camera model fits: the median per-view PnP RMS of ``obs`` against
    the corner noise."""
    from armcal.calibration.joint.solve import CONTRADICTION_FACTOR

    rms = [o.rms_px for o in obs if o.ok and np.isfinite(o.rms_px)]
    med = float(np.median(rms)) if rms else float("nan")
    limit = CONTRADICTION_FACTOR * corner_noise_px
    return {"median_view_rms_px": med, "limit_px": limit, "fits": bool(med <= limit)}


def joint_priors(settings, layout, source: str):
    """The joint estimate's priors from the cell's ``routine.joint``: the steel-rule reading
    (``board_measured_mm``) and the scale references placed on ``layout``."""
    from armcal.calibration.joint.solve import JointPriors

    from .scale_references import resolve_references

    return JointPriors.from_measurement(
        layout, settings.board_measured_mm, settings.board_measured_sigma_mm,
        references=resolve_references(settings.scale_references, layout, source))


def estimate_joint(run: RunContext, state: RoutineState, hand_eye: HandEyeStage, sphere: SphereStage,
                   staged: IdentificationStage) -> JointStage:
    """Step 6b, the final identification: every fitted view made so far (step 0's and the
    observer's), started from the staged results; says what it found."""
    cam_fit = camera_fit(sphere.rows, run.settings.corner_noise_px)
    if not cam_fit["fits"]:
        run.progress.say(
            f"  WARNING: the camera model does not fit these images (median reprojection "
            f"{cam_fit['median_view_rms_px']:.3f} px, far above the corner noise; limit "
            f"{cam_fit['limit_px']:.2g} px): the staged steps above are biased by it. The "
            f"joint estimate refines the model instead of fitting on.")
    run.progress.step("joint estimate")
    data, labels = run_fitted_views(run, state)
    from .scale_bars import view_marks

    with run.timed("joint_estimate"):
        joint = joint_estimate(run.ctx, state.camera_model, data, staged.result, hand_eye.result,
                               sphere.rows, run.progress.say, labels,
                               marks=view_marks(run.observer.made, labels))
    return joint_stage(run, joint, labels, cam_fit,
                       f"fx {joint.value('fx'):.3f} px, print scale {joint.value('scale_x') * 100:+.3f}"
                       f" / {joint.value('scale_y') * 100:+.3f} %")


def run_fitted_views(run: RunContext, state: RoutineState) -> tuple[CornerData, list[str]]:
    """:func:`fitted_views` of the run so far: step 0's views and the observer's."""
    return fitted_views(state.intrinsics.views if state.intrinsics is not None else (),
                        run.observer.made)


def joint_stage(run: RunContext, joint: JointResult, labels: list[str], cam_fit: dict,
                found: str) -> JointStage:
    """The JointStage of a solved joint estimate (either setup): results.json's ``joint``
    section with the fitted views' ``labels`` and without the solver's wall time (a run
    timing, recorded as ``joint_solver``), and what it found said, ``found`` (the setup's own
    figures) after the common ones, then every problem as an ERROR line."""
    joint_data = joint.to_dict()
    run.record_time("joint_solver", joint_data["solver"].pop("time_s", float("nan")))
    joint_data["views"] = labels
    run.progress.say(
        f"  {len(labels)} views, {int(joint.inliers.sum())} corners: reprojection RMS "
        f"{joint.rms_px:.4f} px, predicted position error {joint.predicted['mean_mm']:.4f} mm "
        f"(p95 {joint.predicted['p95_mm']:.4f}), {found}")
    for problem in joint.problems:
        run.progress.say(f"  ERROR: {problem}")
    return JointStage(joint, joint_data, tuple(labels), cam_fit)


def best_start(candidates: list[JointInit], scores: list[float]) -> JointInit:
    """The start of the joint estimate that reprojects best: the candidate of the least
    ``scores`` (median reprojection error at the start, px, one per candidate), its source
    saying so."""
    k = int(np.argmin(scores))
    return dataclasses.replace(candidates[k], source=candidates[k].source
                               + f" (median reprojection at the start {min(scores):.3g} px)")


def joint_estimate(ctx: CellContext, camera_model, data: CornerData, staged: IdentificationResult,
                   he: HandEyeResult, rows: Sequence[Observation], say: Callable[[str], None],
                   labels: Sequence[str] | None = None, marks: Sequence[dict] | None = None) -> JointResult:
    """The joint estimate of the views ``data``, started from the staged results or from PnP +
    classical hand-eye, whichever reprojects better. rows: the sphere's observations (the
    staged start's board placement); say: where a note on the start goes; labels: the views'
    ``step/label`` (the sphere's are what the budget's "twice the sphere points" repeats; None:
    every view). marks: per view of ``data``, the loose scale bars' marks it saw
    (tools/routine/scale_bars.py): with a bar in the cell, the estimate is solved again with
    it as one more scale reference, from the first solution."""
    from armcal.calibration.joint.solve import JointInit, initialise, median_reprojection_px, solve_joint
    from armcal.calibration.pose_design import estimate_T_base_board

    st = ctx.settings
    layout = ctx.layout
    robot = ctx.robot
    q_rows = np.deg2rad([o.q_read_deg for o in rows])
    T_rows = np.array([o.T_board_cam for o in rows])
    T_bb = estimate_T_base_board(staged.robot, q_rows, T_rows, he.T_flange_cam)
    candidates = [JointInit(he.T_flange_cam, T_bb, staged.identified_vector,
                            "staged: single-axis hand-eye, board frame and identification")]
    try:
        candidates.append(initialise(robot, camera_model, layout, data, st.mount_guess_T_flange_cam))
    except IdentificationError as exc:
        # The staged start is always there; a failed second start only narrows the choice.
        say(f"  joint estimate: no PnP + hand-eye start ({exc}); starting from the staged results")
    scores = []
    for c in candidates:
        start_robot = robot if c.mdh_vector is None else robot.with_params(staged.robot.params)
        scores.append(median_reprojection_px(start_robot, camera_model, layout, data, c.T_flange_cam,
                                             c.T_base_board))
    priors = joint_priors(st, layout, ctx.source)
    # the predicted error is for the region the model is claimed in: the joint box of the
    # sphere's fitted poses (results.json's calibrated region, where a simulated cell's truth is scored)
    sphere = None if labels is None else np.array([label.startswith("sphere/") for label in labels])

    def solve(init, priors):
        return solve_joint(robot, camera_model, layout, data, init=init, priors=priors,
                           compliance=st.compliance, corner_noise_px=st.corner_noise_px,
                           region_q=q_rows[staged.fit_index],
                           more_views=sphere if sphere is not None and sphere.any() else None,
                           more_views_what="the sphere's views")

    result = solve(best_start(candidates, scores), priors)
    from .scale_references import bar_specs

    bars = bar_specs(st.scale_references)
    if not bars or marks is None:
        return result
    from armcal.calibration.jacobians import params_to_vector

    from .scale_bars import bar_references

    refs, notes = bar_references(bars, result, data, marks)
    for note in notes:
        say(f"  {note}")
    if not refs:
        return result
    again = JointInit(result.T_flange_cam, result.T_base_board,
                      params_to_vector(result.robot.params, result.robot.has_beta),
                      "the joint estimate without the scale bars")
    return solve(again, dataclasses.replace(priors, references=tuple(priors.references) + refs))
