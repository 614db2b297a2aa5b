"""Chessboard corners whose saddle refinement does not settle: their second estimate on renders.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/chessboard_unsettled.py [--views N] [--seed S]

Scenes: N random 640 x 480 views of a 9 x 6 chessboard (squares of 18-48 px, turned up to 30
deg, a little perspective; dark squares 35, light 175 grey levels; 4 x 4 supersampled, blur
0.5-1.2 px, noise 2), half of them with three opaque discs of a random grey (0.1-0.6 square in
radius) near random corners, half with three glare spots (Gaussian, 0.2-1.5 squares, lifting the
dark squares by 30-110 grey levels). Each view is detected twice: by ChessboardTarget, and by
the same target with the second estimate switched off (a corner whose saddle does not settle
is dropped, as before issue 20's last change). For every corner that did not settle: the error
of cv2.cornerSubPix from the grid estimate against the true corner, its distance from its
neighbours' homography (calibration/vision/neighbour_fit.py) against the view's settled
corners' 95th percentile, and whether it was kept. docs/vision.md, "A corner whose saddle does
not settle", quotes a run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_id_conditions  # noqa: E402

from armcal.calibration.vision.detect import DetectorParams, refine_corners  # noqa: E402
from armcal.calibration.vision.neighbour_fit import neighbour_residuals  # noqa: E402
from armcal.calibration.vision.targets import ChessboardTarget  # noqa: E402

COLS, ROWS, SIZE = 9, 6, (640, 480)


class DropsUnsettled(ChessboardTarget):
    """The chessboard target without a second estimate: an unsettled corner is dropped."""

    def _second_estimate(self, gray, px, step):
        return px, np.zeros(len(px), bool)


class Records(ChessboardTarget):
    """The chessboard target, recording the first estimates of the corners that did not settle."""

    seen: list = []

    def _second_estimate(self, gray, px, step):
        Records.seen.append((px.copy(), step.copy()))
        return super()._second_estimate(gray, px, step)


def board_to_image(square_px: float, angle_deg: float, persp: np.ndarray) -> np.ndarray:
    """(3, 3) board units (squares, origin at the outer top-left corner) -> px."""
    a = np.radians(angle_deg)
    return (np.array([[1, 0, (SIZE[0] - 1) / 2], [0, 1, (SIZE[1] - 1) / 2], [0, 0, 1]])
            @ np.array([[1, 0, 0], [0, 1, 0], [persp[0], persp[1], 1]])
            @ np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
            @ np.array([[square_px, 0, -(COLS + 1) / 2 * square_px], [0, square_px, -(ROWS + 1) / 2 * square_px],
                        [0, 0, 1]]))


def dark_fraction(H: np.ndarray, ss: int = 4) -> np.ndarray:
    """(h, w) float: the fraction of each pixel covered by dark squares."""
    w, h = SIZE
    Hi = np.linalg.inv(H)
    o = (np.arange(ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid((np.arange(w)[:, None] + o).ravel(), (np.arange(h)[:, None] + o).ravel())
    d = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
    u = np.floor((Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / d)
    v = np.floor((Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / d)
    dark = (u >= 0) & (u <= COLS) & (v >= 0) & (v <= ROWS) & ((u + v) % 2 == 0)
    return dark.reshape(h, ss, w, ss).mean((1, 3))


def true_corners(H: np.ndarray) -> np.ndarray:
    """(54, 2) px, id order (corner (r, c) at board (c + 1, r + 1))."""
    r, c = np.divmod(np.arange(COLS * ROWS), COLS)
    uv = np.column_stack([c + 1, r + 1, np.ones(len(r))]) @ H.T
    return uv[:, :2] / uv[:, 2:]


def scene(rng: np.random.Generator, glare: bool) -> tuple[np.ndarray, np.ndarray]:
    """One random view (module docstring): the image and its true corners."""
    sq = rng.uniform(18, 48)
    H = board_to_image(sq, rng.uniform(-30, 30), rng.uniform(-3e-4, 3e-4, 2))
    dark = dark_fraction(H)
    img = dark * 35.0 + (1 - dark) * 175.0
    v, u = np.mgrid[0:SIZE[1], 0:SIZE[0]].astype(np.float64)
    truth = true_corners(H)
    for _ in range(3):
        at = truth[rng.integers(len(truth))] + rng.uniform(-0.5, 0.5, 2) * sq
        if not glare:
            m = np.clip(rng.uniform(0.1, 0.6) * sq + 0.5 - np.hypot(u - at[0], v - at[1]), 0, 1)
            img = img * (1 - m) + rng.uniform(0, 255) * m
        else:
            rad = rng.uniform(0.2, 1.5) * sq
            img = img + dark * rng.uniform(30, 110) * np.exp(-((u - at[0]) ** 2 + (v - at[1]) ** 2) / (2 * rad ** 2))
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.2)) + rng.normal(0, 2.0, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), truth


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--views", type=int, default=200, help="random views, half with discs, half with glare")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    bench_id_conditions.print_conditions("chessboard corners whose saddle does not settle", {
        "opencv": cv2.__version__, "views": str(args.views), "seed": str(args.seed)})
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    new, old, subpix = Records(COLS, ROWS, 20.0), DropsUnsettled(COLS, ROWS, 20.0), DetectorParams(refine="subpix")
    for kind in ("discs", "glare"):
        rows, corners, lost, worse = [], [0, 0], [0, 0], [0, 0]
        for _ in range(args.views // 2):
            img, truth = scene(rng, kind == "glare")
            Records.seen = []
            det, before = new.detect(img), old.detect(img)
            for k, d in enumerate((before, det)):
                if not d.ok:
                    lost[k] += 1
                    continue
                corners[k] += len(d.ids)
                worse[k] += int((np.linalg.norm(d.pixels - truth[d.ids], axis=1) > 0.5).sum())
            if not Records.seen or not before.ok:
                continue
            first, step = Records.seen[0]
            sub, moved_ok = refine_corners(img, first, step, subpix)
            ids = np.argmin(np.linalg.norm(truth[None] - first[:, None], axis=2), axis=1)
            # the settled corners are main's: what the neighbour test compares against
            rc = np.column_stack(np.divmod(np.concatenate([before.ids, ids]), COLS))
            px = np.concatenate([before.pixels, sub])
            settled = np.arange(len(px)) < len(before.ids)
            st = np.concatenate([before.step_px, step])
            own = neighbour_residuals(rc, px, np.flatnonzero(settled), settled, st[settled])
            res = neighbour_residuals(rc, px, np.flatnonzero(~settled), settled, st[~settled])
            limit = np.nanpercentile(own, 95)
            kept = np.isin(ids, det.ids) if det.ok else np.zeros(len(ids), bool)
            for j in range(len(ids)):
                rows.append((float(np.linalg.norm(sub[j] - truth[ids[j]])), float(res[j]), float(limit),
                             bool(moved_ok[j]), bool(kept[j])))
        R = np.array(rows, dtype=float).reshape(-1, 5)
        print(f"\n## {kind}: {args.views // 2} views")
        print(f"boards lost: {lost[0]} without the second estimate, {lost[1]} with it; corners {corners[0]} / "
              f"{corners[1]}; corners more than 0.5 px from the truth {worse[0]} / {worse[1]}")
        if not len(R):
            continue
        err, res, limit, moved_ok, kept = R.T
        gap = np.abs(res - err)[np.isfinite(res)]
        print(f"corners that did not settle: {len(R)}; cornerSubPix from the grid estimate, error against the "
              f"truth: median {np.median(err):.3f} px, {np.min(err):.3f}-{np.max(err):.3f}, beyond 0.5 px "
              f"{int((err > 0.5).sum())}")
        print(f"their distance from the neighbours' homography minus the true error: median "
              f"{np.median(gap):.3f} px, at most {np.max(gap):.3f}")
        print(f"kept: {int(kept.sum())} (errors {np.round(err[kept > 0], 3).tolist()}); refused by the neighbour test "
              f"{int(((res > limit) & (moved_ok > 0)).sum())}, by cornerSubPix's move {int((moved_ok == 0).sum())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
