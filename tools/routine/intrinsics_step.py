"""Step 0: camera intrinsics from planned board views, when the cell has no camera model yet.

The arm carries the camera through tilted, rolled, near and far views of the board
(:func:`armcal.calibration.pose_design.intrinsics_plan`, checked with a pinhole guess from the
image size and the configured field of view). Each view's decoded corners are recorded as an
``intrinsics_view`` event, so a resumed run does not revisit finished views and replay
recomputes the same calibration.

::

    outcome = calibrate_intrinsics(run, q_start, mount_guess)   # RunContext, (6,) rad, (4, 4) mm
    outcome.calibration.camera                                   # the model every later stage uses

The routine puts the calibrated model into its RoutineState (tools/routine/start_step.py);
this step changes nothing of the run's but what it records.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from armcal.calibration import pose_design as design
from armcal.calibration.kinematics import fk_matrix
from armcal.cell_config.errors import RoutineError
from armcal.cell_config.routine import MIN_INTRINSICS_VIEWS

if TYPE_CHECKING:
    from .run_context import RunContext

INTRINSICS_VIEW = "intrinsics_view"
CAMERA_CALIBRATED = "camera_calibrated"
MIN_VIEWS = MIN_INTRINSICS_VIEWS


def _view_event(label, q_rad, det) -> dict:
    return {"label": label, "q_commanded_deg": np.rad2deg(q_rad).tolist(), "ok": bool(det.ok),
            "reason": det.reason, "ids": np.asarray(det.ids).tolist(),
            "pixels": np.asarray(det.pixels).tolist()}


class _RecordedView:
    """A Detection rebuilt from an ``intrinsics_view`` event (what calibration needs of it)."""

    def __init__(self, e: dict):
        self.ok, self.reason = e["ok"], e["reason"]
        self.ids = np.array(e["ids"], int).reshape(-1, 2)
        self.pixels = np.array(e["pixels"], float).reshape(-1, 2)


@dataclass(frozen=True)
class IntrinsicsOutcome:
    """What step 0 gives the routine: the calibration (``calibration.vision.intrinsics``'s
    result: ``camera``, ``rms_px``, ``views_used``, ``provenance()``) and every view it visited,
    ``views``: ((label, q (6,) rad as commanded, Detection or its recorded fields), ...) in
    visiting order (the joint estimate fits them too)."""

    calibration: Any
    views: tuple[tuple[str, np.ndarray, Any], ...] = ()


def calibrate_intrinsics(run: RunContext, q_start: np.ndarray, mount: np.ndarray,
                         plan: design.Plan | None = None) -> IntrinsicsOutcome:
    """Plan, visit and detect the views, calibrate; records a ``camera_calibrated`` event.
    q_start: (6,) rad; mount: (4, 4) the mount guess T_flange_cam (mm). plan: the views
    planned already (a fixed camera's: tools/routine/fixed_camera_step.py), or None to plan
    them here for a camera on the flange."""
    from armcal.calibration.vision.grid_board import detect_grid
    from armcal.calibration.vision.intrinsics import calibrate_intrinsics as calibrate

    s = run.settings
    settings = run.camera.settings_in_force
    size = (settings.width, settings.height)
    layout = run.ctx.layout
    aim = np.array([0.5 * layout.cols * layout.square_mm, 0.5 * layout.rows * layout.square_mm, 0.0])
    # Before any pose is measured: the board is assumed to face the camera at the configured
    # distance, centred under it. Only the plan's visibility checks depend on this guess.
    T_base_board = (fk_matrix(run.ctx.robot.params, q_start)[0] @ mount
                    @ np.linalg.inv(design.centre_pose(aim, s.intrinsics_distance_mm)))
    guess = design.guess_camera(size, s.intrinsics_fov_deg)
    if plan is None:
        plan = run.planner(None).intrinsics(T_base_board, mount, guess, aim, q_start, MIN_VIEWS)
    prior = {e["payload"]["label"]: e["payload"] for e in run.prior_events_of(INTRINSICS_VIEW)}
    run.progress.step("intrinsics", len(plan))
    run.before_motion()
    t0 = time.monotonic()
    views: list[Any] = []   # Detection, or _RecordedView (the same fields, from the session)
    visited: list[tuple[str, np.ndarray, Any]] = []

    def done(label: str, q: np.ndarray, det: Any, reused: bool) -> None:
        if not reused:
            run.event(INTRINSICS_VIEW, _view_event(label, q, det))
        detail = f"{len(det.ids)} corners" if det.ok or reused else det.reason
        run.progress.pose(label, det.ok, detail, reused)
        views.append(det)
        visited.append((label, np.asarray(q, float), det))

    # view k is detected on a worker while the arm moves on to view k + 1 (its event is
    # recorded then); a run stopped meanwhile still records the view it was detecting
    pending: tuple[str, np.ndarray, Future] | None = None

    def finish(view: tuple[str, np.ndarray, Future] | None) -> None:
        if view is not None:
            done(view[0], view[1], view[2].result(), False)

    def finish_pending() -> None:
        nonlocal pending
        view, pending = pending, None
        finish(view)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="armcal-detect") as pool:
        try:
            for label, q in zip(plan.labels, plan.q, strict=True):
                if label in prior:
                    finish_pending()
                    done(label, q, _RecordedView(prior[label]), True)
                    continue
                frame = run.observer.frame_at("intrinsics", label, q)
                # this view's detection is under way before the last one is recorded, so
                # that a stop while recording that one still records this frame's view
                previous, pending = pending, (label, q, pool.submit(detect_grid, frame.gray(), layout))
                finish(previous)
            finish_pending()
        except BaseException:
            finish_pending()
            raise
    run.record_time("intrinsics", time.monotonic() - t0)
    usable = sum(1 for v in views if v.ok)
    if usable < MIN_VIEWS:
        raise RoutineError(f"intrinsics: only {usable} of {len(views)} views decoded (need {MIN_VIEWS})")
    result = calibrate(views, layout, size)
    run.event(CAMERA_CALIBRATED, {"camera": result.camera.to_dict(), **result.provenance()})
    run.progress.say(f"  camera calibrated from {len(result.views_used)} views: "
                     f"RMS {result.rms_px:.3f} px, fx {result.camera.camera_matrix[0, 0]:.2f} px")
    return IntrinsicsOutcome(result, tuple(visited))
