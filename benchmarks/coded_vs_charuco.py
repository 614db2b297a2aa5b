"""The coded board against a ChArUco board of the same size and square, on the routine's own views.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/coded_vs_charuco.py --session SESSION [--every N]

SESSION: a recorded ``armcal run`` of a simulated cell (``sessions/...`` of ``make demo``, or
``armcal run --cell cell_config/cells/sim-edv6007-charuco.yaml --session DIR --yes``). Its
views are every joint configuration the routine commanded and measured at (intrinsics views,
the start pose, hand-eye, board frame, sphere, verification; every N-th with ``--every``).
For each, the cell's simulated world (``simulation`` of the session's cell: the arm's true
geometry, the camera mount, the bent, scaled print, the true intrinsics) gives the camera's
true pose, and two frames are drawn with the cell's ``simulation.image`` (blur, vignetting,
noise, JPEG; no exposure jitter):

- coded: the default coded board's code (window 4 x 9, x^9 + x^4 + 1) on 57 x 35 squares of
  20 mm (boards/default.yaml has 37 rows; 35 here so that both boards are 1140 x 700 mm),
  drawn by drivers/sim/render.py, detected by ``detect_board``;
- charuco: boards/charuco-57x35-s20.yaml (57 x 35 squares of 20 mm, 15 mm DICT_5X5_1000
  markers), drawn by drivers/sim/target_scene.py, detected by ``CharucoTarget.detect``.

Per view: the inner corners in view (the true corners' projection, 5 px inside the frame),
the corners each detector returns, and how many of those carry a wrong id (more than 2 px from
the true corner of that id). A view is partial when some inner corner is out of view; there
a board that must be seen whole (a chessboard) gives nothing. The summary: in how many views
and partial views each board decodes at all, corners per view, wrong ids; and in how many
views the shipped chessboard-9x6 (250 x 175 mm) centred on the board would be wholly in view.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from armcal.calibration.vision.board import BoardSpec, build_layout  # noqa: E402
from armcal.calibration.vision.detect import detect_board  # noqa: E402
from armcal.calibration.vision.grid_board import GridBoard, detect_grid  # noqa: E402
from armcal.calibration.vision.targets import target_from_dict  # noqa: E402
from armcal.cell_config import ROOT, load_yaml  # noqa: E402
from armcal.drivers.camera.simulated import jpeg_round_trip  # noqa: E402
from armcal.drivers.cell import parse_cell  # noqa: E402
from armcal.drivers.session.reader import SessionReader  # noqa: E402
from armcal.drivers.sim.render import render_view, sensor_image, visible_corners  # noqa: E402
from armcal.drivers.sim.target_scene import render_target_scene  # noqa: E402
from armcal.drivers.sim.world import SimulatedWorld  # noqa: E402

WRONG_ID_PX = 2.0
BORDER_PX = 5.0


def coded_board():
    spec = BoardSpec.from_dict({**load_yaml(ROOT / "boards" / "default.yaml"), "rows": 35,
                                "name": "coded-57x35-s20"}, "coded 57x35")
    return build_layout(spec)


def charuco_board() -> GridBoard:
    path = ROOT / "boards" / "charuco-57x35-s20.yaml"
    return GridBoard.of(target_from_dict(load_yaml(path), str(path)))


def session_views(session: Path) -> list[tuple[str, np.ndarray]]:
    """(label, q commanded (6,) deg) of every measured view of a recorded run, in order."""
    out = []
    for e in SessionReader(session).events:
        if e["kind"] in ("intrinsics_view", "observation"):
            p = e["payload"]
            out.append((f"{p.get('step', 'intrinsics')}/{p['label']}", np.asarray(p["q_commanded_deg"], float)))
    return out


def score(board, det, world, T) -> tuple[int, int, int]:
    """(corners in view, corners returned, of those with a wrong id)."""
    ids, uv = visible_corners(board, world.render_camera, T, border_px=BORDER_PX, print_shape=world.print_shape)
    all_ids, all_uv = visible_corners(board, world.render_camera, T, border_px=-50.0, print_shape=world.print_shape)
    if not det.ok:
        return len(ids), 0, 0
    truth = dict(zip(all_ids.tolist(), all_uv, strict=True))
    found = board.inner_corner_id(det.ids[:, 0], det.ids[:, 1])
    wrong = sum(1 for k, px in zip(found.tolist(), det.pixels, strict=True)
                if k not in truth or np.hypot(*(px - truth[k])) > WRONG_ID_PX)
    return len(ids), len(found), wrong


def chessboard_whole(world, T, board_size_mm) -> bool:
    """The shipped chessboard-9x6, centred on the board, wholly in view (5 px inside)?"""
    chess = target_from_dict(load_yaml(ROOT / "boards" / "chessboard-9x6.yaml"), "chessboard-9x6.yaml")
    pts = chess.object_points()
    w, h = chess.size_mm
    pts = pts + [0.5 * (board_size_mm[0] - w), 0.5 * (board_size_mm[1] - h), 0.0]
    cam = world.render_camera
    pc = (np.linalg.inv(T) @ np.c_[pts, np.ones(len(pts))].T).T
    if np.any(pc[:, 2] <= 0):
        return False
    uv = cam.project(T, pts)
    W, H = cam.image_size
    return bool(np.all((uv[:, 0] >= BORDER_PX - 0.5) & (uv[:, 0] <= W - 0.5 - BORDER_PX)
                       & (uv[:, 1] >= BORDER_PX - 0.5) & (uv[:, 1] <= H - 0.5 - BORDER_PX)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", type=Path, required=True, help="a recorded armcal run of a simulated cell")
    ap.add_argument("--every", type=int, default=1, help="every N-th view (default 1: all)")
    ap.add_argument("--json", type=Path, help="also write the per-view rows here")
    args = ap.parse_args(argv)
    manifest = json.loads((args.session / "manifest.json").read_text())
    cell, source = manifest["cell"], manifest["cell_path"]
    coded, charuco = coded_board(), charuco_board()
    parsed = parse_cell(cell, source)      # the files it names, where the recorded run found them
    worlds = {name: SimulatedWorld.from_cell(parsed, layout=b) for name, b in
              (("coded", coded), ("charuco", charuco))}
    image = cell["simulation"].get("image", {})
    blur, noise = float(image.get("blur_px", 0.0)), float(image.get("noise_sigma", 0.0))
    vign, quality = float(image.get("vignetting", 0.0)), image.get("jpeg_quality")
    views = session_views(args.session)[::max(1, args.every)]
    print(f"session {args.session} ({manifest['cell'].get('name')}): {len(views)} views; "
          f"blur {blur} px, noise {noise}, vignetting {vign}, JPEG {quality}")
    print(f"{'view':<34} {'in view':>7} {'partial':>7} | {'coded':>6} {'wrong':>5} | {'charuco':>7} {'wrong':>5}"
          f" | chess-9x6 whole")
    rows = []
    t0 = time.perf_counter()
    for n, (label, q) in enumerate(views):
        rng = np.random.default_rng([20260101, n])
        row = {"view": label}
        for name, board in (("coded", coded), ("charuco", charuco)):
            world = worlds[name]
            T = world.sample(np.deg2rad(q)[None], scatter=False).T_board_cam[0]
            if name == "coded":
                img = render_view(board, world.render_camera, T, blur_px=blur, noise_sigma=noise, vignetting=vign,
                                  rng=rng, print_shape=world.print_shape)
            else:
                img = sensor_image(render_target_scene(board, world.render_camera, T, blur_px=blur, vignetting=vign,
                                                       print_shape=world.print_shape), noise_sigma=noise, rng=rng)
            if quality is not None:
                img = jpeg_round_trip(img, int(quality))
            K = world.render_camera.camera_matrix
            det = (detect_board(img, board, centre=(float(K[0, 2]), float(K[1, 2]))) if name == "coded"
                   else detect_grid(img, board))
            visible, found, wrong = score(board, det, world, T)
            row.update({"in_view": visible, f"{name}": found, f"{name}_wrong": wrong,
                        "partial": visible < board.n_inner_corners})
        row["chess_whole"] = chessboard_whole(worlds["coded"], T, charuco.size_mm)
        rows.append(row)
        print(f"{label:<34} {row['in_view']:>7} {'yes' if row['partial'] else 'no':>7} | {row['coded']:>6} "
              f"{row['coded_wrong']:>5} | {row['charuco']:>7} {row['charuco_wrong']:>5} | "
              f"{'yes' if row['chess_whole'] else 'no'}", flush=True)
    partial = [r for r in rows if r["partial"]]
    print(f"\n{len(rows)} views, {len(partial)} partial (some inner corner out of view), "
          f"{time.perf_counter() - t0:.0f} s")
    for name in ("coded", "charuco"):
        dec = [r for r in rows if r[name] > 0]
        dec_p = [r for r in partial if r[name] > 0]
        counts = np.array([r[name] for r in rows])
        frac = np.array([r[name] / r["in_view"] for r in rows if r["in_view"]])
        print(f"{name:>8}: decodes {len(dec)}/{len(rows)} views, {len(dec_p)}/{len(partial)} partial views; "
              f"corners per view median {np.median(counts):.0f} (min {counts.min()}, max {counts.max()}); "
              f"of those in view median {100 * np.median(frac):.1f} % (min {100 * frac.min():.1f} %); "
              f"wrong ids {sum(r[name + '_wrong'] for r in rows)}")
    whole = sum(r["chess_whole"] for r in rows)
    print(f"chessboard-9x6 (250 x 175 mm) centred on the board wholly in view: {whole}/{len(rows)} views")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
