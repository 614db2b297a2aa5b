"""Standard targets: armcal's detection + refinement against OpenCV's detectors, per 1080p frame.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/target_detection.py [--repeats N] [--views N]

Frames: the prints of `armcal board generate` (target_files.target_png) of the shipped
chessboard-9x6, charuco-5x7 and circles-4x11 and of two larger boards (a 17 x 12 chessboard
of 15 mm, a 12 x 9 ChArUco board of 25 mm with 18 mm DICT_5X5_100 markers), each seen by a
1920x1080 pinhole camera (fx = fy = 1400 px) 20 deg off square-on and rolled by 30 deg, so
that it fills most of the frame (target_render.render_print_view: 4x4 supersampled, blur
0.6 px, noise 2 grey levels, seeded). Per frame and detector: the median over N runs of the
CPU time of this thread (time.thread_time) and of the wall time, the corners found, and their
error against the exact projection (each returned corner against the nearest true one:
OpenCV's order is not armcal's). cv2.setNumThreads(1).

Detectors: armcal's ``Target.detect`` (every corner found and refined, ids assigned);
cv2.findChessboardCornersSB (default flags); cv2.findChessboardCorners (its default
CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE) + cv2.cornerSubPix (11 x 11, the
tutorial's window); cv2.aruco.CharucoDetector.detectBoard on the ChArUco frames (markers,
interpolated corners, OpenCV's own sub-pixel step); on the circle grid, cv2.findCirclesGrid
with armcal's blob detector (the raw blob centres armcal then corrects for perspective). The
detectors run in turn, round after round, so the machine's load hits them alike; one that
fails on a frame runs only once (findChessboardCorners can take many seconds to give up),
one that takes over a second per run three times.
Then armcal's chessboard detector on frames without its board (a ChArUco frame, a blank grey
frame, uniform noise): what a miss costs.

``--views N`` (default 16, 0 skips it): N random views of the two chessboards (300-900 mm,
tilt 0-50 deg, any roll, blur 0.5-1.5 px, noise 1-5, the whole board at least 20 px inside
the frame), each through every chessboard detector once: boards found, corners, CPU time,
and the views where armcal found fewer corners than an OpenCV detector.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from armcal.calibration.vision.target_files import target_png  # noqa: E402
from armcal.calibration.vision.targets import (  # noqa: E402
    CharucoTarget,
    ChessboardTarget,
    CirclesTarget,
    target_from_dict,
)
from armcal.cell_config import ROOT, load_yaml  # noqa: E402
from armcal.drivers.sim.render import look_at  # noqa: E402
from armcal.drivers.sim.target_render import project_points, render_print_view  # noqa: E402

K = np.array([[1400.0, 0.0, 959.5], [0.0, 1400.0, 539.5], [0.0, 0.0, 1.0]])
SIZE = (1920, 1080)


def frame(target, distance_mm: float, seed: int):
    """(image, exact projections of every point, T_target_cam): 20 deg tilt, 30 deg roll."""
    png, origin, ppm = target_png(target, px_per_mm=16)
    c = np.array([0.5 * target.size_mm[0], 0.5 * target.size_mm[1], 0.0])
    t, a = np.radians(20.0), np.radians(40.0)
    T = look_at(c + distance_mm * np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)]), c)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, 0.0, np.radians(30.0)]))[0]
    img = render_print_view(png, ppm, origin, K, T, SIZE, blur_px=0.6, noise_sigma=2.0,
                            rng=np.random.default_rng(seed))
    return img, project_points(K, T, target.object_points()), T


def timed_alternating(fns, repeats: int):
    """[(median CPU ms, median wall ms, result)] of ``repeats`` rounds in which every one of
    ``fns`` runs once in turn (the machine's changing load hits them alike); a detector whose
    first run finds nothing runs only once, one that takes over a second per run three times."""
    cpu: list[list[float]] = [[] for _ in fns]
    wall: list[list[float]] = [[] for _ in fns]
    out: list = [None] * len(fns)
    for r in range(repeats):
        for i, fn in enumerate(fns):
            if r and not _points(out[i])[0] or (r >= 3 and np.median(cpu[i]) > 1.0):
                continue                        # failed, or a second or more a run: enough samples
            c0, w0 = time.thread_time(), time.perf_counter()
            out[i] = fn()
            cpu[i].append(time.thread_time() - c0)
            wall[i].append(time.perf_counter() - w0)
    return [(1e3 * float(np.median(c)), 1e3 * float(np.median(w)), o) for c, w, o in zip(cpu, wall, out, strict=True)]


def timed(fn, repeats: int):
    """(median CPU ms, median wall ms, result) of ``repeats`` calls (one if the first fails)."""
    cpu, wall, out = [], [], None
    for k in range(repeats):
        c0, w0 = time.thread_time(), time.perf_counter()
        out = fn()
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
        if k == 0 and not _points(out)[0]:
            break
    return 1e3 * float(np.median(cpu)), 1e3 * float(np.median(wall)), out


def _points(out):
    """(found, (K, 2) px) of any detector's result."""
    if hasattr(out, "ok"):
        return out.ok, out.pixels
    found, corners = out[0], out[1]
    if corners is None or (isinstance(found, bool | np.bool_) and not found):
        return False, np.zeros((0, 2))
    return True, np.asarray(corners, np.float64).reshape(-1, 2)


def error_vs_truth(px: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """RMS and max px of each point against its nearest true projection."""
    if not len(px):
        return float("nan"), float("nan")
    d = np.linalg.norm(px[:, None, :] - truth[None, :, :], axis=2).min(1)
    return float(np.sqrt(np.mean(d ** 2))), float(d.max())


def detectors(target, img):
    """(name, callable) of every detector run on a frame of ``target``."""
    if isinstance(target, CirclesTarget):
        from armcal.calibration.vision.targets import _blob_detector

        blobs = _blob_detector(img.size)
        return [("armcal Target.detect", lambda: target.detect(img)),
                ("cv2.findCirclesGrid (blob centres)",
                 lambda: cv2.findCirclesGrid(img, (target.cols, target.rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID,
                                             blobDetector=blobs))]
    if isinstance(target, ChessboardTarget):
        pattern = (target.cols, target.rows)
    elif isinstance(target, CharucoTarget):
        pattern = (target.squares_x - 1, target.squares_y - 1)
    else:
        raise TypeError(target.kind)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.001)

    def fcc_subpix():
        found, corners = cv2.findChessboardCorners(img, pattern)
        if found:
            corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), crit)
        return found, corners

    out = [("armcal Target.detect", lambda: target.detect(img)),
           ("cv2.findChessboardCornersSB", lambda: cv2.findChessboardCornersSB(img, pattern)),
           ("cv2.findChessboardCorners + cornerSubPix", fcc_subpix)]
    if isinstance(target, CharucoTarget):
        board = target.opencv_board()

        def charuco():
            corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
            return ids is not None and len(ids) > 0, corners

        out.append(("cv2.aruco.CharucoDetector.detectBoard", charuco))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15, help="runs per detector and frame (default 15)")
    ap.add_argument("--views", type=int, default=16, help="random chessboard views for the robustness scan")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    shipped = {n: target_from_dict(load_yaml(ROOT / "boards" / f"{n}.yaml"), n)
               for n in ("chessboard-9x6", "charuco-5x7", "circles-4x11")}
    cases = [
        ("chessboard-9x6 (shipped)", shipped["chessboard-9x6"], 380.0),
        ("chessboard 17 x 12, 15 mm", target_from_dict({"type": "chessboard", "cols": 17, "rows": 12,
                                                         "square_mm": 15}, "b"), 370.0),
        ("charuco-5x7 (shipped)", shipped["charuco-5x7"], 400.0),
        ("charuco 12 x 9, 25 mm", target_from_dict({"type": "charuco", "squares_x": 12, "squares_y": 9,
                                                    "square_mm": 25, "marker_mm": 18,
                                                    "dictionary": "DICT_5X5_100"}, "b"), 450.0),
        ("circles-4x11 (shipped)", shipped["circles-4x11"], 330.0),
    ]
    print("Standard targets: detection per 1920x1080 frame, one core (cv2.setNumThreads(1))")
    print(f"  load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the start; python "
          f"{platform.python_version()}, opencv {cv2.__version__}, numpy {np.__version__}; "
          f"median of {args.repeats} runs")
    print(f"  {'frame':28s} {'detector':42s} {'CPU ms':>8} {'wall ms':>8} {'corners':>9} "
          f"{'RMS px':>7} {'max px':>7}")
    frames = {}
    for k, (label, target, dist) in enumerate(cases):
        img, truth, _ = frame(target, dist, seed=k)
        frames[label] = img
        dets = detectors(target, img)
        dets[0][1]()                                                 # warm-up (kernels, caches)
        results = timed_alternating([fn for _, fn in dets], args.repeats)
        ref_cpu = results[0][0]
        for (name, _), (cpu, wall, out) in zip(dets, results, strict=True):
            found, px = _points(out)
            rms, mx = error_vs_truth(px, truth)
            ratio = "" if name.startswith("armcal") else f"  armcal/this {ref_cpu / cpu:.3f}"
            print(f"  {label:28s} {name:42s} {cpu:8.1f} {wall:8.1f} {len(px):4d}/{len(truth):<4d} "
                  f"{rms:7.4f} {mx:7.4f}{ratio}")
    chess = cases[0][1]
    noise = np.random.default_rng(0).integers(0, 256, SIZE[::-1]).astype(np.uint8)
    for label, img in (("charuco-5x7 frame", frames["charuco-5x7 (shipped)"]),
                       ("blank grey frame", np.full(SIZE[::-1], 128, np.uint8)),
                       ("uniform noise frame", noise)):
        cpu, wall, det = timed(lambda im=img: chess.detect(im), 3)
        print(f"  {label:28s} {'armcal chessboard-9x6 (no such board)':42s} {cpu:8.1f} {wall:8.1f}  "
              f"ok={det.ok}: {det.reason}")
    if args.views:
        scan([cases[0][1], cases[1][1]], args.views)
    return 0


def random_view(target, png, origin, ppm, rng):
    """A random view with the whole board in the frame (None when it is not)."""
    dist, tilt = rng.uniform(300, 900), np.radians(rng.uniform(0, 50))
    az, roll = rng.uniform(0, 2 * np.pi), rng.uniform(0, 360)
    blur, noise = rng.uniform(0.5, 1.5), rng.uniform(1, 5)
    c = np.array([0.5 * target.size_mm[0], 0.5 * target.size_mm[1], 0.0])
    T = look_at(c + dist * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)]), c)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, 0.0, np.radians(roll)]))[0]
    uv = project_points(K, T, target.object_points())
    if not ((uv > 20) & (uv < np.array(SIZE) - 20)).all():
        return None
    return render_print_view(png, ppm, origin, K, T, SIZE, blur_px=blur, noise_sigma=noise, rng=rng)


def _scan_runs(t, img):
    """The scan's detectors on one view, each returning its number of corners."""
    from armcal.calibration.vision.targets import _chessboard_saddle

    small = cv2.resize(img, (SIZE[0] // 2, SIZE[1] // 2), interpolation=cv2.INTER_AREA)
    pat = (t.cols, t.rows)
    return (lambda: t.detect(img).ids.size,
            lambda: int(_chessboard_saddle(img, t.cols, t.rows, {}) is not None) * t.n_points,
            lambda: _count(cv2.findChessboardCorners(small, pat, flags=0)),
            lambda: _count(cv2.findChessboardCorners(small, pat, flags=cv2.CALIB_CB_FAST_CHECK)),
            lambda: _count(cv2.findChessboardCorners(img, pat)),
            lambda: _count(cv2.findChessboardCornersSB(img, pat)))


def scan(targets, n_views: int) -> None:
    """Every chessboard detector once on ``n_views`` random views (module docstring)."""
    rng = np.random.default_rng(5)
    prints = [target_png(t, px_per_mm=14) for t in targets]
    names = ("armcal Target.detect", "armcal saddle grid alone", "findChessboardCorners 1/2, flags 0",
             "findChessboardCorners 1/2, FAST_CHECK", "findChessboardCorners, default flags",
             "findChessboardCornersSB")
    found = {n: [] for n in names}
    cpu = {n: [] for n in names}
    fewer = {n: 0 for n in names[2:]}
    done = 0
    while done < n_views:
        t = targets[done % len(targets)]
        img = random_view(t, *prints[done % len(targets)], rng)
        if img is None:
            continue
        done += 1
        for name, fn in zip(names, _scan_runs(t, img), strict=True):
            c0 = time.thread_time()
            found[name].append(fn())
            cpu[name].append(1e3 * (time.thread_time() - c0))
        for name in names[2:]:
            fewer[name] += found[names[0]][-1] < found[name][-1]
    print(f"  robustness: {n_views} random views of {' and '.join(f'{t.cols} x {t.rows}' for t in targets)} "
          f"(300-900 mm, tilt 0-50 deg, any roll, blur 0.5-1.5 px, noise 1-5)")
    print(f"  {'detector':42s} {'boards':>8} {'corners':>8} {'CPU ms median':>14} {'max':>8}  armcal found fewer")
    for name in names:
        boards = sum(1 for v in found[name] if v)
        extra = f"  {fewer[name]} views" if name in fewer else ""
        print(f"  {name:42s} {boards:4d}/{n_views:<3d} {sum(found[name]):8d} {np.median(cpu[name]):14.1f} "
              f"{np.max(cpu[name]):8.1f}{extra}")


def _count(out) -> int:
    found, corners = out[0], out[1]
    return 0 if not found or corners is None else int(len(corners))


if __name__ == "__main__":
    raise SystemExit(main())
