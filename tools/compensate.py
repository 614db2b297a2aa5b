"""``armcal compensate``: reach Cartesian targets with the identified arm (the paper's last step).

    armcal compensate --robot CORRECTED.yaml --nominal ROBOT.yaml --targets TARGETS.csv --out OUT.csv

TARGETS.csv: x, y, z (mm) and rx_rad, ry_rad, rz_rad (rotation vector of R_base_flange, rad) of the wanted
flange pose in the base frame; optional q1..q6 (deg) seed the inverse kinematics (else the
robot's home); other columns pass through. OUT.csv: the input columns, then
- q1..q6 (deg): joint angles that put the flange at the target on the IDENTIFIED arm, for a
  controller that takes joint targets;
- x_cmd, y_cmd, z_cmd, rx_rad_cmd, ry_rad_cmd, rz_rad_cmd: the pose to command instead on a controller that
  still computes its IK with the NOMINAL model (its IK of this pose gives the same joints);
- ok (1/0) and reason. Exit 3 if any target is unreachable (the others are still written).
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

TARGET_COLUMNS = ["x", "y", "z", "rx_rad", "ry_rad", "rz_rad"]
JOINT_COLUMNS = [f"q{i}" for i in range(1, 7)]
OUTPUT_COLUMNS = JOINT_COLUMNS + [f"{c}_cmd" for c in TARGET_COLUMNS] + ["ok", "reason"]


def _parser():
    p = command("compensate")
    p.add_argument("--robot", required=True, help="the identified (corrected) robot YAML")
    p.add_argument("--nominal", required=True, help="the nominal robot YAML the controller uses")
    p.add_argument("--targets", required=True, help="CSV with x,y,z (mm), rx_rad,ry_rad,rz_rad")
    p.add_argument("--out", required=True, help="output CSV")
    return p


def _run(args) -> int:
    import numpy as np

    from armcal.calibration.ik import solve_ik
    from armcal.calibration.kinematics import fk_robot
    from armcal.calibration.poses import so3_exp, so3_log
    from armcal.cell_config import load_robot
    from armcal.cell_config.errors import InputDataError, KinematicsError
    from armcal.tools.common import check_outputs, input_path
    from armcal.tools.csvio import fmt, read_table, write_table

    check_outputs({"--out": args.out}, {"--targets": args.targets, "--robot": input_path(args.robot),
                                        "--nominal": input_path(args.nominal)})
    corrected = load_robot(args.robot)
    nominal = load_robot(args.nominal)
    if not np.allclose(corrected.limits, nominal.limits):
        raise InputDataError(f"{args.robot}: joint limits differ from {args.nominal}: "
                             f"expected the identified model of the same robot")
    for key, a, b in (("base", corrected.T_base_frame0, nominal.T_base_frame0),
                      ("flange", corrected.T_frame6_flange, nominal.T_frame6_flange)):
        if (a is None) != (b is None) or (a is not None and not np.allclose(a, b, rtol=0, atol=1e-9)):
            raise InputDataError(f"{args.robot}: {key}: differs from {args.nominal}'s: expected the "
                                 f"identified model of the same robot (identification keeps it)")
    table = read_table(args.targets, TARGET_COLUMNS)
    clash = [c for c in OUTPUT_COLUMNS if c in table.header and c not in JOINT_COLUMNS]
    if clash:
        raise InputDataError(f"{args.targets}: header: column {clash[0]} would be overwritten "
                             f"({', '.join(OUTPUT_COLUMNS[6:])} are outputs; q1..q6 are read as "
                             f"seeds and replaced by the solution)")
    carried = [c for c in table.header if c not in OUTPUT_COLUMNS]
    targets = table.numbers(TARGET_COLUMNS)
    seeds = (np.deg2rad(table.numbers(JOINT_COLUMNS)) if all(c in table.header for c in JOINT_COLUMNS)
             else np.tile(corrected.home, (len(targets), 1)))
    T = np.tile(np.eye(4), (len(targets), 1, 1))
    T[:, :3, :3] = so3_exp(targets[:, 3:])
    T[:, :3, 3] = targets[:, :3]
    rows, failed = [], 0
    for i, row in enumerate(table.rows):
        keep = [row[table.header.index(c)] for c in carried]
        try:
            q = solve_ik(corrected, T[i], seeds[i])
        except KinematicsError as exc:
            failed += 1
            rows.append(keep + [""] * 12 + ["0", str(exc)])
            continue
        R_cmd, p_cmd = fk_robot(nominal, q[None])
        rv = so3_log(R_cmd[0])
        rows.append(keep + [fmt(v) for v in np.rad2deg(q)] + [fmt(v) for v in (*p_cmd[0], *rv)] + ["1", ""])
    write_table(args.out, carried + OUTPUT_COLUMNS, rows)
    print(f"armcal compensate: {len(rows) - failed} of {len(rows)} target(s) reached on "
          f"{corrected.name}; written to {args.out}")
    if failed:
        raise KinematicsError(f"{args.targets}: {failed} target(s) unreachable within the joint "
                              f"limits (ok=0 rows in {args.out})")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
