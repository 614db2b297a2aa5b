"""What a caliper, scale bar or steel rule reads on a simulated cell's TRUE print.

A simulated cell's ``routine.joint.scale_references`` hold numbers, as a real cell's do; this
module is how the shipped simulated cells got theirs (and tests/test_scale_references.py
checks that they still are)::

    world = SimulatedWorld.from_cell(cell)
    reading_mm = simulated_reading(world.print_shape, ref, seed, index)
    certificate_mm = simulated_certificate(world.scale_bar.mark_distance_mm, sigma_mm, seed, index)

The reading is the chord between the two points on the true print (``PrintShape``: scale,
bow, twist and waviness), plus a Gaussian error of the reference's stated sigma drawn from
``default_rng([seed, READING_STREAM, index])`` (a function of the seed and the reference's
place in the list, nothing else), rounded to ``RESOLUTION_MM`` as the cell file stores it.
"""

from __future__ import annotations

import numpy as np

READING_STREAM = 24
"""The seed's sub-stream of the readings (apart from the world's own draws)."""
RESOLUTION_MM = 0.001


def true_distance_mm(print_shape, ref) -> float:
    """The chord (mm) between ``ref.a_mm`` and ``ref.b_mm`` on the print as it really is."""
    P = print_shape.to_physical(np.array([ref.a_mm, ref.b_mm], float))
    return float(np.linalg.norm(P[1] - P[0]))


def simulated_reading(print_shape, ref, seed: int, index: int) -> float:
    """The reading (mm) of reference ``ref`` (its points and sigma_mm) with its error drawn
    from the simulation ``seed`` and the reference's ``index``."""
    rng = np.random.default_rng([int(seed), READING_STREAM, int(index)])
    value = true_distance_mm(print_shape, ref) + float(ref.sigma_mm) * float(rng.normal())
    return round(value / RESOLUTION_MM) * RESOLUTION_MM


def simulated_certificate(true_distance_mm: float, sigma_mm: float, seed: int, index: int) -> float:
    """What a loose scale bar's certificate states (mm) for marks ``true_distance_mm`` apart:
    the truth plus N(0, ``sigma_mm``) from the same stream as :func:`simulated_reading`."""
    rng = np.random.default_rng([int(seed), READING_STREAM, int(index)])
    value = float(true_distance_mm) + float(sigma_mm) * float(rng.normal())
    return round(value / RESOLUTION_MM) * RESOLUTION_MM
