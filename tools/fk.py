"""``armcal fk``: flange poses of joint configurations (CSV in, CSV out).

    armcal fk --robot ROBOT.yaml --joints JOINTS.csv --out POSES.csv

JOINTS.csv: header with q1..q6 (degrees); other columns pass through unchanged.
POSES.csv: the input columns, then x, y, z (mm, flange position in the base frame) and
rx, ry, rz (rotation vector of R_base_flange, radians). Format: docs/identification.md.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]


def _parser():
    p = command("fk", "forward kinematics of joint configurations (CSV in, CSV out)")
    p.add_argument("--robot", required=True, help="robot YAML (path or shipped name)")
    p.add_argument("--joints", required=True, help="CSV with columns q1..q6 in degrees")
    p.add_argument("--out", required=True, help="output CSV: input columns + x,y,z,rx,ry,rz")
    return p


def _run(args) -> int:
    import numpy as np
    from scipy.spatial.transform import Rotation

    from armcal.calibration.kinematics import fk
    from armcal.cell_config import load_robot
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import check_outputs, input_path
    from armcal.tools.csvio import fmt, read_table, write_table

    check_outputs({"--out": args.out}, {"--joints": args.joints, "--robot": input_path(args.robot)})
    robot = load_robot(args.robot)
    table = read_table(args.joints, JOINT_COLUMNS)
    clash = [c for c in ("x", "y", "z", "rx", "ry", "rz") if c in table.header]
    if clash:
        raise InputDataError(f"{args.joints}: header: column {clash[0]} would be overwritten "
                             f"(x, y, z, rx, ry, rz are outputs)")
    q = np.deg2rad(table.numbers(JOINT_COLUMNS))
    R, p = fk(robot.params, q) if len(q) else (np.zeros((0, 3, 3)), np.zeros((0, 3)))
    rv = Rotation.from_matrix(R).as_rotvec() if len(q) else np.zeros((0, 3))
    rows = [row + [fmt(v) for v in (*p[i], *rv[i])] for i, row in enumerate(table.rows)]
    write_table(args.out, table.header + ["x", "y", "z", "rx", "ry", "rz"], rows)
    print(f"armcal fk: {len(rows)} pose(s) of {robot.name} written to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
