"""The routine's final identification: the joint estimate over every fitted view's corners.

Views used: step 0's intrinsics views (their commanded joints: that step records no
read-back), the start pose, both hand-eye sweeps, the board-frame moves, the centre and the
sphere (all of it: the held-out split is the staged identification's). Verification views
stay out and are predicted afterwards. The staged results (hand-eye, board frame,
identification) are the start point and the report's cross-checks.
"""

from __future__ import annotations

import numpy as np

from armcal.calibration.joint.model import CornerData
from armcal.cell_config.errors import IdentificationError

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


def fitted_views(routine) -> tuple[CornerData, list[str]]:
    """Every fitted view with decoded corners, in the order they were made, and their labels."""
    views, labels, seen = [], [], set()
    for label, q, det in routine.intrinsics_views:
        if det.ok and len(det.ids) >= MIN_CORNERS:
            views.append((q, det.ids, det.pixels))
            labels.append(f"intrinsics/{label}")
    for o in routine.observer.made:
        if o.ok and o.step in JOINT_STEPS and o.key not in seen and len(o.ids) >= MIN_CORNERS:
            seen.add(o.key)
            views.append((np.deg2rad(o.q_read_deg), o.ids, o.pixels))
            labels.append(f"{o.step}/{o.label}")
    return _corner_data(views), labels


def verification_views(obs) -> CornerData | None:
    views = [(np.deg2rad(o.q_read_deg), o.ids, o.pixels) for o in obs
             if o.ok and len(o.ids) >= MIN_CORNERS]
    return _corner_data(views) if len(views) >= 3 else None


def camera_fit(obs, corner_noise_px: float) -> dict:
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


def joint_estimate(routine, staged, he, rows, camera_model):
    """The joint estimate, started from the staged results or from PnP + classical hand-eye,
    whichever reprojects better. Returns (JointResult, labels of the views used)."""
    from armcal.calibration.joint.solve import JointInit, initialise, median_reprojection_px, solve_joint
    from armcal.calibration.pose_design import estimate_T_base_board

    st = routine.settings
    layout = routine.ctx.layout
    data, labels = fitted_views(routine)
    q_rows = np.deg2rad([o.q_read_deg for o in rows])
    T_rows = np.array([o.T_board_cam for o in rows])
    T_bb = estimate_T_base_board(staged.robot, q_rows, T_rows, he.T_flange_cam)
    candidates = [JointInit(he.T_flange_cam, T_bb, staged.identified_vector,
                            "staged: single-axis hand-eye, board frame and identification")]
    try:
        candidates.append(initialise(routine.robot, camera_model, layout, data,
                                     st.mount_guess_T_flange_cam))
    except IdentificationError as exc:
        # The staged start is always there; a failed second start only narrows the choice.
        routine.progress.say(f"  joint estimate: no PnP + hand-eye start ({exc}); starting from the staged results")
    scores = []
    for c in candidates:
        robot = routine.robot if c.mdh_vector is None else routine.robot.with_params(
            staged.robot.params)
        scores.append(median_reprojection_px(robot, camera_model, layout, data, c.T_flange_cam,
                                             c.T_base_board))
    best = candidates[int(np.argmin(scores))]
    best.source += f" (median reprojection at the start {min(scores):.3g} px)"
    priors = joint_priors(st, layout, routine.ctx.source)
    res = solve_joint(routine.robot, camera_model, layout, data, init=best, priors=priors,
                      compliance=st.compliance, corner_noise_px=st.corner_noise_px)
    return res, labels
