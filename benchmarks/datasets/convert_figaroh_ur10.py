"""Convert FIGAROH's real UR10 calibration measurements into armcal's files.

    python benchmarks/datasets/convert_figaroh_ur10.py CALIBRATION_CSV [--out DIR]

Source (recorded in DIR/README.md and in every file this writes):

- Repository https://github.com/thanhndv212/figaroh-examples, file
  ``examples/ur10/data/calibration.csv`` (commit c0b5c7f0; first published in
  https://github.com/thanhndv212/figaroh-plus, commit f9c88e92, 2023-02-13,
  "[examples/ur10] Add experiment data").
- Licence: Apache License 2.0 (figaroh-plus ``LICENSE``: Copyright 2021-2025 Thanh Nguyen,
  2022-2023 CNRS, Toward SAS; figaroh-examples states the same terms). Apache-2.0 allows
  redistribution with the licence and attribution, which DIR/README.md carries.

What the data are: 23 static configurations of a real UR10 (FIGAROH's example config:
``calib_level: full_params``, marker on ``wrist_3_link`` with all 6 DOF measured), each row
the six joint readings (rad) and the measured marker pose: x1, y1, z1 (m) and phix1, phiy1,
phiz1 (roll, pitch, yaw, rad, as FIGAROH's ``pin.rpy``: R = Rz(yaw) Ry(pitch) Rx(roll)) in
the measuring system's frame.

What this writes:

- ``measurements.csv``: ``point, q1..q6`` (deg), ``x, y, z`` (mm), ``rx, ry, rz`` (the
  measured orientation as a rotation vector, deg): armcal identify's format.
- ``robot.yaml``: the nominal UR10e geometry of FIGAROH's example URDF
  (``examples/ur10/data/robot.urdf``: d1 180.7, a2 -612.7, a3 -571.55, d4 174.15,
  d5 119.85, d6 116.55 mm) as standard DH, which is armcal's link transform (checked against
  that URDF with Pinocchio: positions and orientations of ``wrist_3_link`` agree to 1e-9
  after the base rotation the URDF adds). The marker's place on the flange is not given by the
  source, so the file carries a tool point at the flange (0, 0, 0) for identify to estimate.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

SOURCE = ("https://github.com/thanhndv212/figaroh-examples examples/ur10/data/calibration.csv "
          "(commit c0b5c7f0), Apache-2.0")
JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint"]
ROBOT_YAML = f"""# Nominal UR10e geometry of FIGAROH's UR10 example URDF, as standard DH (armcal's MDH
# link transform with beta = 0). Converted by benchmarks/datasets/convert_figaroh_ur10.py.
# Source: {SOURCE}.
# The tool point is the measured marker; its place on the flange is unknown (identified).
name: UR10e (FIGAROH example)
model: mdh
description: "UR10e nominal from FIGAROH's examples/ur10/data/robot.urdf"
joints:
  - {{a: 0.0,     alpha: 90.0,  d: 180.7,  theta_offset: 0.0, limits: [-360.0, 360.0]}}
  - {{a: -612.7,  alpha: 0.0,   d: 0.0,    theta_offset: 0.0, beta: 0.0, limits: [-360.0, 360.0]}}
  - {{a: -571.55, alpha: 0.0,   d: 0.0,    theta_offset: 0.0, beta: 0.0, limits: [-180.0, 180.0]}}
  - {{a: 0.0,     alpha: 90.0,  d: 174.15, theta_offset: 0.0, limits: [-360.0, 360.0]}}
  - {{a: 0.0,     alpha: -90.0, d: 119.85, theta_offset: 0.0, limits: [-360.0, 360.0]}}
  - {{a: 0.0,     alpha: 0.0,   d: 116.55, theta_offset: 0.0, limits: [-360.0, 360.0]}}
tool:
  position_mm: [0.0, 0.0, 0.0]
"""


def convert(source_csv: Path, out: Path) -> int:
    with open(source_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{source_csv}: no rows")
    out.mkdir(parents=True, exist_ok=True)
    header = ["point"] + [f"q{i}" for i in range(1, 7)] + ["x", "y", "z", "rx", "ry", "rz"]
    lines = []
    for k, row in enumerate(rows):
        q = np.rad2deg([float(row[j]) for j in JOINTS])
        p = 1000.0 * np.array([float(row[c]) for c in ("x1", "y1", "z1")])
        rpy = [float(row[c]) for c in ("phix1", "phiy1", "phiz1")]
        rv = np.rad2deg(Rotation.from_euler("xyz", rpy).as_rotvec())   # extrinsic xyz = Rz Ry Rx
        lines.append([str(k)] + [repr(float(v)) for v in (*q, *p, *rv)])
    with open(out / "measurements.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(lines)
    (out / "robot.yaml").write_text(ROBOT_YAML)
    return len(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="FIGAROH's examples/ur10/data/calibration.csv")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "figaroh_ur10")
    args = parser.parse_args()
    n = convert(args.source, args.out)
    print(f"{n} configurations written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
