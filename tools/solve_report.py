"""report.md and its plots for a joint estimate (``armcal solve`` and the routine).

Plots (matplotlib, Agg): ``residuals_per_view.png`` (RMS per view), ``residuals_image.png``
(mean residual vector in cells of the image, scaled up), ``residuals_board.png`` (the same over
the board). A systematic pattern in the fields is model error the fit did not absorb (a
camera model too simple for the lens, a print shape beyond the low-order terms).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _binned(xy: np.ndarray, r: np.ndarray, extent, cells=(16, 9)):
    (x0, x1), (y0, y1) = extent
    ix = np.clip(((xy[:, 0] - x0) / (x1 - x0) * cells[0]).astype(int), 0, cells[0] - 1)
    iy = np.clip(((xy[:, 1] - y0) / (y1 - y0) * cells[1]).astype(int), 0, cells[1] - 1)
    k = iy * cells[0] + ix
    n = np.bincount(k, minlength=cells[0] * cells[1])
    mu = np.stack([np.bincount(k, r[:, i], minlength=n.size) for i in range(2)], axis=1).astype(float)
    ok = n >= 5
    mu[ok] /= n[ok, None]
    gx = x0 + (np.arange(cells[0]) + 0.5) * (x1 - x0) / cells[0]
    gy = y0 + (np.arange(cells[1]) + 0.5) * (y1 - y0) / cells[1]
    GX, GY = np.meshgrid(gx, gy)
    return GX.ravel()[ok], GY.ravel()[ok], mu[ok]


def write_plots(res, out: Path) -> list[str]:
    # Figure without pyplot: no global backend state, and a quarter second less to import
    from matplotlib.figure import Figure

    m = res.model
    r = res.residuals_px[res.inliers]
    files = []
    fig = Figure(figsize=(9, 3.2))
    ax = fig.subplots()
    ax.bar(np.arange(len(res.per_view_rms_px)), res.per_view_rms_px, color="tab:blue")
    ax.axhline(res.rms_px, color="k", lw=0.8, label=f"all: {res.rms_px:.4f} px")
    ax.set_xlabel("view")
    ax.set_ylabel("RMS residual (px)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "residuals_per_view.png", dpi=110)
    files.append("residuals_per_view.png")

    w, h = res.camera.image_size
    px = m.data.pixels[res.inliers]
    for name, xy, extent, label in (
            ("residuals_image.png", px, ((0, w), (0, h)), "image u, v (px)"),
            ("residuals_board.png", np.c_[m.X, m.Y][res.inliers],
             ((0, 2 * m.half_w), (0, 2 * m.half_h)), "board x, y (mm)")):
        X, Y, mu = _binned(xy, r, extent)
        fig = Figure(figsize=(8, 4.8))
        ax = fig.subplots()
        peak = float(np.max(np.hypot(*mu.T))) if len(mu) else 0.0
        scale = (extent[0][1] - extent[0][0]) / 16 / max(peak, 1e-6)
        ax.quiver(X, Y, mu[:, 0] * scale, mu[:, 1] * scale, angles="xy", scale_units="xy",
                  scale=1, color="tab:red")
        ax.set_xlim(*extent[0])
        ax.set_ylim(extent[1][1], extent[1][0])
        ax.set_aspect("equal")
        ax.set_xlabel(label)
        ax.set_title(f"mean residual per cell (longest arrow {peak:.4f} px)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        files.append(name)
    return files


def report_text(res, title: str, rows=None, plots=()) -> str:
    d = res.to_dict()
    p = d["predicted_position_error_mm"]
    b = d["board"]
    lines = [f"# {title}", "",
             f"Joint estimate from {len(res.per_view_rms_px)} views, "
             f"{int(res.inliers.sum())} corners used ({int((~res.inliers).sum())} rejected as "
             f"outliers). Started from: {res.init_source}.", "",
             "## Fit", "",
             "| quantity | value |", "|---|---|",
             f"| reprojection RMS | {res.rms_px:.4f} px |",
             f"| corner noise sigma (estimated) | {res.sigma_px:.4f} px |",
             f"| per-view joint noise sigma (estimated) | {res.sigma_joint_deg:.5f} deg |",
             f"| predicted position error, mean | {p['mean_mm']:.4f} mm |",
             f"| predicted position error, p95 | {p['p95_mm']:.4f} mm |",
             *([f"| with the arm's own scatter at fresh poses (sigma "
                f"{p['arm_scatter_sigma_deg']:.5f} deg per joint), mean / p95 | "
                f"{p['mean_mm_with_arm_scatter']:.4f} / {p['p95_mm_with_arm_scatter']:.4f} mm |"]
               if "mean_mm_with_arm_scatter" in p else []),
             f"| share of the print's scale in it | "
             f"{d['scale_budget']['share_of_mean_square_error'] * 100:.0f} % (mean "
             f"{d['scale_budget']['predicted_mean_mm_if_scale_known']:.4f} mm if the scale were "
             f"known exactly) |", "",
             f"Predicted error: {p['what']}.", ""]
    lines += budget_table(d["error_budget"])
    if res.problems:
        lines += ["**The residuals contradict the corner noise:** " + "; ".join(res.problems), ""]
    fixed_camera = d.get("setup") == "eye-to-hand"       # the board on the flange, the camera fixed
    lines += ["## " + ("Fixed camera and board mount" if fixed_camera else "Camera mount and board"), "",
              "| | translation mm | rotation deg | sigma mm | sigma deg |", "|---|---|---|---|---|"]
    for key in (("T_flange_board", "T_base_cam") if fixed_camera else ("T_flange_cam", "T_base_board")):
        e = d[key]
        lines.append(f"| {key} | {_v(e['translation_mm'], 3)} | {_v(e['rotation_deg'], 4)} | "
                     f"{_v(e['std_error_translation_mm'], 4)} | {_v(e['std_error_rotation_deg'], 5)} |")
    lines += ["", "## The print", "", "| term | value | sigma |", "|---|---|---|"]
    for k in ("scale_x", "scale_y"):
        lines.append(f"| {k} | {b[k]['value'] * 100:+.4f} % | {b[k]['std_error'] * 100:.4f} % |")
    for k in ("bow_x_mm", "bow_y_mm", "twist_mm"):
        lines.append(f"| {k} | {b[k]['value']:+.4f} mm | {b[k]['std_error']:.4f} mm |")
    lines.append(f"| squares area | {b['size_mm'][0]:.3f} x {b['size_mm'][1]:.3f} mm | "
                 f"{b['size_std_error_mm'][0]:.3f} / {b['size_std_error_mm'][1]:.3f} mm |")
    lines += ["", "## Camera", "", "| | value | sigma |", "|---|---|---|"]
    for k, e in d["intrinsics"].items():
        lines.append(f"| {k} | {e['value']:.6g} | {e['std_error']:.3g} |")
    if d["compliance"]:
        lines += ["", "## Compliance", "", "| joint | deg per m of lever | sigma |", "|---|---|---|"]
        for k, e in d["compliance"].items():
            lines.append(f"| {k} | {e['value']:+.5f} | {e['std_error']:.5f} |")
    lines += ["", "## Arm parameters of the joint estimate (corrected.yaml)", "",
              "| name | unit | nominal | identified | delta | sigma | status |",
              "|---|---|---|---|---|---|---|"]
    for e in d["parameters"]:
        se = "held" if e["std_error"] is None else f"{e['std_error']:.4g}"
        lines.append(f"| {e['name']} | {e['unit']} | {e['nominal']:.6g} | {e['identified']:.6g} | "
                     f"{e['delta']:+.4g} | {se} | {e['status']} |")
    ident = d["identifiability"]
    lines += ["", f"Held at nominal (the gauge: no image can tell them from the board pose or the "
                  f"camera mount, or from d2): {', '.join(res.held)}. What the pixels alone "
                  f"determine of the others (every other unknown marginalised): rank "
                  f"{ident['rank']} of {ident['parameters']}, condition number "
                  f"{ident['condition_number']:.3g}; weakest direction {ident['weakest_direction']}.", ""]
    if plots:
        lines += ["## Residuals", ""] + [f"![{f}]({f})" for f in plots] + [""]
    return "\n".join(lines)


def budget_table(budget: dict) -> list[str]:
    """The error budget (calibration/joint/budget.py) as a markdown table and its verdict."""
    from armcal.tools.routine.summary import SOURCE_NAMES

    lines = ["| source removed | predicted mean mm without it | share of the mean square error |",
             "|---|---|---|"]
    for name in budget["ranked"]:
        e = budget["sources"][name]
        lines.append(f"| {SOURCE_NAMES[name]}: {e['what']} | {e['predicted_mean_mm_if_removed']:.4f} | "
                     f"{e['share_of_mean_square_error'] * 100:.0f} % |")
    more = budget["more_views"]
    lines.append(f"| none; {more['what']} | {more['predicted_mean_mm']:.4f} | - |")
    refs = budget.get("more_references")
    if refs:
        lines.append(f"| none; {refs['what']} | {refs['predicted_mean_mm']:.4f} | - |")
    top = budget["dominant"]
    lines += ["", f"Limited by: {SOURCE_NAMES[top]}." if top else
              "No single source is over half of the predicted error.", ""]
    return lines


def _v(vals, digits) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}f}" for v in vals) + "]"


def write_report(res, out: Path, title: str, rows=None) -> None:
    out = Path(out)
    plots = write_plots(res, out)
    (out / "report.md").write_text(report_text(res, title, rows, plots), encoding="utf-8")
