"""``armcal fk``: flange poses of joint configurations (CSV in, CSV out).

    armcal fk --robot ROBOT.yaml --joints JOINTS.csv --out POSES.csv

JOINTS.csv: header with q1..q6 (degrees); other columns pass through unchanged.
POSES.csv: the input columns, then x, y, z (mm, flange position in the base frame) and
rx_rad, ry_rad, rz_rad (rotation vector of R_base_flange, radians): always the flange. When the
robot has a tool, tool_x, tool_y, tool_z (mm, tool point in the base frame) and tool_rx_rad,
tool_ry_rad, tool_rz_rad (R_base_tool, radians; the flange's axes for a tool point) follow.
Every column name has one unit in every file armcal reads or writes: ``rx, ry, rz`` are
degrees (identify's and solve's pose columns), these are radians, so they carry the unit in
the name. Format: docs/identification.md.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]


def _parser():
    p = command("fk")
    p.add_argument("--robot", required=True, help="robot YAML (path or shipped name)")
    p.add_argument("--joints", required=True, help="CSV with columns q1..q6 in degrees")
    p.add_argument("--out", required=True, help="output CSV: input columns + x,y,z (mm), rx_rad,ry_rad,rz_rad")
    return p


def _run(args) -> int:
    import numpy as np

    from armcal.calibration.kinematics import fk_robot
    from armcal.calibration.poses import so3_log
    from armcal.cell_config import load_robot
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import check_outputs, input_path
    from armcal.tools.csvio import fmt, read_table, write_table

    check_outputs({"--out": args.out}, {"--joints": args.joints, "--robot": input_path(args.robot)})
    robot = load_robot(args.robot)
    table = read_table(args.joints, JOINT_COLUMNS)
    outputs = ["x", "y", "z", "rx_rad", "ry_rad", "rz_rad"]
    if robot.tool is not None:
        outputs += [f"tool_{c}" for c in outputs]
    clash = [c for c in outputs if c in table.header]
    if clash:
        raise InputDataError(f"{args.joints}: header: column {clash[0]} would be overwritten "
                             f"({', '.join(outputs)} are outputs)")
    q = np.deg2rad(table.numbers(JOINT_COLUMNS))
    poses = [fk_robot(robot, q) if len(q) else (np.zeros((0, 3, 3)), np.zeros((0, 3)))]
    if robot.tool is not None:
        from armcal.calibration import tool_kinematics as tk

        poses.append(tk.forward(robot, tk.nominal_vector(robot), q) if len(q) else poses[0])
    cols = []
    for R, p in poses:
        rv = so3_log(R) if len(q) else np.zeros((0, 3))
        cols.append(np.concatenate([p, rv], axis=1))
    values = np.concatenate(cols, axis=1)
    rows = [row + [fmt(v) for v in values[i]] for i, row in enumerate(table.rows)]
    write_table(args.out, table.header + outputs, rows)
    print(f"armcal fk: {len(rows)} pose(s) of {robot.name} written to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
