"""The caliper crosses of a coded board: three marked inner corners near the middle, for scale references.

``armcal board generate`` marks three inner corners so a user can find them on the print and
measure between them with a caliper (docs/board.md, "Scale references")::

    marks = caliper_marks(layout)      # {"A": (i, j), "B": (i, j + k), "C": (i + k, j)}
    xy = mark_points_mm(layout, marks) # {"A": (x, y), ...} layout mm

A, B and C form an L centred on the board: A-B runs along x (the columns), A-C along y (the
rows), each k squares long, k the whole number of squares nearest ``TARGET_MM`` with k s in
[``MIN_MM``, ``MAX_MM``] that fits between the board's inner corners. A-B gives the print's
scale along x, A-C along y. A board too small (or with squares too large) for such a k has
no crosses (an empty mapping). The positions are a function of rows, cols and square_mm
alone, so the routine finds them from the board spec as the generator placed them.
"""

from __future__ import annotations

MIN_MM = 150.0
MAX_MM = 300.0
TARGET_MM = 200.0
"""Caliper span: 150-300 mm, nearest 200 mm (a 200 or 300 mm caliper reaches it)."""
NAMES = ("A", "B", "C")


def caliper_span_squares(rows: int, cols: int, square_mm: float) -> int | None:
    """k (squares) between A and B (and A and C), or None when no span in range fits."""
    best = None
    for k in range(1, min(rows, cols) - 1):
        span = k * square_mm
        if MIN_MM <= span <= MAX_MM and (best is None or abs(span - TARGET_MM) < abs(best * square_mm - TARGET_MM)):
            best = k
    return best


def caliper_marks(layout) -> dict[str, tuple[int, int]]:
    """{"A", "B", "C"} -> inner corner (i row, j column) of a coded ``layout``; {} without room."""
    k = caliper_span_squares(layout.rows, layout.cols, layout.square_mm)
    if k is None:
        return {}
    i0 = max(1, (layout.rows - k) // 2)
    j0 = max(1, (layout.cols - k) // 2)
    return {"A": (i0, j0), "B": (i0, j0 + k), "C": (i0 + k, j0)}


def mark_points_mm(layout, marks: dict[str, tuple[int, int]] | None = None) -> dict[str, tuple[float, float]]:
    """{name: (x, y)} layout mm of the crosses (inner corner (i, j) is (j s, i s))."""
    marks = caliper_marks(layout) if marks is None else marks
    s = float(layout.square_mm)
    return {name: (j * s, i * s) for name, (i, j) in marks.items()}


def marks_to_dict(layout) -> dict:
    """layout.yaml's ``caliper_marks``: each cross's inner corner and board point, and the
    nominal spans (informational; recomputed from rows, cols and square_mm on load)."""
    marks = caliper_marks(layout)
    pts = mark_points_mm(layout, marks)
    out: dict = {name: {"corner_ij": [int(v) for v in marks[name]],
                        "board_mm": [float(v) for v in pts[name]]} for name in marks}
    if marks:
        s = float(layout.square_mm)
        out["spans_mm"] = {"A-B": (marks["B"][1] - marks["A"][1]) * s,
                           "A-C": (marks["C"][0] - marks["A"][0]) * s}
    return out
