"""Identification alternatives side by side on synthetic truth (engineer A's measurement).

For each design (the paper's fixed-orientation sphere, and varied orientation), noise level
and error seed: synthetic measurements from a random true geometry, then identification by
  lm-abs   regularised LM, absolute residuals (unknown frame origin)  <- armcal default
  lm-disp  regularised LM, displacement residuals from the centre (the paper's error model)
  lm-noreg LM on the determined set without the cross-validated ridge
  gn-disp  the paper's Gauss-Newton with pseudo-inverse, displacement residuals
and the error of the predicted end points against the TRUE noise-free ones on fresh
configurations inside the sampled sphere (r <= 75 mm) and on a sphere of twice its radius.
Nominal = the uncorrected model with the best frame origin. Figures in mm (RMS over points),
mean over the seeds where the method returned a model; "failed" counts runs where it raised
(diverged), "worse" runs that ended worse than nominal inside the sphere.

    .venv/bin/python benchmarks/identification_alternatives.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.kinematics import fk
from armcal.calibration.synthetic import centre_pose, design_joints, measure_end_points, random_error_set, sphere_design
from armcal.cell_config import load_robot
from armcal.cell_config.errors import ArmcalError

VARIANTS = {"lm-abs": IdentifySettings(method="lm", residual="absolute"),
            "lm-disp": IdentifySettings(method="lm", residual="displacement"),
            "lm-noreg": IdentifySettings(method="lm", residual="absolute", regularisation="none"),
            "gn-disp": IdentifySettings(method="gn", residual="displacement")}


def test_configs(robot, T_centre, radius, orientation, n, seed):
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    pts = T_centre[:3, 3] + dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * \
        radius * np.cbrt(rng.uniform(0, 1, (n, 1)))
    T = sphere_design(T_centre, 1.0, n, orientation, rng)
    T[1:, :3, 3] = pts
    return design_joints(robot, T)[1:]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.01, 0.05, 0.1])
    args = ap.parse_args()
    robot = load_robot("robots/edv6007.yaml")
    Tc = centre_pose()
    print(f"{'design':<7} {'noise':>5} {'variant':<9} {'in-sphere':>9} {'2x radius':>9} "
          f"{'worse':>5} {'failed':>6} {'time s':>7}")
    for orientation in ("fixed", "varied"):
        q_in = test_configs(robot, Tc, 75.0, orientation, 200, 99)
        q_out = sphere_design(Tc, 150.0, 200, orientation, np.random.default_rng(98))
        q_out = design_joints(robot, q_out)[1:]
        for noise in args.noise:
            acc = {k: [] for k in ["nominal", *VARIANTS]}
            for seed in range(args.seeds):
                rng = np.random.default_rng(seed)
                truth = random_error_set(robot, rng, 0.5, 0.05)
                q = design_joints(robot, sphere_design(Tc, 75.0, 94, orientation, rng))
                m = measure_end_points(truth, q, rng, noise)
                true_in, true_out = fk(truth, q_in)[1], fk(truth, q_out)[1]
                # nominal: frame origin by least squares on the same data
                t0 = np.mean(m - fk(robot.params, q)[1], axis=0)
                e_in = np.sqrt(np.mean(np.sum((fk(robot.params, q_in)[1] + t0 - true_in) ** 2, 1)))
                e_out = np.sqrt(np.mean(np.sum((fk(robot.params, q_out)[1] + t0 - true_out) ** 2, 1)))
                acc["nominal"].append((e_in, e_out, 0.0))
                for name, kw in VARIANTS.items():
                    t = time.perf_counter()
                    try:
                        res = identify(robot, q, m, kw)
                    except ArmcalError:
                        acc[name].append((np.inf, np.inf, time.perf_counter() - t))
                        continue
                    dt = time.perf_counter() - t
                    ei = np.sqrt(np.mean(np.sum((res.predict_measurements(q_in) - true_in) ** 2, 1)))
                    eo = np.sqrt(np.mean(np.sum((res.predict_measurements(q_out) - true_out) ** 2, 1)))
                    acc[name].append((ei, eo, dt))
            nominal_in = np.array([a[0] for a in acc["nominal"]])
            for name, rows in acc.items():
                a = np.array(rows)
                ok = np.isfinite(a[:, 0])
                worse = int(np.sum(a[ok, 0] > nominal_in[ok])) if name != "nominal" else 0
                mean_in = f"{np.mean(a[ok, 0]):9.4f}" if ok.any() else f"{'-':>9}"
                mean_out = f"{np.mean(a[ok, 1]):9.4f}" if ok.any() else f"{'-':>9}"
                print(f"{orientation:<7} {noise:5.2f} {name:<9} {mean_in} {mean_out} {worse:5d} "
                      f"{int(np.sum(~ok)):6d} {np.median(a[:, 2]):7.3f}", flush=True)


if __name__ == "__main__":
    main()
