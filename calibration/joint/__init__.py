"""Joint estimation from pixels: one robust least-squares problem over every decoded corner.

- :mod:`.model`: the measurement model (arm, mount, board pose, board shape and scale,
  camera) and its analytic Jacobians, factored per view.
- :mod:`.solve`: the estimate (gauge, priors, initialisation, robust fit, outliers,
  posterior covariance, predicted position error).

See docs/solve.md.
"""
