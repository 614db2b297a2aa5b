"""The truth score of a simulated cell: the corrected model against the simulated TRUE arm.

For a simulated cell the routine knows what a real cell never can: where the arm really is.
``results.json`` then carries ``truth`` beside the camera-measured verification::

    truth = simulated_truth(ctx, corrected_robot, q_fit_rad)

- configurations: fresh, uniform in the joint-space box of the fitted poses
  (``calibrated_region``) and in the box twice as wide about its centre (``twice_region``),
  clipped to the joint limits; drawn from ``default_rng([seed, 23])`` (the cell's seed);
- the arm there: :meth:`armcal.drivers.sim.world.SimulatedWorld.sample` (link errors,
  reported joints, warm arm), twice:

  - ``unidirectional`` (the headline): every joint arriving from below, as the routine's
    measurement moves do (``routine.approach_deg``), at the arm's mean position over repeated
    visits (the repeatability scatter left out): ISO 9283's pose accuracy, which a robot
    program approaching its points the same way sees;
  - the plain entries: one visit from a random direction per joint, scatter included: what a
    single move from anywhere sees (the gear play and repeatability no kinematic model removes);
- error: the flange position the model predicts from the REPORTED joints against the true
  flange, after the best rigid alignment (:func:`armcal.calibration.truth_score.truth_score`);
  and ``any_flange_point``: the same with a point fixed in the flange free as well
  (:func:`~armcal.calibration.truth_score.truth_score_any_flange_point`), because the last
  link's fixed part and the camera mount are one transform no camera data can split.

Everything is a function of the cell file and the fit, so a replay writes the same numbers.
"""

from __future__ import annotations

import numpy as np

from armcal.calibration.kinematics import fk
from armcal.calibration.truth_score import sample_joint_box, truth_score, truth_score_any_flange_point

CONFIGURATIONS = 200
SCALES = (("calibrated_region", 1.0), ("twice_region", 2.0))


def simulated_truth(ctx, corrected_robot, q_fit_rad: np.ndarray, n: int = CONFIGURATIONS) -> dict:
    """The ``truth`` section of results.json for a simulated cell (see the module docstring)."""
    from armcal.drivers.sim.world import SimulatedWorld

    world = SimulatedWorld.from_cell(ctx.cell, robot=ctx.robot, layout=ctx.layout)
    rng = np.random.default_rng([int(world.settings.get("seed", 0)), 23])
    q_fit = np.atleast_2d(np.asarray(q_fit_rad, dtype=float))
    out: dict = {"configurations": int(n), "point": "flange origin (frame 6)",
                 "alignment": "best rigid alignment per set (the base frame is a gauge)",
                 "sources": world.sources()}
    rng_mean = np.random.default_rng([int(world.settings.get("seed", 0)), 29])
    for name, scale in SCALES:
        q_cmd = sample_joint_box(q_fit, rng, n, scale=scale, limits=ctx.robot.limits)
        lo, hi = q_cmd.min(axis=0), q_cmd.max(axis=0)
        out[name] = {"joint_box_deg": np.rad2deg(np.stack([lo, hi], axis=1)).tolist()}
        single = world.sample(q_cmd, rng=rng)
        mean = world.sample(q_cmd, rng=rng_mean, approach=1.0, scatter=False)
        out[name].update(_scores(ctx.robot, corrected_robot, single))
        out[name]["unidirectional"] = _scores(ctx.robot, corrected_robot, mean)
    return out


def _scores(nominal_robot, corrected_robot, s) -> dict:
    p_true = s.T_base_flange[:, :3, 3]
    out = {}
    for model, robot in (("nominal", nominal_robot), ("corrected", corrected_robot)):
        R, p = fk(robot.params, robot.effective_joints(s.q_reported_rad))
        out[model] = {**truth_score(p, p_true), "any_flange_point": truth_score_any_flange_point(p, R, p_true)}
    return out


def truth_lines(truth: dict | None) -> list[str]:
    """Markdown lines of the report's truth section (empty for a real cell)."""
    if not truth:
        return []
    lines = ["## True error (simulated cell)", "",
             f"Against the simulated TRUE arm on {truth['configurations']} fresh configurations per "
             f"region (joint-space box of the fitted poses, and twice that box), flange position "
             f"after the best rigid alignment (the base frame is a gauge), in mm; \"corrected\" is the "
             f"final model, the joint estimate (corrected.yaml). This is what the camera-measured "
             f"verification above estimates. \"Approached from below\" is the arm's "
             f"mean position with every joint arriving from below, as the routine's measurement "
             f"moves do (ISO 9283 pose accuracy); \"one move, any direction\" is a single visit from "
             f"a random direction, the gear play and the repeatability scatter included, which no "
             f"kinematic model removes. The \"any flange point\" columns free a point fixed in the "
             f"flange as well: the last link's fixed part (d6, a6, ...) and the camera mount are one "
             f"transform that no camera data can split (a tool calibration fixes it).", "",
             "| region | visit | model | mean | rms | p95 | max | mean, any flange point | p95, any flange point |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, title in (("calibrated_region", "calibrated"), ("twice_region", "twice as large")):
        region = truth[name]
        for visit, scores in (("approached from below", region.get("unidirectional")),
                              ("one move, any direction", region)):
            if scores is None:  # results written before the unidirectional score existed
                continue
            for model in ("nominal", "corrected"):
                s = scores[model]
                a = s["any_flange_point"]
                lines.append(f"| {title} | {visit} | {model} | {s['mean_mm']:.4f} | {s['rms_mm']:.4f} | "
                             f"{s['p95_mm']:.4f} | {s['max_mm']:.4f} | {a['mean_mm']:.4f} | "
                             f"{a['p95_mm']:.4f} |")
    src = truth["sources"]
    lines += ["", "The simulated world's error sources: "
              + "; ".join(f"{k}: {v}" for k, v in _flat(src).items()), ""]
    return lines


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif isinstance(v, float):
            out[f"{prefix}{k}"] = f"{v:.4g}"
        elif isinstance(v, list):
            out[f"{prefix}{k}"] = "[" + ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v) + "]"
        elif v is not None:
            out[f"{prefix}{k}"] = str(v)
    return out
