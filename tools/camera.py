"""``armcal camera calibrate``: camera intrinsics from views of the coded board;
``armcal camera check``: is the camera set up well enough for a run.

    armcal camera calibrate --board LAYOUT_OR_SPEC --out CAMERA.yaml
                            [--model k1k2|k1k2p1p2|k1k2p1p2k3|rational] IMAGE...
    armcal camera check --cell CELL.yaml [--watch] [--frames N] [--out DIR]

Writes a camera YAML (docs/vision.md: image_size, camera_matrix, dist_coeffs, provenance with
the reprojection RMS, per-parameter standard deviations and the images used) that every
``--camera`` option reads, and prints the estimate with its uncertainty. Partial views are
fine: every corner carries its board id.

``check`` captures frames through the cell's camera backend and reports sharpness, exposure,
the decoded board and the camera model's fit (docs/camera-check.md); exit status 0 when the
setup is ready for a run, 1 when it is not.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

# the keys of armcal.calibration.vision.intrinsics.MODELS (kept here so --help stays light)
MODEL_CHOICES = ("k1k2", "k1k2p1p2", "k1k2p1p2k3", "rational")
DEFAULT_MODEL = "k1k2p1p2k3"


def _parser():
    p = command("camera")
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
    k = sub.add_parser("check", help="is the camera set up well enough for a run",
                       description="Capture frames through the cell's camera and report sharpness "
                                   "(edge width), exposure, the decoded board and the camera model's "
                                   "fit; exit 0 when ready for a run, 1 when not (docs/camera-check.md).")
    k.add_argument("--cell", required=True, help="cell YAML (path or shipped name)")
    k.add_argument("--watch", action="store_true",
                   help="check frame after frame, one status line each, until Ctrl-C")
    k.add_argument("--frames", type=int, default=None,
                   help="frames to check (default 1; with --watch: until Ctrl-C)")
    k.add_argument("--out", default=None,
                   help="folder for camera-check.png (annotated last frame) and camera-check.yaml")
    return p


def _run(args) -> int:
    if args.action == "check":
        return _check(args)
    return _calibrate(args)


def _check(args) -> int:
    from pathlib import Path

    from armcal.cell_config.errors import InputDataError
    from armcal.drivers.cell import load_cell
    from armcal.tools.common import check_integer, check_output_dir
    from armcal.tools.measure import load_board
    from armcal.tools.routine.camera_check import open_check_camera, watch, write_outputs

    if args.frames is not None and args.frames < 1:
        raise InputDataError(f"--frames: expected at least 1, got {args.frames}")
    check_integer("--frames", args.frames, 1, 1_000_000)
    cell = load_cell(args.cell)
    if args.out:
        check_output_dir("--out", args.out, {"--cell": cell.source},
                         writes=("camera-check.png", "camera-check.yaml"))
    layout = cell.require_board()
    if not hasattr(layout, "bits"):    # the check measures a coded board: say so as its reader does
        layout = load_board(str(cell.board_file))
    model = cell.require_camera().model
    if model is None:
        print("no camera.model in the cell: the model fit is not checked (the run calibrates it)")
    from armcal.calibration.vision.setup_check import print_scale_prior
    from armcal.cell_config.routine import RoutineSettings

    # the print's measurement alone: a camera check needs none of the routine's motion settings
    routine = cell.routine or RoutineSettings()
    prior = print_scale_prior(layout, routine.board_measured_mm, routine.board_measured_sigma_mm)
    frames = args.frames if (args.frames is not None or args.watch) else 1
    with open_check_camera(cell) as cam:
        s = cam.settings_in_force
        print(f"{cam.name}: {s.width}x{s.height} {s.pixel_format}"
              + (f" {s.fps:g} fps" if s.fps else ""))
        check, extras, n = watch(cam, layout, model, frames=frames, scale_prior=prior,
                                 out=print if (args.watch or frames > 1) else (lambda line: None))
    if check is None:
        print("no frame checked")
        return 1
    _print_check(check)
    if args.out:
        paths = write_outputs(Path(args.out), extras["gray"], check, extras, layout)
        print(f"-> {paths['png']}, {paths['yaml']}")
    return 0 if check.ready else 1


def _print_check(c) -> None:
    def f(v, spec, unit=""):
        return "-" if v is None or v != v else format(v, spec) + unit

    rows = [("sharpness: edge width (10-90 %)", f"{f(c.edge_width_px, '.2f', ' px')} median, "
                                                 f"{f(c.edge_width_p90_px, '.2f', ' px')} 90th percentile, "
                                                 f"{c.edges_measured} profiles"),
            ("exposure: black / white level", f"{f(c.black_level, '.0f')} / {f(c.white_level, '.0f')}"),
            ("exposure: clipped pixels", f"{f(100 * c.clipped_fraction, '.2f', ' %')} of the board, "
                                         f"{f(100 * c.clipped_fraction_image, '.2f', ' %')} of the image"),
            ("corners detected / decoded", f"{c.corners_detected} / {c.corners_decoded}"),
            ("decoded board", f"{c.board_area_mm2 / 100:.0f} cm2, {100 * c.view_fraction:.0f} % of the view, "
                              f"{f(c.distance_mm, '.0f', ' mm')} away"),
            ("reprojection RMS / corner noise", f"{f(c.rms_px, '.3f', ' px')} / {f(c.corner_noise_px, '.3f', ' px')}"
                                                + {None: " (no model)", True: " (model fits)",
                                                   False: " (MODEL DOES NOT FIT)"}[c.model_fits]),
            *([("with the print's shape fitted", f"{f(c.rms_print_px, '.3f', ' px')}: {c.print_summary}")]
              if c.print_fit else [])]
    for name, value in rows:
        print(f"  {name:34s} {value}")
    for warning in c.warnings:
        print(f"WARNING: {warning}")
    print("READY for a run" if c.ready else "NOT READY:\n" + "\n".join(f"  - {p}" for p in c.problems))


def _calibrate(args) -> int:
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
    for name, value in zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), res.camera.dist_coeffs, strict=False):
        if name in sd:
            print(f"  {name} = {value:+.6f} +- {sd[name]:.6f}")
    print(f"-> {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
