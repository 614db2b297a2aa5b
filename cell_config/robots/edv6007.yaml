# EDV6007 6-axis arm, nominal 5-parameter MDH geometry: Table 1 of the paper
# (Chen et al., Tongji University). Format: docs/robot-format.md.
# Lengths in mm, angles in degrees. T_{i-1}_{i} = RotZ(q+theta_offset) TransZ(d) TransX(a)
# RotX(alpha) RotY(beta); beta only where joints i and i+1 are nominally parallel (joint 2).
# The joint limits are plausible values for a 6 kg arm of this size, not a datasheet.
name: EDV6007
model: mdh
description: "Nominal geometry from Table 1 of the paper"
joints:
  - {a: 180.0, alpha: 90.0,  d: 383.0,  theta_offset: 180.0, limits: [-170.0, 170.0], max_speed: 180.0}
  - {a: 600.0, alpha: 180.0, d: 0.0,    theta_offset: 90.0, beta: 0.0, limits: [-90.0, 150.0], max_speed: 180.0}
  - {a: 0.0,   alpha: 90.0,  d: 0.0,    theta_offset: 0.0,   limits: [-150.0, 150.0], max_speed: 180.0}
  - {a: 0.0,   alpha: 90.0,  d: 680.0,  theta_offset: 180.0, limits: [-180.0, 180.0], max_speed: 360.0}
  - {a: 0.0,   alpha: -90.0, d: 0.0,    theta_offset: 90.0,  limits: [-125.0, 125.0], max_speed: 360.0}
  - {a: 0.0,   alpha: 0.0,   d: -137.0, theta_offset: 0.0,   limits: [-360.0, 360.0], max_speed: 360.0}
home: [0, 0, 0, 0, 0, 0]
