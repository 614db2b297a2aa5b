"""``routine.joint.scale_references``: the syntax of the distances measured on the print.

Each item is one measurement (docs/board.md, "Scale references"); :func:`parse_references`
reads them when the cell is read (no board needed). Placing them on the cell's board and
checking them against it is the routine's: ``armcal.tools.routine.scale_references``.
"""

from __future__ import annotations

from dataclasses import dataclass

from armcal.calibration.joint.references import KINDS
from armcal.calibration.vision.marks import MarkGeometry

from .fields import Fields

MAX_REFERENCES = 100
MARK_BOUNDS_MM = {"marker_mm": (2.0, 200.0), "cross_mm": (1.0, 100.0), "offset_mm": (-500.0, 500.0)}
"""The range of each of a mark's sizes (:class:`MarkGeometry`'s fields), wherever one is read."""


@dataclass(frozen=True)
class ReferenceSpec:
    """One parsed item, before it is placed on a board. ends: two ends, each a cross name
    (str) or an inner corner (i, j); or None with ``along`` set ("x" or "y"), or with
    ``marks`` set: a loose scale bar's two coded marks (ArUco ids), found in the images, and
    ``mark`` how they are printed."""

    index: int
    kind: str
    ends: tuple | None
    along: str | None
    distance_mm: float
    sigma_mm: float
    marks: tuple[int, int] | None = None
    mark: MarkGeometry = MarkGeometry()


def _end(f: Fields, item, k: int):
    if isinstance(item, str):
        return item
    if (isinstance(item, list) and len(item) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in item)):
        return (int(item[0]), int(item[1]))
    raise f.error("between", f"item {k}: expected a caliper cross (A, B or C) or an inner "
                             f"corner [i, j] of two integers, got {item!r}")


def parse_references(jt: Fields) -> tuple[ReferenceSpec, ...]:
    """The items of ``scale_references`` under the ``routine.joint`` fields ``jt``."""
    if not jt.has("scale_references"):
        return ()
    items = jt.items("scale_references")
    if len(items) > MAX_REFERENCES:
        raise jt.error("scale_references", f"expected at most {MAX_REFERENCES} references, got {len(items)}")
    out = []
    for k in range(len(items)):
        f = jt.sub("scale_references", k)
        f.unknown_keys({"kind", "between", "along", "marks", "marker_mm", "cross_mm", "offset_mm",
                        "distance_mm", "sigma_mm"})
        kind = f.text("kind", choices=KINDS)
        ends, along, marks = None, None, None
        if f.has("marks"):
            marks = _marks(f, kind)
        elif f.has("along"):
            if kind != "steel_rule":
                raise f.error("along", f"only a steel_rule reads along a whole side; a {kind} "
                                       f"gives between: [A, B]")
            if f.has("between"):
                raise f.error("along", "give along or between, not both")
            along = f.text("along", choices=("x", "y"))
        else:
            pair = f.items("between", length=2)
            ends = (_end(f, pair[0], 0), _end(f, pair[1], 1))
            if ends[0] == ends[1]:
                raise f.error("between", f"the two ends are the same point {list(pair)}")
        mark = read_mark_geometry(f)
        out.append(ReferenceSpec(k, kind, ends, along,
                                 f.number("distance_mm", min=1.0, max=10000.0),
                                 f.number("sigma_mm", min=1e-6, max=100.0), marks, mark))
    return tuple(out)


def read_mark_geometry(f: Fields) -> MarkGeometry:
    """The keys ``marker_mm``, ``cross_mm``, ``offset_mm`` under ``f`` (each defaults to
    :class:`MarkGeometry`'s, within :data:`MARK_BOUNDS_MM`). ConfigError on ``offset_mm`` when
    the cross would lie on its marker (:func:`mark_overlap`)."""
    d = MarkGeometry()
    geometry = MarkGeometry(*(f.number(key, getattr(d, key), min=lo, max=hi)
                              for key, (lo, hi) in MARK_BOUNDS_MM.items()))
    overlap = mark_overlap(geometry)
    if overlap:
        raise f.error("offset_mm", overlap)
    return geometry


def mark_overlap(g: MarkGeometry) -> str:
    """Why ``g``'s cross would lie on its marker, or "" when it does not."""
    need = g.marker_mm / 2 + g.cross_mm
    if abs(g.offset_mm) < need:
        return (f"{g.offset_mm:g} mm puts the cross on its marker: expected at least {need:g} mm "
                f"(half the marker and the cross)")
    return ""


def _marks(f: Fields, kind: str) -> tuple[int, int]:
    """``marks: [id, id]`` of a loose scale bar (two different ArUco ids of DICT_4X4_50)."""
    if kind != "scale_bar":
        raise f.error("marks", f"only a scale_bar has coded marks; a {kind} gives between: [A, B]")
    for other in ("between", "along"):
        if f.has(other):
            raise f.error("marks", f"give marks or {other}, not both")
    pair = f.items("marks", length=2)
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 49 for v in pair) or pair[0] == pair[1]:
        raise f.error("marks", f"expected two different ArUco ids 0..49 (DICT_4X4_50), got {pair!r}")
    return (int(pair[0]), int(pair[1]))


