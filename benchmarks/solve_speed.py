"""Speed of the joint estimate (`armcal solve`'s solver), no rendering.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/solve_speed.py [--views 150] [--corners 1500]
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/solve_speed.py --session sessions/demo-...

Synthetic (default): the simulated cell's geometry (docs/solve.md): true arm = nominal +
N(0, 0.8 mm / 0.1 deg), print scaled +0.15 % / -0.04 % with 0.35 / -0.2 mm bows and a
0.12 mm twist, the given camera model off by fx, fy +0.3 %, cx +1.5 px, k1 -0.035 -> -0.033;
corner noise 0.03 px, joint noise 0.001 deg, 0.2 % outliers of up to 8 px. Views on a 75 mm
sphere 300 mm from the board, tilted up to 25 deg and rolled up to 40 deg; each keeps its
corners nearest the image centre.

``--session``: a recorded `armcal run` session's own corners (its events.jsonl: the intrinsics
views and the observations the routine's final identification uses, in the routine's order,
tools/routine/joint_step.py), its step-0 camera model, its cell's robot, board, mount guess
and ``routine.joint`` settings, started from PnP + classical hand-eye (``initialise``; the
demo's joint step picks that start when it reprojects better than the staged results, as
it did in the recorded demos). ``--save FILE`` writes the results (npz) and ``--compare
FILE`` prints how far they are from an earlier run's, in standard errors.

Prints the CPU time of solve_joint (one process; pin one BLAS thread for one core), the
passes, iterations and normal-equation evaluations, and the figures it recovers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def synthetic_case(a):
    from armcal.calibration.joint.synthetic import (
        SyntheticTruth,
        design_joints,
        earlier_calibration,
        synthetic_views,
    )
    from armcal.calibration.poses import transform_from_rotvec_deg
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import ROOT, load_robot, load_yaml

    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default")
    cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    rng = np.random.default_rng(a.seed)
    truth = SyntheticTruth.default(robot, rng, cam, layout)
    q = design_joints(truth, layout, a.views, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, joint_noise_deg=0.001,
                           outlier_fraction=0.002, max_corners=a.corners)
    kwargs = {"mount_guess": transform_from_rotvec_deg([35, 5, -45], [180, 0, 0])}
    return robot, earlier_calibration(cam), layout, data, kwargs, (cam, truth)


def session_case(a):
    from armcal.calibration.joint.model import CornerData
    from armcal.calibration.joint.solve import JointPriors, initialise
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import ROOT, load_robot, load_yaml
    from armcal.cell_config.fields import Fields
    from armcal.cell_config.routine import RoutineSettings
    from armcal.tools.routine.joint_step import JOINT_STEPS, MIN_CORNERS

    session = Path(a.session)
    cell = json.loads((session / "manifest.json").read_text())["cell"]
    # the manifest's cell names files relative to where it was; its routine section alone
    st = RoutineSettings.from_section(Fields(cell.get("routine", {}), str(session / "manifest.json"), "routine"))
    robot = load_robot(ROOT / cell["robot"])
    layout = board_from_dict(load_yaml(ROOT / cell["board"]), cell["board"])
    intrinsics, observed, seen, camera = [], [], set(), None
    with open(session / "events.jsonl") as f:
        for line in f:
            e = json.loads(line)
            p = e.get("payload")
            if e["kind"] == "intrinsics_view" and p["ok"] and len(p["ids"]) >= MIN_CORNERS:
                intrinsics.append((np.deg2rad(p["q_commanded_deg"]), p["ids"], p["pixels"]))
            elif (e["kind"] == "observation" and p["ok"] and p["step"] in JOINT_STEPS
                  and len(p["ids"]) >= MIN_CORNERS and (p["step"], p["label"]) not in seen):
                seen.add((p["step"], p["label"]))
                observed.append((np.deg2rad(p["q_read_deg"]), p["ids"], p["pixels"]))
            elif e["kind"] == "camera_calibrated":
                camera = CameraModel.from_dict(p["camera"], "calibrated")
    if camera is None:
        camera = CameraModel.from_dict(load_yaml(ROOT / cell["camera"]["model"]), "given")
    views = intrinsics + observed
    data = CornerData(np.array([v[0] for v in views]),
                      np.concatenate([np.full(len(v[1]), k) for k, v in enumerate(views)]),
                      np.concatenate([np.asarray(v[1], int).reshape(-1, 2) for v in views]),
                      np.concatenate([np.asarray(v[2], float).reshape(-1, 2) for v in views]))
    init = initialise(robot, camera, layout, data, st.mount_guess_T_flange_cam)
    priors = JointPriors.from_measurement(layout, st.board_measured_mm, st.board_measured_sigma_mm)
    kwargs = {"init": init, "priors": priors, "compliance": st.compliance,
              "corner_noise_px": st.corner_noise_px}
    return robot, camera, layout, data, kwargs, None


class _Counter:
    """Counts JointModel.normal_equations calls that were not answered from its cache."""

    def __init__(self):
        from armcal.calibration.joint import model

        self.calls = self.computed = 0
        orig = model.JointModel.normal_equations
        counter = self

        def counted(m, x, weights=None):
            counter.calls += 1
            before = getattr(m, "_ne_key", None)
            out = orig(m, x, weights)
            # a model without that cache (older code) computes every time
            counter.computed += not hasattr(m, "_ne_key") or m._ne_key is not before
            return out

        model.JointModel.normal_equations = counted


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=150)
    ap.add_argument("--corners", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--session", help="a recorded armcal run session directory")
    ap.add_argument("--save", help="write the results to this .npz")
    ap.add_argument("--compare", help="an earlier --save file to compare the results with")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args()

    from armcal.calibration.joint.solve import solve_joint

    robot, given, layout, data, kwargs, synth = (session_case(a) if a.session else
                                                 synthetic_case(a))
    counter = _Counter()
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    if a.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
    res = solve_joint(robot, given, layout, data, **kwargs)
    cpu, wall = time.process_time() - t_cpu, time.perf_counter() - t_wall
    if a.profile:
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    print(f"views {data.n_views}, corners {len(data.view)} "
          f"({len(data.view) / data.n_views:.0f} per view), unknowns {res.model.n_total}")
    print(f"solve_joint: CPU {cpu:.2f} s, wall {wall:.2f} s "
          f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.1f})")
    iters = [p["iterations"] for p in res.solver["passes"]]
    robust = sum(p["robust"] for p in res.solver["passes"])
    print(f"passes {len(iters)} ({robust} robust), iterations {iters}; normal equations "
          f"asked {counter.calls}, computed {counter.computed}")
    print(f"RMS {res.rms_px:.4f} px, sigma {res.sigma_px:.4f} px, joint noise "
          f"{res.sigma_joint_deg:.5f} deg, outliers rejected {int((~res.inliers).sum())}, "
          f"predicted error {res.predicted['mean_mm']:.4f} mm")
    if synth is not None:
        cam, truth = synth
        print(f"fx error {res.value('fx') - cam.camera_matrix[0, 0]:+.4f} px, "
              f"mount error {np.round(res.T_flange_cam[:3, 3] - truth.T_flange_cam[:3, 3], 3)} mm")
    pred = [res.predicted[k] for k in ("mean_mm", "p95_mm", "rms_mm")]
    if a.save:
        np.savez(a.save, x=res.x, se=res.std_error, predicted=pred, inliers=res.inliers,
                 sigma=[res.sigma_px, res.sigma_joint_deg], names=np.array(res.names))
    if a.compare:
        ref = np.load(a.compare)
        dx = np.abs(res.x - ref["x"]) / ref["se"]
        k = int(np.argmax(dx))
        print(f"against {a.compare}: max |dx| {dx.max():.2g} standard errors ({res.names[k]}), "
              f"max relative change of a standard error {np.max(np.abs(res.std_error / ref['se'] - 1)):.2g}, "
              f"predicted error (mean, p95, rms) relative change "
              f"{np.max(np.abs(np.array(pred) / ref['predicted'] - 1)):.2g}, "
              f"same inliers: {bool(np.array_equal(res.inliers, ref['inliers']))}")


if __name__ == "__main__":
    main()
