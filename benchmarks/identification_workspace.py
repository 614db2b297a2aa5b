"""Identification judged where the arm is used: the TRUE error of the identified model in the
workspace, not only on held-out points of the same design.

For each design (the paper's fixed-orientation sphere, and varied orientation), noise level,
seed and method: a random true arm (nominal + N(0, 0.8 mm) on d, a and N(0, 0.1 deg) on theta,
alpha, beta), 94 sphere points + centre (75 mm, centre 300 mm above the board, flange at
(460, 0, 846) mm), identify with 20 % held out, then evaluate the true position error of the
nominal and of the identified model on fresh configurations:

- 1x, 2x, 4x: q = q_centre + N(0, 1) * k * (per-joint std of the design's joints), inside the
  limits (300 each; joints that the design never moves stay at the centre value);
- whole: uniform inside the joint limits (300).

Each error is taken after the best rigid alignment (rotation + translation) of the model's
points to the true ones: the measurement frame is free, so only the shape matters.

Columns: held-out mean (mm, the identify statistic), workspace mean error (mm) at 1x / 2x /
4x / whole, averaged over seeds; `worse`: runs where any workspace figure exceeds nominal's;
`failed`: runs that raised (the paper's GN diverging); wall time median (s).

    .venv/bin/python benchmarks/identification_workspace.py --seeds 4
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from armcal.calibration.identification import identify  # noqa: E402
from armcal.calibration.identify_settings import IdentifySettings  # noqa: E402
from armcal.calibration.kinematics import fk  # noqa: E402
from armcal.calibration.synthetic import centre_pose, design_joints, measure_end_points, random_error_set, sphere_design  # noqa: E402
from armcal.cell_config import ROOT, load_robot  # noqa: E402
from armcal.cell_config.errors import IdentificationError  # noqa: E402

CENTRE_MM = (460.0, 0.0, 846.0)
METHODS = {
    "nominal": None,
    "prior": IdentifySettings(holdout=0.2, seed=1, regularisation="prior"),
    "tolerance": IdentifySettings(holdout=0.2, seed=1, regularisation="tolerance"),
    "cv": IdentifySettings(holdout=0.2, seed=1, regularisation="cv"),
    "none": IdentifySettings(holdout=0.2, seed=1, regularisation="none"),
    "gn": IdentifySettings(holdout=0.2, seed=1, method="gn"),
}
SPREADS = ("1x", "2x", "4x", "whole")


def aligned_errors(p_model: np.ndarray, p_true: np.ndarray) -> np.ndarray:
    """(N,) |R p_model + t - p_true| after the best rigid alignment, mm."""
    a = p_model - p_model.mean(axis=0)
    b = p_true - p_true.mean(axis=0)
    rot, _ = Rotation.align_vectors(b, a)
    return np.linalg.norm(rot.apply(a) - b, axis=1)


def workspace_sets(robot, q_design: np.ndarray, rng: np.random.Generator, n: int = 300) -> dict:
    """Evaluation configurations (rad): 1x, 2x, 4x around the design's centre, and whole."""
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    qc, sd = q_design[0], q_design.std(axis=0)
    sets = {}
    for k in (1, 2, 4):
        qs = qc + rng.normal(size=(4 * n, 6)) * k * sd
        sets[f"{k}x"] = qs[np.all((qs >= lo) & (qs <= hi), axis=1)][:n]
    sets["whole"] = rng.uniform(lo, hi, (n, 6))
    return sets


def workspace_error(params: np.ndarray, truth: np.ndarray, sets: dict) -> dict:
    return {k: float(aligned_errors(fk(params, qs)[1], fk(truth, qs)[1]).mean())
            for k, qs in sets.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.001, 0.01, 0.05, 0.1])
    ap.add_argument("--designs", nargs="+", default=["fixed", "varied"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    args = ap.parse_args(argv)
    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    print(f"true arm: N(0, 0.8 mm) lengths, N(0, 0.1 deg) angles; 94 sphere points + centre, "
          f"75 mm, flange centre {CENTRE_MM} mm; holdout 0.2; {args.seeds} seeds "
          f"(error seeds 10..{9 + args.seeds}); errors in mm after rigid alignment")
    print("| design | noise mm | method | held-out mean | 1x | 2x | 4x | whole | worse | failed "
          "| wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for design in args.designs:
        q = design_joints(robot, sphere_design(centre_pose(CENTRE_MM), 75.0, 94, design,
                                               np.random.default_rng(0)), q_seed=np.zeros(6))
        sets = workspace_sets(robot, q, np.random.default_rng(99))
        for noise in args.noise:
            rows = {name: {"hold": [], "ws": [], "worse": 0, "failed": 0, "t": []}
                    for name in args.methods}
            for seed in range(10, 10 + args.seeds):
                rng = np.random.default_rng(seed)
                truth = random_error_set(robot, rng, 0.8, 0.1)
                m = measure_end_points(truth, q, rng, noise)
                nominal = workspace_error(robot.params, truth, sets)
                for name in args.methods:
                    row = rows[name]
                    if METHODS[name] is None:
                        res = identify(robot, q, m, IdentifySettings(holdout=0.2, seed=1, regularisation="cv"))
                        row["hold"].append(res.stats["before"]["holdout"]["mean"])
                        row["ws"].append([nominal[k] for k in SPREADS])
                        continue
                    t0 = time.perf_counter()
                    try:
                        res = identify(robot, q, m, METHODS[name])
                    except IdentificationError:
                        row["failed"] += 1
                        continue
                    row["t"].append(time.perf_counter() - t0)
                    e = workspace_error(res.robot.params, truth, sets)
                    row["hold"].append(res.stats["after"]["holdout"]["mean"])
                    row["ws"].append([e[k] for k in SPREADS])
                    row["worse"] += int(any(e[k] > nominal[k] for k in SPREADS))
            for name, row in rows.items():
                if not row["ws"]:
                    print(f"| {design} | {noise:g} | {name} | - | - | - | - | - | - | "
                          f"{row['failed']} | - |")
                    continue
                ws = np.mean(row["ws"], axis=0)
                t = f"{np.median(row['t']):.3f}" if row["t"] else "0"
                print(f"| {design} | {noise:g} | {name} | {np.mean(row['hold']):.4f} | "
                      + " | ".join(f"{v:.3f}" for v in ws)
                      + f" | {row['worse']} | {row['failed']} | {t} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
