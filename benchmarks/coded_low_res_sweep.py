"""The coded board's detector on rendered LOW-resolution steep views, against a reference detector.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/coded_low_res_sweep.py \
        --reference OLD_DETECT_PY [--per-size N] [--seed S]

    (OLD_DETECT_PY: a copy of calibration/vision/detect.py to compare with, e.g. written by
    ``git show main:calibration/vision/detect.py > /tmp/detect_main.py``.)

Why: the fault-injection cell (tests/test_fault_injection.py, the simulated 120 deg camera
scaled to 768 x 432) lost a hand-eye view to a detector change that 30 renders at 1920 x 1080
had not caught: at low resolution a steep view's far squares are 4-6 px, near the linker's
limit, and the board can fall apart into pieces.

Views: the shipped default board (57 x 37 squares of 20 mm) seen by the shipped
sim-1080p-120 camera scaled to 768 x 432 (0.4) and 960 x 540 (0.5), as the fault cell scales
it (focal length and size scaled, principal point at the centre). N random views per size
(seeded): distance 250-700 mm to a point anywhere on the board's middle 80 %, tilt 0-60 deg
(half of them 40-60 deg), any azimuth and roll; rendered 4x4 supersampled with blur 0-0.8 px
and noise 0-2 grey levels (each view's own seed). A view counts when the true projection of
at least 12 inner corners lies in the frame.

Per detector: views decoded, corners found, corners whose id is wrong (more than 2 px from
the true projection of their id), and the views that one detector decodes and the other not.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from armcal.calibration.vision import detect as current  # noqa: E402
from armcal.calibration.vision.board import board_from_dict  # noqa: E402
from armcal.calibration.vision.camera_model import CameraModel  # noqa: E402
from armcal.cell_config import load_yaml  # noqa: E402
from armcal.drivers.sim.render import orbit_view, render_view  # noqa: E402

ROOT = Path(__file__).resolve().parents[1] / "cell_config"
WRONG_ID_PX = 2.0


def load_reference(path: Path):
    """The detector module in ``path``, imported beside the current one (same package, so
    its relative imports resolve)."""
    name = "armcal.calibration.vision._reference_detect"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"coded_low_res_sweep: error: {path}: not a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def scaled_camera(scale: float) -> CameraModel:
    cam = load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml")
    w, h = round(1920 * scale), round(1080 * scale)
    f = 554.26 * scale
    cam.update(name=f"sim-{w}x{h}-120", image_size=[w, h],
               camera_matrix=[[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return CameraModel.from_dict(cam, "sweep")


def views(layout, camera, n: int, rng: np.random.Generator):
    """Yield (T_board_cam (4, 4), gray image, true inner-corner px (N, 2), their (i, j))."""
    i, j = np.mgrid[1:layout.rows, 1:layout.cols]
    ij = np.c_[i.ravel(), j.ravel()]
    obj = np.c_[ij[:, 1] * layout.square_mm, ij[:, 0] * layout.square_mm, np.zeros(len(ij))]
    w, h = camera.image_size
    W, H = layout.cols * layout.square_mm, layout.rows * layout.square_mm
    made = 0
    while made < n:
        target = (rng.uniform(0.1, 0.9) * W, rng.uniform(0.1, 0.9) * H, 0.0)
        tilt = rng.uniform(40, 60) if made % 2 else rng.uniform(0, 60)
        T = orbit_view(target, rng.uniform(250, 700), tilt, rng.uniform(0, 360), rng.uniform(0, 360))
        px = camera.project(T, obj)
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        if inside.sum() < 12:
            continue
        img = render_view(layout, camera, T, blur_px=rng.uniform(0, 0.8), noise_sigma=rng.uniform(0, 2),
                          rng=np.random.default_rng(rng.integers(1 << 31)))
        made += 1
        yield (target, tilt), img, px, ij


def score(module, img, layout, truth_px, truth_ij) -> tuple[bool, int, int]:
    """(decoded, corners, corners with a wrong id) of ``module.detect_board`` on ``img``."""
    det = module.detect_board(img, layout)
    if not det.ok:
        return False, 0, 0
    index = {tuple(x): k for k, x in enumerate(truth_ij.tolist())}
    rows = np.array([index.get(tuple(x), -1) for x in det.ids.tolist()])
    err = np.where(rows >= 0, np.linalg.norm(det.pixels - truth_px[np.maximum(rows, 0)], axis=1), np.inf)
    return True, len(det.ids), int((err > WRONG_ID_PX).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", type=Path, required=True, help="a detect.py to compare with")
    ap.add_argument("--per-size", type=int, default=60, help="views per image size")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    reference = load_reference(args.reference)
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default.yaml")
    for scale in (0.4, 0.5):
        camera = scaled_camera(scale)
        rng = np.random.default_rng(args.seed)
        tot = {"reference": [0, 0, 0], "current": [0, 0, 0]}
        res: dict[str, tuple[bool, int, int]] = {}
        only: dict[str, list[str]] = {"reference": [], "current": []}
        wrong: dict[str, list[str]] = {"reference": [], "current": []}
        for k, (pose, img, px, ij) in enumerate(views(layout, camera, args.per_size, rng)):
            for name, module in (("reference", reference), ("current", current)):
                res[name] = score(module, img, layout, px, ij)
                tot[name] = [t + v for t, v in zip(tot[name], res[name], strict=True)]
                if res[name][2]:
                    wrong[name].append(f"#{k} ({res[name][2]} of {res[name][1]})")
            for a, b in (("reference", "current"), ("current", "reference")):
                if res[a][0] and not res[b][0]:
                    only[a].append(f"#{k} tilt {pose[1]:.0f}")
        w, h = camera.image_size
        print(f"{w} x {h}, {args.per_size} views:")
        for name in ("reference", "current"):
            ok, n, bad = tot[name]
            print(f"  {name:9s}: {ok} views decoded, {n} corners, {bad} with a wrong id;"
                  f" decoded only by it: {', '.join(only[name]) or 'none'};"
                  f" wrong ids in: {', '.join(wrong[name]) or 'none'}")


if __name__ == "__main__":
    main()
