"""One frame measured: the camera pose and every decoded corner, with the cell's board and a camera model.

::

    measure = pose_measure(layout, camera_model, "all")    # gray image -> PoseMeasurement
    m = measure(frame.gray())
    if m.ok: m.T_board_cam, m.ids, m.pixels

The routine builds one per camera model in force: the cell's, or step 0's once it has
calibrated one (tools/routine/intrinsics_step.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class PoseMeasurement(NamedTuple):
    """One frame measured: the camera pose and every decoded corner (the joint estimate's data).
    A tuple, so the observer's ``(ok, T, rms, n, reason, ...)`` reading of any measure function
    holds."""

    ok: bool
    T_board_cam: np.ndarray | None          # (4, 4) mm, None when not ok
    rms_px: float
    n_corners: int
    reason: str                             # why not ok ("" when ok)
    ids: np.ndarray                         # (K, 2) int inner-corner (i, j)
    pixels: np.ndarray                      # (K, 2) px
    marks: dict | None = None               # {ArUco id: (2,) px} a loose scale bar's marks seen


def pose_measure(layout, camera_model, method: str, marks: dict | None = None
                 ) -> Callable[[np.ndarray], PoseMeasurement]:
    """gray image (H, W) uint8 -> :class:`PoseMeasurement` with the vision package
    (:func:`armcal.calibration.vision.pose.measure_pose`, ``method`` its corner choice).
    marks: {ArUco id: MarkGeometry} of loose scale bars' marks to find too
    (:func:`armcal.calibration.vision.marks.detect_marks`), in frames where the board measured."""
    from armcal.calibration.vision.marks import detect_marks
    from armcal.calibration.vision.pose import measure_pose

    groups: dict = {}
    for i, geometry in (marks or {}).items():
        groups.setdefault(geometry, []).append(i)

    def measure(gray: np.ndarray) -> PoseMeasurement:
        m = measure_pose(gray, layout, camera_model, method=method)
        det = m.detection
        ids = det.ids if (m.ok and det is not None) else np.zeros((0, 2), int)
        px = det.pixels if (m.ok and det is not None) else np.zeros((0, 2))
        seen: dict = {}
        if m.ok:
            for geometry, wanted in groups.items():
                seen.update(detect_marks(gray, wanted, geometry))
        return PoseMeasurement(m.ok, m.T_board_cam if m.ok else None, m.rms_px, m.n_corners, m.reason, ids, px,
                               seen)

    return measure
