"""The sphere step's plan chosen by its information (``routine.pose_design.method`` d-optimal or
a-optimal): the glue between the routine and calibration/optimal_design.py.

The views made so far (step 0's, the start pose, the hand-eye sweeps and the board-frame
moves, with the corners each decoded) and the joint estimate's priors (the print's
measurement, the scale references) are what the design already knows; it adds the
``design_views`` candidates that teach the joint estimate most about the arm. A resumed or
replayed run reads the same observations, so it designs the same plan.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from armcal.calibration import optimal_design as od

from .joint_step import JOINT_STEPS, MIN_CORNERS, joint_priors

if TYPE_CHECKING:
    from .observe import Observation
    from .planning import Planner


def views_made(intrinsics_views: Iterable[tuple[str, np.ndarray, Any]],
               observations: Iterable[Observation]) -> od.ViewSet:
    """The fitted views made so far (step 0's (label, q, detection) and the run's observations,
    as :func:`.joint_step.fitted_views` takes them): joint readings (V, 6) rad and their
    decoded corners."""
    q, ij = [], []
    for _, qk, det in intrinsics_views:
        if det.ok and len(det.ids) >= MIN_CORNERS:
            q.append(np.asarray(qk, float))
            ij.append(np.asarray(det.ids, int).reshape(-1, 2))
    seen = set()
    for o in observations:
        if o.ok and o.step in JOINT_STEPS and o.key not in seen and len(o.ids) >= MIN_CORNERS:
            seen.add(o.key)
            q.append(np.deg2rad(o.q_read_deg))
            ij.append(np.asarray(o.ids, int).reshape(-1, 2))
    return od.ViewSet(np.array(q).reshape(-1, 6), ij)


def designed_sphere(planner: Planner, q_start, T_base_board, T_flange_cam, aim_board_mm,
                    base_views: od.ViewSet | None, say: Callable[[str], None] | None, check: dict):
    """(centre plan, designed plan) for :meth:`.planning.Planner.sphere`; ``say`` gets the
    design's line. base_views None: nothing made yet (a dry run)."""
    ctx = planner.ctx
    st, layout = ctx.settings, ctx.layout
    ids, _ = layout.inner_corners()
    i, j = layout.inner_corner_ij(ids)
    board_ij = np.c_[np.ravel(i), np.ravel(j)].astype(int)
    if base_views is None:
        base_views = od.ViewSet(np.zeros((0, 6)), [])
    centre, plan, chosen = od.designed_sphere_plan(
        planner.plan_robot, T_base_board, T_flange_cam, planner.camera_model, board_ij, layout.square_mm,
        layout.size_mm, aim_board_mm, q_start, criterion=st.pose_design, views=st.design_views,
        candidates=st.design_candidates, distance_mm=st.sphere_distance_mm, radius_mm=st.sphere_radius_mm,
        orientation=st.orientation, max_roll_deg=st.design_max_roll_deg, region=st.design_region,
        seed=st.seed, base_views=base_views,
        priors=joint_priors(st, layout, ctx.source), compliance=st.compliance, **check)
    if say is not None:
        say(f"  pose design {chosen.summary()}")
    return centre, plan
