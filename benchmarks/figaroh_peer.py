"""armcal vs FIGAROH, side by side on the same synthetic data (benchmark venv only).

    make bench-peers                       # creates .venv-bench, then runs this script
    .venv-bench/bin/python benchmarks/figaroh_peer.py [--cells 94:0.03 500:0.03] [--seeds 2]

FIGAROH (PyPI ``figaroh``, on Pinocchio) is a benchmark-only dependency: it lives in
``.venv-bench``, never in armcal's runtime. What of it is used is described precisely in
``bench_id_figaroh.py``: its ``BaseCalibration`` tool (config YAML + CSV, full_params, unknown
base and tip frames, LM), with its default parameter selection (``structural``) and its
regularised one (``map_cv``), on armcal's nominal model exported to URDF.

Per design (paper: fixed orientation; varied) x cell (points:noise) x seed, every method gets
the same arrays (the data fingerprint is printed) and is scored on the same noise-free
held-out postures, inside the sampled ball and at twice its radius: 3-D position error (mm)
of the method's own prediction in the measurement frame (each method identifies the frame
itself). armcal runs three times: with its default ``frame_rotation auto`` (axes parallel to
the base unless a free rotation fits far better), with ``none`` (axes known parallel to the
base, the paper's setting) and with ``full`` (the measurement axes' rotation also estimated,
i.e. the same unknowns as FIGAROH's base frame). Times are wall time of the
identification alone, wall and process CPU (FIGAROH: initialize + solve; file writing and
URDF parsing excluded); on a shared machine CPU time is the steadier figure.
Also printed: a Pinocchio check that the exported URDF reproduces armcal's FK, and FK
throughput of Pinocchio's per-configuration loop next to armcal's vectorised fk.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import bench_id_conditions  # noqa: F401  (must precede numpy: one BLAS thread)
import bench_id_data as data
import bench_id_figaroh as figaroh
import numpy as np

from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.kinematics import fk, fk_matrix
from armcal.calibration.urdf import robot_to_urdf

warnings.filterwarnings("ignore")


def armcal_method(frame_rotation: str):
    def run(case: data.Case):
        t0, c0 = time.perf_counter(), time.process_time()
        result = identify(case.nominal, case.q, case.measured_mm, IdentifySettings(frame_rotation=frame_rotation))
        return result.predict_measurements, (time.perf_counter() - t0, time.process_time() - c0)
    return run


def figaroh_method(method: str, cache: dict):
    """FIGAROH run; its scores are cached by data fingerprint (they do not depend on armcal's
    identification, so re-running after an armcal change need not redo minutes of FIGAROH)."""
    def run(case: data.Case):
        key = f"{data.fingerprint(case)}:{method}:{figaroh.versions()['figaroh']}"
        if key not in cache:
            predict, info = figaroh.identify(case.nominal, case.q, case.measured_mm, method)
            if not info["success"]:
                print(f"#     FIGAROH {method}: solver reports no convergence")
            cache[key] = {"errors": data.position_errors(predict, case),
                          "times": [info["seconds"], info["cpu_seconds"]],
                          "n_params": info["n_params"]}
        entry = cache[key]
        return entry["errors"], tuple(entry["times"])
    return run


def nominal_method(case: data.Case):
    return data.offset_predictor(case.nominal.params, case.q, case.measured_mm), (0.0, 0.0)


def urdf_check(seed: int = 0) -> float:
    """Max |pinocchio - armcal| flange position (mm) on a perturbed model, 200 configurations."""
    import pinocchio as pin

    robot = data.nominal_robot()
    rng = np.random.default_rng(seed)
    robot = robot.with_params(robot.params + rng.normal(size=(6, 5)) * [1e-2, 2, 2, 1e-2, 1e-2])
    model = pin.buildModelFromXML(robot_to_urdf(robot))
    d = model.createData()
    fid = model.getFrameId("flange")
    q = rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(200, 6))
    T = fk_matrix(robot.params, q)
    worst = 0.0
    for k in range(len(q)):
        pin.framesForwardKinematics(model, d, q[k])
        worst = max(worst, float(np.abs(d.oMf[fid].translation * 1000 - T[k, :3, 3]).max()))
    return worst


def pinocchio_fk_rate(n: int = 20000) -> tuple[float, float]:
    """Configurations/s: Pinocchio per-configuration loop (flange frame) vs armcal fk."""
    import pinocchio as pin

    robot = data.nominal_robot()
    model = pin.buildModelFromXML(robot_to_urdf(robot))
    d = model.createData()
    fid = model.getFrameId("flange")
    q = np.random.default_rng(1).uniform(robot.limits[:, 0], robot.limits[:, 1], size=(n, 6))
    t_pin = t_arm = np.inf
    fk(robot.params, q)
    for _ in range(3):  # best of 3: the machine is shared
        t0 = time.perf_counter()
        for k in range(n):
            pin.forwardKinematics(model, d, q[k])
            pin.updateFramePlacement(model, d, fid)
        t_pin = min(t_pin, time.perf_counter() - t0)
        t0 = time.perf_counter()
        fk(robot.params, q)
        t_arm = min(t_arm, time.perf_counter() - t0)
    return n / t_pin, n / t_arm


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", nargs="+", default=list(data.DESIGNS),
                        choices=list(data.DESIGNS))
    parser.add_argument("--cells", nargs="+", default=["94:0.01", "94:0.03", "94:0.1", "500:0.03"],
                        help="POINTS:NOISE_MM pairs (noise: standard deviation per axis)")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--figaroh-cache", type=Path, default=None,
                        help="JSON file caching FIGAROH's scores by data fingerprint")
    parser.add_argument("--map-cv-cells", nargs="*", default=["94:0.03"],
                        help="cells where FIGAROH's map_cv also runs (it makes 25 "
                             "cross-validation fits: minutes per case)")
    parser.add_argument("--map-cv-designs", nargs="*", default=["paper"],
                        choices=list(data.DESIGNS), help="designs where map_cv runs")
    parser.add_argument("--map-cv-seeds", type=int, default=1,
                        help="seeds (0..S-1) on which map_cv runs")
    args = parser.parse_args()
    cells = [(int(c.split(":")[0]), float(c.split(":")[1])) for c in args.cells]
    try:
        import figaroh as _  # noqa: F401
        import pinocchio as _  # noqa: F401,F811
    except ImportError:
        # `make bench` runs every script with armcal's own venv, which must not hold FIGAROH.
        print("# figaroh_peer: FIGAROH/Pinocchio not installed in this interpreter; "
              "run `make bench-peers` (uses .venv-bench)")
        return 0

    bench_id_conditions.print_conditions("armcal vs FIGAROH on the same data", {
        **figaroh.versions(),
        "seeds": f"0..{args.seeds - 1}",
        "error set": f"sigma {data.LENGTH_SIGMA_MM} mm (d, a), {data.ANGLE_SIGMA_DEG} deg",
        "held-out": f"{data.N_HELDOUT} inside r = {data.RADIUS_MM} mm, {data.N_HELDOUT} on 2r",
    })
    print(f"# URDF check: Pinocchio vs armcal FK, max flange position difference "
          f"{urdf_check():.2e} mm (perturbed model, 200 configurations)")
    pin_rate, arm_rate = pinocchio_fk_rate()
    print(f"# FK throughput: Pinocchio loop {pin_rate:.3e} configurations/s, armcal fk "
          f"{arm_rate:.3e} configurations/s (20000 configurations, best of 3, one thread)")

    print("| design | points | noise mm | method | inside mean / max | 2r mean / max | "
          "time s wall / cpu (median) |")
    print("|---|---|---|---|---|---|---|")
    cache = {}
    if args.figaroh_cache and args.figaroh_cache.exists():
        cache = json.loads(args.figaroh_cache.read_text())
        print(f"# FIGAROH scores cached in {args.figaroh_cache} are reused (same data "
              "fingerprint, same FIGAROH version)")
    for design in args.designs:
        for n, noise in cells:
            methods = {"nominal (before)": nominal_method,
                       "armcal (default: frame auto)": armcal_method("auto"),
                       "armcal (frame none)": armcal_method("none"),
                       "armcal (frame full)": armcal_method("full"),
                       "FIGAROH structural": figaroh_method("structural", cache)}
            map_cv = f"{n}:{noise:g}" in {f"{c.split(':')[0]}:{float(c.split(':')[1]):g}"
                                          for c in args.map_cv_cells}
            if map_cv and design in args.map_cv_designs:
                methods["FIGAROH map_cv"] = figaroh_method("map_cv", cache)
            scores = {name: [] for name in methods}
            for seed in range(args.seeds):
                case = data.make_case(design, n, noise, seed)
                print(f"#   {design} n={n} noise={noise} seed={seed} data "
                      f"{data.fingerprint(case)}", flush=True)
                for name, method in methods.items():
                    if name == "FIGAROH map_cv" and seed >= args.map_cv_seeds:
                        continue
                    predict, seconds = method(case)
                    errors = predict if isinstance(predict, dict) else \
                        data.position_errors(predict, case)
                    scores[name].append((errors, seconds))
                    if args.figaroh_cache:
                        args.figaroh_cache.write_text(json.dumps(cache))
            for name, runs in scores.items():
                print(_row(design, n, noise, name, runs, args.seeds), flush=True)
            few = len(scores.get("FIGAROH map_cv", [None] * args.seeds))
            for name in ("armcal (frame none)", "armcal (frame full)") if few < args.seeds else ():
                # the same seeds as map_cv, for a like-for-like comparison with it
                print(_row(design, n, noise, name, scores[name][:few], args.seeds), flush=True)
    return 0


def _row(design, n, noise, name, runs, seeds) -> str:
    def cell(where):
        mean = np.mean([r[0][where]["mean"] for r in runs])
        worst = np.max([r[0][where]["max"] for r in runs])
        return f"{mean:.4f} / {worst:.4f}"
    wall = np.median([r[1][0] for r in runs])
    cpu = np.median([r[1][1] for r in runs])
    t = "-" if name.startswith("nominal") else f"{wall:.2f} / {cpu:.2f}"
    if len(runs) < seeds:
        name += f" ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
    return f"| {design} | {n} | {noise:g} | {name} | {cell('inside')} | {cell('twice')} | {t} |"


if __name__ == "__main__":
    raise SystemExit(main())
