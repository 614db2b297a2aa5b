"""``armcal identify``: kinematic (and tool) parameters from measured tool points.

    armcal identify --robot ROBOT.yaml --measurements MEAS.csv --out-robot CORRECTED.yaml
                    [--report REPORT.yaml] [--solver lm|gn] [--frame-rotation auto|none|z|full]
                    [--residual absolute|displacement]
                    [--frame-z-deg DEG | --frame-rvec RX RY RZ]
                    [--holdout F] [--seed N] [--cv K|loo]
                    [--regularisation prior|tolerance|cv|none] [--no-widen-prior]
                    [--prior-length-mm S] [--prior-angle-deg S] [--prior-offset-deg S]
                    [--prior-tool-mm S] [--prior-tool-deg S]
                    [--noise-mm S] [--rotation-noise-deg S] [--log-level LEVEL]

MEAS.csv: q1..q6 (degrees), x, y, z (mm, measured tool point; origin arbitrary), optional
rx, ry, rz (measured tool orientation R_meas_tool as a rotation vector in DEGREES), optional
``role`` with exactly one ``centre`` row (default: the first row). Formats and exit codes:
docs/identification.md.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]
POINT_COLUMNS = ["x", "y", "z"]
ROTATION_COLUMNS = ["rx", "ry", "rz"]


def _parser():
    p = command("identify")
    p.add_argument("--robot", required=True, help="nominal robot YAML (path or shipped name)")
    p.add_argument("--measurements", required=True,
                   help="CSV: q1..q6 (deg), x,y,z (mm), [rx,ry,rz (deg)], [role]")
    p.add_argument("--out-robot", required=True, help="write the identified robot YAML here")
    p.add_argument("--report", help="write the full report (YAML) here")
    p.add_argument("--solver", choices=("lm", "gn"), default="lm",
                   help="lm: regularised Levenberg-Marquardt (default); gn: the paper's "
                        "Gauss-Newton with pseudo-inverse, for comparison")
    p.add_argument("--frame-rotation", choices=("auto", "none", "z", "full"), default="auto",
                   help="estimate the measurement axes' rotation: auto (default: parallel to "
                        "the base unless a free rotation fits far better, then said), none "
                        "(axes as given), z (about Z), full (3-D)")
    p.add_argument("--residual", choices=("absolute", "displacement"), default="absolute",
                   help="absolute: unknown frame origin (default); displacement: differences "
                        "from the centre point (the paper)")
    p.add_argument("--frame-z-deg", type=float, default=0.0, metavar="DEG",
                   help="known rotation of the measurement axes about base Z (R_meas_base = "
                        "RotZ(DEG)); default 0")
    p.add_argument("--frame-rvec", type=float, nargs=3, metavar=("RX", "RY", "RZ"),
                   help="known 3-D rotation of the measurement axes: R_meas_base as a rotation "
                        "vector in radians (as rx_rad,ry_rad,rz_rad of armcal fk); excludes --frame-z-deg")
    p.add_argument("--holdout", type=float, default=0.0, metavar="F",
                   help="fraction of points (never the centre) kept out of the fit for "
                        "validation, 0 <= F < 1; default 0")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the held-out draw and of the --cv folds (default 0)")
    p.add_argument("--cv", metavar="K|loo",
                   help="also report K-fold (or leave-one-out: loo) cross-validated held-out "
                        "errors, each fold a full identification")
    p.add_argument("--regularisation", choices=("prior", "tolerance", "cv", "none"),
                   default="prior",
                   help="lm only. prior (default): MAP, prior isotropic in the workspace metric "
                        "sized by the tolerances; tolerance: independent prior per parameter; "
                        "cv: ridge chosen by leave-one-point-out CV; none: plain LM")
    p.add_argument("--no-widen-prior", action="store_true",
                   help="keep the stated tolerances even where the data contradict them "
                        "(default: widened per kind by empirical Bayes, and reported)")
    p.add_argument("--prior-length-mm", type=float, default=1.0, metavar="S",
                   help="tolerance of the link lengths (d, a), mm; default 1")
    p.add_argument("--prior-angle-deg", type=float, default=0.1, metavar="S",
                   help="tolerance of the twists (alpha, beta), deg; default 0.1")
    p.add_argument("--prior-offset-deg", type=float, default=0.1, metavar="S",
                   help="tolerance of the joint offsets (theta), deg; default 0.1")
    p.add_argument("--prior-tool-mm", type=float, default=10.0, metavar="S",
                   help="tolerance of the tool point, mm; default 10")
    p.add_argument("--prior-tool-deg", type=float, default=1.0, metavar="S",
                   help="tolerance of the tool axes, deg; default 1")
    p.add_argument("--noise-mm", type=float, default=None, metavar="S",
                   help="known measurement noise sigma per axis, mm (default: estimated from "
                        "the residuals)")
    p.add_argument("--rotation-noise-deg", type=float, default=None, metavar="S",
                   help="known orientation noise sigma per axis, deg (rx,ry,rz columns; "
                        "default: estimated)")
    p.add_argument("--no-regularise", action="store_true",
                   help="same as --regularisation none")
    return p


def read_measurements(path: str, with_rotations: bool = False):
    """(q rad (N, 6), m mm (N, 3), centre row index) from a MEAS.csv; InputDataError on errors.

    ``with_rotations``: also return R_meas_tool (N, 3, 3) from rx, ry, rz (rotation vector,
    deg), or None when the file has none of those columns.
    """
    import numpy as np

    from armcal.calibration.poses import rotation_from_rotvec_deg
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
    if not with_rotations:
        return q, m, centre
    present = [c for c in ROTATION_COLUMNS if c in table.header]
    if not present:
        return q, m, centre, None
    if len(present) < 3:
        missing = [c for c in ROTATION_COLUMNS if c not in table.header][0]
        raise InputDataError(f"{path}: header: missing column {missing} (orientation needs "
                             f"rx, ry, rz)")

    R = rotation_from_rotvec_deg(table.numbers(ROTATION_COLUMNS))
    return q, m, centre, R


def _run(args) -> int:
    import numpy as np

    from armcal.calibration.identification import identify
    from armcal.cell_config import load_robot, resolve, save_robot, save_yaml
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import armcal_version, check_outputs, input_path

    _check_numbers(args)
    check_outputs({"--out-robot": args.out_robot, "--report": args.report},
                  {"--robot": input_path(args.robot), "--measurements": args.measurements})
    folds = _folds(args.cv)
    robot_path = resolve(args.robot)
    robot = load_robot(robot_path)
    q, m, centre, R_meas_tool = read_measurements(args.measurements, with_rotations=True)
    bad = np.flatnonzero(~robot.within_limits(q))
    if bad.size:
        raise InputDataError(f"{args.measurements}: row {bad[0] + 1} (line {bad[0] + 2}): joint "
                             f"readings outside the limits of {robot.name}")
    R_known = _known_rotation(args)
    settings = _settings(args)
    try:
        res = identify(robot, q, m, settings, centre=centre, R_meas_base=R_known,
                       R_meas_tool=R_meas_tool)
        cv = None
        if folds is not None:
            from armcal.calibration.cross_validation import cross_validate

            cv = cross_validate(robot, q, m, folds, seed=args.seed, centre=centre,
                                R_meas_tool=R_meas_tool, settings=settings, R_meas_base=R_known)
    except InputDataError as exc:
        raise InputDataError(f"{args.measurements}: {exc}") from None

    identified = res.robot
    identified.name = robot.name
    identified.description = (f"identified by armcal {armcal_version()} from "
                              f"{args.measurements} ({args.solver})")
    save_robot(identified, args.out_robot)
    if args.report:
        report = {"armcal_report": "identify", **_report_head(args, robot_path, settings, q, centre, R_meas_tool),
                  **res.to_report()}
        if cv is not None:
            report["cross_validation"] = cv
        save_yaml(report, args.report)
    print(format_summary(res, cv))
    return 0


def _check_numbers(args) -> None:
    """Every number flag in its documented range (docs/inputs.md); InputDataError names the flag."""
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import check_number, check_seed

    if not 0.0 <= args.holdout < 1.0:
        raise InputDataError(f"--holdout: expected a fraction 0 <= F < 1, got {args.holdout}")
    for flag, value, hi, unit in (("--prior-length-mm", args.prior_length_mm, 1000.0, "mm"),
                                  ("--prior-angle-deg", args.prior_angle_deg, 90.0, "deg"),
                                  ("--prior-offset-deg", args.prior_offset_deg, 90.0, "deg"),
                                  ("--prior-tool-mm", args.prior_tool_mm, 1000.0, "mm"),
                                  ("--prior-tool-deg", args.prior_tool_deg, 90.0, "deg"),
                                  ("--noise-mm", args.noise_mm, 1000.0, "mm"),
                                  ("--rotation-noise-deg", args.rotation_noise_deg, 90.0, "deg")):
        check_number(flag, value, 0.0, hi, lo_open=True, unit=unit)
    check_number("--frame-z-deg", args.frame_z_deg, -360.0, 360.0, unit="deg")
    for value in args.frame_rvec or ():
        check_number("--frame-rvec", value, -10.0, 10.0, unit="rad")
    check_seed("--seed", args.seed)


def _settings(args):
    """The IdentifySettings the flags ask for (``--no-regularise``: ``--regularisation none``)."""
    from armcal.calibration.identify_settings import IdentifySettings, PriorTolerances

    prior = PriorTolerances(length_mm=args.prior_length_mm, angle_deg=args.prior_angle_deg,
                            offset_deg=args.prior_offset_deg, tool_mm=args.prior_tool_mm,
                            tool_deg=args.prior_tool_deg)
    return IdentifySettings(method=args.solver, residual=args.residual,
                            frame_rotation=args.frame_rotation, holdout=args.holdout, seed=args.seed,
                            regularisation="none" if args.no_regularise else args.regularisation,
                            prior=prior, widen_prior=not args.no_widen_prior, noise_mm=args.noise_mm,
                            rotation_noise_deg=args.rotation_noise_deg)


def _report_head(args, robot_path, settings, q, centre: int, R_meas_tool) -> dict:
    """The report's ``provenance`` and ``input`` sections (docs/identification.md, "Report")."""
    import datetime

    from armcal.tools.common import armcal_version, sha256_file

    return {
        "provenance": {
            "armcal_version": armcal_version(),
            "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "robot_file": str(robot_path), "robot_sha256": sha256_file(robot_path),
            "measurements_file": str(args.measurements),
            "measurements_sha256": sha256_file(args.measurements),
            "output_robot": str(args.out_robot),
        },
        "input": {"points": int(len(q)), "centre_row": int(centre + 1),
                  "orientations": R_meas_tool is not None,
                  "holdout_fraction": float(settings.holdout), "seed": int(settings.seed),
                  "cv": args.cv,
                  "frame_z_deg": float(args.frame_z_deg),
                  "frame_rvec": None if args.frame_rvec is None else [float(v) for v in args.frame_rvec],
                  "frame_rotation": settings.frame_rotation,
                  "regularisation": settings.regularisation,
                  "widen_prior": settings.widen_prior,
                  **settings.prior.to_report(),
                  "noise_mm": None if settings.noise_mm is None else float(settings.noise_mm),
                  "rotation_noise_deg": None if settings.rotation_noise_deg is None else
                  float(settings.rotation_noise_deg)},
    }


def _folds(text):
    """--cv value: None, 'loo' or an int >= 2 (InputDataError otherwise)."""
    from armcal.cell_config.errors import InputDataError

    if text is None:
        return None
    if text.strip().lower() == "loo":
        return "loo"
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 2:
        raise InputDataError(f"--cv: expected 'loo' or a number of folds >= 2, got {text!r}")
    return k


def _known_rotation(args):
    """R_meas_base given by --frame-z-deg or --frame-rvec (identity by default)."""
    import numpy as np

    from armcal.calibration.poses import rotation_about, so3_exp
    from armcal.cell_config.errors import InputDataError

    if args.frame_rvec is not None:
        if args.frame_z_deg != 0.0:
            raise InputDataError("give either --frame-z-deg or --frame-rvec")
        if not np.all(np.isfinite(args.frame_rvec)):
            raise InputDataError("--frame-rvec: expected three finite numbers")
        return so3_exp(args.frame_rvec)
    return rotation_about((0.0, 0.0, 1.0), np.deg2rad(args.frame_z_deg))


def format_summary(res, cv: dict | None = None) -> str:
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
    if cv is not None:
        for label in ("before", "after"):
            st = cv[label]
            lines.append(f"  {label:<6} cv {str(cv['folds']):<5}    {st['max']:8.4f} "
                         f"{st['mean']:8.4f} {st['std']:8.4f} {st['n']:4d}")
    s = res.solver
    lines.append(f"solver: {s['method']} ({s['residual']}, frame rotation {s['frame_rotation']}), "
                 f"{s['function_evaluations']} evaluations, {s['time_s']:.3f} s")
    widened = res.regularisation.get("widened") or {}
    if widened:
        lines.append("prior widened (the data contradict the stated tolerances): " + ", ".join(
            f"{k} x{v:.3g}" for k, v in widened.items()))
    lines += [f"WARNING: {w}" for w in res.warnings]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
