"""armcal's joint estimate against mrcal on the same detected corners of truth-known renders.

    make bench-mrcal          # = .venv/bin/python benchmarks/mrcal_peer.py
    .venv/bin/python benchmarks/mrcal_peer.py [--views 50] [--cases warped,wide,warped-notwist,wide-notwist]
        [--source render|synthetic] [--seed 8] [--camera-only] [--jpeg-quality 92] [--out DIR]

Issue 8's peer benchmark of the intrinsics and board-shape part. For each case a true cell
(calibration/joint/synthetic.py: the simulated cell's arm with N(0, 0.8 mm / 0.1 deg) errors,
mount and board pose) is viewed from arm configurations on the routine's varied sphere (75 mm
radius, 300 mm from the board, tilted up to 25 deg, rolled up to 40 deg), with 0.001 deg joint
noise. ``--source render`` renders every view with the true camera and a warped print
(drivers/sim/render.py, PrintShape; blur 0.6 px, sensor noise 2 grey levels, a JPEG
round trip at quality 92 like a USB camera's MJPG) and runs armcal's detector;
``--source synthetic`` projects the true corners instead (0.05 px noise).
Both tools then get the SAME corners and the same seed camera (the true one off as an earlier
calibration leaves it: fx, fy +0.3 %, cx +1.5 px, k1 +0.002):

- armcal: ``solve_joint`` with the joint readings (its design: arm, mount, board pose, print
  and camera together); with ``--camera-only`` also with every view's pose free (per-view
  joint offsets with a 30 deg prior held fixed: the arm constrains nothing).
- mrcal (benchmarks/mrcal_side.py under /usr/bin/python3, Debian's python3-mrcal):
  LENSMODEL_OPENCV5 (the same k1, k2, p1, p2, k3 as armcal's), board frames seeded from
  per-view PnP with the seed model, weight -1 for every inner corner not detected,
  ``do_optimize_calobject_warp=True``.

Metrics, the same for every estimate: fx, fy, cx, cy errors against the truth; the projection
difference to the true model over a 64 x 36 grid of the image at 300 mm after the best
rotation (calibration/vision/model_diff.py; mrcal's own ``projection_diff`` beside it as a
cross-check); the board surface height against the true print over the squares area (mrcal:
two parabolic factors over the inner corners' span; armcal: bow_x, bow_y, twist over the
squares area) after removing the best plane (the board's pose); reprojection RMS; CPU time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MRCAL_PYTHON = "/usr/bin/python3"
SIDE = Path(__file__).with_name("mrcal_side.py")
RANGE_MM = 300.0

CASES = {
    # name: (camera, print bow_x, bow_y, twist mm)
    "warped": ("sim-1080p-120", (0.8, -0.5, 0.3)),
    "wide": ("wide-1080p-143", (0.4, 0.3, -0.2)),
    # controls: the same without twist, the shape mrcal's model holds exactly
    "warped-notwist": ("sim-1080p-120", (0.8, -0.5, 0.0)),
    "wide-notwist": ("wide-1080p-143", (0.4, 0.3, 0.0)),
}
WIDE = {"name": "wide-1080p-143", "image_size": [1920, 1080],
        "camera_matrix": [[460.0, 0.0, 959.5], [0.0, 460.0, 539.5], [0.0, 0.0, 1.0]],
        "dist_coeffs": [-0.07, 0.004, 0.0002, -0.0001, 0.0]}
"""A wider lens with stronger distortion than the shipped one: 143 deg horizontally, the image
corner pulled in by about 28 % (the shipped 120-deg camera: 6 %); still one OPENCV5 model."""


def mrcal_available() -> str | None:
    """None when /usr/bin/python3 imports mrcal, else why not."""
    if not os.path.exists(MRCAL_PYTHON):
        return f"{MRCAL_PYTHON} does not exist"
    p = subprocess.run([MRCAL_PYTHON, "-c", "import mrcal"], capture_output=True, text=True)
    return None if p.returncode == 0 else (p.stderr.strip().splitlines() or ["import failed"])[-1]


def given_camera(cam):
    """The seed both tools start from: the truth off as an earlier calibration leaves it."""
    from armcal.calibration.joint.synthetic import earlier_calibration

    return earlier_calibration(cam)


def intrinsics_vector(cam) -> np.ndarray:
    K, D = cam.camera_matrix, np.zeros(5)
    D[:cam.dist_coeffs.size] = cam.dist_coeffs[:5]
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], D]


def camera_from_vector(v, image_size, name=""):
    from armcal.calibration.vision.camera_model import CameraModel

    return CameraModel(image_size, [[v[0], 0, v[2]], [0, v[1], v[3]], [0, 0, 1]], list(v[4:9]), name)


def make_views(case, n_views, seed, source, jpeg_quality=92):
    """Truth, joint readings and the detected corners (CornerData) of one case."""
    from armcal.calibration.joint.model import CornerData
    from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, synthetic_views
    from armcal.calibration.kinematics import fk_matrix
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import ROOT, load_robot, load_yaml

    cam_name, (bx, by, tw) = CASES[case]
    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default")
    cam = (CameraModel.from_dict(load_yaml(ROOT / "cameras" / f"{cam_name}.yaml"), cam_name)
           if cam_name != WIDE["name"] else CameraModel.from_dict(WIDE, cam_name))
    rng = np.random.default_rng(seed)
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=(0.0, 0.0, bx, by, tw))
    q = design_joints(truth, layout, n_views, rng)
    info = {"camera": cam_name, "print_bow_x_mm": bx, "print_bow_y_mm": by, "print_twist_mm": tw,
            "source": source, "joint_noise_deg": 0.001}
    if source == "synthetic":
        data = synthetic_views(truth, layout, q, rng, noise_px=0.05, joint_noise_deg=0.001)
        info["corner_noise_px"] = 0.05
        return robot, layout, cam, truth, data, info
    import inspect

    from armcal.calibration.vision.detect import detect_board
    from armcal.drivers.sim.render import render_view
    try:
        from armcal.calibration.vision.print_shape import PrintShape
    except ImportError:
        PrintShape = None
    if PrintShape is None or "print_shape" not in inspect.signature(render_view).parameters:
        raise SystemExit("mrcal_peer: this renderer cannot draw a warped print (needs "
                         "calibration/vision/print_shape.py); use --source synthetic")
    shape = PrintShape(size_mm=layout.size_mm, bow_x_mm=bx, bow_y_mm=by, twist_mm=tw)
    q_link = truth.link_angles(q) + np.deg2rad(0.001) * rng.normal(size=q.shape)
    T_base_cam = fk_matrix(truth.robot.params, q_link) @ truth.T_flange_cam
    T_board_cam = np.linalg.inv(truth.T_base_board) @ T_base_cam
    views, ijs, pix, err = [], [], [], []
    ids_all = np.arange(layout.n_inner_corners)
    i_all, j_all = layout.inner_corner_ij(ids_all)
    P_true = truth.board_points(j_all * layout.square_mm * 1.0, i_all * layout.square_mm * 1.0,
                                layout.size_mm)
    for v, T in enumerate(T_board_cam):
        img = render_view(layout, cam, T, blur_px=0.6, noise_sigma=2.0, rng=rng, print_shape=shape)
        if jpeg_quality:
            # the MJPG a USB camera sends: a JPEG round trip through OpenCV
            import cv2

            _, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        det = detect_board(img, layout)
        if not det.ok:
            print(f"  view {v}: no board ({det.reason})", file=sys.stderr)
            continue
        ij = np.asarray(det.ids, int)
        k = layout.inner_corner_id(ij[:, 0], ij[:, 1])
        uv_true = cam.project(T, P_true[k])
        err.append(det.pixels - uv_true)
        views.append(np.full(len(ij), v))
        ijs.append(ij)
        pix.append(det.pixels)
    e = np.concatenate(err)
    info["detector_error_rms_px"] = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    info["render"] = ("blur 0.6 px, sensor noise 2 grey levels, supersample 4, "
                      + (f"JPEG quality {jpeg_quality}" if jpeg_quality else "no JPEG"))
    data = CornerData(q, np.concatenate(views), np.concatenate(ijs), np.concatenate(pix))
    return robot, layout, cam, truth, data, info


def run_armcal(robot, layout, given, data, camera_only=False):
    from armcal.calibration.joint.solve import JointPriors, solve_joint

    t0 = time.process_time()
    if camera_only:
        res = solve_joint(robot, given, layout, data, priors=JointPriors(joint_noise_deg=30.0),
                          joint_noise_fixed=True)
    else:
        res = solve_joint(robot, given, layout, data)
    dt = time.process_time() - t0
    return {"intrinsics": intrinsics_vector(res.camera),
            "shape": np.array([res.value("bow_x_mm"), res.value("bow_y_mm"), res.value("twist_mm")]),
            "rms_px": float(res.rms_px), "time_s": dt,
            "outliers": int(np.sum(~res.inliers))}


def mrcal_inputs(layout, given, data):
    """mrcal's observations (F, rows-1, cols-1, 3) and PnP seeds of frames_rt_toref."""
    import cv2

    from armcal.calibration.vision.pose import solve_pose

    H, W = layout.rows - 1, layout.cols - 1
    s = layout.square_mm
    b = data.bounds()
    obs, frames, kept = [], [], []
    # mrcal's board point (r, c) is (c s, r s, 0); armcal's corner (i, j) = (r + 1, c + 1) is
    # (j s, i s, 0): the frames map mrcal's object frame, shifted by (s, s), to the camera.
    shift = np.eye(4)
    shift[:2, 3] = s
    for v in range(data.n_views):
        a, e = b[v], b[v + 1]
        if e - a < 12:
            continue
        ij = data.ij[a:e]
        obj = np.c_[ij[:, 1] * s, ij[:, 0] * s, np.zeros(e - a)]
        sol = solve_pose(obj, data.pixels[a:e], given.camera_matrix, given.dist_coeffs)
        if not sol.ok:
            continue
        T_cam_obj = np.linalg.inv(sol.T_board_cam) @ shift
        frames.append(np.r_[cv2.Rodrigues(T_cam_obj[:3, :3])[0].ravel(), T_cam_obj[:3, 3]])
        o = np.zeros((H, W, 3))
        o[..., 2] = -1.0
        o[ij[:, 0] - 1, ij[:, 1] - 1, 0:2] = data.pixels[a:e]
        o[ij[:, 0] - 1, ij[:, 1] - 1, 2] = 1.0
        obs.append(o)
        kept.append(v)
    return np.array(obs), np.array(frames), kept


def surfaces(layout, truth_shape, est, kind, n=(58, 38)):
    """True and estimated heights (mm) on a grid over the squares area."""
    W, H = layout.size_mm
    s = layout.square_mm
    x, y = np.meshgrid(np.linspace(0, W, n[0]), np.linspace(0, H, n[1]))
    u, w = (x - W / 2) / (W / 2), (y - H / 2) / (H / 2)
    bx, by, tw = truth_shape
    z_true = bx * (1 - u**2) + by * (1 - w**2) + tw * u * w
    if kind == "armcal":
        z = est[0] * (1 - u**2) + est[1] * (1 - w**2) + est[2] * u * w
    else:
        # mrcal: 4 k xr (1 - xr), xr = 0..1 over the inner corners (r, c), i.e. from s to W - s
        xr, yr = (x - s) / (W - 2 * s), (y - s) / (H - 2 * s)
        z = 4 * est[0] * xr * (1 - xr) + 4 * est[1] * yr * (1 - yr)
    return x, y, z_true, z


def evaluate(name, cam_true, layout, truth_shape, intr, shape, kind):
    from armcal.calibration.vision.model_diff import projection_difference, surface_difference

    est = camera_from_vector(intr, cam_true.image_size, name)
    t = intrinsics_vector(cam_true)
    pd = projection_difference(cam_true, est, RANGE_MM)
    sd = surface_difference(*surfaces(layout, truth_shape, shape, kind))
    return {"fx_err_px": float(intr[0] - t[0]), "fy_err_px": float(intr[1] - t[1]),
            "cx_err_px": float(intr[2] - t[2]), "cy_err_px": float(intr[3] - t[3]),
            "proj_rms_px": pd["rms_px"], "proj_max_px": pd["max_px"],
            "proj_rotation_deg": pd["rotation_deg"],
            "shape_rms_mm": sd["rms_mm"], "shape_max_mm": sd["max_mm"]}


def run_case(case, a) -> dict:
    t0 = time.perf_counter()
    robot, layout, cam, truth, data, info = make_views(case, a.views, a.seed, a.source, a.jpeg_quality)
    info["views"] = int(data.n_views)
    info["views_with_corners"] = int(np.sum(np.bincount(data.view, minlength=data.n_views) > 0))
    info["corners"] = int(len(data.view))
    info["corners_per_view_median"] = float(np.median(np.bincount(data.view, minlength=data.n_views)))
    info["prepare_s"] = time.perf_counter() - t0
    given = given_camera(cam)
    truth_shape = tuple(truth.geometry[2:5])
    out = {"case": case, "conditions": info, "rows": {}}
    runs = {"armcal (joint readings)": run_armcal(robot, layout, given, data)}
    if a.camera_only:
        runs["armcal (camera only)"] = run_armcal(robot, layout, given, data, camera_only=True)
    obs, frames, kept = mrcal_inputs(layout, given, data)
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        names = list(runs)
        np.savez(src, observations=obs, intrinsics_seed=intrinsics_vector(given),
                 frames_rt_toref_seed=frames, imagersize=np.array(cam.image_size),
                 spacing_mm=layout.square_mm, intrinsics_true=intrinsics_vector(cam),
                 compare_names=np.array(names + ["seed"]),
                 compare_intrinsics=np.array([runs[n]["intrinsics"] for n in names]
                                             + [intrinsics_vector(given)]),
                 diff_range_mm=RANGE_MM)
        if a.keep:
            Path(a.out).mkdir(parents=True, exist_ok=True)
            np.savez(Path(a.out) / f"{case}-in.npz", **dict(np.load(src)))
        p = subprocess.run([MRCAL_PYTHON, str(SIDE), str(src), str(dst)], capture_output=True,
                           text=True)
        if p.returncode != 0:
            raise SystemExit(f"mrcal_side.py failed ({p.returncode}):\n{p.stderr.strip()}")
        m = dict(np.load(dst))
    info["mrcal_frames"] = len(kept)
    info["mrcal_version"] = str(m["mrcal_version"])
    runs["mrcal"] = {"intrinsics": m["intrinsics"], "shape": m["calobject_warp"],
                     "rms_px": float(m["rms_px"]), "time_s": float(m["solve_time_s"]),
                     "outliers": int(m["outliers"])}
    cross = {str(n): (float(r), float(x)) for n, r, x in
             zip(m["diff_names"], m["diff_rms_px"], m["diff_max_px"], strict=True)}
    seed_row = evaluate("seed", cam, layout, truth_shape, intrinsics_vector(given), (0, 0, 0), "armcal")
    seed_row.update({"rms_px": float("nan"), "time_s": 0.0, "outliers": 0,
                     "mrcal_proj_rms_px": cross["seed"][0], "mrcal_proj_max_px": cross["seed"][1]})
    for name, r in runs.items():
        row = evaluate(name, cam, layout, truth_shape, r["intrinsics"], r["shape"],
                       "mrcal" if name == "mrcal" else "armcal")
        row.update({k: r[k] for k in ("rms_px", "time_s", "outliers")})
        row["mrcal_proj_rms_px"], row["mrcal_proj_max_px"] = cross[name]
        row["shape_estimate_mm"] = [float(v) for v in r["shape"]]
        out["rows"][name] = row
    out["rows"]["seed (given model)"] = seed_row
    return out


def print_table(results) -> None:
    print("| case | estimate | fx err px | fy err px | cx err px | cy err px | proj. diff RMS / max px "
          "(mrcal's projection_diff) | shape err RMS / max mm | reproj. RMS px | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for res in results:
        for name, r in res["rows"].items():
            rms = "-" if not np.isfinite(r["rms_px"]) else f"{r['rms_px']:.3f}"
            print(f"| {res['case']} | {name} | {r['fx_err_px']:+.3f} | {r['fy_err_px']:+.3f} | "
                  f"{r['cx_err_px']:+.3f} | {r['cy_err_px']:+.3f} | {r['proj_rms_px']:.3f} / "
                  f"{r['proj_max_px']:.3f} ({r['mrcal_proj_rms_px']:.3f} / {r['mrcal_proj_max_px']:.3f}) | "
                  f"{r['shape_rms_mm']:.3f} / {r['shape_max_mm']:.3f} | {rms} | {r['time_s']:.1f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=50)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--source", choices=("render", "synthetic"), default="render")
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("--jpeg-quality", type=int, default=92,
                    help="JPEG round trip of every render (MJPG), 0 for none")
    ap.add_argument("--camera-only", action="store_true",
                    help="also run armcal with every view's pose free (no arm constraint)")
    ap.add_argument("--out", default=".cache/bench-mrcal", help="folder for results.json")
    ap.add_argument("--keep", action="store_true", help="also keep mrcal's input .npz in --out")
    a = ap.parse_args(argv)
    why = mrcal_available()
    if why is not None:
        print(f"mrcal_peer: {MRCAL_PYTHON} cannot import mrcal ({why}); install it with "
              f"`apt-get install python3-mrcal`", file=sys.stderr)
        return 1
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        print(f"mrcal_peer: --cases: unknown {bad}, expected some of {sorted(CASES)}", file=sys.stderr)
        return 2
    results = []
    for c in cases:
        print(f"== {c}", file=sys.stderr)
        results.append(run_case(c, a))
        cond = results[-1]["conditions"]
        print("   " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                for k, v in cond.items()), file=sys.stderr)
    print_table(results)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    with open(Path(a.out) / "results.json", "w") as f:
        json.dump({"argv": sys.argv[1:], "seed": a.seed, "results": results}, f, indent=1,
                  default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
