"""Scale references: measured distances between two points of the print, as rows of the joint estimate.

No image sees the print's overall scale (docs/solve.md), so a length measured on the print by
hand is what fixes it. Each reference is two points of the layout (x, y mm, the nominal board
frame of calibration/vision/board.py), the distance a caliper, a scale bar or a steel rule
read between them on the mounted print, and the reading's sigma::

    ref = ScaleReference("caliper", "caliper A-B", (460, 260), (660, 260), 200.013, 0.02)
    r, J = reference_rows([ref], geometry, half_w, half_h)    # (K,), (K, 5)

The residual of one reference is ``(|P(b) - P(a)| - distance_mm) / sigma_mm`` with ``P`` the
point ON THE BENT PRINT, the print model of :class:`~.model.JointModel` (geometry =
scale_x, scale_y, bow_x_mm, bow_y_mm, twist_mm)::

    P(x, y) = (x (1 + scale_x), y (1 + scale_y), bow_x (1 - u^2) + bow_y (1 - w^2) + twist u w)

with u = (x - half_w) / half_w, w = (y - half_h) / half_h. It is the straight (chord)
distance, which is what a caliper's jaws and a scale bar's marks span; a steel rule laid on
the sheet follows its arc, longer by under 1e-5 mm over 1 m at the bows a print has
(8 h^2 / 3 L), so the chord serves for it too. Several references are several rows: each is
one more measurement with its own sigma, and they combine as independent measurements do.

A loose scale bar's two marks are not on the print (``on_print=False``): their points are
(x, y, z) in layout units, where the images placed them (calibration/joint/scale_bar.py). Poses
from the print's corners scale the whole scene with the print's mean scale (the images fix the
two scales' ratio, not each alone), so the bar's length does too, in every direction::

    d = |P(b) - P(a)| (1 + (scale_x + scale_y) / 2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("caliper", "scale_bar", "steel_rule")
"""The instruments a reference may come from (they differ only in the sigma a user states)."""


@dataclass(frozen=True)
class ScaleReference:
    """One measured distance on the print.

    kind: one of :data:`KINDS`. label: how reports and messages name it. a_mm, b_mm: (x, y)
    layout points, mm (board frame, z = 0 on the layout); with ``on_print`` False, (x, y, z)
    points off the print in layout units (a loose scale bar's marks). distance_mm: the
    reading, mm. sigma_mm: the reading's 1-sigma, mm.
    """

    kind: str
    label: str
    a_mm: tuple[float, ...]
    b_mm: tuple[float, ...]
    distance_mm: float
    sigma_mm: float
    on_print: bool = True

    @property
    def nominal_mm(self) -> float:
        """The distance in layout units (the print at exact scale, flat), mm."""
        return float(np.linalg.norm(np.subtract(self.b_mm, self.a_mm)))

    def to_dict(self) -> dict:
        return {"kind": self.kind, "label": self.label, "a_mm": [float(v) for v in self.a_mm],
                "b_mm": [float(v) for v in self.b_mm], "distance_mm": float(self.distance_mm),
                "sigma_mm": float(self.sigma_mm), "nominal_mm": self.nominal_mm,
                # only off the print: the results of sessions recorded before replay unchanged
                **({} if self.on_print else {"on_print": False})}


def _basis(xy: np.ndarray, half_w: float, half_h: float) -> np.ndarray:
    """(K, 3) shape basis (1 - u^2, 1 - w^2, u w) at layout points xy (K, 2) mm."""
    u = (xy[:, 0] - half_w) / half_w
    w = (xy[:, 1] - half_h) / half_h
    return np.stack([1 - u**2, 1 - w**2, u * w], axis=1)


def print_points(xy, geometry, half_w: float, half_h: float) -> np.ndarray:
    """(K, 3) board-frame points (mm) on the print of layout points ``xy`` (K, 2) mm, for the
    joint model's ``geometry`` (5,) = scale_x, scale_y, bow_x_mm, bow_y_mm, twist_mm."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    g = np.asarray(geometry, float)
    B = _basis(xy, half_w, half_h)
    return np.stack([xy[:, 0] * (1 + g[0]), xy[:, 1] * (1 + g[1]), B @ g[2:5]], axis=1)


def reference_rows(refs, geometry, half_w: float, half_h: float) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residuals (K,) and their Jacobian (K, 5) with respect to ``geometry``.

    refs: K :class:`ScaleReference`. geometry: (5,) scale_x, scale_y (relative), bow_x_mm,
    bow_y_mm, twist_mm. half_w, half_h: half the squares area (mm), the shape basis' centre.
    Row k: ``(d_k - distance_mm) / sigma_mm`` with d_k the chord on the print (mm).
    """
    refs = list(refs)
    if not refs:
        return np.zeros(0), np.zeros((0, 5))
    if not all(r.on_print for r in refs):
        r = np.zeros(len(refs))
        J = np.zeros((len(refs), 5))
        for k, ref in enumerate(refs):
            rows = reference_rows if ref.on_print else _off_print_rows
            r[k:k + 1], J[k:k + 1] = rows([ref], geometry, half_w, half_h)
        return r, J
    g = np.asarray(geometry, float)
    a = np.array([r.a_mm for r in refs], float)
    b = np.array([r.b_mm for r in refs], float)
    sigma = np.array([r.sigma_mm for r in refs], float)
    measured = np.array([r.distance_mm for r in refs], float)
    delta = print_points(b, g, half_w, half_h) - print_points(a, g, half_w, half_h)   # (K, 3)
    d = np.linalg.norm(delta, axis=1)
    unit = delta / d[:, None]
    dB = _basis(b, half_w, half_h) - _basis(a, half_w, half_h)                          # (K, 3)
    J = np.empty((len(refs), 5))
    J[:, 0] = unit[:, 0] * (b[:, 0] - a[:, 0])
    J[:, 1] = unit[:, 1] * (b[:, 1] - a[:, 1])
    J[:, 2:5] = unit[:, 2:3] * dB
    return (d - measured) / sigma, J / sigma[:, None]


def _off_print_rows(refs, geometry, half_w: float, half_h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reference_rows` of references whose points are off the print (3-D, layout units)."""
    g = np.asarray(geometry, float)
    layout_mm = np.array([np.linalg.norm(np.subtract(r.b_mm, r.a_mm)) for r in refs], float)   # (K,)
    d = layout_mm * (1 + (g[0] + g[1]) / 2)
    sigma = np.array([r.sigma_mm for r in refs], float)
    measured = np.array([r.distance_mm for r in refs], float)
    J = np.zeros((len(refs), 5))
    J[:, 0] = J[:, 1] = layout_mm / 2
    return (d - measured) / sigma, J / sigma[:, None]
