"""armcal vs FIGAROH on REAL calibration data of other arms, by leave-one-out and K-fold error.

    make bench-peers                                   # runs this after figaroh_peer.py
    .venv-bench/bin/python benchmarks/real_datasets.py [--folds loo 5] [--no-figaroh]

Datasets: every folder under ``benchmarks/datasets/`` with a ``robot.yaml`` and a
``measurements.csv`` (armcal identify's formats; each converted by a script there that records
its source and licence). Per dataset and fold scheme every method is fitted on the same rows
and scored on the held-out rows by 3-D position error (mm) of its own prediction in the
measurement frame (each method fits that frame itself on the fitted rows):

- nominal: the robot file's model, measurement frame (full rotation) fitted;
- armcal default, positions only: ``identify`` with no options on x, y, z alone;
- armcal default on the file: the same with the file's measured orientations (rx, ry, rz),
  which is what ``armcal identify`` runs on the file without flags;
- armcal frame none: the measurement axes taken as parallel to the base (the old default);
- FIGAROH structural: FIGAROH 1.0.2's ``BaseCalibration`` (full_params, unknown base and tip
  frames, LM; position-only marker) on the robot file's model exported to URDF
  (``bench_id_figaroh.py``; needs ``.venv-bench``).

These are real measurements: the errors include whatever the measuring system and the arm
did (noise, non-geometric errors); no truth is known beyond the held-out measurements.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import bench_id_conditions  # noqa: F401  (must precede numpy: one BLAS thread)
import numpy as np

from armcal.calibration import tool_kinematics as tk
from armcal.calibration.cross_validation import make_folds
from armcal.calibration.identification import fit_measurement_frame, identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.cell_config import load_robot
from armcal.tools.identify import read_measurements

warnings.filterwarnings("ignore")
DATASETS = Path(__file__).parent / "datasets"


def datasets() -> list[Path]:
    return sorted(p for p in DATASETS.iterdir()
                  if (p / "robot.yaml").exists() and (p / "measurements.csv").exists())


def load(folder: Path):
    robot = load_robot(folder / "robot.yaml")
    q, m, _, R = read_measurements(str(folder / "measurements.csv"), with_rotations=True)
    return robot, q, m, R


def armcal_method(orientation: bool = False, **settings):
    def run(robot, q, m, R, fit, hold):
        res = identify(robot, q, m, IdentifySettings(**settings), centre=int(fit[0]), holdout_index=hold,
                       R_meas_tool=R if orientation else None)
        return res.predict_measurements(q[hold])
    return run


def nominal_method(robot, q, m, R, fit, hold):
    Rm, t = fit_measurement_frame(robot, q[fit], m[fit], "full")
    return tk.forward(robot, tk.nominal_vector(robot), q[hold])[1] @ Rm.T + t


def figaroh_method(robot, q, m, R, fit, hold):
    import bench_id_figaroh as figaroh

    predict, _ = figaroh.identify(robot.with_tool(None), q[fit], m[fit], "structural")
    return predict(q[hold])


def score(method, robot, q, m, R, scheme) -> tuple[np.ndarray, float]:
    errors = np.full(len(q), np.nan)
    t0 = time.process_time()
    for hold in make_folds(len(q), scheme, seed=0):
        fit = np.setdiff1d(np.arange(len(q)), hold)
        errors[hold] = np.linalg.norm(method(robot, q, m, R, fit, hold) - m[hold], axis=1)
    return errors, time.process_time() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", nargs="+", default=["loo", "5"])
    parser.add_argument("--no-figaroh", action="store_true")
    args = parser.parse_args()
    schemes = [f if f == "loo" else int(f) for f in args.folds]
    have_figaroh = not args.no_figaroh
    if have_figaroh:
        try:
            import figaroh as _  # noqa: F401
            import pinocchio as _  # noqa: F401,F811
        except ImportError:
            print("# FIGAROH/Pinocchio not installed in this interpreter (make bench-peers uses "
                  ".venv-bench): armcal rows only")
            have_figaroh = False
    bench_id_conditions.print_conditions("armcal vs FIGAROH on real data", {
        "datasets": ", ".join(p.name for p in datasets()),
        "folds": ", ".join(map(str, schemes)) + " (K-fold shuffled with seed 0)"})
    print("| dataset | points | folds | method | held-out mean / rms / max mm | cpu s |")
    print("|---|---|---|---|---|---|")
    for folder in datasets():
        robot, q, m, R = load(folder)
        methods = {"nominal (frame fitted)": nominal_method,
                   "armcal default, positions only": armcal_method()}
        if R is not None:       # what `armcal identify` runs on the file: its rx, ry, rz too
            methods["armcal default on the file (rx, ry, rz)"] = armcal_method(orientation=True)
        methods["armcal frame none"] = armcal_method(frame_rotation="none")
        if have_figaroh:
            methods["FIGAROH structural"] = figaroh_method
        for scheme in schemes:
            for name, method in methods.items():
                e, cpu = score(method, robot, q, m, R, scheme)
                print(f"| {folder.name} | {len(q)} | {scheme} | {name} | {e.mean():.2f} / "
                      f"{np.sqrt(np.mean(e**2)):.2f} / {e.max():.2f} | {cpu:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
