"""The routine with a fixed camera (``camera.mount: fixed``, eye-to-hand): the board on the flange.

::

    stages = run_fixed_camera(run, q_now)     # after the pre-flight; FixedCameraStages

The steps (docs/routine.md, "A fixed camera"):

- step 0, intrinsics when the cell has no camera model: pose_design's calibration views of the
  board, carried in front of the camera (:func:`armcal.calibration.fixed_camera_design.fixed_camera_intrinsics_plan`,
  planned with the cell's ``routine.camera_guess`` and ``routine.board_mount_guess``);
- step 1, the start pose, measured;
- the start transforms: T_flange_board and T_base_cam from the views made so far by PnP and the
  classical hand-eye on the nominal arm (:func:`armcal.calibration.joint.solve.initialise` in its
  eye-to-hand form), the guesses as one candidate; the best reprojecting one plans the sphere;
- step 4, the centre view and the varied sphere of views (the eye-in-hand sphere's relative
  poses, the board carried to them: ``fixed_camera_sphere_plan``);
- step 6b, the joint estimate in its eye-to-hand form over every view (the final model);
- step 6, verification on fresh views: the joint estimate's flange error from their pixels, and
  the nominal arm's (its transforms, camera and print fitted on the same views, the arm held).

The paper's staged steps (single-axis hand-eye, level-aligned board frame, identification from
end-point displacements) are defined for a camera on the flange and are skipped. Every motion
is a plan checked on the controller's limits and observed through the run's Observer (recorded,
so resume and replay work as for any run).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration import fixed_camera_design as fixed
from armcal.calibration import pose_design as design
from armcal.calibration.identification import error_stats
from armcal.cell_config.errors import IdentificationError, RoutineError

from .joint_step import (
    JointStage,
    best_start,
    camera_fit,
    joint_priors,
    joint_stage,
    run_fitted_views,
    verification_views,
)
from .observe import Observation, measured
from .start_step import start_pose
from .verify_step import VerificationStage

if TYPE_CHECKING:
    from armcal.calibration.joint.model import CornerData
    from armcal.calibration.joint.solve import JointInit, JointResult

    from .run_context import RunContext
    from .state import RoutineState

SETUP = "eye-to-hand"
NOMINAL_PRIOR_LENGTH_MM = 1e-6
NOMINAL_PRIOR_ANGLE_DEG = 1e-7
"""The arm held at nominal for the verification's nominal model (priors far below any effect)."""
SKIPPED_STAGED = ("skipped with a fixed camera: the single-axis hand-eye, the level-aligned board "
                  "frame and the identification from end-point displacements are defined for a "
                  "camera on the flange (docs/routine.md, 'A fixed camera')")


@dataclass(frozen=True)
class FixedCameraViews:
    """The start transforms and the sphere of views.

    T_base_cam, T_flange_board: (4, 4) mm, the start transforms the sphere was planned with.
    start_source: where they came from. centre_plan, sphere_plan: the plans. rows: the
    sphere's measured observations (the centre first)."""

    T_base_cam: np.ndarray
    T_flange_board: np.ndarray
    start_source: str
    centre_plan: design.Plan
    sphere_plan: design.Plan
    rows: tuple[Observation, ...]


@dataclass(frozen=True)
class FixedCameraStages:
    """Every stage's result of a completed fixed-camera run, in the order they ran."""

    state: RoutineState
    views: FixedCameraViews
    joint: JointStage
    verification: VerificationStage


def guesses(run: RunContext) -> tuple[np.ndarray, np.ndarray]:
    """(T_base_cam, T_flange_board) (4, 4) mm: the cell's ``routine.camera_guess`` and
    ``routine.board_mount_guess`` (the cell's parse made them required)."""
    st = run.settings
    if st.camera_guess_T_base_cam is None or st.board_mount_guess_T_flange_board is None:
        raise RoutineError(f"{run.ctx.source}: routine.camera_guess and routine.board_mount_guess "
                           f"are needed with camera.mount: fixed")
    return st.camera_guess_T_base_cam, st.board_mount_guess_T_flange_board


def _checks(run: RunContext, planner) -> dict:
    """The plans' visibility checks: a whole-view board's outline (``Planner.whole_view_check``),
    else the window under the optical axis, on the board."""
    whole = planner.whole_view_check()
    if whole:
        return {**whole, "margin_px": run.settings.margin_px}
    layout, st = run.ctx.layout, run.settings
    s = layout.square_mm
    return {"window_size_mm": st.window_size_mm, "margin_px": st.margin_px,
            "board_extent_mm": (s, (layout.cols - 1) * s, s, (layout.rows - 1) * s)}


def _aim(run: RunContext) -> np.ndarray:
    """(3,) the board's squares centre, board frame (mm)."""
    w, h = run.ctx.layout.size_mm
    return np.array([0.5 * w, 0.5 * h, 0.0])


def intrinsics_plan(run: RunContext, q_start: np.ndarray) -> design.Plan:
    """Step 0's views with the fixed camera, planned from the guesses and a pinhole guess."""
    from .intrinsics_step import MIN_VIEWS

    T_bc, T_fb = guesses(run)
    settings = run.camera.settings_in_force
    guess = design.guess_camera((settings.width, settings.height), run.settings.intrinsics_fov_deg)
    planner = run.planner(None)
    return planner.planned("intrinsics", "give camera.model (a calibrated camera skips this step)",
                           fixed.fixed_camera_intrinsics_plan, planner.plan_robot, T_bc, T_fb, guess,
                           _aim(run), q_start, min_views=MIN_VIEWS, **_checks(run, planner))


def run_fixed_camera(run: RunContext, q_now: np.ndarray) -> FixedCameraStages:
    """Every stage after the pre-flight for a fixed camera (the module docstring)."""
    T_bc, T_fb = guesses(run)
    state = start_pose(run, q_now, T_fb, lambda q: intrinsics_plan(run, q))
    views = measure_views(run, state)
    joint = estimate_fixed_camera_joint(run, state, views)
    verification = verify_fixed_camera(run, state, views, joint)
    return FixedCameraStages(state, views, joint, verification)


def start_transforms(run: RunContext, state: RoutineState, data: CornerData | None) -> JointInit:
    """T_flange_board and T_base_cam to plan the sphere with: the best reprojecting of PnP +
    classical hand-eye on the views so far (nominal arm) and the guesses placed by the start
    view (:func:`armcal.calibration.joint.solve.initialise`, eye-to-hand)."""
    from armcal.calibration.joint.solve import JointInit, initialise

    _, T_fb = guesses(run)
    T_bc = fixed.estimate_T_base_cam(run.ctx.robot, state.q_start_rad[None], state.T_board_cam0[None], T_fb)
    fallback = JointInit(T_fb, T_bc, None, "routine.board_mount_guess, the camera placed by the start view")
    if data is None:
        return fallback
    try:
        return initialise(run.ctx.robot, state.camera_model, run.ctx.layout, data, T_fb, SETUP)
    except IdentificationError as exc:
        run.progress.say(f"  start transforms: no PnP + hand-eye start ({exc}); using the guesses")
        return fallback


def measure_views(run: RunContext, state: RoutineState) -> FixedCameraViews:
    """Plan the centre and the sphere of views from the start transforms, observe them."""
    so_far = _views_so_far(run, state)
    init = start_transforms(run, state, so_far)
    run.progress.say(f"  start transforms: {init.source}; camera at "
                     f"{np.round(init.T_base_board[:3, 3], 1).tolist()} mm in the base")
    st = run.settings
    planner = run.planner(state.camera_model)
    # JointInit's slots: T_flange_cam holds T_flange_board, T_base_board holds T_base_cam
    centre, sphere = planner.planned(
        "sphere", "a larger routine.sphere.distance_mm or a smaller radius_mm",
        fixed.fixed_camera_sphere_plan, planner.plan_robot, init.T_base_board, init.T_flange_cam,
        state.camera_model, _aim(run), state.q_start_rad, distance_mm=st.sphere_distance_mm,
        radius_mm=st.sphere_radius_mm, points=st.sphere_points, orientation=st.orientation,
        seed=st.seed, **_checks(run, planner))
    rows = measured(run.observe_plan("centre", centre, state.measure))
    rows += measured(run.observe_plan("sphere", sphere, state.measure))
    if len(rows) < 3:
        raise RoutineError(f"sphere: only {len(rows)} of {len(sphere) + 1} views measured (need 3)")
    return FixedCameraViews(init.T_base_board, init.T_flange_cam, init.source, centre, sphere, tuple(rows))


def _views_so_far(run: RunContext, state: RoutineState) -> CornerData | None:
    """Step 0's views and the start's as CornerData, None with fewer than 3."""
    try:
        return run_fitted_views(run, state)[0]
    except RoutineError:
        return None


def estimate_fixed_camera_joint(run: RunContext, state: RoutineState, views: FixedCameraViews) -> JointStage:
    """Step 6b: the joint estimate (eye-to-hand) over every fitted view: the final model."""
    from armcal.calibration.joint.solve import JointInit, initialise, median_reprojection_px, solve_joint

    ctx, st = run.ctx, run.settings
    cam_fit = camera_fit(views.rows, st.corner_noise_px)
    run.progress.step("joint estimate")
    data, labels = run_fitted_views(run, state)
    candidates = [JointInit(views.T_flange_board, views.T_base_cam, None,
                            f"the sphere's start transforms ({views.start_source})")]
    try:
        candidates.append(initialise(ctx.robot, state.camera_model, ctx.layout, data,
                                     views.T_flange_board, SETUP))
    except IdentificationError as exc:
        run.progress.say(f"  joint estimate: no PnP + hand-eye start ({exc})")
    scores = [median_reprojection_px(ctx.robot, state.camera_model, ctx.layout, data, c.T_flange_cam,
                                     c.T_base_board, SETUP) for c in candidates]
    with run.timed("joint_estimate"):
        joint = solve_joint(ctx.robot, state.camera_model, ctx.layout, data,
                            init=best_start(candidates, scores),
                            priors=joint_priors(st, ctx.layout, ctx.source), compliance=st.compliance,
                            corner_noise_px=st.corner_noise_px, setup=SETUP,
                            region_q=data.q)   # the region its truth score samples: every view's box
    return joint_stage(run, joint, labels, cam_fit,
                       f"camera at {np.round(joint.T_base_cam[:3, 3], 2).tolist()} mm in the base")


def nominal_arm_fit(run: RunContext, state: RoutineState, joint: JointResult) -> JointResult:
    """The nominal arm's best model of the same views: the joint estimate with the arm held at
    nominal (its priors far below any effect), the transforms, camera and print fitted. What
    the nominal kinematics with a perfect hand-eye would predict, for the verification."""
    from armcal.calibration.joint.solve import JointInit, solve_joint

    ctx, st = run.ctx, run.settings
    priors = dataclasses.replace(joint_priors(st, ctx.layout, ctx.source),
                                 prior_length_mm=NOMINAL_PRIOR_LENGTH_MM,
                                 prior_angle_deg=NOMINAL_PRIOR_ANGLE_DEG)
    init = JointInit(joint.T_flange_board, joint.T_base_cam, None, "the joint estimate's transforms")
    return solve_joint(ctx.robot, state.camera_model, ctx.layout, joint.model.data, init=init,
                       priors=priors, corner_noise_px=st.corner_noise_px, setup=SETUP)


def dry_run_plans(run: RunContext) -> dict[str, design.Plan]:
    """``armcal run --dry-run`` with a fixed camera: every plan from where the arm stands and the
    cell's guesses, nothing moved. Without a camera model: step 0's views (the real run's plan:
    it depends on the guesses alone), then the sphere and verification checked with the pinhole
    guess; with one, the camera placed by the frame at the current pose."""
    from .measure import pose_measure

    ctx, st = run.ctx, run.settings
    q_start = run.controller.read_joints()
    T_bc, T_fb = guesses(run)
    plans: dict[str, design.Plan] = {}
    camera: object = ctx.camera_model              # a CameraModel, or step 0's pinhole guess
    if ctx.camera_model is None:
        plans["intrinsics"] = intrinsics_plan(run, q_start)
        settings = run.camera.settings_in_force
        camera = design.guess_camera((settings.width, settings.height), st.intrinsics_fov_deg)
    else:
        m = pose_measure(ctx.layout, ctx.camera_model, st.measurement)(run.camera.capture(step="dry-run/start").gray())
        if not m.ok or m.T_board_cam is None:
            raise RoutineError(f"dry run: the board is not visible at the current pose ({m.reason})")
        T_bc = fixed.estimate_T_base_cam(ctx.robot, q_start[None], m.T_board_cam[None], T_fb)
    planner = run.planner(camera)
    check = _checks(run, planner)
    centre, sphere = planner.planned(
        "sphere", "a larger routine.sphere.distance_mm or a smaller radius_mm",
        fixed.fixed_camera_sphere_plan, planner.plan_robot, T_bc, T_fb, camera, _aim(run), q_start,
        distance_mm=st.sphere_distance_mm, radius_mm=st.sphere_radius_mm, points=st.sphere_points,
        orientation=st.orientation, seed=st.seed, **check)
    plans.update({"centre": centre, "sphere": sphere})
    if st.verification_points:
        plans["verification"] = planner.planned(
            "verification", "a larger routine.sphere.distance_mm or a smaller radius_mm",
            fixed.fixed_camera_verification_plan, planner.plan_robot, T_bc, T_fb, camera,
            centre.T_board_cam[0], centre.q[0], points=st.verification_points,
            radius_mm=st.sphere_radius_mm, orientation=st.verification_orientation, seed=st.seed + 1,
            **check)
    return plans


def verify_fixed_camera(run: RunContext, state: RoutineState, views: FixedCameraViews,
                        joint: JointStage) -> VerificationStage:
    """Step 6: fresh views, never fitted; the flange error of the joint estimate and of the
    nominal arm at each, from its pixels (:func:`~armcal.calibration.joint.solve.view_position_errors`)."""
    from armcal.calibration.joint.solve import view_position_errors

    st = run.settings
    if not st.verification_points:
        return VerificationStage()
    res = joint.result
    planner = run.planner(state.camera_model)
    vplan = planner.planned(
        "verification", "a larger routine.sphere.distance_mm or a smaller radius_mm",
        fixed.fixed_camera_verification_plan, planner.plan_robot, res.T_base_cam, res.T_flange_board,
        state.camera_model, views.centre_plan.T_board_cam[0], views.centre_plan.q[0],
        points=st.verification_points, radius_mm=st.sphere_radius_mm,
        orientation=st.verification_orientation, seed=st.seed + 1, **_checks(run, planner))
    vobs = measured(run.observe_plan("verify", vplan, state.measure))
    vdata = verification_views(vobs)
    if vdata is None:
        raise RoutineError(f"verification: only {len(vobs)} of {len(vplan)} fresh views measured (need 3)")
    after = view_position_errors(res, vdata)
    before = view_position_errors(nominal_arm_fit(run, state, res), vdata)
    ok = np.isfinite(after) & np.isfinite(before)
    before, after = before[ok], after[ok]
    improved = bool(after.mean() < before.mean())
    nominal = {"points": int(len(before)), "improved": improved, "before_mm": error_stats(before),
               "per_point_before_mm": before.tolist(),
               "what": "flange position error of the nominal arm at the fresh views, from their "
                       "pixels (its transforms, camera and print fitted on the same views as the "
                       "joint estimate, the arm held at nominal)"}
    verify_joint = {"points": int(len(after)), "after_mm": error_stats(after), "improved": improved,
                    "per_point_after_mm": after.tolist(),
                    "what": "flange position error of the joint estimate at the fresh views, from "
                            "their pixels (a 6-dof displacement fitted to each view's residuals)"}
    run.progress.say(f"  on {len(after)} fresh views: mean flange error {before.mean():.4f} mm "
                     f"nominal -> {after.mean():.4f} mm joint estimate (from their pixels)")
    if not improved:
        run.progress.say("  WARNING: the identified model is worse than the nominal one on fresh poses; "
                         "do not deploy it (see docs/routine.md, 'When verification fails')")
    return VerificationStage(nominal, verify_joint)
