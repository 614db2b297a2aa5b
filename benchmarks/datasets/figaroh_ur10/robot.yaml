# Nominal UR10e geometry of FIGAROH's UR10 example URDF, as standard DH (armcal's MDH
# link transform with beta = 0). Converted by benchmarks/datasets/convert_figaroh_ur10.py.
# Source: https://github.com/thanhndv212/figaroh-examples examples/ur10/data/calibration.csv (commit c0b5c7f0), Apache-2.0.
# The tool point is the measured marker; its place on the flange is unknown (identified).
name: UR10e (FIGAROH example)
model: mdh
description: "UR10e nominal from FIGAROH's examples/ur10/data/robot.urdf"
joints:
  - {a: 0.0,     alpha: 90.0,  d: 180.7,  theta_offset: 0.0, limits: [-360.0, 360.0]}
  - {a: -612.7,  alpha: 0.0,   d: 0.0,    theta_offset: 0.0, beta: 0.0, limits: [-360.0, 360.0]}
  - {a: -571.55, alpha: 0.0,   d: 0.0,    theta_offset: 0.0, beta: 0.0, limits: [-180.0, 180.0]}
  - {a: 0.0,     alpha: 90.0,  d: 174.15, theta_offset: 0.0, limits: [-360.0, 360.0]}
  - {a: 0.0,     alpha: -90.0, d: 119.85, theta_offset: 0.0, limits: [-360.0, 360.0]}
  - {a: 0.0,     alpha: 0.0,   d: 116.55, theta_offset: 0.0, limits: [-360.0, 360.0]}
tool:
  position_mm: [0.0, 0.0, 0.0]
