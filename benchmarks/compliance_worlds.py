"""Gravity compliance fitted (and applied) or not, on fresh worlds with the print's scale pinned.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/compliance_worlds.py [--worlds 100-104] [--compliance 2]

Each world is drawn as `benchmarks/ablation_images.py --worlds` draws its worlds (a new seed,
every error source from the documented ranges: print scale, bows, twist and waviness; camera
off its nominal file; JPEG and exposure jitter; repeatability, backlash, gravity compliance
0.005-0.03 deg on joints 2-3, thermal growth 10-50 ppm), on `sim-edv6007-caliper.yaml`: the
steel rule reads the squares area (0.3 mm sigma, to 0.5 mm) and the two caliper readings of
that cell (A-B, A-C, 200 mm, 0.02 mm sigma) are drawn from the drawn world's TRUE print with
its seed (drivers/sim/scale_readings.py). Every world is run twice through `armcal run` (rendered
1080p frames, MJPG, the whole routine): `routine.joint.compliance` false and ``--compliance``
(default 2,3: both terms; 2: the shoulder alone). The figure is
the TRUE error (results.json `truth.calibrated_region.unidirectional.corrected.any_flange_point`):
200 fresh poses of the calibrated region, any flange point, approached from below. World
indices start at 100 by default, apart from the 0-19 of the uncertainty table, so that none of
these worlds was seen while the compliance terms were built.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ablation_images  # noqa: E402  (the world draws and the run helper)

ROOT = Path(__file__).resolve().parent.parent
CELL = ROOT / "cell_config" / "cells" / "sim-edv6007-caliper.yaml"
BAR_CELL = ROOT / "cell_config" / "cells" / "sim-edv6007-scale-bar.yaml"


def caliper_world(k: int, readings: int = 1) -> dict:
    """World ``k`` on the caliper cell, its caliper readings drawn from its own true print;
    ``readings``: how many times each span is read (each reading its own draw; the first of
    each span is the one-reading world's)."""
    from armcal.drivers.cell import parse_cell
    from armcal.drivers.sim.scale_readings import simulated_reading
    from armcal.drivers.sim.world import SimulatedWorld
    from armcal.tools.routine.scale_references import resolve_references

    base = yaml.safe_load(CELL.read_text())
    spans = base["routine"]["joint"]["scale_references"]
    refs = copy.deepcopy(spans) + [copy.deepcopy(r) for _ in range(readings - 1) for r in spans]
    cell = ablation_images.drawn_world(base, k)
    cell["routine"]["joint"]["scale_references"] = refs
    source = str(CELL)
    parsed = parse_cell(cell, source)
    world = SimulatedWorld.from_cell(parsed)
    resolved = resolve_references(parsed.require_routine().scale_references, world.layout, source)
    seed = cell["simulation"]["seed"]
    for i, (ref, r) in enumerate(zip(refs, resolved, strict=True)):
        ref["distance_mm"] = simulated_reading(world.print_shape, r, seed, i)
    cell["name"] = f"sim-edv6007-caliper-world{k}"
    return cell


def scale_bar_world(k: int) -> dict:
    """World ``k`` (the sources of :func:`caliper_world`'s world k) on the scale-bar cell: the
    steel rule as drawn there, no calipers, and the loose bar laid anew: its middle 50-90 mm
    to either side of the board's centre along y and up to 40 mm along x, turned up to 10 deg
    from x, its marks' TRUE distance 480 +- 0.2 mm; the certificate is that plus N(0, its
    sigma) drawn from the world's seed (drivers/sim/scale_readings.py's stream, index 0)."""
    import numpy as np

    from armcal.drivers.sim.scale_readings import simulated_certificate

    base = yaml.safe_load(BAR_CELL.read_text())
    cell = ablation_images.drawn_world(base, k)
    rng = np.random.default_rng([20261222, k])
    w, h = 1140.0, 740.0
    dy = float(rng.choice([-1.0, 1.0]) * rng.uniform(50, 90))
    bar = cell["simulation"]["scale_bar"]
    bar.update(centre_mm=[round(w / 2 + float(rng.uniform(-40, 40)), 1), round(h / 2 + dy, 1)],
               yaw_deg=round(float(rng.uniform(-10, 10)), 2),
               distance_mm=round(480.0 + float(rng.uniform(-0.2, 0.2)), 4))
    ref = cell["routine"]["joint"]["scale_references"][0]
    ref["distance_mm"] = simulated_certificate(bar["distance_mm"], ref["sigma_mm"], cell["simulation"]["seed"], 0)
    cell["name"] = f"sim-edv6007-scale-bar-world{k}"
    return cell


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="100-104", help="world indices, e.g. 100-104 or 3,7")
    ap.add_argument("--keep", type=Path, required=True, help="folder for the cells and sessions")
    ap.add_argument("--compliance", default="2,3", metavar="J,...",
                    help="the joints of the fitted side, routine.joint.compliance (default 2,3: both terms)")
    a = ap.parse_args(argv)
    if "-" in a.worlds:
        lo, hi = (int(v) for v in a.worlds.split("-"))
        worlds = list(range(lo, hi + 1))
    else:
        worlds = [int(v) for v in a.worlds.split(",")]
    a.keep.mkdir(parents=True, exist_ok=True)
    print(f"# {CELL.name} worlds {a.worlds}, `armcal run` each with routine.joint.compliance false / [{a.compliance}]; "
          f"TRUE mean (p95) mm, calibrated region, any flange point, approached from below; "
          f"load {os.getloadavg()[0]:.1f} at the start")
    print("| world | drawn compliance deg (j2 = j3) | rigid | compliance fitted | fitted deg/m (per joint) "
          "| predicted (rigid) |")
    print("|---|---|---|---|---|---|")
    wins = 0
    for k in worlds:
        cell = caliper_world(k)
        out = []
        joints = sorted(int(j) for j in a.compliance.split(","))
        for comp in (False, True):
            c = copy.deepcopy(cell)
            c["routine"]["joint"]["compliance"] = joints if comp else False
            out.append(ablation_images.run(c, a.keep, f"w{k}-{'comp' if comp else 'rigid'}"))
        if any("failed" in r for r in out):
            print(f"| {k} | failed: {[r.get('failed') for r in out]} |", flush=True)
            continue
        t = [r["data"]["truth"]["calibrated_region"]["unidirectional"]["corrected"]["any_flange_point"] for r in out]
        fitted = out[1]["data"]["joint"]["compliance"]
        pred = out[0]["data"]["joint"]["predicted_position_error_mm"]["mean_mm"]
        drawn = cell["simulation"]["arm"]["gravity_compliance_deg"]["joint2"]
        wins += t[1]["mean_mm"] < t[0]["mean_mm"]
        terms = ", ".join(f"{v['value']:.4f}" for v in fitted.values())
        print(f"| {k} | {drawn} | {t[0]['mean_mm']:.4f} ({t[0]['p95_mm']:.4f}) | **{t[1]['mean_mm']:.4f}** "
              f"({t[1]['p95_mm']:.4f}) | {terms} | {pred:.4f} |", flush=True)
    print(f"\ncompliance fitted better in {wins} of {len(worlds)} worlds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
