"""Paper Fig. 6 on renders: error of measured camera displacements, centre window vs all corners.

    .venv/bin/python benchmarks/vision_displacement.py [--quick]

For each working distance (150..500 mm) the camera looks at the default board (5 deg tilt,
7 deg roll, so no edge is pixel-aligned) and is moved along the board's X, Y and Z by 2, 5
and 10 mm; each image is rendered independently (blur 0.6 px, sensor noise 2 grey levels,
vignetting 0.15: the simulated cell's settings). A displacement error is
|measured displacement vector - true displacement vector| in mm; the table gives the mean
over the three steps per axis, for the paper's centre window (PnP on the 5 x 10 corners of
the 4 x 9 window nearest the image centre) and for all decoded corners (full distortion
model). The same images are then measured with wrong intrinsics to show how accuracy
degrades: fx and fy +0.5 %, k1 +10 %, principal point +2 px.

What this does not measure: print flatness, real lens blur varying with depth, rolling
shutter, the arm. Renders use the ideal camera model, so "exact intrinsics" is a best case.
"""

from __future__ import annotations

import argparse
import copy
import platform
import sys
import time

import cv2
import numpy as np

from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import detect_board
from armcal.calibration.vision.pose import measure_pose
from armcal.cell_config import ROOT, load_yaml
from armcal.drivers.sim.render import look_at, render_view

TARGET = np.array([570.0, 370.0, 0.0])
STEPS_MM = (2.0, 5.0, 10.0)


def base_pose(dist_mm: float) -> np.ndarray:
    t = np.radians(5.0)
    c = TARGET + dist_mm * np.array([np.sin(t), 0.0, -np.cos(t)])
    T = look_at(c, TARGET)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, 0.0, np.radians(7.0)]))[0]
    return T


def moved(T: np.ndarray, axis: int, d: float) -> np.ndarray:
    T2 = T.copy()
    T2[axis, 3] += d
    return T2


def perturbed(camera: CameraModel, kind: str) -> CameraModel:
    c = copy.deepcopy(camera)
    if kind == "fx+0.5%":
        c.camera_matrix[0, 0] *= 1.005
        c.camera_matrix[1, 1] *= 1.005
    elif kind == "k1+10%":
        c.dist_coeffs[0] *= 1.10
    elif kind == "cx,cy+2px":
        c.camera_matrix[0, 2] += 2.0
        c.camera_matrix[1, 2] += 2.0
    return c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 distances, one step (a smoke run)")
    args = ap.parse_args(argv)
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default.yaml")
    camera = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    distances = (200, 300, 400) if args.quick else (150, 200, 250, 300, 350, 400, 450, 500)
    steps = (5.0,) if args.quick else STEPS_MM
    variants = ("exact", "fx+0.5%", "k1+10%", "cx,cy+2px")
    cams = {v: perturbed(camera, v) for v in variants}
    rng = np.random.default_rng(20260101)
    t0 = time.time()
    # err[variant][method][dist][axis] = list of displacement errors (mm)
    err = {v: {m: {d: {a: [] for a in range(3)} for d in distances} for m in ("window", "all")}
           for v in variants}
    fails = 0
    for dist in distances:
        T0 = base_pose(dist)

        def shot(T):
            # one detection of every corner; the window method picks its window from it, as
            # measure_pose does by default
            img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, vignetting=0.15, rng=rng)
            full = detect_board(img, layout, centre=camera.principal_point)
            return full, full

        base = shot(T0)
        for axis in range(3):
            for step in steps:
                T1 = moved(T0, axis, step)
                cur = shot(T1)
                for v in variants:
                    for method in ("window", "all"):
                        det0, det1 = (base[1], cur[1]) if method == "window" else (base[0], cur[0])
                        m0 = _measure(det0, layout, cams[v], method)
                        m1 = _measure(det1, layout, cams[v], method)
                        if not (m0.ok and m1.ok):
                            fails += 1
                            continue
                        dm = m1.camera_centre_mm - m0.camera_centre_mm
                        dt = T1[:3, 3] - T0[:3, 3]
                        err[v][method][dist][axis].append(float(np.linalg.norm(dm - dt)))
        print(f"  {dist} mm done ({time.time() - t0:.0f} s)", file=sys.stderr)

    print("Vision displacement benchmark (paper Fig. 6 on renders)")
    print(f"  board {layout.rows}x{layout.cols} squares of {layout.square_mm:g} mm, window "
          f"{layout.window[0]}x{layout.window[1]}; camera {camera.width}x{camera.height}, "
          f"fx {camera.fx:.2f} px, dist {list(camera.dist_coeffs)}")
    print(f"  view: 5 deg tilt, 7 deg roll; steps {list(steps)} mm along board X, Y, Z; "
          f"blur 0.6 px, noise 2.0, vignetting 0.15; independent noise per image")
    print(f"  python {platform.python_version()}, opencv {cv2.__version__}; {fails} failed measurements")
    for v in variants:
        print(f"\nintrinsics: {v}   mean displacement error, mm (X / Y / Z)")
        print(f"  {'dist mm':>7}  {'centre window':>26}  {'all corners':>26}")
        for dist in distances:
            cells = []
            for method in ("window", "all"):
                e = [np.mean(err[v][method][dist][a]) if err[v][method][dist][a] else np.nan for a in range(3)]
                cells.append(" / ".join(f"{x:7.4f}" for x in e))
            print(f"  {dist:7d}  {cells[0]:>26}  {cells[1]:>26}")
        for method in ("window", "all"):
            sel = [x for d in distances if 200 <= d <= 400 for a in range(3) for x in err[v][method][d][a]]
            allv = [x for d in distances for a in range(3) for x in err[v][method][d][a]]
            print(f"  {method:>6}: mean over 200-400 mm {np.mean(sel):.4f} mm (max {np.max(sel):.4f}); "
                  f"over all distances {np.mean(allv):.4f} mm")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0


def _measure(det, layout, camera, method):
    # the pose from a given detection; the image itself is not needed again
    return measure_pose(None, layout, camera, method, detection=det)


if __name__ == "__main__":
    sys.exit(main())
