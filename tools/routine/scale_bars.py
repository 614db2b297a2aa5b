"""Loose scale bars in the joint estimate: their marks placed by the fitted views, then one row each.

A cell's ``routine.joint.scale_references`` item ``{kind: scale_bar, marks: [3, 7],
distance_mm: 480.003, sigma_mm: 0.005}`` is a bar lying where the camera sees it (docs/board.md,
"A loose scale bar"). Every frame is searched for its marks (tools/routine/measure.py); once
the joint estimate has fitted the intrinsics and the print, each mark is triangulated from the
fitted views that saw it, and the estimate is solved again with the bar as one more scale
reference (calibration/joint/scale_bar.py)::

    refs, notes = bar_references(specs, result, data, view_marks)   # ScaleReference rows
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def view_marks(observations, labels: Sequence[str]) -> list[dict]:
    """The marks each fitted view saw ({id: (2,) px}), in the order of ``labels``
    (``step/label``; step 0's intrinsics views: none)."""
    by_label = {f"{o.step}/{o.label}": o.marks for o in observations}
    return [dict(by_label.get(label, {})) for label in labels]


def bar_references(specs, result, data, marks: Sequence[dict]) -> tuple[tuple, list[str]]:
    """(the ScaleReference of each bar of ``specs`` whose two marks were seen in enough views,
    what to say of each). result: the joint estimate without the bars (its fitted camera and
    print); data: its CornerData; marks: per view of ``data``, :func:`view_marks`."""
    from armcal.calibration.joint.scale_bar import MIN_VIEWS, bar_reference, triangulate, view_poses

    m = result.model
    geometry = result.x[m.s_geom]
    # the estimate's inliers only: a board corner the bar hides in part, or a spurious one on
    # the bar, is off by pixels and would tilt its view's pose (0.03 mm on the bar's length)
    data = data.subset(result.inliers)
    needed = sorted({v for v, seen in enumerate(marks) if any(i in seen for s in specs for i in s.marks)})
    poses = view_poses(result.camera, data, geometry, m.square_mm, m.half_w, m.half_h, views=needed)
    refs, notes = [], []
    for spec in specs:
        label = f"scale bar {spec.marks[0]}-{spec.marks[1]}"
        seen = {i: [v for v in needed if i in marks[v] and np.all(np.isfinite(poses[v]))] for i in spec.marks}
        few = [i for i, views in seen.items() if len(views) < MIN_VIEWS]
        if few:
            notes.append(f"{label}: mark {few[0]} seen in {len(seen[few[0]])} fitted views (need {MIN_VIEWS}): "
                         f"the bar is not used")
            continue
        points = [triangulate(np.array([marks[v][i] for v in views]), poses[views], result.camera)
                  for i, views in seen.items()]
        ref = bar_reference(label, points[0], points[1], geometry, spec.distance_mm, spec.sigma_mm)
        refs.append(ref)
        notes.append(f"{label}: marks seen in {points[0].views} and {points[1].views} views "
                     f"(reprojection {max(points[0].rms_px, points[1].rms_px):.3f} px), "
                     f"{ref.nominal_mm:.4f} mm apart in layout units, certified {spec.distance_mm:g} mm: "
                     f"sigma {ref.sigma_mm:.4f} mm with the triangulation")
    return tuple(refs), notes
