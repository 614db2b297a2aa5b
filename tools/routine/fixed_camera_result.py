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

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .robot_time import run_robot_time

if TYPE_CHECKING:
    from armcal.calibration.joint.solve import JointResult
    from armcal.calibration.robot_model import RobotModel

    from .fixed_camera_step import FixedCameraStages
    from .run_context import RunContext
    from .settings import RoutineSettings


@dataclass
class FixedCameraResult:
    """A fixed-camera run's numbers (``data`` is results.json), as :class:`.results.RoutineResult`
    has them for the commands (``to_dict``, ``settings``, ``robot_time``, ``contradicted``)."""

    data: dict
    corrected_robot: RobotModel
    joint: JointResult
    settings: RoutineSettings
    robot_time: dict | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def contradicted(self) -> list[str]:
        return list(self.joint.problems)

    def to_dict(self) -> dict:
        return self.data


def _pose(T: np.ndarray) -> dict:
    from armcal.calibration.poses import rotvec_deg_from_rotation

    return {"translation_mm": [float(v) for v in T[:3, 3]],
            "rotation_deg": [float(v) for v in rotvec_deg_from_rotation(T[:3, :3])]}


def results_data(run: RunContext, s: FixedCameraStages) -> dict[str, Any]:
    """``results.json`` without the simulated cell's truth."""
    from .fixed_camera_step import SETUP, SKIPPED_STAGED

    calib = s.state.intrinsics.calibration if s.state.intrinsics is not None else None
    plan = s.views.sphere_plan
    return {
        "cell": run.ctx.cell.name if run.ctx.cell.name is not None else run.ctx.source,
        "setup": SETUP,
        "q_start_deg": np.rad2deg(s.state.q_start_rad).tolist(),
        "camera_calibration": None if calib is None else {"camera": calib.camera.to_dict(), **calib.provenance()},
        "start_transforms": {"T_base_cam": _pose(s.views.T_base_cam),
                             "T_flange_board": _pose(s.views.T_flange_board),
                             "source": s.views.start_source},
        "staged_steps": SKIPPED_STAGED,
        "poses": {
            "sphere_planned": len(plan), "sphere_measured": sum(o.step == "sphere" for o in s.views.rows),
            "sphere_dropped_at_planning": [[int(i), r] for i, r in plan.dropped],
            "skipped": [[o.step, o.label, o.reason] for o in run.observer.made if not o.ok],
        },
        "verification": s.verification.staged,
        "camera_model_fit": s.joint.camera_fit,
        "joint": s.joint.data,
        "verification_joint": s.verification.joint,
    }


def fixed_camera_result(run: RunContext, s: FixedCameraStages, started_s: float) -> FixedCameraResult:
    """The result of a completed fixed-camera run; on a simulated cell with the TRUE error of
    the joint estimate (tools/routine/truth.py) on fresh configurations."""
    import time

    ctx = run.ctx
    data = results_data(run, s)
    run.record_time("total", time.monotonic() - started_s)
    joint = s.joint.result
    corrected = dataclasses.replace(
        joint.robot.with_params(joint.robot.params, name=ctx.robot.name),
        description=f"armcal run on cell {data['cell']} (fixed camera): joint estimate from "
                    f"{len(s.joint.labels)} views; flange as the nominal last link defines it")
    if ctx.simulated:
        from .truth import simulated_truth

        data["truth"] = simulated_truth(ctx, corrected, joint.model.data.q)
    run.close_robot_step("other")
    rt = run_robot_time(ctx, run.controller, run.robot_steps)
    return FixedCameraResult(data, corrected.with_fixed_ends(*ctx.fixed_ends), joint, ctx.settings,
                             None if not ctx.simulated and run.controller.backend == "replay" else rt,
                             dict(run.timings))


def write_fixed_camera_outputs(out: Path, result: FixedCameraResult, title: str) -> dict[str, Path]:
    """results.json, robot_time.json, corrected.yaml and .urdf (unless the residuals contradict
    the fit), errors.png and report.md into ``out``; returns {name: path}."""
    from armcal.calibration.urdf import robot_to_urdf
    from armcal.cell_config import save_robot, write_atomic
    from armcal.tools.solve_report import report_text, write_plots

    from .report import (
        CORRECTED_URDF,
        CORRECTED_YAML,
        ERROR_PLOT,
        JOINT_TITLE,
        REPORT,
        RESULTS,
        ROBOT_TIME,
        _plot_final,
        _writing,
        results_bytes,
    )

    out.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    paths = {"results": out / RESULTS, "report": out / REPORT, "corrected_yaml": out / CORRECTED_YAML,
             "corrected_urdf": out / CORRECTED_URDF, "plot": out / ERROR_PLOT}
    with _writing(paths["results"]):
        write_atomic(paths["results"], results_bytes(data))
    if result.robot_time is not None:
        paths["robot_time"] = out / ROBOT_TIME
        with _writing(paths["robot_time"]):
            write_atomic(paths["robot_time"], results_bytes(result.robot_time))
    if result.contradicted:
        for key in ("corrected_yaml", "corrected_urdf"):
            paths.pop(key).unlink(missing_ok=True)
    else:
        with _writing(paths["corrected_yaml"]):
            save_robot(result.corrected_robot, paths["corrected_yaml"])
        with _writing(paths["corrected_urdf"]):
            write_atomic(paths["corrected_urdf"], robot_to_urdf(result.corrected_robot).encode())
    with _writing(paths["plot"]):
        _plot_final(paths["plot"], data)
    with _writing(out):
        plots = write_plots(result.joint, out)
    joint_section = ("\n" + report_text(result.joint, JOINT_TITLE, plots=plots)).replace(
        "\n## ", "\n### ").replace("\n# ", "\n## ")
    with _writing(paths["report"]):
        write_atomic(paths["report"], report_markdown(data, result, title, joint_section).encode())
    return paths


def report_markdown(data: dict, result: FixedCameraResult, title: str, joint_section: str) -> str:
    """report.md of a fixed-camera run: the result, the fresh views, the TRUE error (simulated
    cells), the joint estimate, the start transforms, the poses, the time."""
    from .report import ERROR_PLOT, final_table
    from .robot_time import report_lines
    from .summary import summary_markdown
    from .truth import truth_lines

    lines = [f"# {title}", "", f"Cell: `{data['cell']}` (fixed camera: the board on the flange)", ""]
    lines += summary_markdown(data, result.settings, robot_time=result.robot_time)
    v = data.get("verification_joint")
    if v and not v["improved"]:
        lines += ["**Warning: on fresh poses the identified model is worse than the nominal one. "
                  "Do not deploy `corrected.yaml`; see docs/routine.md, 'When verification fails'.**", ""]
    lines += ["## Position error of the final model", "",
              "Flange position error at the fresh verification views, which no fit used, each from "
              "that view's own pixels: the joint estimate's, and the nominal arm's (its transforms, "
              "camera and print fitted on the same views, the arm held at nominal). mm.", ""]
    lines += final_table(data)
    lines += ["", f"![per-pose error of the final model]({ERROR_PLOT})", ""]
    lines += truth_lines(data.get("truth"))
    lines += [joint_section.strip("\n"), ""]
    st = data["start_transforms"]
    poses = data["poses"]
    lines += ["## Start transforms and staged steps", "",
              f"- the sphere was planned with T_base_cam at {np.round(st['T_base_cam']['translation_mm'], 2).tolist()} "
              f"mm and T_flange_board at {np.round(st['T_flange_board']['translation_mm'], 2).tolist()} mm "
              f"({st['source']})", f"- staged steps: {data['staged_steps']}", "",
              "## Poses", "",
              f"- sphere: {poses['sphere_measured']} measured of {poses['sphere_planned']} planned "
              f"({len(poses['sphere_dropped_at_planning'])} dropped at planning)"]
    lines += [f"- skipped {step}/{label}: {reason}" for step, label, reason in poses["skipped"]]
    lines += [""] + report_lines(result.robot_time)
    if result.timings:
        lines += ["", "## Time", ""] + [f"- {k}: {t:.1f} s" for k, t in result.timings.items()]
    lines += ["", "Files: `corrected.yaml` (robot model, usable by every `--robot` option), "
              "`corrected.urdf`, `results.json` (all numbers).", ""]
    return "\n".join(lines)
