"""armcal's hardware edge: the abstract ``Camera`` and ``RobotController`` and their backends.

Backends are chosen by name (``backend:`` in the cell YAML) through :mod:`.registry`; the
simulated and replay backends are ordinary backends, not test doubles.
"""
