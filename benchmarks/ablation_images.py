"""TRUE accuracy from rendered images: each error source alone, all together, and fresh worlds.

Every row is one full `armcal run` (the automated routine, rendered 1080p images through the
simulated camera, the staged steps and the joint estimate) on a variant of the shipped
realistic cell `sim-edv6007.yaml`, and reads the simulated cell's TRUE error from its
results.json (tools/routine/truth.py): the deployed joint estimate (`truth`) and the paper's
staged path of the same run (`truth_staged`). The score is the flange position on 200 fresh
configurations of the calibrated region (and of twice its size), after the best rigid
alignment and with a point fixed in the flange free; "approached from below" is the arm's
mean position with every joint arriving from below as the routine's measurement moves do
(ISO 9283 pose accuracy), "any direction" one move from random directions (the gear play and
the repeatability no kinematic model removes).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/ablation_images.py            # ablation
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/ablation_images.py --worlds 5 # fresh worlds

The ablation switches every source off but one (the ideal world keeps the geometric error set,
the sensor's blur, noise and vignetting). `--worlds N` draws N fresh worlds instead: a new seed
(new link errors, frames, draws) and every source drawn from issue 8's ranges (print scale
0.05-0.5 % per axis, bow and twist 0.1-0.5 mm; camera off by focal 0.1-0.5 %, principal point
1-3 px, k1 2-5 %; JPEG quality 85-95, exposure jitter 2-8 %; repeatability 0.0005-0.002 deg,
backlash 0.002-0.01 deg, compliance 0.005-0.03 deg, thermal 10-50 ppm; signs random), with the
print's size read by a steel rule (N(0, 0.3 mm), to 0.5 mm): data the method was not
developed on. Each run takes 1-3 minutes.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/ablation_images.py --worlds 20 --first 300 \
        --caliper --compliance 2 --keep DIR             # the caliper cell's worlds; the print scale's z
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/ablation_images.py --worlds 10 --first 300 \
        --caliper --compliance 2 --readings 2 --keep DIR2   # each caliper span read twice

With `--caliper` the calibration table also gives each world's print-scale error in the fit's
standard errors (z), and the ratio TRUE / predicted is fitted against it. `--keep DIR` reads a
kept session again when its cell file is unchanged.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
CELL = ROOT / "cell_config" / "cells" / "sim-edv6007.yaml"
ARMCAL = Path(sys.executable).parent / "armcal"
SOURCES = ("print", "camera_error", "mjpg", "repeatability", "backlash", "compliance", "encoder", "thermal")


def realistic_cell() -> dict:
    return yaml.safe_load(CELL.read_text())


def only(cell: dict, keep: set[str]) -> dict:
    """The realistic cell with every error source not in ``keep`` switched off."""
    c = copy.deepcopy(cell)
    sim = c["simulation"]
    if "print" not in keep:
        sim.pop("print", None)
        # a perfect print: the steel rule reads the layout's size (with its reading error)
        c["routine"]["joint"]["board_measured_mm"] = [1140.0, 740.0]
    if "camera_error" not in keep and "camera_model_given" not in keep:
        sim.pop("camera_error", None)
    if "camera_model_given" in keep:
        c["camera"]["model"] = "cameras/sim-1080p-120.yaml"
    if "mjpg" not in keep:
        sim["image"].pop("jpeg_quality", None)
        sim["image"].pop("exposure_jitter", None)
    arm = sim["arm"]
    for source, key in (("repeatability", "repeatability_deg"), ("backlash", "backlash_deg"),
                        ("compliance", "gravity_compliance_deg"), ("encoder", "encoder_resolution_deg"),
                        ("thermal", "thermal")):
        if source not in keep:
            arm.pop(key, None)
    return c


def drawn_world(cell: dict, k: int) -> dict:
    """World ``k`` of ``--worlds``: a new seed and every source drawn from issue 8's ranges."""
    rng = np.random.default_rng([20261215, k])

    def mag(lo, hi, digits=4):
        return round(float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi)), digits)

    c = copy.deepcopy(cell)
    sim = c["simulation"]
    sim["seed"] = int(rng.integers(1, 2 ** 31))
    sx, sy = mag(0.05, 0.5), mag(0.05, 0.5)
    sim["print"] = {"scale_x_pct": sx, "scale_y_pct": sy, "bow_x_mm": mag(0.1, 0.5), "bow_y_mm": mag(0.1, 0.5),
                    "twist_mm": mag(0.1, 0.5),
                    "waviness": {"amplitude_mm": round(float(rng.uniform(0.0, 0.05)), 3), "wavelength_mm": 250}}
    sim["camera_error"] = {"fx_pct": mag(0.1, 0.5), "fy_pct": mag(0.1, 0.5), "cx_px": mag(1, 3, 2),
                           "cy_px": mag(1, 3, 2), "k1_pct": mag(2, 5, 2)}
    sim["image"]["jpeg_quality"] = int(rng.integers(85, 96))
    sim["image"]["exposure_jitter"] = round(float(rng.uniform(0.02, 0.08)), 3)
    comp = round(float(rng.uniform(0.005, 0.03)), 4)
    sim["arm"] = {"repeatability_deg": round(float(rng.uniform(0.0005, 0.002)), 5),
                  "backlash_deg": round(float(rng.uniform(0.002, 0.01)), 4),
                  "gravity_compliance_deg": {"joint2": comp, "joint3": comp},
                  "encoder_resolution_deg": 0.0001,
                  "thermal": {"growth_ppm": round(float(rng.uniform(10, 50)), 1), "time_constant_moves": 150}}
    # the user's steel-rule reading of the squares area (1140 x 740 mm laid out)
    w, h = 1140.0 * (1 + sx / 100), 740.0 * (1 + sy / 100)
    reading = [round(2 * (v + rng.normal(0, 0.3))) / 2 for v in (w, h)]
    c["routine"]["joint"]["board_measured_mm"] = reading
    c["routine"]["joint"]["board_measured_sigma_mm"] = 0.3
    c["name"] = f"sim-edv6007-world{k}"
    return c


REMOVABLE = {
    "thermal": lambda sim: sim["arm"]["thermal"].update(growth_ppm=0.0),
    "elbow_sag": lambda sim: sim["arm"]["gravity_compliance_deg"].update(joint3=0.0),
    "waviness": lambda sim: sim["print"]["waviness"].update(amplitude_mm=0.0),
    "backlash": lambda sim: sim["arm"].update(backlash_deg=0.0),
    "repeatability": lambda sim: sim["arm"].update(repeatability_deg=0.0),
}
"""``--remove``: each takes one error source out of a drawn world's ``simulation`` section."""


def _drawn(base: dict, k: int, args) -> dict:
    """World ``k`` as ``--worlds`` draws it, on the caliper cell with ``--caliper``, with
    ``--compliance`` set."""
    if args.caliper:
        import compliance_worlds  # the caliper cell's worlds (it imports this module)

        cell = compliance_worlds.caliper_world(k, args.readings)
    elif args.scale_bar:
        import compliance_worlds

        cell = compliance_worlds.scale_bar_world(k)
    else:
        cell = drawn_world(base, k)
    sim = cell["simulation"]
    for source in args.remove:
        REMOVABLE[source](sim)
    if args.compliance == "off":
        cell["routine"]["joint"]["compliance"] = False
    elif args.compliance:
        cell["routine"]["joint"]["compliance"] = sorted(int(j) for j in args.compliance.split(","))
    return cell


def run(cell: dict, workdir: Path, name: str) -> dict:
    """``armcal run`` of ``cell`` as ``workdir/session-NAME``; a session already there from the
    same cell file (``--keep`` of an earlier run) is read instead of run again, one from another
    cell file stops the script (it is never overwritten), and an unfinished one of the same cell
    (no results.json) is run again."""
    path = workdir / f"{name}.yaml"
    text = yaml.safe_dump(cell, sort_keys=False)
    session = workdir / f"session-{name}"
    results = session / "results" / "results.json"
    if session.exists() and (not path.exists() or path.read_text() != text):
        raise SystemExit(f"{session} holds a run of another cell than this one ({path} differs or is "
                         "missing): give another --keep folder")
    if results.exists():
        return {"name": name, "wall_s": float("nan"), "data": json.loads(results.read_text())}
    if session.exists():
        shutil.rmtree(session)
    path.write_text(text)
    t0 = time.monotonic()
    proc = subprocess.run([str(ARMCAL), "run", "--cell", str(path), "--session", str(session), "--yes"],
                          capture_output=True, text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {"name": name, "failed": f"exit {proc.returncode}: {' / '.join(tail)}", "wall_s": wall}
    data = json.loads((session / "results" / "results.json").read_text())
    return {"name": name, "wall_s": wall, "data": data}


def _any(scores: dict, model: str) -> float:
    return scores[model]["any_flange_point"]["mean_mm"]


def row(r: dict) -> str:
    if "failed" in r:
        return f"| {r['name']} | failed: {r['failed']} |"
    d = r["data"]
    t, ts = d["truth"], d["truth_staged"]
    c, c2 = t["calibrated_region"], t["twice_region"]
    s, s2 = ts["calibrated_region"], ts["twice_region"]
    pred = ((d.get("joint") or {}).get("predicted_position_error_mm") or {}).get("mean_mm", float("nan"))
    joint, staged = _any(c["unidirectional"], "corrected"), _any(s["unidirectional"], "corrected")
    return (f"| {r['name']} | {_any(c['unidirectional'], 'nominal'):.4f} | {staged:.4f} | **{joint:.4f}** | "
            f"{joint / staged:.3f} | {pred:.4f} | {_any(c, 'corrected'):.4f} | "
            f"{_any(s2['unidirectional'], 'corrected'):.4f} | {_any(c2['unidirectional'], 'corrected'):.4f} | "
            f"{r['wall_s']:.0f} |")


def scale_error_sigmas(cell: dict, data: dict) -> float:
    """How far the estimated print scale is from the world's true one, in its standard errors
    (the mean of the x and y axes': the images fix their ratio, so the two are nearly one)."""
    true = cell["simulation"]["print"]
    board = data["joint"]["board"]
    return float(np.mean([(board[f"scale_{ax}"]["value"] - true[f"scale_{ax}_pct"] / 100.0)
                          / board[f"scale_{ax}"]["std_error"] for ax in "xy"]))


def _v_fit(z: np.ndarray, ratio: np.ndarray, centre: float) -> float:
    """Sum of squared residuals of ratio = a + b |z - centre| (least squares in a, b)."""
    A = np.c_[np.ones_like(z), np.abs(z - centre)]
    coef = np.linalg.lstsq(A, ratio, rcond=None)[0]
    return float(np.sum((A @ coef - ratio) ** 2))


def calibration_row(r: dict, cell: dict) -> tuple[str, float, bool, bool, float, float] | None:
    """Issue 24's check of one world: the TRUE mean and p95 (calibrated region, any flange point,
    approached from below) against the joint estimate's predicted mean and p95, and the print
    scale's error in its standard errors."""
    if "data" not in r:
        return None
    d = r["data"]
    true = d["truth"]["calibrated_region"]["unidirectional"]["corrected"]["any_flange_point"]
    pred = d["joint"]["predicted_position_error_mm"]
    ratio = true["mean_mm"] / pred["mean_mm"]
    # the TRUE p95 is over the 200 poses: against the predicted p95 over poses (its 95 % bound
    # over draws); the TRUE mean against the predicted 90 % interval of the mean (p5-p95)
    inside = true["p95_mm"] <= pred["pose_p95_upper_mm"]
    covered = pred["p5_mm"] <= true["mean_mm"] <= pred["p95_mm"]
    z = scale_error_sigmas(cell, d)
    return (f"| {r['name']} | {true['mean_mm']:.4f} | {pred['mean_mm']:.4f} | {ratio:.2f} | "
            f"{true['p95_mm']:.4f} | {pred['pose_p95_mm']:.4f} / {pred['pose_p95_upper_mm']:.4f} | "
            f"{'yes' if inside else 'no'} | {pred['p5_mm']:.4f}-{pred['p95_mm']:.4f} | "
            f"{'yes' if covered else 'no'} | {z:+.2f} |", ratio, inside, covered, z,
            d["joint"]["scale_budget"]["share_of_mean_square_error"])


HEADER = ("| world | nominal | staged | joint estimate | joint / staged | joint predicted | joint, any direction "
          "| staged 2x | joint 2x | run s |\n|---|---|---|---|---|---|---|---|---|---|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=0, help="fresh drawn worlds instead of the ablation")
    ap.add_argument("--first", type=int, default=0, help="index of the first drawn world (default 0)")
    ap.add_argument("--caliper", action="store_true",
                    help="the drawn worlds on sim-edv6007-caliper.yaml: the steel rule and two caliper "
                         "readings drawn from each world's true print (benchmarks/compliance_worlds.py)")
    ap.add_argument("--scale-bar", action="store_true",
                    help="the drawn worlds on sim-edv6007-scale-bar.yaml: the steel rule and a loose scale bar "
                         "laid anew in each, its certificate drawn from the world's true bar "
                         "(benchmarks/compliance_worlds.py scale_bar_world)")
    ap.add_argument("--readings", type=int, default=1,
                    help="with --caliper: how many times each caliper span is read (each its own draw)")
    ap.add_argument("--remove", nargs="*", default=[], choices=sorted(REMOVABLE),
                    help="error sources taken out of every drawn world (one run per world)")
    ap.add_argument("--compliance", default=None, metavar="J,...",
                    help="routine.joint.compliance of every drawn world (such as 2; off: rigid)")
    ap.add_argument("--only", nargs="*", help="ablation rows to run (default: all)")
    ap.add_argument("--keep", type=Path, help="keep the cells and sessions in this folder")
    args = ap.parse_args(argv)
    if args.readings < 1 or (args.readings > 1 and not args.caliper):
        ap.error("--readings: expected a whole number >= 1, and more than 1 only with --caliper")
    if args.caliper and args.scale_bar:
        ap.error("--caliper and --scale-bar: give one")
    base = realistic_cell()
    if args.worlds:
        variants = [(f"world {k}", _drawn(base, k, args)) for k in range(args.first, args.first + args.worlds)]
    else:
        variants = [("ideal (geometry, sensor noise)", only(base, set()))]
        variants += [(f"{s} alone", only(base, {s})) for s in SOURCES]
        variants += [("camera model given (earlier calibration) alone", only(base, {"camera_model_given"})),
                     ("all (as shipped)", only(base, set(SOURCES))),
                     ("all + camera model given", only(base, set(SOURCES) | {"camera_model_given"}))]
        if args.only:
            variants = [v for v in variants if any(o in v[0] for o in args.only)]
    cell_name = ("sim-edv6007-caliper.yaml" if args.caliper else
                 "sim-edv6007-scale-bar.yaml" if args.scale_bar else CELL.name)
    print(f"# armcal {cell_name} variants, `armcal run` each; TRUE error in mm, mean over 200 fresh "
          f"configurations, any flange point, approached from below unless said; load {os.getloadavg()[0]:.1f}")
    print(HEADER, flush=True)
    calibration: list = []
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for i, (name, cell) in enumerate(variants):
            r = run(cell, workdir, f"v{i}")
            r["name"] = name
            print(row(r), flush=True)
            if args.worlds and "data" in r:
                print(f"|   sources: {json.dumps(r['data']['truth']['sources'], separators=(',', ':'))} |", flush=True)
                calibration.append((r["name"], calibration_row(r, cell)))
    if calibration:
        print("\n# uncertainty calibration (issue 24): TRUE against predicted, calibrated region, any flange point")
        print("| world | TRUE mean | predicted mean | ratio | TRUE p95 | predicted p95 over poses (mean / 95 % bound) "
              "| TRUE p95 under the bound | predicted 90 % interval of the mean | TRUE mean inside it "
              "| print scale error / its sigma |\n"
              "|---|---|---|---|---|---|---|---|---|---|")
        rows = [c for _, c in calibration if c is not None]
        for text, *_ in rows:
            print(text)
        within = sum(1 for _, ratio, *_ in rows if 0.67 <= ratio <= 1.5)
        under = sum(1 for _, _, inside, *_ in rows if inside)
        covered = sum(1 for *_, c, _, _ in rows if c)
        print(f"\nmean within 0.67-1.5x of predicted: {within} of {len(rows)}; "
              f"TRUE p95 under predicted p95: {under} of {len(rows)} (target: 18 of 20 each); "
              f"TRUE mean inside the predicted 90 % interval of the mean: {covered} of {len(rows)} "
              f"(18 of 20 if calibrated)")
        if len(rows) > 2:
            ratio = np.array([row[1] for row in rows])
            z = np.abs([row[4] for row in rows])
            slope, intercept = np.polyfit(z, ratio, 1)
            print(f"the TRUE / predicted ratio against the print scale's error |z| (in its sigmas): correlation "
                  f"{np.corrcoef(z, ratio)[0, 1]:.2f}, ratio = {intercept:.2f} + {slope:.2f} |z| (least squares)")
            signed = np.array([row[4] for row in rows])
            sse, centre = min((_v_fit(signed, ratio, c), c) for c in np.linspace(-3.0, 3.0, 121))
            share = [row[5] for row in rows]
            print(f"a V about z = c fits best at c = {centre:+.2f} (sum of squared residuals {sse:.2f}, against "
                  f"{_v_fit(signed, ratio, 0.0):.2f} at c = 0); the scale's share of the predicted mean square "
                  f"error: {min(share):.0%}-{max(share):.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
