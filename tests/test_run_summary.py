"""What ``armcal run`` prints last, and what its report opens with: the final result (the joint
estimate), its accuracy, its predicted error and what limits it; the staged path further down."""

from __future__ import annotations

import json

import pytest

from armcal.tools.routine.settings import RoutineSettings
from armcal.tools.routine.summary import limited_by, summary_items, summary_lines


@pytest.mark.xdist_group("realistic_run")
def test_run_ends_with_the_summary_and_the_report_leads_with_the_result(realistic_run, realistic_replay):
    """On conftest.py's realistic_run (the shipped realistic cell: step 0 calibrates the camera,
    the print is measured; a shorter routine), shared with tests/test_routine_e2e.py."""
    session = realistic_run["session"]
    assert realistic_run["code"] == 0
    out = realistic_run["out"]
    results = session / "results"
    data = json.loads((results / "results.json").read_text())
    u = data["truth"]["calibrated_region"]["unidirectional"]
    nominal = u["nominal"]["any_flange_point"]["mean_mm"]
    corrected = u["corrected"]["any_flange_point"]["mean_mm"]
    predicted = data["joint"]["predicted_position_error_mm"]
    budget = data["joint"]["error_budget"]
    share = budget["sources"]["print_scale"]["share_of_mean_square_error"]

    top = out.index("Result: the joint estimate from pixels, written as corrected.yaml (and corrected.urdf)")
    tail = out[top:]
    assert len(tail) <= 12, tail                       # short: the detail is in the report
    text = " ".join(" ".join(tail).split())   # the wrapped lines as one text
    assert tail[1].startswith(f"  accuracy    {nominal:.4f} mm nominal -> {corrected:.4f} mm corrected: "
                              f"TRUE error against the simulated arm")
    assert "any flange point, approached as the routine approaches" in text
    assert f"predicted {predicted['mean_mm']:.4f} mm mean, p95 {predicted['p95_mm']:.4f} mm" in text
    if budget["dominant"] == "print_scale":   # the cell measures the print with a 0.3 mm rule
        known = budget["sources"]["print_scale"]["predicted_mean_mm_if_removed"]
        assert f"limited by the print's scale, {share * 100:.0f} % of the predicted error" in text
        assert (f"measure the print finer than the rule's 0.3 mm, by caliper or a scale bar (docs/board.md): "
                f"expected {known:.4f} mm "
                f"with the scale known exactly") in text
    else:
        from armcal.drivers.cell import load_cell

        settings = load_cell(str(realistic_run["cell"])).require_routine()
        assert "limited by " + limited_by(data, settings) in text
    assert tail[-3] == f"  report      {results / 'report.md'}"
    assert tail[-2].startswith(f"  model       {results / 'corrected.yaml'}")
    assert tail[-1] == f"  session     {session}"
    # the staged path's table and the flange-origin figures are no longer the run's last word
    assert not any("TRUE error (calibrated region" in line or "| points |" in line for line in out)

    report = (results / "report.md").read_text()
    order = ["## Result", "**Model:** the joint estimate from pixels", "## Position error of the final model",
             "![per-pose error of the final model](errors.png)", "## True error (simulated cell)",
             "## The joint estimate from pixels (the final model: corrected.yaml)",
             "### Arm parameters of the joint estimate (corrected.yaml)",
             "## The staged path (the paper's method), for comparison",
             "![per-point error, staged path](errors_staged.png)",
             "### Parameter corrections of the staged identification (not the deployed model)",
             "### Hand-eye (single-axis rotation)", "## Poses", "## Time"]
    at = [report.index(heading) for heading in order]
    assert at == sorted(at), [h for h, a, b in zip(order, at, sorted(at), strict=True) if a != b]
    first_table = report.split("## Position error of the final model", 1)[1].split("\n\n##", 1)[0]
    assert "**joint estimate** (from their pixels)" in first_table and "staged" not in first_table
    assert f"- **accuracy:** {nominal:.4f} mm nominal -> {corrected:.4f} mm corrected" in report
    assert (results / "errors.png").stat().st_size > 0 and (results / "errors_staged.png").stat().st_size > 0

    # the replay prints the same summary, and its results.json is the live one
    assert realistic_replay["code"] == 0
    replayed = realistic_replay["printed"]
    top = replayed.index(tail[0])
    assert replayed[top:top + len(tail) - 3] == tail[:-3]
    assert "results.json is byte-identical to the live run's" in replayed


def _source(share, removed_mm):
    return {"share_of_mean_square_error": share, "predicted_mean_mm_if_removed": removed_mm, "what": ""}


def _budget(print_scale=0.99, camera=0.01, corner_noise=0.2, arm_scatter=0.3):
    """An error_budget as calibration/joint/budget.py writes it, with made-up numbers."""
    from armcal.calibration.joint.budget import dominant_source

    sources = {"print_scale": _source(print_scale, 0.0021), "camera": _source(camera, 0.0180),
               "corner_noise": _source(corner_noise, 0.0110), "arm_scatter": _source(arm_scatter, 0.0090)}
    return {"sources": sources, "ranked": sorted(sources, key=lambda k: -sources[k]["share_of_mean_square_error"]),
            "dominant": dominant_source(sources), "more_views": {"factor": 2.0, "predicted_mean_mm": 0.0133}}


def _data(**over) -> dict:
    """The results.json fields the summary reads, with made-up numbers."""
    data = {"joint": {"predicted_position_error_mm": {"mean_mm": 0.0187, "p95_mm": 0.045},
                      "scale_budget": {"share_of_mean_square_error": 0.99,
                                       "predicted_mean_mm_if_scale_known": 0.0021},
                      "error_budget": _budget(),
                      "residuals": {"joint_noise_sigma_deg": 0.00123},
                      "problems": []},
            "verification": {"points": 20, "before_mm": {"mean": 0.451}},
            "verification_joint": {"points": 20, "after_mm": {"mean": 0.025}}}
    data.update(over)
    return data


def test_summary_on_a_real_cell_gives_the_camera_measured_error_and_asks_for_the_print():
    items = dict(summary_items(_data(), RoutineSettings()))
    assert items["accuracy"].startswith("0.4510 mm nominal -> 0.0250 mm corrected: mean flange error "
                                        "at 20 fresh poses the fit did not use, measured through the camera")
    assert "TRUE" not in items["accuracy"]
    assert items["limited by"] == ("the print's scale, 99 % of the predicted error: measure the print (a "
                                   "caliper between the board's crosses is best) and give "
                                   "routine.joint.scale_references (docs/board.md): expected 0.0021 mm "
                                   "with the scale known exactly")
    measured = RoutineSettings(board_measured_mm=(1143.0, 739.0), board_measured_sigma_mm=0.3)
    assert dict(summary_items(_data(), measured))["limited by"].startswith(
        "the print's scale, 99 % of the predicted error: measure the print finer than the rule's 0.3 mm, "
        "by caliper or a scale bar (docs/board.md): expected 0.0021 mm")
    from armcal.cell_config.scale_references import ReferenceSpec

    calipers = RoutineSettings(scale_references=(ReferenceSpec(0, "caliper", ("A", "B"), None, 200.5, 0.02),
                                                 ReferenceSpec(1, "caliper", ("A", "C"), None, 199.7, 0.03)))
    assert dict(summary_items(_data(), calipers))["limited by"].startswith(
        "the print's scale, 99 % of the predicted error: more or finer scale references than the 2 given "
        "(finest 0.02 mm; docs/board.md, \"Scale references\"): expected 0.0021 mm")
    # with references, the budget's more_references is the realistic gain, said first
    data = _data()
    data["joint"]["error_budget"]["more_references"] = {"factor": 2.0, "predicted_mean_mm": 0.0142}
    assert dict(summary_items(data, calipers))["limited by"].endswith(
        "(finest 0.02 mm; docs/board.md, \"Scale references\"): expected 0.0142 mm with as many more spans "
        "of the same sigma, 0.0021 mm with the scale known exactly")


@pytest.mark.parametrize(("shares", "expected"), [
    ({"print_scale": 0.1, "camera": 0.62, "corner_noise": 0.9},
     "the camera model, 62 % of the predicted error: calibrate the camera on its own with many views that "
     "fill the image (armcal camera calibrate, docs/vision.md) and give it as camera.model: expected "
     "0.0180 mm with the intrinsics known exactly"),
    ({"print_scale": 0.1, "corner_noise": 0.8, "arm_scatter": 0.4},
     "the corner noise, 80 % of the predicted error: more views, or sharper corners (docs/camera-check.md): "
     "with twice the sphere points (routine.sphere.points: 188): expected 0.0133 mm"),
    ({"print_scale": 0.02, "corner_noise": 0.3, "arm_scatter": 0.95},
     "the arm's scatter between views (sigma 0.00123 deg per joint), 95 % of the predicted error: approach "
     "every pose the same way and let it settle, or a more repeatable arm: expected 0.0090 mm without it; "
     "with twice the sphere points (routine.sphere.points: 188): expected 0.0133 mm"),
    ({"print_scale": 0.3, "camera": 0.05, "corner_noise": 0.45, "arm_scatter": 0.2},
     "no single source is over half of the predicted error; the largest are the corner noise (45 %, "
     "0.0110 mm without it) and the print's scale (30 %, 0.0021 mm without it); with twice the sphere "
     "points (routine.sphere.points: 188): expected 0.0133 mm"),
])
def test_summary_names_the_dominant_source_with_what_to_do_and_the_gain(shares, expected):
    data = _data()
    data["joint"]["error_budget"] = _budget(**{"print_scale": 0.0, "camera": 0.0, "corner_noise": 0.0,
                                               "arm_scatter": 0.0, **shares})
    assert dict(summary_items(data, RoutineSettings()))["limited by"] == expected


def test_summary_of_an_older_results_file_reads_its_scale_budget():
    data = _data()
    del data["joint"]["error_budget"]
    data["joint"]["scale_budget"]["share_of_mean_square_error"] = 0.12
    assert dict(summary_items(data))["limited by"].startswith(
        "no single source is over half of the predicted error; the largest are the print's scale (12 %, "
        "0.0021 mm without it)")
    data["joint"]["scale_budget"]["share_of_mean_square_error"] = 0.8
    assert dict(summary_items(data))["limited by"].startswith("the print's scale, 80 % of the predicted error")


def test_summary_without_verification_or_with_contradicted_residuals():
    data = _data(verification=None, verification_joint=None)
    data["joint"]["problems"] = ["reprojection RMS 0.9 px is more than 3x the corner noise 0.1 px"]
    lines = summary_lines(data, None, [("report", "r/report.md")])
    assert lines[0].startswith("Result: the joint estimate from pixels; NO corrected model is written")
    assert "  accuracy    not measured: no verification poses (routine.verification_points is 0)" in lines
    assert lines[-1] == "  report      r/report.md"
    assert all(len(line) <= 100 for line in lines)


@pytest.mark.parametrize("measured", [None, (1143.0, 739.0)])
def test_summary_is_a_function_of_the_results_and_the_settings(measured):
    s = RoutineSettings(board_measured_mm=measured, board_measured_sigma_mm=0.3)
    assert summary_lines(_data(), s) == summary_lines(json.loads(json.dumps(_data())), s)


def test_the_solve_reports_budget_table_has_the_references_row_only_with_references():
    """report.md of `armcal solve` lists what twice the views and, with scale references, what
    twice the references' information would give."""
    from armcal.tools.solve_report import budget_table

    budget = _budget()
    budget["more_views"]["what"] = "twice the views"
    assert not any("references" in line for line in budget_table(budget))
    budget["more_references"] = {"factor": 2.0, "predicted_mean_mm": 0.0142, "what": "twice the references"}
    rows = budget_table(budget)
    views, refs = "| none; twice the views | 0.0133 | - |", "| none; twice the references | 0.0142 | - |"
    assert refs in rows and rows.index(refs) == rows.index(views) + 1
