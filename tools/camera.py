"""``armcal camera calibrate``: camera intrinsics from views of the coded board.

    armcal camera calibrate --board LAYOUT_OR_SPEC --out CAMERA.yaml
                            [--model k1k2|k1k2p1p2|k1k2p1p2k3|rational] IMAGE...

Writes a camera YAML (docs/vision.md: image_size, camera_matrix, dist_coeffs, provenance with
the reprojection RMS, per-parameter standard deviations and the images used) that every
``--camera`` option reads, and prints the estimate with its uncertainty. Partial views are
fine: every corner carries its board id.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

# the keys of armcal.calibration.vision.intrinsics.MODELS (kept here so --help stays light)
MODEL_CHOICES = ("k1k2", "k1k2p1p2", "k1k2p1p2k3", "rational")
DEFAULT_MODEL = "k1k2p1p2k3"


def _parser():
    p = command("camera", "camera intrinsics from views of the coded board")
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    c = sub.add_parser("calibrate", help="estimate intrinsics from board images",
                       description="Detect the coded board in every image and estimate the camera "
                                   "matrix and distortion (cv2.calibrateCameraExtended).")
    c.add_argument("--board", required=True, help="layout.yaml or board spec YAML")
    c.add_argument("--out", required=True, help="camera YAML to write")
    c.add_argument("--model", choices=MODEL_CHOICES, default=DEFAULT_MODEL,
                   help=f"distortion model (default {DEFAULT_MODEL}: OpenCV k1, k2, p1, p2, k3)")
    c.add_argument("--min-corners", type=int, default=20,
                   help="skip views with fewer decoded corners (default 20)")
    c.add_argument("images", nargs="+", metavar="IMAGE", help="image files of the board")
    return p


def _run(args) -> int:
    import sys

    from armcal.calibration.vision.detect import detect_board
    from armcal.calibration.vision.intrinsics import calibrate_intrinsics
    from armcal.cell_config import save_yaml
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import armcal_version, check_integer, check_outputs, input_path
    from armcal.tools.measure import load_board, read_gray

    check_integer("--min-corners", args.min_corners, 4, 1_000_000)
    check_outputs({"--out": args.out}, {"--board": input_path(args.board), "IMAGE": args.images})
    layout = load_board(args.board)
    size = None
    dets, names = [], []
    for path in args.images:
        img, why = read_gray(path)
        if img is None:
            print(f"{path}: skipped: {why}", file=sys.stderr)
            continue
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            print(f"{path}: skipped: {img.shape[1]}x{img.shape[0]}, the first image is "
                  f"{size[0]}x{size[1]}", file=sys.stderr)
            continue
        det = detect_board(img, layout)
        print(f"{path}: {len(det.ids) if det.ok else 0} corners" + ("" if det.ok else f" ({det.reason})"))
        dets.append(det)
        names.append(path)
    if size is None:
        raise InputDataError("no readable image among the arguments")
    res = calibrate_intrinsics(dets, layout, size, model=args.model, min_corners=args.min_corners)
    data = res.camera.to_dict()
    data["name"] = "calibrated"
    prov = res.provenance()
    prov["images"] = [names[i] for i in res.views_used]
    prov["armcal"] = armcal_version()
    data["provenance"] = prov
    save_yaml(data, args.out)
    K = res.camera.camera_matrix
    sd = res.std
    print(f"{len(res.views_used)} views, {res.n_corners} corners, reprojection RMS {res.rms_px:.4f} px")
    for name, value in (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
        print(f"  {name} = {value:10.4f} +- {sd.get(name, float('nan')):.4f} px")
    for name, value in zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), res.camera.dist_coeffs):
        if name in sd:
            print(f"  {name} = {value:+.6f} +- {sd[name]:.6f}")
    print(f"-> {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
