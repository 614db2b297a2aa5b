"""``armcal solve``: the joint estimate from any recorded views (docs/solve.md).

    armcal solve --robot R.yaml --camera C.yaml --board LAYOUT.yaml --observations OBS.csv
                 --out DIR [--mount-guess tx,ty,tz,rx,ry,rz] [--board-measured-mm W,H]
                 [--board-measured-sigma-mm S] [--corner-noise-px S] [--compliance [J,...]]

OBS.csv: ``image`` (relative to the CSV's folder, or absolute), ``q1..q6`` (joint readings,
degrees); other columns are ignored, but flange-pose columns beside joint columns are an error.
With ``--poses`` the rows are flange poses instead and the arm is not identified
(tools/solve_poses.py). Without ``--camera`` the intrinsics start from a calibration on the
images themselves. DIR gets corrected.yaml, camera.yaml, solution.yaml,
report.md and the report's plots. Exit 2 for bad input (file, row and column named), 3 when
the fit fails or its residuals contradict the corner noise (the views at fault named);
nothing is written then.
"""

from __future__ import annotations

import argparse

from armcal.tools.common import command, run_command

JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]
DEFAULT_MEASURED_SIGMA_MM = 0.5
"""Sigma of a steel-rule measurement of the print over ~1 m when none is given."""


def _parser():
    p = command("solve")
    p.add_argument("--poses", action="store_true",
                   help="OBS.csv gives flange poses (image, x, y, z, rx, ry, rz or qw, qx, qy, qz) "
                        "instead of joint readings: hand-eye, intrinsics and print, no arm identified")
    p.add_argument("--setup", choices=("eye-in-hand", "eye-to-hand"), default="eye-in-hand",
                   help="camera on the flange and target fixed (default), or target on the flange "
                        "and camera fixed; with joint rows the arm is identified either way")
    p.add_argument("--pose-error-model", choices=("pixel", "full"), default="pixel",
                   help="with --poses: the robot pose errors' covariance: per view, alike in pixels "
                        "(default; predicts views best on real data), or one full 6 x 6 at the flange "
                        "(better-determined transforms when the errors are alike at the flange)")
    p.add_argument("--holdout-folds", type=int, default=10, metavar="K",
                   help="with --poses: folds of the held-out check (default 10; >= views is "
                        "leave-one-view-out)")
    p.add_argument("--robot", help="nominal robot YAML (path or shipped name); needed without --poses")
    p.add_argument("--camera", help="camera model YAML to start from (default: calibrated from the "
                                    "images themselves first)")
    p.add_argument("--board", required=True, help="target: layout.yaml or board spec YAML (with "
                                                  "--poses any target type)")
    p.add_argument("--observations", required=True, help="CSV: image, q1..q6 (deg); with --poses "
                                                         "image and the flange pose")
    p.add_argument("--out", required=True, help="output folder (created; its parent must exist)")
    p.add_argument("--mount-guess", metavar="TX,TY,TZ,RX,RY,RZ",
                   help="rough T_flange_cam (with --setup eye-to-hand: T_flange_board): translation "
                        "mm, rotation vector deg")
    p.add_argument("--board-measured-mm", metavar="W,H",
                   help="width and height of the squares area (outer corners) measured on the "
                        "print, mm (default: an unmeasured office print, 0.3 %% sigma)")
    p.add_argument("--board-measured-sigma-mm", type=float, metavar="S",
                   help=f"sigma of that measurement, mm (default {DEFAULT_MEASURED_SIGMA_MM})")
    p.add_argument("--corner-noise-px", type=float, default=None, metavar="S",
                   help="corner noise the residuals are judged against, px (default 0.1)")
    p.add_argument("--compliance", nargs="?", const="2,3", default=None, metavar="J,...",
                   type=_compliance_joints,
                   help="also estimate the gravity compliance of joints 2 and 3, or of the joints "
                        "given (2: the shoulder alone; docs/solve.md)")
    return p


def _compliance_joints(text: str) -> tuple[int, ...]:
    """``--compliance 2`` or ``2,3``: the joints whose gravity compliance is estimated."""
    try:
        joints = tuple(sorted({int(v) for v in text.split(",")}))
    except ValueError:
        joints = ()
    if not joints or not set(joints) <= {2, 3}:
        raise argparse.ArgumentTypeError(f"expected joints among 2 and 3 (such as 2 or 2,3), got {text!r}")
    return joints


MAX_MOUNT_MM = 2000.0
"""--mount-guess translation bound, mm (a camera two metres off the flange is a unit mistake)."""


def _numbers(text: str, n: int, option: str) -> list[float]:
    import math

    from armcal.cell_config.errors import InputDataError
    from armcal.cell_config.numbers import parse_number

    parsed = [parse_number(v.strip()) for v in text.split(",")]
    vals = [v for v in parsed if v is not None]
    if len(parsed) != n or len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputDataError(f"{option}: expected {n} comma-separated plain decimal numbers, got {text!r}")
    return vals


def image_paths(path: str, table) -> list[str]:
    """The ``image`` column as paths (relative ones to the CSV's folder); an empty cell is an
    InputDataError naming the row."""
    from pathlib import Path

    from armcal.cell_config.errors import InputDataError

    base = Path(path).expanduser().resolve().parent
    images = []
    for r, name in enumerate(table.column("image")):
        name = name.strip()
        if not name:
            raise InputDataError(f"{path}: row {r + 1} (line {r + 2}), column image: empty")
        images.append(str(base / name))
    return images


def read_observations(path: str, robot):
    """(image paths, q (N, 6) rad) from OBS.csv; InputDataError names file, row, column."""

    import numpy as np

    from armcal.cell_config.errors import InputDataError
    from armcal.tools.csvio import read_table

    table = read_table(path, ["image"] + JOINT_COLUMNS)
    pose_columns = [c for c in ("x", "y", "z", "rx", "ry", "rz", "qw", "qx", "qy", "qz") if c in table.header]
    if pose_columns:
        raise InputDataError(f"{path}: header: both joint columns (q1..q6) and flange-pose columns "
                             f"({', '.join(pose_columns)}) given; solve reads one kind: drop the pose "
                             f"columns, or drop the joint columns and give --poses")
    if not table.rows:
        raise InputDataError(f"{path}: no data rows")
    q = np.deg2rad(table.numbers(JOINT_COLUMNS))
    images = image_paths(path, table)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    for r in range(len(q)):
        bad = np.flatnonzero((q[r] < lo) | (q[r] > hi))
        if bad.size:
            j = int(bad[0])
            raise InputDataError(
                f"{path}: row {r + 1} (line {r + 2}), column q{j + 1}: {np.rad2deg(q[r, j]):g} deg "
                f"is outside the limits [{np.rad2deg(lo[j]):g}, {np.rad2deg(hi[j]):g}] of {robot.name}")
    return images, q, table


def detect_views(images, q, layout, camera, csv_path):
    """CornerData of every image whose board decodes, and the (row, reason) of the others."""
    import numpy as np

    from armcal.calibration.joint.model import CornerData
    from armcal.calibration.vision.detect import detect_board
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.measure import read_gray

    rows: list[int] = []
    views: list = []
    ij: list = []
    px: list = []
    skipped: list[tuple[int, str]] = []
    w, h = camera.image_size
    for r, path in enumerate(images):
        img, why = read_gray(path)
        if img is None:
            raise InputDataError(f"{csv_path}: row {r + 1} (line {r + 2}), column image: "
                                 f"{path}: {why}")
        if img.shape != (h, w):
            raise InputDataError(f"{csv_path}: row {r + 1} (line {r + 2}), column image: {path} "
                                 f"is {img.shape[1]}x{img.shape[0]}, the camera model is {w}x{h}")
        det = detect_board(img, layout, centre=tuple(camera.camera_matrix[:2, 2]))
        if not det.ok:
            skipped.append((r, det.reason))
            continue
        k = len(rows)
        rows.append(r)
        views.append(np.full(len(det.ids), k))
        ij.append(np.asarray(det.ids, int).reshape(-1, 2))
        px.append(np.asarray(det.pixels, float).reshape(-1, 2))
    if len(rows) < 3:
        raise InputDataError(f"{csv_path}: only {len(rows)} of {len(images)} images show a "
                             f"decodable board (need 3)"
                             + (f"; row {skipped[0][0] + 1}: {skipped[0][1]}" if skipped else ""))
    data = CornerData(q[rows], np.concatenate(views), np.concatenate(ij), np.concatenate(px))
    return data, rows, skipped


def camera_from_images(images, layout, csv_path):
    """A camera model calibrated from the images' own decoded corners (the routine's step 0
    does the same), for a solve given no --camera."""
    from armcal.calibration.vision.detect import detect_board
    from armcal.calibration.vision.intrinsics import calibrate_intrinsics
    from armcal.cell_config.errors import InputDataError, VisionError
    from armcal.tools.measure import read_gray

    dets, size = [], None
    for r, path in enumerate(images):
        img, why = read_gray(path)
        if img is None:
            raise InputDataError(f"{csv_path}: row {r + 1} (line {r + 2}), column image: {path}: {why}")
        size = size or (int(img.shape[1]), int(img.shape[0]))
        dets.append(detect_board(img, layout))
    if size is None:
        raise InputDataError(f"{csv_path}: no images")
    try:
        return calibrate_intrinsics(dets, layout, size).camera
    except VisionError as exc:
        raise InputDataError(f"{csv_path}: no camera model given and none can be calibrated from "
                             f"the images: {exc}") from None


def _run(args) -> int:
    import sys

    from armcal.cell_config import load_robot
    from armcal.cell_config.errors import IdentificationError, InputDataError
    from armcal.tools.common import check_integer, check_number
    from armcal.tools.measure import load_board, load_camera

    check_integer("--holdout-folds", args.holdout_folds, 2, 10000)
    if args.poses:
        from armcal.tools.solve_poses import run_poses

        return run_poses(args)
    if args.robot is None:
        raise InputDataError("--robot: needed to solve from joint readings (or give --poses with "
                             "flange-pose rows)")
    robot = load_robot(args.robot)
    camera = load_camera(args.camera) if args.camera else None
    layout = load_board(args.board)
    out = _output_folder(args.out)
    mount = _mount_guess(args.mount_guess)
    measured, sigma = _board_measurement(args, layout)
    noise = args.corner_noise_px
    check_number("--corner-noise-px", noise, 0.0, 100.0, lo_open=True, unit="px")

    from armcal.calibration.joint.solve import DEFAULT_CORNER_NOISE_PX, JointPriors, solve_joint

    images, q, _ = read_observations(args.observations, robot)
    if camera is None:
        print(f"no camera model given: calibrating one from the {len(images)} images ...")
        camera = camera_from_images(images, layout, args.observations)
    print(f"detecting the board in {len(images)} images ...")
    data, rows, skipped = detect_views(images, q, layout, camera, args.observations)
    for r, why in skipped:
        print(f"{args.observations}: row {r + 1}: skipped: {why}", file=sys.stderr)
    print(f"{data.n_views} views, {len(data.view)} corners; solving ...")
    priors = JointPriors.from_measurement(layout, measured, sigma)
    # The joint estimate works on the chain from MDH frame 0 to frame 6 (its mount is in frame
    # 6, its board in frame 0); the robot file's fixed ends go back on the corrected model.
    res = solve_joint(robot.chain_only(), camera, layout, data, mount_guess=mount, priors=priors,
                      compliance=args.compliance or False,
                      corner_noise_px=noise or DEFAULT_CORNER_NOISE_PX, setup=args.setup)
    if res.problems:
        raise IdentificationError(
            "the fit contradicts the corner noise (" + "; ".join(res.problems)
            + "); views are counted from 0 in the order of the usable rows: "
            + ", ".join(f"view {k} = row {r + 1}" for k, r in enumerate(rows)
                        if any(f"view {k} " in p for p in res.problems)))
    _write_outputs(args, out, res, robot, data, rows, skipped, measured, sigma)
    _print_summary(res, out, measured, sigma)
    return 0


def _output_folder(text: str):
    """The --out folder as a Path: its parent must exist, and it must not be a file."""
    from pathlib import Path

    from armcal.cell_config.errors import InputDataError

    out = Path(text).expanduser()
    if not out.resolve().parent.is_dir():
        raise InputDataError(f"{text}: folder {out.resolve().parent} does not exist")
    if out.exists() and not out.is_dir():
        raise InputDataError(f"{text}: exists and is not a folder")
    return out


def _mount_guess(text: str | None):
    """(4, 4) T_flange_cam from --mount-guess X,Y,Z,RX,RY,RZ (mm, rotation vector deg), or None."""
    if not text:
        return None
    from armcal.calibration.poses import transform_from_rotvec_deg
    from armcal.tools.common import check_number

    v = _numbers(text, 6, "--mount-guess")
    for value in v[:3]:
        check_number("--mount-guess translation", value, -MAX_MOUNT_MM, MAX_MOUNT_MM, unit="mm")
    for value in v[3:]:
        check_number("--mount-guess rotation", value, -360.0, 360.0, unit="deg")
    return transform_from_rotvec_deg(v[:3], v[3:])


def _board_measurement(args, layout) -> tuple[list[float] | None, float]:
    """(measured W, H of the squares area in mm or None, its sigma in mm) from
    --board-measured-mm and --board-measured-sigma-mm, checked against the layout."""
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import check_number

    measured = None
    if args.board_measured_mm:
        measured = _numbers(args.board_measured_mm, 2, "--board-measured-mm")
        if min(measured) <= 0:
            raise InputDataError(f"--board-measured-mm: expected positive sizes, got "
                                 f"{args.board_measured_mm!r}")
        w, h = layout.size_mm
        if abs(measured[0] / w - 1) > 0.05 or abs(measured[1] / h - 1) > 0.05:
            raise InputDataError(f"--board-measured-mm: {measured[0]:g} x {measured[1]:g} mm is "
                                 f"more than 5 % off the layout's {w:g} x {h:g} mm squares area "
                                 f"(measure the outer corners of the squares, not the sheet)")
    sigma = args.board_measured_sigma_mm
    check_number("--board-measured-sigma-mm", sigma, 0.0, 100.0, lo_open=True, unit="mm")
    if sigma is not None and measured is None:
        raise InputDataError("--board-measured-sigma-mm needs --board-measured-mm")
    return measured, sigma or DEFAULT_MEASURED_SIGMA_MM


def _write_outputs(args, out, res, robot, data, rows, skipped, measured, sigma_mm: float) -> None:
    """corrected.yaml, camera.yaml, solution.yaml (with the provenance) and report.md in ``out``."""
    from pathlib import Path

    from armcal.cell_config import plain, save_robot, save_yaml
    from armcal.tools.common import armcal_version, sha256_file
    from armcal.tools.solve_report import write_report

    out.mkdir(exist_ok=True)
    provenance = {"armcal_version": armcal_version(), "command": "solve",
                  "robot_file": str(args.robot), "camera_file": str(args.camera) if args.camera else None,
                  "board_file": str(args.board), "observations_file": str(args.observations),
                  "observations_sha256": sha256_file(args.observations),
                  "views": data.n_views, "rows_used": [r + 1 for r in rows],
                  "rows_skipped": [[r + 1, why] for r, why in skipped],
                  "board_measured_mm": measured,
                  "board_measured_sigma_mm": sigma_mm if measured else None}
    corrected = res.robot.with_params(res.robot.params, name=robot.name).with_fixed_ends(
        robot.T_base_frame0, robot.T_frame6_flange)
    corrected.description = (f"armcal solve (joint estimate from {data.n_views} views) of "
                             f"{robot.name}; flange as the nominal last link defines it")
    save_robot(corrected, out / "corrected.yaml")
    cam = res.camera.to_dict()
    source = Path(args.camera).name if args.camera else "a calibration from the images"
    cam["description"] = (f"refined by armcal solve from {source}: "
                          f"reprojection RMS {res.rms_px:.4f} px over {int(res.inliers.sum())} corners")
    save_yaml(cam, out / "camera.yaml")
    solution = {"armcal_solution": "solve", "provenance": provenance, **res.to_dict()}
    save_yaml(plain(solution), out / "solution.yaml")
    write_report(res, out, title=f"armcal solve: {robot.name}", rows=rows)


def _print_summary(res, out, measured, sigma_mm: float) -> None:
    """What the fit found and what limits it, then where the outputs are."""
    from armcal.tools.routine.summary import limit_text

    p = res.predicted
    print(f"reprojection RMS {res.rms_px:.4f} px (sigma {res.sigma_px:.4f} px, joint noise "
          f"{res.sigma_joint_deg:.5f} deg), {int((~res.inliers).sum())} outlier corners")
    print(f"board scale x {res.value('scale_x') * 100:+.4f} +- {res.sigma('scale_x') * 100:.4f} %, "
          f"y {res.value('scale_y') * 100:+.4f} +- {res.sigma('scale_y') * 100:.4f} %; bow "
          f"{res.value('bow_x_mm'):+.3f} / {res.value('bow_y_mm'):+.3f} mm, twist "
          f"{res.value('twist_mm'):+.3f} mm")
    print(f"predicted position error over the data's workspace: mean {p['mean_mm']:.4f} mm, "
          f"p95 {p['p95_mm']:.4f} mm ({res.scale_budget['share_of_mean_square_error'] * 100:.0f} % "
          f"of it the print's scale)")
    print("limited by " + limit_text(
        res.error_budget, scatter_deg=res.sigma_joint_deg, more_views="twice the views",
        print_advice=("measure the print and give --board-measured-mm W,H (docs/board.md)" if measured is None
                      else f"measure the print finer than --board-measured-sigma-mm "
                           f"{sigma_mm:g} (docs/board.md)")))
    print(f"-> {out}/corrected.yaml, camera.yaml, solution.yaml, report.md")


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
