"""Step 6, identification: the paper's staged fit of the kinematic parameters to the sphere's end points.

::

    staged = identify_staged(run, sphere)      # IdentificationStage
    staged.result.robot, staged.report         # the staged model, results.json "identification"

The numbers are :func:`armcal.calibration.identification.identify` (docs/identification.md):
the board is level-aligned, so the routine states its frame model explicitly. The joint
estimate (tools/routine/joint_step.py) starts from this fit; the report keeps it for
comparison.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armcal.calibration.identification import IdentificationResult, identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.kinematics import fk
from armcal.cell_config.errors import IdentificationError

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel

    from .run_context import RunContext
    from .sphere_step import SphereStage


@dataclass(frozen=True)
class IdentificationStage:
    """result: the staged identification (``robot``, ``predict_measurements``, ``fit_index``,
    ...). report: its results.json section ``identification`` (the solver's wall time taken
    out: replay compares results.json byte for byte)."""

    result: IdentificationResult
    report: dict


def identify_staged(run: RunContext, sphere: SphereStage) -> IdentificationStage:
    """The staged identification of the sphere's end points (``centre=0``: the centre pose)."""
    st = run.settings
    run.progress.step("identification")
    with run.timed("identification"):
        result = identify(run.ctx.robot, sphere.q_rad, sphere.m_mm, IdentifySettings(
            method=st.method, frame_rotation=st.frame_rotation,
            holdout=st.holdout_fraction, seed=st.seed), centre=0)
    report = result.to_report()
    # Wall time is not a result: kept out of results.json so replay compares byte for byte.
    run.record_time("identification_solver", report["solver"].pop("time_s", float("nan")))
    return IdentificationStage(result, report)


def errors_before_after(robot: RobotModel, result: IdentificationResult, q_rad: np.ndarray,
                        m_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) position errors (mm) of the NOMINAL ``robot`` and of the identified model at the
    joints ``q_rad`` (N, 6) against the end points ``m_mm`` (N, 3). The nominal model is placed
    by the measurement frame fitted on the fit rows with the freedom the identification had
    (``result.nominal_frame``: the one fit its statistics' "before" uses)."""
    if result.nominal_frame is None:   # identify() always sets it; a hand-made result may not
        raise IdentificationError("the identification carries no nominal measurement frame")
    _, p_nom = fk(robot.params, q_rad)
    R_nom, t_nom = result.nominal_frame
    before = np.linalg.norm(m_mm - (p_nom @ R_nom.T + t_nom), axis=1)
    after = np.linalg.norm(m_mm - result.predict_measurements(q_rad), axis=1)
    return before, after


def per_point(robot: RobotModel, staged: IdentificationStage, sphere: SphereStage) -> dict:
    """The report's per-point errors of the staged fit: ``before_mm``, ``after_mm`` (N,) and
    ``role`` (N,) "fit" or "held_out"."""
    before, after = errors_before_after(robot, staged.result, sphere.q_rad, sphere.m_mm)
    role = np.array(["fit"] * len(sphere.q_rad), dtype=object)
    role[staged.result.holdout_index] = "held_out"
    return {"before_mm": before, "after_mm": after, "role": role}
