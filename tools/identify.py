"""``armcal identify``: kinematic parameters from measured end points.

    armcal identify --robot ROBOT.yaml --measurements MEAS.csv --out-robot CORRECTED.yaml
                    [--report REPORT.yaml] [--method lm|gn] [--frame-rotation none|z|full]
                    [--residual absolute|displacement]
                    [--known-rotation-z-deg DEG | --known-rotation-rvec RX RY RZ]
                    [--holdout F] [--seed N] [--regularisation prior|tolerance|cv|none]
                    [--prior-length-mm S] [--prior-angle-deg S] [--noise-mm S]

MEAS.csv: q1..q6 (degrees), x, y, z (mm, measured end point; axes parallel to the base
unless told otherwise; origin arbitrary), optional ``role`` with exactly one ``centre`` row
(default: the first row). Formats and exit codes: docs/identification.md.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]
POINT_COLUMNS = ["x", "y", "z"]


def _parser():
    p = command("identify", "identify kinematic parameters from measured end points")
    p.add_argument("--robot", required=True, help="nominal robot YAML (path or shipped name)")
    p.add_argument("--measurements", required=True, help="CSV: q1..q6 (deg), x,y,z (mm), [role]")
    p.add_argument("--out-robot", required=True, help="write the identified robot YAML here")
    p.add_argument("--report", help="write the full report (YAML) here")
    p.add_argument("--method", choices=("lm", "gn"), default="lm",
                   help="lm: regularised Levenberg-Marquardt (default); gn: the paper's "
                        "Gauss-Newton with pseudo-inverse, for comparison")
    p.add_argument("--frame-rotation", choices=("none", "z", "full"), default="none",
                   help="estimate the measurement axes' rotation: none (axes as given), z "
                        "(about Z), full (3-D); default none")
    p.add_argument("--residual", choices=("absolute", "displacement"), default="absolute",
                   help="absolute: unknown frame origin (default); displacement: differences "
                        "from the centre point (the paper)")
    p.add_argument("--known-rotation-z-deg", type=float, default=0.0, metavar="DEG",
                   help="known rotation of the measurement axes about base Z (R_meas_base = "
                        "RotZ(DEG)); default 0")
    p.add_argument("--known-rotation-rvec", type=float, nargs=3, metavar=("RX", "RY", "RZ"),
                   help="known 3-D rotation of the measurement axes: R_meas_base as a rotation "
                        "vector in radians (as rx,ry,rz of armcal fk); excludes "
                        "--known-rotation-z-deg")
    p.add_argument("--holdout", type=float, default=0.0, metavar="F",
                   help="fraction of points (never the centre) kept out of the fit for "
                        "validation, 0 <= F < 1; default 0")
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out draw (default 0)")
    p.add_argument("--regularisation", choices=("prior", "tolerance", "cv", "none"),
                   default="prior",
                   help="lm only. prior (default): MAP, prior isotropic in the workspace metric "
                        "sized by the tolerances; tolerance: independent prior per parameter; "
                        "cv: ridge chosen by leave-one-point-out CV; none: plain LM")
    p.add_argument("--prior-length-mm", type=float, default=1.0, metavar="S",
                   help="size of the length errors (d, a) you expect on this arm, mm; default 1")
    p.add_argument("--prior-angle-deg", type=float, default=0.1, metavar="S",
                   help="size of the angle errors (theta, alpha, beta) you expect, deg; "
                        "default 0.1")
    p.add_argument("--noise-mm", type=float, default=None, metavar="S",
                   help="known measurement noise sigma per axis, mm (default: estimated from "
                        "the residuals)")
    p.add_argument("--no-regularise", action="store_true",
                   help="same as --regularisation none")
    return p


def read_measurements(path: str):
    """(q rad (N, 6), m mm (N, 3), centre row index) from a MEAS.csv; InputDataError on errors."""
    import numpy as np

    from armcal.cell_config.errors import InputDataError
    from armcal.tools.csvio import read_table

    table = read_table(path, JOINT_COLUMNS + POINT_COLUMNS)
    if not table.rows:
        raise InputDataError(f"{path}: no data rows")
    q = np.deg2rad(table.numbers(JOINT_COLUMNS))
    m = table.numbers(POINT_COLUMNS)
    centre = 0
    if "role" in table.header:
        roles = [v.strip().lower() for v in table.column("role")]
        rows = [i for i, v in enumerate(roles) if v in ("centre", "center")]
        if len(rows) != 1:
            where = f"rows {', '.join(str(i + 1) for i in rows)}" if rows else "no row"
            raise InputDataError(f"{path}: column role: expected exactly one 'centre' row, "
                                 f"found {where}")
        centre = rows[0]
    return q, m, centre


def _run(args) -> int:
    import datetime

    import numpy as np

    from armcal.cell_config.errors import InputDataError
    from armcal.calibration.identification import identify
    from armcal.cell_config import load_robot, resolve, save_robot, save_yaml
    from armcal.tools.common import (armcal_version, check_number, check_outputs, check_seed,
                                     input_path, sha256_file)

    if not 0.0 <= args.holdout < 1.0:
        raise InputDataError(f"--holdout: expected a fraction 0 <= F < 1, got {args.holdout}")
    # ranges: docs/inputs.md
    check_number("--prior-length-mm", args.prior_length_mm, 0.0, 1000.0, lo_open=True, unit="mm")
    check_number("--prior-angle-deg", args.prior_angle_deg, 0.0, 90.0, lo_open=True, unit="deg")
    check_number("--noise-mm", args.noise_mm, 0.0, 1000.0, lo_open=True, unit="mm")
    check_number("--known-rotation-z-deg", args.known_rotation_z_deg, -360.0, 360.0, unit="deg")
    for value in args.known_rotation_rvec or ():
        check_number("--known-rotation-rvec", value, -10.0, 10.0, unit="rad")
    check_seed("--seed", args.seed)
    check_outputs({"--out-robot": args.out_robot, "--report": args.report},
                  {"--robot": input_path(args.robot), "--measurements": args.measurements})
    robot_path = resolve(args.robot)
    robot = load_robot(robot_path)
    q, m, centre = read_measurements(args.measurements)
    bad = np.flatnonzero(~robot.within_limits(q))
    if bad.size:
        raise InputDataError(f"{args.measurements}: row {bad[0] + 1} (line {bad[0] + 2}): joint "
                             f"readings outside the limits of {robot.name}")
    if args.known_rotation_rvec is not None:
        from scipy.spatial.transform import Rotation

        if args.known_rotation_z_deg != 0.0:
            raise InputDataError("give either --known-rotation-z-deg or --known-rotation-rvec")
        if not np.all(np.isfinite(args.known_rotation_rvec)):
            raise InputDataError("--known-rotation-rvec: expected three finite numbers")
        R_known = Rotation.from_rotvec(args.known_rotation_rvec).as_matrix()
    else:
        a = np.deg2rad(args.known_rotation_z_deg)
        R_known = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0],
                            [0.0, 0.0, 1.0]])
    try:
        res = identify(robot, q, m, centre=centre, method=args.method, residual=args.residual,
                       frame_rotation=args.frame_rotation, R_meas_base=R_known,
                       holdout=args.holdout, seed=args.seed,
                       regularisation="none" if args.no_regularise else args.regularisation,
                       prior_length_mm=args.prior_length_mm,
                       prior_angle_deg=args.prior_angle_deg, noise_mm=args.noise_mm)
    except InputDataError as exc:
        raise InputDataError(f"{args.measurements}: {exc}") from None

    identified = res.robot
    identified.name = robot.name
    identified.description = (f"identified by armcal {armcal_version()} from "
                              f"{args.measurements} ({args.method})")
    save_robot(identified, args.out_robot)
    if args.report:
        report = {
            "armcal_report": "identify",
            "provenance": {
                "armcal_version": armcal_version(),
                "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"),
                "robot_file": str(robot_path), "robot_sha256": sha256_file(robot_path),
                "measurements_file": str(args.measurements),
                "measurements_sha256": sha256_file(args.measurements),
                "output_robot": str(args.out_robot),
            },
            "input": {"points": int(len(q)), "centre_row": int(centre + 1),
                      "holdout_fraction": float(args.holdout), "seed": int(args.seed),
                      "known_rotation_z_deg": float(args.known_rotation_z_deg),
                      "known_rotation_rvec": None if args.known_rotation_rvec is None else
                      [float(v) for v in args.known_rotation_rvec],
                      "regularise": not args.no_regularise,
                      "regularisation": "none" if args.no_regularise else args.regularisation,
                      "prior_length_mm": float(args.prior_length_mm),
                      "prior_angle_deg": float(args.prior_angle_deg),
                      "noise_mm": None if args.noise_mm is None else float(args.noise_mm)},
            **res.to_report(),
        }
        save_yaml(report, args.report)
    print(format_summary(res))
    return 0


def format_summary(res) -> str:
    """The short table printed by the command."""
    lines = [f"{'param':<8} {'nominal':>11} {'identified':>12} {'delta':>10} {'std err':>9}  unit"]
    for row in res.parameter_table():
        se = "held" if row["status"] == "held_at_nominal" else (
            f"{row['std_error']:.2g}" if row["std_error"] is not None else "-")
        lines.append(f"{row['name']:<8} {row['nominal']:>11.4f} {row['identified']:>12.5f} "
                     f"{row['delta']:>+10.5f} {se:>9}  {row['unit']}")
    ana = res.identifiability
    lines.append(f"identifiability: rank {ana.rank} of {len(ana.names)}, condition number "
                 f"{ana.condition_number:.3g}; held at nominal: {', '.join(ana.held) or 'none'}")
    lines.append(f"position error (mm)    {'max':>8} {'mean':>8} {'std':>8}   n")
    for label in ("before", "after"):
        for part in ("fit", "holdout"):
            st = res.stats[label][part]
            if st is not None:
                lines.append(f"  {label:<6} {part:<8}     {st['max']:8.4f} {st['mean']:8.4f} "
                             f"{st['std']:8.4f} {st['n']:4d}")
    s = res.solver
    lines.append(f"solver: {s['method']} ({s['residual']}, frame rotation {s['frame_rotation']}), "
                 f"{s['function_evaluations']} evaluations, {s['time_s']:.3f} s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
