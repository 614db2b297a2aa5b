"""TRUE error of ``armcal run`` with a fixed camera (eye-to-hand) on the shipped cell and other seeds.

    .venv/bin/python benchmarks/fixed_camera_seeds.py [--seeds 20260101 7 11 23] [--out DIR]

For each seed: the shipped ``cells/sim-edv6007-eye-to-hand.yaml`` with ``simulation.seed``
replaced (the seed draws the arm's error set, the print's and camera's errors given as ranges,
the arm's scatter and every frame's noise), one ``armcal run --yes``, then results.json's TRUE
error (tools/routine/truth.py: 200 fresh configurations, any flange point, approached from
below) beside the joint estimate's predicted error and the camera-measured verification. Prints
one Markdown table (docs/benchmarks.md, "A fixed camera").
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1] / "cell_config"


def run_seed(seed: int, folder: Path) -> dict:
    """results.json of one run of the shipped eye-to-hand cell with ``simulation.seed`` = seed."""
    from armcal.tools import run

    cell = yaml.safe_load((ROOT / "cells" / "sim-edv6007-eye-to-hand.yaml").read_text())
    cell["simulation"]["seed"] = seed
    for key in ("robot", "board"):
        cell[key] = str(ROOT / cell[key])
    cell["camera"]["simulated_model"] = str(ROOT / cell["camera"]["simulated_model"])
    cell["controller"]["map"] = str(ROOT / cell["controller"]["map"])
    path = folder / f"cell-{seed}.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    session = folder / f"session-{seed}"
    with contextlib.redirect_stdout(io.StringIO()):
        code = run.main(["--cell", str(path), "--session", str(session), "--yes", "--quiet"])
    if code != 0:
        raise SystemExit(f"seed {seed}: armcal run exited {code}")
    return json.loads((session / "results" / "results.json").read_text())


def row(seed: int, data: dict) -> str:
    cal, twice = (data["truth"][k]["unidirectional"] for k in ("calibrated_region", "twice_region"))

    def mean(u, model):
        return u[model]["any_flange_point"]["mean_mm"]

    p = data["joint"]["predicted_position_error_mm"]
    v, vj = data["verification"], data["verification_joint"]
    return (f"| {seed} | {mean(cal, 'nominal'):.4f} | **{mean(cal, 'corrected'):.4f}** | "
            f"{mean(twice, 'nominal'):.4f} | {mean(twice, 'corrected'):.4f} | {p['mean_mm']:.4f} "
            f"(p95 {p['p95_mm']:.4f}) | {v['before_mm']['mean']:.4f} -> {vj['after_mm']['mean']:.4f} | "
            f"{len(data['joint']['views'])} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[20260101, 7, 11, 23])
    p.add_argument("--out", help="keep the sessions here (default: a temporary directory)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.out or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print("| seed | TRUE nominal mm | TRUE corrected mm | twice region nominal | twice region "
              "corrected | predicted mean mm | verification (camera) mm | views |")
        print("|---|---|---|---|---|---|---|---|")
        for seed in args.seeds:
            print(row(seed, run_seed(seed, folder)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
