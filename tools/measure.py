"""``armcal measure``: the camera's pose in the board frame, one CSV row per image.

    armcal measure --camera CAMERA.yaml --board LAYOUT_OR_SPEC --out POSES.csv
                   [--method all|window] IMAGE...

Columns (docs/vision.md): image, ok, x, y, z (camera centre in the board frame, mm), rx_rad,
ry_rad, rz_rad (rotation vector of R_board_cam, rad), corners (used in the PnP), rms_px (reprojection
RMS), reason (why not ok; empty when ok). An image without a decodable board, a blank or
unreadable file, or one of another size than the camera model is a row with ok = 0 and a
reason, never an error: the other images are still measured.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

COLUMNS = ["image", "ok", "x", "y", "z", "rx_rad", "ry_rad", "rz_rad", "corners", "rms_px", "reason"]


def _parser():
    p = command("measure")
    p.add_argument("--camera", required=True, help="camera model YAML (path or shipped name, "
                                                   "e.g. cameras/sim-1080p-120.yaml)")
    p.add_argument("--board", required=True, help="layout.yaml from `armcal board generate`, or a "
                                                  "board spec YAML (e.g. boards/default.yaml)")
    p.add_argument("--out", required=True, help="output CSV (written atomically)")
    p.add_argument("--method", choices=("all", "window"), default="all",
                   help="all: PnP on every decoded corner (default, as the routine); window: the "
                        "paper's m x n window nearest the image centre, picked after decoding from "
                        "every detected corner")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any format OpenCV reads)")
    return p


def load_board(name: str):
    """A BoardLayout from a layout.yaml or a board spec (path or shipped name)."""
    from armcal.calibration.vision.board import board_from_dict
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name)
    return board_from_dict(load_yaml(path), str(path))


def load_target(name: str):
    """A target of any type (calibration/vision/targets.py: coded, chessboard, charuco,
    circles) from a spec or a layout.yaml, a path or a shipped name (``boards/charuco-5x7.yaml``).
    The coded-only commands keep :func:`load_board`."""
    from armcal.calibration.vision.targets import target_from_dict
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name)
    return target_from_dict(load_yaml(path), str(path))


def load_camera(name: str):
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name)
    return CameraModel.from_dict(load_yaml(path), str(path))


def read_gray(path: str):
    """(image or None, reason): cv2.imread in grayscale; None when OpenCV cannot read it."""
    import os

    import cv2

    if not os.path.isfile(path):
        return None, "no such file"
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        return None, "unreadable image (OpenCV could not decode it)"
    return img, ""


def _run(args) -> int:
    import sys

    from armcal.calibration.vision.pose import measure_pose
    from armcal.tools.common import check_outputs, input_path
    from armcal.tools.csvio import fmt, write_table

    check_outputs({"--out": args.out}, {"--camera": input_path(args.camera),
                                        "--board": input_path(args.board), "IMAGE": args.images})
    camera = load_camera(args.camera)
    layout = load_board(args.board)
    rows = []
    n_ok = 0
    rms_all = []
    for path in args.images:
        img, why = read_gray(path)
        if img is None:
            rows.append([path, 0] + [""] * 8 + [why])
            print(f"{path}: not ok: {why}", file=sys.stderr)
            continue
        m = measure_pose(img, layout, camera, method=args.method)
        if m.ok:
            n_ok += 1
            rms_all.append(m.rms_px)
            x, y, z = m.camera_centre_mm
            rx, ry, rz = m.rotation_vector
            rows.append([path, 1, fmt(x), fmt(y), fmt(z), fmt(rx), fmt(ry), fmt(rz),
                         m.n_corners, fmt(m.rms_px), ""])
            print(f"{path}: x {x:9.3f}  y {y:9.3f}  z {z:9.3f} mm  {m.n_corners:4d} corners  "
                  f"rms {m.rms_px:.3f} px")
        else:
            rows.append([path, 0] + [""] * 8 + [m.reason])
            print(f"{path}: not ok: {m.reason}", file=sys.stderr)
    write_table(args.out, COLUMNS, rows)
    print(f"{n_ok} of {len(rows)} images measured ({args.method}) -> {args.out}")
    warning = model_misfit_warning(rms_all)
    if warning:
        print(warning, file=sys.stderr)
    return 0


def model_misfit_warning(rms_px) -> str:
    """A warning line when the camera model does not fit the images (median per-image RMS
    far above the corner noise), else ""."""
    import numpy as np

    from armcal.calibration.joint.solve import CONTRADICTION_FACTOR, DEFAULT_CORNER_NOISE_PX

    if not len(rms_px):
        return ""
    med = float(np.median(rms_px))
    limit = CONTRADICTION_FACTOR * DEFAULT_CORNER_NOISE_PX
    if med <= limit:
        return ""
    return (f"warning: the camera model does not fit these images: median reprojection RMS "
            f"{med:.3f} px, far above the corner noise (~{DEFAULT_CORNER_NOISE_PX:g} px; limit "
            f"{limit:.2g} px); the poses are biased. Refine the model (armcal camera, or "
            f"armcal solve, which estimates it with the arm)")


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
