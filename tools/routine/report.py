"""Write the routine's results: results.json, report.md, plots, corrected robot YAML and URDF.

``results.json`` holds only numbers computed from the observations (no timings, no paths), so
the file written by a live run and by ``armcal replay`` of its session compare byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from armcal.cell_config import plain

RESULTS = "results.json"
REPORT = "report.md"
CORRECTED_YAML = "corrected.yaml"
CORRECTED_URDF = "corrected.urdf"
ERROR_PLOT = "errors.png"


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
    vj = data.get("verification_joint")
    if vj:
        lines.append(_stats_row("verification, joint estimate (from pixels)", vj["after_mm"]))
    return lines


def _plot(path: Path, per_point: dict, verification: dict | None) -> None:
    # without pyplot: no global backend state
    from matplotlib.figure import Figure

    before, after = np.asarray(per_point["before_mm"]), np.asarray(per_point["after_mm"])
    held = np.asarray(per_point["role"]) == "held_out"
    fig = Figure(figsize=(10, 4.5), dpi=100)
    ax = fig.subplots()
    idx = np.arange(len(before))
    ax.plot(idx, before, "o-", ms=3, lw=1, color="tab:red", label="nominal model")
    ax.plot(idx, after, "o-", ms=3, lw=1, color="tab:blue", label="identified model")
    if held.any():
        ax.plot(idx[held], after[held], "s", ms=6, mfc="none", color="k", label="held out")
    if verification:
        n0 = len(before)
        vb, va = verification["per_point_before_mm"], verification["per_point_after_mm"]
        vi = np.arange(n0, n0 + len(vb))
        ax.plot(vi, vb, "^", ms=4, color="tab:red", alpha=0.6, label="verification, nominal")
        ax.plot(vi, va, "^", ms=4, color="tab:blue", alpha=0.6, label="verification, identified")
        ax.axvline(n0 - 0.5, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("measurement point (sphere points, then fresh verification poses)")
    ax.set_ylabel("position error (mm)")
    ax.set_title("Position error per point before and after identification")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path)


def write_outputs(out_dir: str | Path, result, *, timings: dict | None = None,
                  title: str = "armcal calibration report") -> dict[str, Path]:
    """Write every output of a routine run into ``out_dir``; returns {name: path}."""
    from armcal.calibration.urdf import robot_to_urdf
    from armcal.cell_config import save_robot, write_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    paths = {"results": out / RESULTS, "report": out / REPORT, "corrected_yaml": out / CORRECTED_YAML,
             "corrected_urdf": out / CORRECTED_URDF, "plot": out / ERROR_PLOT}
    write_atomic(paths["results"], results_bytes(data))
    contradicted = list(getattr(result, "contradicted", []))
    if contradicted:
        # No calibration is written whose standard errors its own residuals contradict.
        for key in ("corrected_yaml", "corrected_urdf"):
            paths.pop(key).unlink(missing_ok=True)
    else:
        save_robot(result.corrected_robot, paths["corrected_yaml"])
        write_atomic(paths["corrected_urdf"], robot_to_urdf(result.corrected_robot).encode())
    _plot(paths["plot"], result.per_point, data.get("verification"))
    text = report_markdown(data, timings or {}, title)
    joint = getattr(result, "joint", None)
    if joint is not None:
        from armcal.tools.solve_report import report_text, write_plots

        plots = write_plots(joint, out)
        section = "\n" + report_text(joint, "Joint estimate from pixels (the final identification)",
                                      plots=plots)
        text += section.replace("\n## ", "\n### ").replace("\n# ", "\n## ")
    write_atomic(paths["report"], text.encode())
    return paths


def _truth_section(data: dict) -> list[str]:
    """The simulated cell's TRUE error (tools/routine/truth.py), nothing for a real cell."""
    from .truth import truth_lines

    return truth_lines(data.get("truth"))


def report_markdown(data: dict, timings: dict, title: str) -> str:
    ident = data["identification"]
    he, bf = data["hand_eye"], data["board_frame"]
    lines = [f"# {title}", "", f"Cell: `{data['cell']}`", "",
             "## Position error before and after", "",
             "Errors are distances between measured end points and each model's prediction "
             "(measurement frame fitted on the fitted points), in mm.", ""]
    lines += before_after_table(data)
    v = data.get("verification_joint") or data.get("verification")
    if v and not v["improved"]:
        lines += ["", "**Warning: on fresh poses the identified model is worse than the nominal one. "
                  "Do not deploy `corrected.yaml`; see docs/routine.md, 'When verification fails'.**"]
    lines += ["", f"![per-point error]({ERROR_PLOT})", ""]
    lines += _truth_section(data)
    lines += ["## Parameter corrections", "",
              "| parameter | nominal | identified | delta | std error | status |",
              "|---|---|---|---|---|---|"]
    for p in ident["parameters"]:
        se = "–" if p["std_error"] is None else f"{p['std_error']:.5f}"
        lines.append(f"| {p['name']} ({p['unit']}) | {p['nominal']:.5f} | {p['identified']:.5f} | "
                     f"{p['delta']:+.5f} | {se} | {p['status'].replace('_', ' ')} |")
    idf = ident["identifiability"]
    lines += ["", "## Identifiability", ""]
    lines.append(f"- numerical rank {idf['rank']} of {idf['parameters']} parameters; condition number "
                 f"{idf['condition_number']:.3g} (all parameters: {idf['condition_number_all']:.3g})")
    lines.append(f"- identified: {', '.join(idf['identified']) or 'none'}")
    held = ", ".join(idf["held_at_nominal"]) or "none"
    lines.append(f"- held at nominal (no data of this kind can determine them): {held}")
    for combo in idf["undetermined_combinations"]:
        lines.append(f"- undetermined combination: {combo}")
    lines += ["", "## Hand-eye (single-axis rotation)", "",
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
    lines += ["", "## Board frame (level-aligned)", "",
              f"- rotation about base Z: {bf['yaw_deg']:.4f} deg (standard error {bf['yaw_sigma_deg']:.4f})",
              f"- departure from the level assumption: {bf['level_departure_deg']:.4f} deg; line tilts "
              f"{np.round(bf['tilt_deg'], 4).tolist()} deg; X-Y angle {bf['xy_angle_deg']:.4f} deg"]
    poses = data["poses"]
    lines += ["", "## Poses", "",
              f"- sphere: {poses['sphere_measured']} measured of {poses['sphere_planned']} planned "
              f"({len(poses['sphere_dropped_at_planning'])} dropped at planning)"]
    for step, label, reason in poses["skipped"]:
        lines.append(f"- skipped {step}/{label}: {reason}")
    if timings:
        lines += ["", "## Time", ""] + [f"- {k}: {v:.1f} s" for k, v in timings.items()]
    lines += ["", "Files: `corrected.yaml` (robot model, usable by every `--robot` option), "
              "`corrected.urdf`, `results.json` (all numbers).", ""]
    return "\n".join(lines)
