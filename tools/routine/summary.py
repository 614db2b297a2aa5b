"""The run's short summary: what ``armcal run`` (and ``armcal replay``) print last, and what the
report opens with.

Five facts about the deployed model and the run, the joint estimate from pixels (``corrected.yaml``):

- accuracy: on a simulated cell the TRUE error against the simulated arm (mean over the fresh
  configurations of the calibrated region, any flange point, every joint approached from below
  as the routine's moves approach: tools/routine/truth.py); on a real cell the camera-measured
  error at the fresh verification poses (the true error is unknown there);
- predicted: the joint estimate's own prediction of its position error (mean, p95);
- limited by: the source over half of that prediction (``error_budget``: the print's scale, the
  camera model, the corner noise or the arm's scatter between views), what to do about it and
  the error expected then; when none is, the two largest;
- robot time: how long the arm moved and settled (tools/routine/robot_time.py), simulated
  seconds on a simulated cell, wall seconds on a real one;
- where the report is (added by the command).

Everything but the robot time comes from ``results.json`` (and the run's settings, for whether
the print was measured), so a replay prints the same summary as the live run; the robot time is
the run's own (``robot_time.json``: a stopped and resumed session moves more than one run
straight through, so it is not in results.json).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .settings import RoutineSettings

SCALE_DOMINATES = 0.5
"""Without ``error_budget`` (an older results.json), the print's scale is named as the limit when
its share of the predicted mean square error is over this (calibration/joint/budget.py DOMINATES)."""
LABEL_WIDTH = 12
WIDTH = 100


def headline(data: dict) -> str:
    """The first line: which model the result is, and whether it was written."""
    problems = (data.get("joint") or {}).get("problems") or []
    if problems:
        return ("the joint estimate from pixels; NO corrected model is written: its residuals "
                "contradict its own standard errors (see the report)")
    return "the joint estimate from pixels, written as corrected.yaml (and corrected.urdf)"


def accuracy(data: dict) -> str:
    truth = data.get("truth")
    if truth:
        u = truth["calibrated_region"]["unidirectional"]
        nom, cor = u["nominal"]["any_flange_point"], u["corrected"]["any_flange_point"]
        return (f"{nom['mean_mm']:.4f} mm nominal -> {cor['mean_mm']:.4f} mm corrected: TRUE error "
                f"against the simulated arm, mean over {truth['configurations']} fresh poses the "
                f"fit did not use, any flange point, approached as the routine approaches")
    vj, v = data.get("verification_joint"), data.get("verification")
    if vj and v:
        return (f"{v['before_mm']['mean']:.4f} mm nominal -> {vj['after_mm']['mean']:.4f} mm "
                f"corrected: mean flange error at {vj['points']} fresh poses the fit did not use, "
                f"measured through the camera (a real cell's true error is not known)")
    if v:
        return ("not measured for the joint estimate: its fresh poses carry too few decoded "
                "corners (see the report)")
    return "not measured: no verification poses (routine.verification_points is 0)"


def predicted(data: dict) -> str:
    p = data["joint"]["predicted_position_error_mm"]
    return f"{p['mean_mm']:.4f} mm mean, p95 {p['p95_mm']:.4f} mm (the joint estimate's own prediction)"


SOURCE_NAMES = {"print_scale": "the print's scale", "camera": "the camera model",
                "corner_noise": "the corner noise", "arm_scatter": "the arm's scatter between views"}


def _budget(joint: dict) -> dict:
    """``joint.error_budget``, or one built from the older ``scale_budget`` alone (a
    results.json written before the other sources were budgeted)."""
    if joint.get("error_budget"):
        return joint["error_budget"]
    old = joint["scale_budget"]
    share = float(old["share_of_mean_square_error"])
    mean = float(joint["predicted_position_error_mm"]["mean_mm"])
    sources = {name: {"share_of_mean_square_error": 0.0, "predicted_mean_mm_if_removed": mean}
               for name in SOURCE_NAMES}
    sources["print_scale"] = {"share_of_mean_square_error": share,
                              "predicted_mean_mm_if_removed": float(old["predicted_mean_mm_if_scale_known"])}
    return {"sources": sources, "ranked": sorted(sources, key=lambda k: -sources[k]["share_of_mean_square_error"]),
            "dominant": "print_scale" if share > SCALE_DOMINATES else None, "more_views": None}


def limit_text(budget: dict, *, print_advice: str, more_views: str, scatter_deg: float | None = None) -> str:
    """What limits the predicted error, what to do, and the expected gain (one sentence).

    budget: ``joint.error_budget`` (calibration/joint/budget.py). print_advice: how to measure
    the print better, in the command's terms. more_views: what twice the data is, in the
    command's terms ("twice the sphere points (routine.sphere.points: 188)"). scatter_deg: the
    estimated per-view joint noise sigma (deg), said with the arm's scatter.
    """
    src = budget["sources"]
    more = budget.get("more_views")
    gain = f"; with {more_views}: expected {more['predicted_mean_mm']:.4f} mm" if more else ""

    def share(name):
        return f"{src[name]['share_of_mean_square_error'] * 100:.0f} %"

    def removed(name):
        return f"{src[name]['predicted_mean_mm_if_removed']:.4f} mm"

    top = budget.get("dominant")
    if top == "print_scale":
        refs = budget.get("more_references")
        again = (f"{refs['predicted_mean_mm']:.4f} mm with as many more spans of the same sigma, "
                 if refs else "")
        return (f"the print's scale, {share(top)} of the predicted error: {print_advice}: expected "
                f"{again}{removed(top)} with the scale known exactly")
    if top == "camera":
        return (f"the camera model, {share(top)} of the predicted error: calibrate the camera on its own "
                f"with many views that fill the image (armcal camera calibrate, docs/vision.md) and give it "
                f"as camera.model: expected {removed(top)} with the intrinsics known exactly")
    if top == "corner_noise":
        if more:
            return (f"the corner noise, {share(top)} of the predicted error: more views, or sharper corners "
                    f"(docs/camera-check.md): with {more_views}: expected {more['predicted_mean_mm']:.4f} mm")
        return f"the corner noise, {share(top)} of the predicted error: more views, or sharper corners"
    if top == "arm_scatter":
        sigma = f" (sigma {scatter_deg:.5f} deg per joint)" if scatter_deg else ""
        return (f"the arm's scatter between views{sigma}, {share(top)} of the predicted error: approach every "
                f"pose the same way and let it settle, or a more repeatable arm: expected {removed(top)} "
                f"without it{gain}")
    a, b = budget["ranked"][:2]
    return (f"no single source is over half of the predicted error; the largest are {SOURCE_NAMES[a]} "
            f"({share(a)}, {removed(a)} without it) and {SOURCE_NAMES[b]} ({share(b)}, {removed(b)} "
            f"without it){gain}")


def limited_by(data: dict, settings: RoutineSettings | None = None) -> str:
    """The "limited by" line of a run: :func:`limit_text` in the cell's terms (settings: the
    run's, None when not known: generic advice)."""
    joint = data["joint"]
    measured = settings.board_measured_mm if settings is not None else None
    references = settings.scale_references if settings is not None else ()
    if settings is None:
        print_advice = "a (finer) measurement of the print lowers it (docs/board.md)"
    elif references:
        finest = min(r.sigma_mm for r in references)
        print_advice = (f"more or finer scale references than the {len(references)} given (finest "
                        f"{finest:g} mm; docs/board.md, \"Scale references\")")
    elif measured is None:
        print_advice = ("measure the print (a caliper between the board's crosses is best) and give "
                        "routine.joint.scale_references (docs/board.md)")
    else:
        print_advice = (f"measure the print finer than the rule's {settings.board_measured_sigma_mm:g} mm, "
                        f"by caliper or a scale bar (docs/board.md)")
    points = settings.sphere_points if settings is not None else None
    more = ("twice the sphere points" if points is None
            else f"twice the sphere points (routine.sphere.points: {2 * points})")
    if settings is not None and settings.pose_design != "sphere":    # the sphere's views were designed
        more = f"twice the designed views (routine.pose_design.views: {2 * settings.design_views})"
    scatter = (joint.get("residuals") or {}).get("joint_noise_sigma_deg")
    return limit_text(_budget(joint), print_advice=print_advice, more_views=more, scatter_deg=scatter)


def summary_items(data: dict, settings=None, robot_time: dict | None = None) -> list[tuple[str, str]]:
    """[(label, text)] of the summary (see the module docstring). robot_time: the run's robot
    time section (tools/routine/robot_time.py), or None (no line)."""
    from .robot_time import summary_text

    items = [("accuracy", accuracy(data)), ("predicted", predicted(data)),
             ("limited by", limited_by(data, settings))]
    if robot_time:
        items.append(("robot time", summary_text(robot_time)))
    return items


def summary_lines(data: dict, settings=None, places: Sequence[tuple[str, object]] = (), *,
                  robot_time: dict | None = None) -> list[str]:
    """The summary as the command prints it; ``places``: [(label, path)] appended (report, ...)."""
    indent = " " * (2 + LABEL_WIDTH)
    lines = textwrap.wrap("Result: " + headline(data), WIDTH, subsequent_indent=indent)
    for label, text in summary_items(data, settings, robot_time):
        lines += textwrap.wrap(text, WIDTH, initial_indent="  " + label.ljust(LABEL_WIDTH),
                               subsequent_indent=indent, break_on_hyphens=False)
    lines += ["  " + label.ljust(LABEL_WIDTH) + str(path) for label, path in places]
    return lines


def summary_markdown(data: dict, settings=None, *, robot_time: dict | None = None) -> list[str]:
    """The report's opening section."""
    lines = ["## Result", "", f"**Model:** {headline(data)}.", ""]
    lines += [f"- **{label}:** {text}" for label, text in summary_items(data, settings, robot_time)]
    return lines + [""]
