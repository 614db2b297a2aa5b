"""``identify``'s ``frame_rotation="auto"`` across seeded worlds: which frame model it picks
and the error it then makes where the fit never looked.

Each world: a UR10 (cell_config/robots/ur10.yaml) with a random true geometry (nominal +
N(0, 0.5 mm) on d, a and N(0, 0.05 deg) on the angles), 50 configurations uniform inside
wide joint ranges, positions only, measured in a frame turned by the case's angles (about z,
then x) with iid Gaussian scatter per axis (0.05 mm: a tracker; 1.2 mm: the scale of a real
arm's non-geometric errors). Scored on 300 fresh configurations: mean distance between the
model's prediction (in the frame it fitted) and the true noiseless measurement, mm.

    .venv/bin/python benchmarks/frame_choice.py --seeds 10
"""

from __future__ import annotations

import argparse
from collections import Counter

import bench_id_conditions
import numpy as np
from scipy.spatial.transform import Rotation

from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.synthetic import measure_end_points, random_error_set
from armcal.cell_config import load_robot

CASES = (("parallel axes", (0.0, 0.0)), ("20 deg about z, 0.2 deg tilt", (20.0, 0.2)),
         ("0.05 deg tilt", (0.0, 0.05)))
LIMITS_DEG = np.array([[-170, 170], [-170, -10], [-150, 150], [-170, 170], [-120, 120], [-170, 170]])
ORIGIN_MM = np.array([1500.0, -300.0, 200.0])


def world(robot, seed: int, angles_deg, noise_mm: float):
    rng = np.random.default_rng(100 + seed)
    true = robot.with_params(random_error_set(robot, rng, 0.5, 0.05))
    lim = np.deg2rad(LIMITS_DEG)
    q = rng.uniform(lim[:, 0], lim[:, 1], (50, 6))
    R = Rotation.from_euler("zx", angles_deg, degrees=True).as_matrix()
    m = measure_end_points(true, q, rng, noise_mm=noise_mm, R_meas_base=R, t_meas_base_mm=ORIGIN_MM)
    q_new = rng.uniform(lim[:, 0], lim[:, 1], (300, 6))
    m_new = measure_end_points(true, q_new, rng, 0.0, R_meas_base=R, t_meas_base_mm=ORIGIN_MM)
    return q, m, q_new, m_new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    bench_id_conditions.print_conditions("identify --frame-rotation auto across seeded worlds", {"seeds": args.seeds})
    robot = load_robot("robots/ur10.yaml").chain_only()
    print(f"{'case':30s} {'noise':>6s}  {'auto chose':24s} fresh-pose mean error, mm: none / full / auto")
    for label, angles in CASES:
        for noise in (0.05, 1.2):
            chosen: Counter[str] = Counter()
            errors = []
            for seed in range(args.seeds):
                q, m, q_new, m_new = world(robot, seed, angles, noise)
                fits = {f: identify(robot, q, m, IdentifySettings(frame_rotation=f)) for f in ("none", "full", "auto")}
                chosen[fits["auto"].solver["frame_rotation"]] += 1
                errors.append([np.mean(np.linalg.norm(fits[f].predict_measurements(q_new) - m_new, axis=1))
                               for f in ("none", "full", "auto")])
            e = np.mean(errors, axis=0)
            picks = ", ".join(f"{k} {v}" for k, v in sorted(chosen.items()))
            print(f"{label:30s} {noise:6.2f}  {picks:24s} {e[0]:.3f} / {e[1]:.3f} / {e[2]:.3f}", flush=True)


if __name__ == "__main__":
    main()
