"""Corner accuracy on renders: RMS pixel error of detected corners, with and without marks.

    .venv/bin/python benchmarks/vision_corners.py

For several views (frontal, rolled, tilted 30 and 45 deg; 200-400 mm) and two image
conditions (clean; blur 0.6 px + noise 2 + vignetting 0.15), the coded board is rendered
twice at the same pose: with its half-disc marks and as a plain checkerboard. The same
starting points (the true corners displaced by up to +-0.7 px, fixed seed) are refined on
both images, by armcal's saddle refinement (default) and by cv2.cornerSubPix, and compared
with the true projections (cv2.projectPoints of the render pose). A last column gives the
full detector (detect_board on the marked image, its own starting points).

What the figure includes: the renderer's own error (4x4 area sampling of edge pixels: a
pixel-aligned edge, as in the frontal unrolled view, is quantised to 1/4 px steps per row).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import DetectorParams, detect_board, refine_corners
from armcal.cell_config import ROOT, load_yaml
from armcal.drivers.sim.render import look_at, render_view, visible_corners

TARGET = np.array([570.0, 370.0, 0.0])
VIEWS = {"frontal 300 mm": (300, 0, 0, 0), "frontal 300 mm, roll 17": (300, 0, 0, 17),
         "tilt 30, 250 mm": (250, 30, 60, 100), "tilt 45, 400 mm": (400, 45, 200, 230),
         "tilt 20, 200 mm": (200, 20, 300, 300)}


def view(dist_mm, tilt_deg, azimuth_deg, roll_deg):
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    c = TARGET + dist_mm * np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)])
    T = look_at(c, TARGET)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, 0.0, np.radians(roll_deg)]))[0]
    return T


def rms(e):
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) if len(e) else float("nan")


def main() -> int:
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default.yaml")
    camera = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    rng = np.random.default_rng(3)
    print("Corner accuracy on renders (RMS px against the true projections)")
    print(f"  default board (20 mm squares, mark radius {layout.mark_radius} s), camera fx "
          f"{camera.fx:.1f} px; start points = truth + U(-0.7, 0.7) px")
    print(f"  {'view':26s} {'image':10s} {'N':>5}  {'saddle':>7} {'saddle':>7}  {'subpix':>7} {'subpix':>7}  "
          f"{'detector':>8}")
    print(f"  {'':26s} {'':10s} {'':>5}  {'marks':>7} {'plain':>7}  {'marks':>7} {'plain':>7}  {'marks':>8}")
    totals = {k: [] for k in ("sm", "sp", "cm", "cp", "det")}
    for name, p in VIEWS.items():
        T = view(*p)
        ids, uv = visible_corners(layout, camera, T, border_px=20)
        for cond, kw in (("clean", {}), ("blur+noise", dict(blur_px=0.6, noise_sigma=2.0, vignetting=0.15))):
            seed = int(rng.integers(1 << 30))
            marked = render_view(layout, camera, T, rng=np.random.default_rng(seed), **kw)
            plain = render_view(layout, camera, T, marks=False, rng=np.random.default_rng(seed), **kw)
            det = detect_board(marked, layout)
            # local square size (px) for the refinement windows, from the truth's neighbours
            i, j = layout.inner_corner_ij(ids)
            pos = {(a, b): k for k, (a, b) in enumerate(zip(i, j, strict=True))}
            step = np.array([min([np.linalg.norm(uv[k] - uv[pos[q]])
                                  for q in ((a + 1, b), (a - 1, b), (a, b + 1), (a, b - 1)) if q in pos] or [np.nan])
                             for k, (a, b) in enumerate(zip(i, j, strict=True))])
            sel = np.isfinite(step) & (step >= 10)
            start = uv[sel] + rng.uniform(-0.7, 0.7, (sel.sum(), 2))
            out = {}
            for method, key in (("saddle", "s"), ("subpix", "c")):
                params = DetectorParams(refine=method)
                for label, img in (("m", marked), ("p", plain)):
                    r, ok = refine_corners(img, start, step[sel], params)
                    out[key + label] = (r - uv[sel])[ok]
            if det.ok:
                truth = camera.project(T, np.c_[det.ids[:, 1] * layout.square_mm, det.ids[:, 0] * layout.square_mm,
                                                np.zeros(len(det.ids))])
                out["det"] = det.pixels - truth
            else:
                out["det"] = np.zeros((0, 2))
            for k in totals:
                totals[k].append(out[k])
            print(f"  {name:26s} {cond:10s} {int(sel.sum()):5d}  {rms(out['sm']):7.4f} {rms(out['sp']):7.4f}  "
                  f"{rms(out['cm']):7.4f} {rms(out['cp']):7.4f}  {rms(out['det']):8.4f}")
    print(f"  {'all views':26s} {'':10s} {'':5s}  " + "  ".join(
        f"{rms(np.concatenate(totals[a])):7.4f} {rms(np.concatenate(totals[b])):7.4f}"
        for a, b in (("sm", "sp"), ("cm", "cp")))
        + f"  {rms(np.concatenate(totals['det'])):8.4f}")
    print("  (marks - plain) is the marks' effect on corner localisation; saddle vs subpix the refinement's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
