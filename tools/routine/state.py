"""What every stage after the start knows: where the routine started and with which camera model.

The RoutineState is made once, by the start stage (tools/routine/start_step.py), and passed to
every stage after it; it is frozen, so no stage changes what another reads. What was hidden
on the routine object before (the camera model step 0 adopted, step 0's views the joint
estimate fits too) is a field here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .measure import PoseMeasurement
from .observe import Observation

if TYPE_CHECKING:
    from armcal.calibration.vision.camera_model import CameraModel

    from .intrinsics_step import IntrinsicsOutcome


@dataclass(frozen=True)
class RoutineState:
    """The run's start, for every later stage.

    q_start_rad: (6,) the start pose's joints (rad): where a fresh session found the arm, or
        the recorded start of the run that began a resumed session.
    start: the start pose's Observation (its T_board_cam places the board for the plans).
    camera_model: the intrinsics in force: the cell's ``camera.model``, or step 0's.
    measure: gray image -> PoseMeasurement with that camera model
        (tools/routine/measure.py); every observation after the start is measured by it.
    mount_guess_T_flange_cam: (4, 4) the cell's ``routine.mount_guess`` (mm).
    intrinsics: step 0's outcome (its calibration and every view it visited), or None when
        the cell gave a camera model.
    """

    q_start_rad: np.ndarray
    start: Observation
    camera_model: CameraModel
    measure: Callable[[np.ndarray], PoseMeasurement] = field(compare=False)
    mount_guess_T_flange_cam: np.ndarray
    intrinsics: IntrinsicsOutcome | None = None

    @property
    def T_board_cam0(self) -> np.ndarray:
        """(4, 4) the camera in the board frame at the start pose (mm)."""
        assert self.start.T_board_cam is not None     # a start that did not measure is refused
        return self.start.T_board_cam
