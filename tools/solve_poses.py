"""``armcal solve --poses``: hand-eye, intrinsics and print from images and flange poses
(docs/solve.md, "From flange poses").

    armcal solve --poses --board TARGET.yaml --observations OBS.csv --out DIR
                 [--camera C.yaml] [--setup eye-in-hand|eye-to-hand] [--holdout-folds K]

OBS.csv: ``image`` (relative to the CSV's folder, or absolute) and the flange pose
T_base_flange of the view: ``x, y, z`` (mm) and either ``rx, ry, rz`` (rotation vector, deg)
or ``qw, qx, qy, qz`` (unit quaternion). DIR gets solution.yaml (the two transforms by frame
name, with standard errors), camera.yaml, views.csv and report.md. Exit 2 for bad input,
including rows that look like metres, inverted poses, Euler angles or a shifted pairing; 3
when the fit fails.
"""

from __future__ import annotations

POSE_COLUMNS = ["x", "y", "z"]
ROTVEC_COLUMNS = ["rx", "ry", "rz"]
QUAT_COLUMNS = ["qw", "qx", "qy", "qz"]
JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]
QUAT_NORM_TOL = 1e-3
OUTPUTS = ("solution.yaml", "camera.yaml", "views.csv", "report.md")


def read_pose_observations(path: str):
    """(image paths, xyz (N, 3) mm, rotation (N, 3) rotation-vector deg or None, T (N, 4, 4)),
    InputDataError naming file, row and column for every bad cell."""

    import numpy as np
    from scipy.spatial.transform import Rotation

    from armcal.calibration.joint.pose_checks import flange_poses
    from armcal.calibration.poses import transform
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.csvio import read_table
    from armcal.tools.solve import image_paths

    table = read_table(path, ["image"] + POSE_COLUMNS)
    header = table.header
    if any(c in header for c in JOINT_COLUMNS):
        raise InputDataError(f"{path}: header: both joint columns (q1..q6) and flange-pose columns "
                             f"(x, y, z, ...) given; --poses reads x, y, z and rx, ry, rz or "
                             f"qw, qx, qy, qz (drop the joint columns, or solve without --poses)")
    has_r = all(c in header for c in ROTVEC_COLUMNS)
    has_q = all(c in header for c in QUAT_COLUMNS)
    if has_r == has_q:
        raise InputDataError(f"{path}: header: expected the rotation as rx, ry, rz (rotation vector, "
                             f"deg) or as qw, qx, qy, qz (unit quaternion), "
                             + ("got both" if has_r else "got neither"))
    if not table.rows:
        raise InputDataError(f"{path}: no data rows")
    xyz = table.numbers(POSE_COLUMNS)
    if has_r:
        r = table.numbers(ROTVEC_COLUMNS)
        T = flange_poses(xyz, r)
    else:
        q = table.numbers(QUAT_COLUMNS)
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1) > QUAT_NORM_TOL)
        if bad.size:
            k = int(bad[0])
            raise InputDataError(f"{path}: row {k + 1} (line {k + 2}), columns qw..qz: not a rotation "
                                 f"(quaternion norm {norms[k]:.6f}, expected 1 within {QUAT_NORM_TOL:g})")
        R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
        T = transform(R, xyz)
        r = None
    return image_paths(path, table), xyz, r, T


def detect_target_views(images, T_base_flange, target, csv_path, image_size=None):
    """PoseViews of every image whose target is detected, the rows used, the (row, reason) of
    the others, and the image size (w, h)."""
    import numpy as np

    from armcal.calibration.joint.pose_model import PoseViews
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.measure import read_gray

    rows: list[int] = []
    skipped: list[tuple[int, str]] = []
    view, pts, px, ids = [], [], [], []
    for r, path in enumerate(images):
        img, why = read_gray(path)
        where = f"{csv_path}: row {r + 1} (line {r + 2}), column image: {path}"
        if img is None:
            raise InputDataError(f"{where}: {why}")
        size = (img.shape[1], img.shape[0])
        if image_size is None:
            image_size = size
        elif size != tuple(image_size):
            raise InputDataError(f"{where} is {size[0]}x{size[1]}, expected {image_size[0]}x{image_size[1]} "
                                 f"(the first image or the camera model)")
        det = target.detect(img)
        if not det.ok or len(det.ids) < 4:
            skipped.append((r, det.reason or f"{len(det.ids)} points detected (need 4)"))
            continue
        k = len(rows)
        rows.append(r)
        view.append(np.full(len(det.ids), k))
        ids.append(np.asarray(det.ids, int))
        pts.append(target.object_points(det.ids))
        px.append(np.asarray(det.pixels, float))
    if len(rows) < 3:
        raise InputDataError(f"{csv_path}: the target ({target.kind}) is detected in only {len(rows)} "
                             f"of {len(images)} images (need 3)"
                             + (f"; row {skipped[0][0] + 1}: {skipped[0][1]}" if skipped else ""))
    data = PoseViews(T_base_flange[rows], np.concatenate(view), np.concatenate(pts),
                     np.concatenate(px), np.concatenate(ids))
    return data, rows, skipped, image_size


def _transform_line(name: str, T, se) -> str:
    from armcal.calibration.poses import rotvec_deg_from_rotation

    t, st = T[:3, 3], se["translation_mm"]
    r, sr = rotvec_deg_from_rotation(T[:3, :3]), se["rotation_deg"]
    return (f"{name}: t = ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) +- ({st[0]:.2f}, {st[1]:.2f}, {st[2]:.2f}) mm, "
            f"rotation vector ({r[0]:.3f}, {r[1]:.3f}, {r[2]:.3f}) +- ({sr[0]:.3f}, {sr[1]:.3f}, {sr[2]:.3f}) deg")


def run_poses(args) -> int:
    import sys
    from pathlib import Path

    from armcal.calibration.joint.pose_checks import diagnose_poses
    from armcal.calibration.joint.pose_holdout import held_out
    from armcal.calibration.joint.pose_solve import intrinsics_from_views, solve_poses
    from armcal.cell_config import plain, save_yaml
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import armcal_version, check_output_dir, sha256_file
    from armcal.tools.measure import load_camera, load_target

    target = load_target(args.board)
    camera = load_camera(args.camera) if args.camera else None
    out = check_output_dir("--out", args.out, {"--board": args.board, "--observations": args.observations,
                                               "--camera": args.camera}, writes=OUTPUTS)
    images, xyz, r, T = read_pose_observations(args.observations)
    print(f"detecting the {target.kind} target in {len(images)} images ...")
    data, rows, skipped, size = detect_target_views(images, T, target, args.observations,
                                                    camera.image_size if camera else None)
    for row, why in skipped:
        print(f"{args.observations}: row {row + 1}: skipped: {why}", file=sys.stderr)
    start_camera = camera or intrinsics_from_views(data, size)[0]
    if r is not None:
        finding = diagnose_poses(data, xyz[rows], r[rows], start_camera, args.setup)
        if finding is not None:
            raise InputDataError(f"{args.observations}: {finding.message}")
    print(f"{data.n_views} views, {len(data.view)} points; solving ({args.setup}) ...")
    res = solve_poses(data, args.setup, size, camera=camera, effects=args.pose_error_model)
    ho = held_out(data, args.setup, size, folds=args.holdout_folds, camera=camera,
                  effects=args.pose_error_model)

    out.mkdir(parents=True, exist_ok=True)
    provenance = {"armcal_version": armcal_version(), "command": "solve --poses",
                  "setup": args.setup, "pose_error_model": args.pose_error_model,
                  "board_file": str(args.board),
                  "camera_file": str(args.camera) if args.camera else None,
                  "observations_file": str(args.observations),
                  "observations_sha256": sha256_file(args.observations),
                  "rows_used": [rows[v] + 1 for v in res.view_rows],
                  "rows_skipped": [[row + 1, why] for row, why in skipped],
                  "rows_left_out": [[rows[v] + 1, why] for v, why in res.dropped_views]}
    held = {"folds": ho.folds, "rms_px": ho.rms_px, "predicted_rms_px": ho.predicted_rms_px,
            "failed_folds_views": [[rows[v] + 1, why] for v, why in ho.failed]}
    save_yaml(plain({"armcal_solution": "solve --poses", "provenance": provenance, **res.to_dict(),
                     "held_out": held}), out / "solution.yaml")
    cam = res.camera.to_dict()
    cam["description"] = (f"armcal solve --poses from {data.n_views} views: corner RMS "
                          f"{res.rms_px:.4f} px, held-out through the poses {ho.rms_px:.3f} px")
    save_yaml(cam, out / "camera.yaml")
    write_views_and_report(res, ho, out, rows, images, summary_lines(res, ho, rows))

    for line in summary_lines(res, ho, rows):
        print(line)
    print(f"-> {Path(out)}/solution.yaml, camera.yaml, views.csv, report.md")
    return 0


def summary_lines(res, ho, rows) -> list[str]:
    """The short summary solve prints: the transforms, the noise, the held-out error, and what
    limits it."""
    lines = [_transform_line(name, T, res.std_errors[name]) for name, T in res.transforms.items()]
    lines.append(f"noise: corners {res.sigma_px:.3f} px; the robot's reported poses "
                 f"{res.sigma_t_mm:.3f} mm and {res.sigma_r_deg:.4f} deg per axis")
    lines.append(f"held-out views ({ho.folds} folds), predicted from their flange poses alone: "
                 f"{ho.rms_px:.3f} px RMS (the fit predicted {ho.predicted_rms_px:.3f} px; "
                 f"corners fit at {res.rms_px:.3f} px with each view's pose error free)")
    if ho.rms_px > 3 * res.rms_px:
        lines.append("what limits it: the robot's pose error, not the camera: the corners fit "
                     f"{ho.rms_px / res.rms_px:.0f}x better than the poses predict them; a more "
                     f"accurate arm (or armcal's kinematic calibration with joint readings) gains most")
    for v, why in res.dropped_views:
        lines.append(f"left out: row {rows[v] + 1}: {why}")
    return lines


def write_views_and_report(res, ho, out, rows, images, summary: list[str]) -> None:
    """views.csv (one row per usable view: its fit, its pose error, its held-out error) and a
    short report.md."""
    import numpy as np

    from armcal.cell_config import write_file_atomic
    from armcal.tools.csvio import fmt, write_table

    m = res.model
    E = m.view_effects(res.x)
    r = m.residuals(res.x)
    b = m.data.bounds()
    table = []
    for k, v in enumerate(res.view_rows):
        rv = r[b[k]:b[k + 1]][res.inliers[b[k]:b[k + 1]]]
        rms = float(np.sqrt(np.mean(np.sum(rv**2, axis=1))))
        table.append([rows[v] + 1, images[rows[v]], b[k + 1] - b[k], fmt(rms),
                      fmt(float(np.linalg.norm(E[k, :3]))), fmt(float(np.rad2deg(np.linalg.norm(E[k, 3:])))),
                      fmt(ho.per_view_rms_px[v]), fmt(ho.per_view_predicted_px[v]), ""])
    for v, why in res.dropped_views:
        table.append([rows[v] + 1, images[rows[v]], "", "", "", "", fmt(ho.per_view_rms_px[v]),
                      fmt(ho.per_view_predicted_px[v]), why])
    table.sort(key=lambda row: row[0])
    write_table(out / "views.csv", ["row", "image", "points", "rms_px", "pose_error_mm",
                                    "pose_error_deg", "held_out_rms_px", "held_out_predicted_px",
                                    "left_out"], table)
    text = ["# armcal solve --poses", "", f"Setup: {res.setup}, {len(res.view_rows)} views fitted.", ""]
    text += [f"- {line}" for line in summary]
    text += ["", "The print: " + ", ".join(f"{k} {v:+.5f} +- {res.geometry_std[k]:.5f}"
                                          for k, v in res.geometry.items()),
             "", f"Start: OpenCV's {res.start.method} closed form, median {res.start.median_px:.3f} px "
                 f"through the poses; free-pose corner RMS {res.start.pnp_rms_px:.3f} px.",
             "", "Per view: views.csv. Format and method: docs/solve.md, \"From flange poses\".", ""]
    write_file_atomic(out / "report.md", "\n".join(text).encode("utf-8"))
