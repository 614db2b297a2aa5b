"""TRUE error against robot minutes: today's sphere plan against the designed one (issue 24 item 5).

Each world is drawn as benchmarks/ablation_images.py ``--worlds`` draws it (a new seed and
every error source from the documented ranges; the print read by a steel rule) and run
through `armcal run` once per plan (rendered 1080p frames, MJPG, the whole routine):

- ``sphere``: today's plan, routine.sphere.points (94) on the Fibonacci sphere;
- ``a-optimal:N``, ``d-optimal:N``: routine.pose_design with N views chosen from 400 candidates
  inside the same sphere (calibration/optimal_design.py);
- ``designed``: the whole designed routine, ``routine.plan: designed`` (cell_config/routine.py
  ``DESIGNED_PLAN``: step 0, hand-eye, board frame, sphere and verification all shortened), the
  realistic cell's explicit hand_eye, board_frame and verification_points keys taken out so
  that the plan's own defaults apply (its sphere distance and radius stay).

Robot time is the run's own (results/robot_time.json: simulated seconds of the simulated
arm), the sphere step's and the whole run's. TRUE error: any flange point, mean over 200 fresh
poses, approached from below as the routine approaches. Each run's own results.json scores
its model in the joint box of ITS fitted poses, and a plan of fewer views spans a smaller box
(an easier region), so every model is scored again here on one region per world: the
calibrated region of today's run (its joint box as results.json states it), the same 200
configurations for every plan (tools/routine/truth.py ``simulated_truth``).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 5
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 5 \
        --designs a-optimal:16 d-optimal:16
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 500-504 \
        --designs designed --keep DIR      # worlds 500-504: drawn as world k of --worlds
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 510-514 \
        --designs sphere/compliance=2 designed/compliance=2 --keep DIR   # the shoulder's sag fitted
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 120-124 --caliper \
        --designs designed --keep DIR      # the scale pinned by calipers, the shoulder's sag fitted
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/pose_design_time.py --worlds 130-134 --caliper \
        --designs designed --remove repeatability --keep DIR   # the same without the arm's scatter
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation_images import REMOVABLE, drawn_world, realistic_cell, run  # noqa: E402


def with_plan(cell: dict, plan: str) -> dict:
    """The cell with ``plan``: "sphere" (as it is), "designed" (routine.plan: designed, the keys
    that spell today's counts removed) or "CRITERION:VIEWS"; a suffix "/compliance=J,..." also
    sets routine.joint.compliance (such as "designed/compliance=2"), "/region=NAME", "/roll=DEG"
    and "/views=N" routine.pose_design's region, max_roll_deg and views."""
    plan, *options = plan.split("/")
    c = copy.deepcopy(cell)
    for option in options:
        key, _, value = option.partition("=")
        if key == "compliance" and value:
            c["routine"].setdefault("joint", {})["compliance"] = sorted(int(j) for j in value.split(","))
        elif key == "region" and value:
            c["routine"].setdefault("pose_design", {})["region"] = value
        elif key == "roll" and value:
            c["routine"].setdefault("pose_design", {})["max_roll_deg"] = float(value)
        elif key == "views" and value:
            c["routine"].setdefault("pose_design", {})["views"] = int(value)
        else:
            raise SystemExit(f"--designs: unknown plan option {option!r} "
                             "(expected compliance=J,..., region=NAME, roll=DEG or views=N)")
    if plan == "designed":
        for key in ("hand_eye", "board_frame", "verification_points"):
            c["routine"].pop(key, None)
        c["routine"]["plan"] = "designed"
    elif plan != "sphere":
        method, views = plan.split(":")
        c["routine"].setdefault("pose_design", {}).update(method=method, views=int(views))
    return c


def rescore(cell_path: Path, session: Path, box_deg: np.ndarray) -> dict:
    """The run's corrected model scored on the joint box ``box_deg`` (6, 2) deg."""
    from armcal.cell_config import load_robot
    from armcal.drivers.cell import load_cell
    from armcal.tools.routine.runner import CellContext
    from armcal.tools.routine.truth import simulated_truth

    ctx = CellContext.from_cell(load_cell(str(cell_path)))
    corrected = load_robot(session / "results" / "corrected.yaml").chain_only()
    truth = simulated_truth(ctx, corrected, np.deg2rad(np.asarray(box_deg, float).T))
    return truth["calibrated_region"]["unidirectional"]


def world_indices(text: str) -> list[int]:
    """"5" -> [0, ..., 4]; "500-504" -> [500, ..., 504]."""
    if "-" in text:
        a, b = (int(v) for v in text.split("-", 1))
        return list(range(a, b + 1))
    return list(range(int(text)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="5", type=world_indices,
                    help="N (worlds 0 to N-1) or A-B (worlds A to B, as ablation_images.py draws world k)")
    ap.add_argument("--designs", nargs="*", default=["a-optimal:16", "d-optimal:16"])
    ap.add_argument("--keep", type=Path, help="keep the cells and sessions in this folder")
    ap.add_argument("--caliper", action="store_true",
                    help="the worlds on sim-edv6007-caliper.yaml (its rule, calipers and routine.joint.compliance; "
                         "benchmarks/compliance_worlds.py)")
    ap.add_argument("--remove", nargs="*", default=[], choices=sorted(REMOVABLE),
                    help="take these error sources out of every world (as ablation_images.py --remove): "
                         "which source a plan's error comes from")
    args = ap.parse_args(argv)
    plans = ["sphere", *args.designs]
    base = realistic_cell()
    print(f"# TRUE error (mm, any flange point, approached from below, 200 fresh poses in today's "
          f"calibrated region) against robot time (simulated s); load {os.getloadavg()[0]:.1f}"
          + (f"; removed from every world: {', '.join(args.remove)}" if args.remove else ""))
    print("| world | plan | fitted views | sphere views | robot time, sphere step s | robot time, run s (min) "
          "| TRUE mean | TRUE p95 | TRUE mean, own region | predicted mean | nominal |\n"
          + "|---" * 11 + "|", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for k in args.worlds:
            if args.caliper:
                import compliance_worlds  # the caliper cell's worlds

                world = compliance_worlds.caliper_world(k)
            else:
                world = drawn_world(base, k)
            for source in args.remove:
                REMOVABLE[source](world["simulation"])
            box = None
            for plan in plans:
                name = f"w{k}-{plan.replace(':', '-').replace('/', '-').replace('=', '').replace(',', '')}"
                r = run(with_plan(world, plan), workdir, name)   # a kept run of the same cell is read again
                if "failed" in r:
                    print(f"| world {k} | {plan} | failed: {r['failed']} |", flush=True)
                    continue
                d = r["data"]
                own = d["truth"]["calibrated_region"]
                if box is None:
                    box = np.array(own["joint_box_deg"])
                rt = json.loads((workdir / f"session-{name}" / "results" / "robot_time.json").read_text())
                s = rescore(workdir / f"{name}.yaml", workdir / f"session-{name}", box)
                true = s["corrected"]["any_flange_point"]
                row = {"world": k, "plan": plan, "views": d["poses"]["sphere_measured"],
                       "fitted": len(d["joint"]["views"]), "steps_s": {
                           step: v["motion_s"] + v["settling_s"] for step, v in rt["steps"].items()},
                       "sphere_s": rt["steps"]["sphere"]["motion_s"] + rt["steps"]["sphere"]["settling_s"],
                       "total_s": rt["total_s"], "mean": true["mean_mm"], "p95": true["p95_mm"],
                       "own": own["unidirectional"]["corrected"]["any_flange_point"]["mean_mm"],
                       "predicted": d["joint"]["predicted_position_error_mm"]["mean_mm"],
                       "nominal": s["nominal"]["any_flange_point"]["mean_mm"]}
                rows.append(row)
                print(f"| world {k} | {plan} | {row['fitted']} | {row['views']} | {row['sphere_s']:.1f} | "
                      f"{row['total_s']:.1f} ({row['total_s'] / 60:.2f}) | "
                      f"**{row['mean']:.4f}** | {row['p95']:.4f} | {row['own']:.4f} | {row['predicted']:.4f} | "
                      f"{row['nominal']:.4f} |", flush=True)
            if box is None:
                print(f"| world {k} | today's run failed: no region to score on |", flush=True)
    print("\n# per plan, over the worlds: the TRUE mean and the whole run's robot time against today's, per world")
    print("| plan | TRUE mean / today's, per world | worlds at or below today's error | median TRUE ratio "
          "| sphere step time / today's | run time / today's, per world | largest run time ratio |"
          "\n|---|---|---|---|---|---|---|")
    today = {r["world"]: r for r in rows if r["plan"] == "sphere"}
    for plan in plans:
        mine = [r for r in rows if r["plan"] == plan and r["world"] in today]
        if not mine:
            continue
        err = [r["mean"] / today[r["world"]]["mean"] for r in mine]
        tt = [r["total_s"] / today[r["world"]]["total_s"] for r in mine]
        ts = np.median([r["sphere_s"] / today[r["world"]]["sphere_s"] for r in mine])
        better = sum(1 for e in err if e <= 1.0)
        print(f"| {plan} | {', '.join(f'{e:.2f}' for e in err)} | {better} of {len(mine)} | {np.median(err):.2f} | "
              f"{ts:.2f} | {', '.join(f'{t:.3f}' for t in tt)} | {max(tt):.3f} |")
    print("\n# robot time per step, simulated s (mean over the worlds)")
    steps = sorted({step for r in rows for step in r["steps_s"]})
    print("| plan | " + " | ".join(steps) + " | run |\n|---" * 1 + "|---" * (len(steps) + 1) + "|")
    for plan in plans:
        mine = [r for r in rows if r["plan"] == plan]
        if mine:
            print(f"| {plan} | " + " | ".join(f"{np.mean([r['steps_s'].get(s, 0.0) for r in mine]):.2f}"
                                             for s in steps) + f" | {np.mean([r['total_s'] for r in mine]):.2f} |")
    if args.keep:
        (args.keep / "pose_design_time.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
