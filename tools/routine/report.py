"""Write the routine's results: results.json, report.md, plots, corrected robot YAML and URDF.

The report opens with the final result, the joint estimate from pixels (the deployed
``corrected.yaml``: tools/routine/summary.py), its error at the fresh poses (``errors.png``)
and, on a simulated cell, its TRUE error; then the joint estimate's detail; then the paper's
staged path for comparison (its before/after table, ``errors_staged.png``, its parameters,
the hand-eye and the board frame), the poses and the time per step.

``results.json`` holds only numbers computed from the observations (no timings, no paths), so
the file written by a live run and by ``armcal replay`` of its session compare byte for byte.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from armcal.cell_config import plain

if TYPE_CHECKING:
    from .fixed_camera_result import FixedCameraResult
    from .results import RoutineResult, RunResult

RESULTS = "results.json"
REPORT = "report.md"
CORRECTED_YAML = "corrected.yaml"
CORRECTED_URDF = "corrected.urdf"
ERROR_PLOT = "errors.png"
STAGED_PLOT = "errors_staged.png"
ROBOT_TIME = "robot_time.json"
OUTPUT_FILES = (RESULTS, REPORT, CORRECTED_YAML, CORRECTED_URDF, ERROR_PLOT, STAGED_PLOT, ROBOT_TIME)
"""Every file write_outputs may write (a replay checks none of them lands in the session)."""
JOINT_TITLE = "The joint estimate from pixels (the final model: corrected.yaml)"


def results_bytes(data: dict) -> bytes:
    """Canonical JSON of the results (sorted keys, repr-exact floats, NaN as null)."""

    return (json.dumps(plain(data, nonfinite="null"), sort_keys=True, indent=1) + "\n").encode()


def _stats_row(name: str, s: dict | None) -> str:
    if not s:
        return f"| {name} | – | – | – | – |"
    return f"| {name} | {s['max']:.4f} | {s['mean']:.4f} | {s['std']:.4f} | {s['n']} |"


def before_after_table(data: dict) -> list[str]:
    """The paper's before/after table (max / mean / std, mm) as Markdown lines."""
    stats = data["identification"]["statistics_mm"]
    lines = ["| points | max (mm) | mean (mm) | std (mm) | n |", "|---|---|---|---|---|"]
    for key, title in (("fit", "fitted"), ("holdout", "held out")):
        lines.append(_stats_row(f"{title}, nominal", stats["before"].get(key)))
        lines.append(_stats_row(f"{title}, identified", stats["after"].get(key)))
    v = data.get("verification")
    if v:
        lines.append(_stats_row("verification, nominal", v["before_mm"]))
        lines.append(_stats_row("verification, identified (staged)", v["after_mm"]))
    return lines


def final_table(data: dict) -> list[str]:
    """The final model's error at the fresh verification poses (max / mean / std, mm)."""
    v, vj = data.get("verification"), data.get("verification_joint")
    lines = ["| fresh poses (not fitted) | max (mm) | mean (mm) | std (mm) | n |", "|---|---|---|---|---|"]
    lines.append(_stats_row("nominal model (camera-measured)", v["before_mm"] if v else None))
    lines.append(_stats_row("**joint estimate** (from their pixels)", vj["after_mm"] if vj else None))
    return lines


def _plot_staged(path: Path, per_point: dict, verification: dict | None) -> None:
    """The staged path's per-point error before and after (the paper's Fig. 7)."""
    # without pyplot: no global backend state
    from matplotlib.figure import Figure

    before, after = np.asarray(per_point["before_mm"]), np.asarray(per_point["after_mm"])
    held = np.asarray(per_point["role"]) == "held_out"
    fig = Figure(figsize=(10, 4.5), dpi=100)
    ax = fig.subplots()
    idx = np.arange(len(before))
    ax.plot(idx, before, "o-", ms=3, lw=1, color="tab:red", label="nominal model")
    ax.plot(idx, after, "o-", ms=3, lw=1, color="tab:blue", label="identified model (staged)")
    if held.any():
        ax.plot(idx[held], after[held], "s", ms=6, mfc="none", color="k", label="held out")
    if verification:
        n0 = len(before)
        vb, va = verification["per_point_before_mm"], verification["per_point_after_mm"]
        vi = np.arange(n0, n0 + len(vb))
        ax.plot(vi, vb, "^", ms=4, color="tab:red", alpha=0.6, label="verification, nominal")
        ax.plot(vi, va, "^", ms=4, color="tab:blue", alpha=0.6, label="verification, identified (staged)")
        ax.axvline(n0 - 0.5, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("measurement point (sphere points, then fresh verification poses)")
    ax.set_ylabel("position error (mm)")
    ax.set_title("The staged path, for comparison: position error per point before and after")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path)


def _plot_final(path: Path, data: dict) -> None:
    """The final model's (the joint estimate's) error at each fresh verification pose, beside
    the nominal model's there."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    v, vj = data.get("verification"), data.get("verification_joint")
    fig = Figure(figsize=(10, 4.5), dpi=100)
    ax = fig.subplots()
    if vj:
        after = np.asarray(vj["per_point_after_mm"])
        before = np.asarray(v["per_point_before_mm"]) if v else np.zeros(0)
        aligned = len(before) == len(after)
        if not aligned:  # a pose without enough corners for the pixel measure: compare sorted
            before, after = np.sort(before), np.sort(after)
        ax.plot(np.arange(len(before)), before, "^-", ms=4, lw=1, color="tab:red",
                label="nominal model (camera-measured)")
        ax.plot(np.arange(len(after)), after, "o-", ms=4, lw=1, color="tab:blue",
                label="joint estimate (from the pose's pixels)")
        ax.set_xlabel("fresh verification pose" if aligned else "fresh verification poses, each curve sorted")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no fresh verification poses measured", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_ylabel("flange position error (mm)")
    ax.set_title("The final model (joint estimate) at fresh poses the fit did not use")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


@contextlib.contextmanager
def _writing(path: Path) -> Iterator[None]:
    """An OSError of the block names ``path``: a failed write() (ENOSPC) carries no file name,
    and the caller's one-line error must say which file could not be written."""
    try:
        yield
    except OSError as exc:
        if exc.filename:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def write_outputs(out_dir: str | Path, result: RoutineResult | FixedCameraResult, *,
                  title: str = "armcal calibration report") -> dict[str, Path]:
    """Write every output of a routine run into ``out_dir``; returns {name: path}. The
    report's Time section is ``result.timings``."""
    from armcal.cell_config import write_atomic

    from .fixed_camera_result import FixedCameraResult, write_fixed_camera_outputs

    out = Path(out_dir)
    if isinstance(result, FixedCameraResult):             # a fixed camera's run: no staged steps
        return write_fixed_camera_outputs(out, result, title)
    out.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    paths = write_results_and_models(out, result, {**output_paths(out), "plot_staged": out / STAGED_PLOT})
    with _writing(paths["plot_staged"]):
        _plot_staged(paths["plot_staged"], result.per_point, data.get("verification"))
    text = report_markdown(data, result.timings, title, joint_section=joint_report_section(out, result),
                           settings=result.settings,
                           robot_time=result.robot_time)
    with _writing(paths["report"]):
        write_atomic(paths["report"], text.encode())
    return paths


def output_paths(out: Path) -> dict[str, Path]:
    """{name: path} in ``out`` of the outputs every run writes (either camera mount)."""
    return {"results": out / RESULTS, "report": out / REPORT, "corrected_yaml": out / CORRECTED_YAML,
            "corrected_urdf": out / CORRECTED_URDF, "plot": out / ERROR_PLOT}


def write_results_and_models(out: Path, result: RunResult,
                             paths: dict[str, Path]) -> dict[str, Path]:
    """Write the outputs both camera mounts write before their own: results.json, the run's
    robot_time.json (when it has one), corrected.yaml and .urdf (removed instead when the
    residuals contradict the fit) and errors.png, to ``paths`` (:func:`output_paths` and the
    caller's own). Returns ``paths`` with robot_time added and the models dropped as done."""
    from armcal.calibration.urdf import robot_to_urdf
    from armcal.cell_config import save_robot, write_atomic

    paths = dict(paths)
    data = result.to_dict()
    with _writing(paths["results"]):
        write_atomic(paths["results"], results_bytes(data))
    if result.robot_time is not None:   # this run's, not the session's: beside results.json, not in it
        paths["robot_time"] = out / ROBOT_TIME
        with _writing(paths["robot_time"]):
            write_atomic(paths["robot_time"], results_bytes(result.robot_time))
    if result.contradicted:
        # No calibration is written whose standard errors its own residuals contradict.
        for key in ("corrected_yaml", "corrected_urdf"):
            paths.pop(key).unlink(missing_ok=True)
    else:
        with _writing(paths["corrected_yaml"]):
            save_robot(result.corrected_robot, paths["corrected_yaml"])
        with _writing(paths["corrected_urdf"]):
            write_atomic(paths["corrected_urdf"], robot_to_urdf(result.corrected_robot).encode())
    with _writing(paths["plot"]):
        _plot_final(paths["plot"], data)
    return paths


def joint_report_section(out: Path, result: RunResult) -> str:
    """The report's section on the joint estimate (tools/solve_report.py's report, one heading
    level down), its residual plots written into ``out``."""
    from armcal.tools.solve_report import report_text, write_plots

    with _writing(out):
        plots = write_plots(result.joint, out)
    return ("\n" + report_text(result.joint, JOINT_TITLE, plots=plots)).replace(
        "\n## ", "\n### ").replace("\n# ", "\n## ")


def _truth_section(data: dict) -> list[str]:
    """The simulated cell's TRUE error (tools/routine/truth.py), nothing for a real cell."""
    from .truth import truth_lines

    return truth_lines(data.get("truth"))


def _staged_truth(data: dict) -> list[str]:
    """One line: the staged model's TRUE error, beside the final one (simulated cells)."""
    staged, final = data.get("truth_staged"), data.get("truth")
    if not staged or not final or "unidirectional" not in staged["calibrated_region"]:
        return []
    s = staged["calibrated_region"]["unidirectional"]
    f = final["calibrated_region"]["unidirectional"]["corrected"]["any_flange_point"]["mean_mm"]
    return [f"TRUE error of the staged model against the simulated arm (calibrated region, any "
            f"flange point, approached from below, as in the section above): "
            f"{s['nominal']['any_flange_point']['mean_mm']:.4f} mm nominal -> "
            f"{s['corrected']['any_flange_point']['mean_mm']:.4f} mm staged, against "
            f"{f:.4f} mm for the joint estimate.", ""]


def report_markdown(data: dict, timings: dict, title: str, *, joint_section: str = "",
                    settings=None, robot_time: dict | None = None) -> str:
    """report.md: the final result first, the staged path further down (module docstring).
    robot_time: tools/routine/robot_time.py's section, or None."""
    lines = report_opening(
        data, title, "", settings, robot_time, data.get("verification_joint") or data.get("verification"),
        "The joint estimate's flange position error at the fresh verification poses, which "
        "no fit used, each from that pose's own pixels; the nominal model's at the same "
        "poses as the camera measures it (hand-eye end point, measurement frame fitted). mm.")
    if joint_section:
        lines += [joint_section.strip("\n"), ""]
    lines += _staged_markdown(data)
    lines += report_closing(data, robot_time, timings)
    return "\n".join(lines)


def report_opening(data: dict, title: str, cell_note: str, settings, robot_time: dict | None,
                   verification: dict | None, error_what: str) -> list[str]:
    """report.md's opening lines, either camera mount: the title, the cell (``cell_note`` after
    its name), the summary, a warning when ``verification`` (results.json's section on the
    deployed model's fresh poses) says it got worse, the final model's position error
    (``error_what`` says whose, where, from what) with its plot, and on a simulated cell its
    TRUE error."""
    from .summary import summary_markdown

    lines = [f"# {title}", "", f"Cell: `{data['cell']}`{cell_note}", ""]
    lines += summary_markdown(data, settings, robot_time=robot_time)
    if verification and not verification["improved"]:
        lines += ["**Warning: on fresh poses the identified model is worse than the nominal one. "
                  "Do not deploy `corrected.yaml`; see docs/routine.md, 'When verification fails'.**", ""]
    lines += ["## Position error of the final model", "", error_what, ""]
    lines += final_table(data)
    lines += ["", f"![per-pose error of the final model]({ERROR_PLOT})", ""]
    lines += _truth_section(data)
    return lines


def report_closing(data: dict, robot_time: dict | None, timings: dict[str, float]) -> list[str]:
    """report.md's closing lines, either camera mount: the poses (the sphere's, every skipped
    one), the robot time, the wall time per step (``timings``, s) and the files written."""
    from .robot_time import report_lines

    poses = data["poses"]
    lines = ["## Poses", "",
             f"- sphere: {poses['sphere_measured']} measured of {poses['sphere_planned']} planned "
             f"({len(poses['sphere_dropped_at_planning'])} dropped at planning)"]
    for step, label, reason in poses["skipped"]:
        lines.append(f"- skipped {step}/{label}: {reason}")
    lines += [""] + report_lines(robot_time)
    if timings:
        lines += ["", "## Time", ""] + [f"- {k}: {v:.1f} s" for k, v in timings.items()]
    lines += ["", "Files: `corrected.yaml` (robot model, usable by every `--robot` option), "
              "`corrected.urdf`, `results.json` (all numbers).", ""]
    return lines


def _staged_markdown(data: dict) -> list[str]:
    """The paper's staged path, for comparison: not the deployed model."""
    ident = data["identification"]
    lines = ["## The staged path (the paper's method), for comparison", "",
             "The paper's steps run first: single-axis hand-eye, level-aligned board frame and "
             "identification from the measured end points. They give the joint estimate its "
             "start and cross-check it; their model is NOT the one written to `corrected.yaml`.", "",
             "### Position error before and after (staged)", "",
             "Errors are distances between measured end points and each model's prediction "
             "(measurement frame fitted on the fitted points), in mm.", ""]
    lines += before_after_table(data)
    lines += ["", f"![per-point error, staged path]({STAGED_PLOT})", ""]
    lines += _staged_truth(data)
    lines += ["### Parameter corrections of the staged identification (not the deployed model)", "",
              "| parameter | nominal | identified (staged) | delta | std error | status |",
              "|---|---|---|---|---|---|"]
    for p in ident["parameters"]:
        se = "–" if p["std_error"] is None else f"{p['std_error']:.5f}"
        lines.append(f"| {p['name']} ({p['unit']}) | {p['nominal']:.5f} | {p['identified']:.5f} | "
                     f"{p['delta']:+.5f} | {se} | {p['status'].replace('_', ' ')} |")
    idf = ident["identifiability"]
    lines += ["", "### Identifiability of the staged identification", ""]
    lines.append(f"- numerical rank {idf['rank']} of {idf['parameters']} parameters; condition number "
                 f"{idf['condition_number']:.3g} (all parameters: {idf['condition_number_all']:.3g})")
    lines.append(f"- identified: {', '.join(idf['identified']) or 'none'}")
    held = ", ".join(idf["held_at_nominal"]) or "none"
    lines.append(f"- held at nominal (no data of this kind can determine them): {held}")
    for combo in idf["undetermined_combinations"]:
        lines.append(f"- undetermined combination: {combo}")
    return lines + [""] + _hand_eye_and_board(data)


def _hand_eye_and_board(data: dict) -> list[str]:
    he, bf = data["hand_eye"], data["board_frame"]
    lines = ["### Hand-eye (single-axis rotation)", "",
             f"- end point in the camera frame: {np.round(he['p_cam_end_mm'], 4).tolist()} mm, "
             f"standard error {np.round(he['sigma_p_cam_end_mm'], 4).tolist()} mm",
             f"- joint-6 axis: circle RMS {he['joint6_axis']['circle_rms_mm']:.4f} mm, plane RMS "
             f"{he['joint6_axis']['plane_rms_mm']:.4f} mm, radius {he['joint6_axis']['radius_mm']:.2f} mm",
             f"- joint-5 axis: circle RMS {he['joint5_axis']['circle_rms_mm']:.4f} mm, plane RMS "
             f"{he['joint5_axis']['plane_rms_mm']:.4f} mm, radius {he['joint5_axis']['radius_mm']:.2f} mm",
             f"- angle between the axes {he['axis_angle_deg']:.4f} deg, common normal "
             f"{he['axis_distance_mm']:.4f} mm"]
    for method, c in (he.get("classical") or {}).items():
        if isinstance(c, dict) and "distance_mm" in c:
            lines.append(f"- classical {method} hand-eye (nominal model) differs by {c['distance_mm']:.3f} mm")
    lines += ["", "### Board frame (level-aligned)", "",
              f"- rotation about base Z: {bf['yaw_deg']:.4f} deg (standard error {bf['yaw_sigma_deg']:.4f})",
              f"- departure from the level assumption: {bf['level_departure_deg']:.4f} deg; line tilts "
              f"{np.round(bf['tilt_deg'], 4).tolist()} deg; X-Y angle {bf['xy_angle_deg']:.4f} deg", ""]
    return lines
