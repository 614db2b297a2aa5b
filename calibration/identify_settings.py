"""What :func:`armcal.calibration.identification.identify` is asked to do: one frozen settings
object, validated when it is made, instead of a row of keyword arguments.

Synopsis::

    settings = IdentifySettings(frame_rotation="full", holdout=0.2, seed=1,
                                prior=PriorTolerances(length_mm=0.5))
    res = identify(robot, q_rad, m_mm, settings)
    res = identify(robot, q_rad, m_mm, dataclasses.replace(settings, regularisation="cv"))

Every field has the default ``identify`` used before it took settings; the module docstring of
:mod:`.identification` says what each choice does. Units are in the names: mm, deg.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armcal.cell_config.errors import InputDataError

from .prior_fit import prior_sigmas

METHODS = ("lm", "gn")
"""``lm``: regularised Levenberg-Marquardt; ``gn``: the paper's Gauss-Newton (pseudo-inverse)."""
REGULARISATIONS = ("prior", "tolerance", "cv", "none")
RESIDUALS = ("absolute", "displacement")
FRAME_ROTATIONS = ("auto", "none", "z", "full")


@dataclass(frozen=True)
class PriorTolerances:
    """Prior sigmas of the deviations from nominal, per kind of parameter (each > 0).

    Attributes:
        length_mm: link lengths d and a, mm.
        angle_deg: twists alpha and beta, deg.
        offset_deg: joint offsets theta (each joint's zero), deg.
        tool_mm: the tool point, mm (a tool is rarely known to better than millimetres).
        tool_deg: the tool axes, deg.
    """

    length_mm: float = 1.0
    angle_deg: float = 0.1
    offset_deg: float = 0.1
    tool_mm: float = 10.0
    tool_deg: float = 1.0

    def __post_init__(self) -> None:
        for name in ("length_mm", "angle_deg", "offset_deg", "tool_mm", "tool_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputDataError(f"prior sigmas must be positive numbers, got prior_{name} = {value}")

    def sigmas(self, names: list[str]) -> np.ndarray:
        """(P,) the prior sigma of each named parameter: mm for lengths and the tool point, rad
        for angles (``prior_fit.prior_sigmas``)."""
        return prior_sigmas(names, self.length_mm, np.deg2rad(self.angle_deg),
                            prior_offset_rad=np.deg2rad(self.offset_deg), prior_tool_mm=self.tool_mm,
                            prior_tool_rad=np.deg2rad(self.tool_deg))

    def to_report(self) -> dict:
        """The five sigmas under the report's names (``prior_length_mm`` ...)."""
        return {f"prior_{name}": float(getattr(self, name))
                for name in ("length_mm", "angle_deg", "offset_deg", "tool_mm", "tool_deg")}


@dataclass(frozen=True)
class IdentifySettings:
    """How to identify (the data, the centre row and a known frame are arguments of ``identify``).

    Attributes:
        method: one of :data:`METHODS`.
        residual: ``absolute`` (unknown frame origin) or ``displacement`` (the paper's
            differences from the centre point; positions only).
        frame_rotation: ``auto``, ``none``, ``z`` or ``full``: what of the measurement axes'
            rotation to estimate on top of the known one.
        holdout: fraction 0 <= F < 1 of the rows (never the centre) kept out of the fit for
            validation, drawn with ``seed``; ignored when ``identify`` is given the rows.
        seed: the held-out draw's seed.
        regularisation: ``lm`` only, one of :data:`REGULARISATIONS`.
        prior: the tolerances of ``prior`` and ``tolerance``.
        widen_prior: widen a kind's tolerance where the data contradict it (empirical Bayes).
        noise_mm: known position noise sigma per axis, mm; None: estimated from the residuals.
        rotation_noise_deg: known orientation noise sigma per axis, deg; None: estimated.
    """

    method: str = "lm"
    residual: str = "absolute"
    frame_rotation: str = "auto"
    holdout: float = 0.0
    seed: int = 0
    regularisation: str = "prior"
    prior: PriorTolerances = field(default_factory=PriorTolerances)
    widen_prior: bool = True
    noise_mm: float | None = None
    rotation_noise_deg: float | None = None

    def __post_init__(self) -> None:
        for name, choices in (("regularisation", REGULARISATIONS), ("method", METHODS),
                              ("residual", RESIDUALS), ("frame_rotation", FRAME_ROTATIONS)):
            if getattr(self, name) not in choices:
                raise InputDataError(f"{name} must be one of {', '.join(choices)}, got "
                                     f"{getattr(self, name)!r}")
        if not 0.0 <= self.holdout < 1.0:
            raise InputDataError(f"holdout fraction must be in [0, 1), got {self.holdout}")
        for name in ("noise_mm", "rotation_noise_deg"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InputDataError(f"{name} must be a positive number, got {value}")
