"""The result of a fixed-camera run (eye-to-hand): ``results.json``, the report and the models.

::

    result = fixed_camera_result(run, stages, started_s)    # FixedCameraResult
    paths = write_fixed_camera_outputs(out_dir, result)      # via report.write_outputs

``results.json`` has the keys the summary reads (``joint``, ``verification``,
``verification_joint``, ``truth``: tools/routine/summary.py prints the same five facts as for
a camera on the flange) and, instead of the staged steps', ``setup``, ``start_transforms`` and
``staged_steps`` (why they are skipped). Every number is a function of the observations, so a
replay writes the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .results import (
    RunResult,
    camera_calibration,
    cell_label,
    joint_estimate_robot,
    joint_sections,
    poses_section,
    this_run_robot_time,
)

if TYPE_CHECKING:
    from .fixed_camera_step import FixedCameraStages
    from .run_context import RunContext


@dataclass(kw_only=True)
class FixedCameraResult(RunResult):
    """A fixed-camera run's numbers: :class:`.results.RunResult`'s alone (no staged path)."""


def _pose(T: np.ndarray) -> dict:
    from armcal.calibration.poses import rotvec_deg_from_rotation

    return {"translation_mm": [float(v) for v in T[:3, 3]],
            "rotation_deg": [float(v) for v in rotvec_deg_from_rotation(T[:3, :3])]}


def results_data(run: RunContext, s: FixedCameraStages) -> dict[str, Any]:
    """``results.json`` without the simulated cell's truth."""
    from .fixed_camera_step import SETUP, SKIPPED_STAGED

    return {
        "cell": cell_label(run),
        "setup": SETUP,
        "q_start_deg": np.rad2deg(s.state.q_start_rad).tolist(),
        "camera_calibration": camera_calibration(s.state),
        "start_transforms": {"T_base_cam": _pose(s.views.T_base_cam),
                             "T_flange_board": _pose(s.views.T_flange_board),
                             "source": s.views.start_source},
        "staged_steps": SKIPPED_STAGED,
        "poses": poses_section(run, s.views.sphere_plan, sum(o.step == "sphere" for o in s.views.rows)),
        **joint_sections(s.joint, s.verification),
    }


def fixed_camera_result(run: RunContext, s: FixedCameraStages, started_s: float) -> FixedCameraResult:
    """The result of a completed fixed-camera run; on a simulated cell with the TRUE error of
    the joint estimate (tools/routine/truth.py) on fresh configurations."""
    import time

    ctx = run.ctx
    data = results_data(run, s)
    run.record_time("total", time.monotonic() - started_s)
    joint = s.joint.result
    corrected = joint_estimate_robot(run, s.joint, data["cell"], " (fixed camera)")
    if ctx.simulated:
        from .truth import simulated_truth

        data["truth"] = simulated_truth(ctx, corrected, joint.model.data.q)
    robot_time = this_run_robot_time(run)
    return FixedCameraResult(data=data, corrected_robot=corrected.with_fixed_ends(*ctx.fixed_ends), joint=joint,
                             settings=ctx.settings, robot_time=robot_time, timings=dict(run.timings))


def write_fixed_camera_outputs(out: Path, result: FixedCameraResult, title: str) -> dict[str, Path]:
    """results.json, robot_time.json, corrected.yaml and .urdf (unless the residuals contradict
    the fit), errors.png and report.md into ``out``; returns {name: path}."""
    from armcal.cell_config import write_atomic

    from .report import _writing, joint_report_section, output_paths, write_results_and_models

    out.mkdir(parents=True, exist_ok=True)
    paths = write_results_and_models(out, result, output_paths(out))
    text = report_markdown(result.to_dict(), result, title, joint_report_section(out, result))
    with _writing(paths["report"]):
        write_atomic(paths["report"], text.encode())
    return paths


def report_markdown(data: dict, result: FixedCameraResult, title: str, joint_section: str) -> str:
    """report.md of a fixed-camera run: the result, the fresh views, the TRUE error (simulated
    cells), the joint estimate, the start transforms, the poses, the time."""
    from .report import report_closing, report_opening

    lines = report_opening(
        data, title, " (fixed camera: the board on the flange)", result.settings, result.robot_time,
        data.get("verification_joint"),
        "Flange position error at the fresh verification views, which no fit used, each from "
        "that view's own pixels: the joint estimate's, and the nominal arm's (its transforms, "
        "camera and print fitted on the same views, the arm held at nominal). mm.")
    lines += [joint_section.strip("\n"), ""]
    st = data["start_transforms"]
    lines += ["## Start transforms and staged steps", "",
              f"- the sphere was planned with T_base_cam at {np.round(st['T_base_cam']['translation_mm'], 2).tolist()} "
              f"mm and T_flange_board at {np.round(st['T_flange_board']['translation_mm'], 2).tolist()} mm "
              f"({st['source']})", f"- staged steps: {data['staged_steps']}", ""]
    lines += report_closing(data, result.robot_time, result.timings)
    return "\n".join(lines)
