"""``routine.joint.scale_references``: distances measured on the print, read from the cell.

Each item is one measurement (docs/board.md, "Scale references")::

    scale_references:
      - {kind: caliper, between: [A, B], distance_mm: 200.013, sigma_mm: 0.02}
      - {kind: caliper, between: [[13, 23], [23, 23]], distance_mm: 199.71, sigma_mm: 0.02}
      - {kind: scale_bar, between: [A, C], distance_mm: 199.700, sigma_mm: 0.005}
      - {kind: steel_rule, along: x, distance_mm: 1142.9, sigma_mm: 0.3}

- ``between``: two points of the print, each a caliper cross of ``armcal board generate``
  (``A``, ``B``, ``C``; calibration/vision/scale_marks.py) or an inner corner ``[i, j]``
  (row i, column j, as in layout.yaml).
- ``along`` (steel rule only, instead of ``between``): ``x`` the width of the squares area
  along its middle row, ``y`` its height along its middle column (the reading of
  ``board_measured_mm``).
- ``distance_mm``, ``sigma_mm``: the reading and its 1-sigma.

``armcal.cell_config.scale_references.parse_references`` checks the syntax when the cell is read (no board needed);
:func:`resolve_references` places the points on the cell's board and checks them against it
(a cross the board does not have, a corner off the board, a reading more than
``MAX_OFF_FRACTION`` off the layout's distance).
"""

from __future__ import annotations

from armcal.calibration.joint.references import ScaleReference
from armcal.cell_config.fields import Fields
from armcal.cell_config.scale_references import ReferenceSpec

MAX_OFF_FRACTION = 0.02
"""A reading further than this from the layout's distance is refused: a print is off by
0.1-0.5 %, so 2 % is a wrong pair of points or a typo, not a print."""


def bar_specs(specs: tuple[ReferenceSpec, ...]) -> tuple[ReferenceSpec, ...]:
    """The loose scale bars among ``specs`` (``marks``: placed by the images, not the layout)."""
    return tuple(s for s in specs if s.marks is not None)


def bar_marks(specs: tuple[ReferenceSpec, ...]) -> dict:
    """{ArUco id: MarkGeometry} of every loose scale bar's marks in ``specs`` (what each frame
    is searched for; calibration/vision/marks.py)."""
    return {i: s.mark for s in bar_specs(specs) for i in s.marks or ()}


def resolve_references(specs: tuple[ReferenceSpec, ...], layout, source: str) -> tuple[ScaleReference, ...]:
    """The references placed on ``layout`` (a coded BoardLayout or a GridBoard with rows,
    cols, square_mm and size_mm), loose scale bars left out (:func:`bar_specs`: the joint
    estimate places them, armcal.tools.routine.scale_bars). Raises ConfigError naming
    ``source`` and the item."""
    from armcal.calibration.vision.scale_marks import caliper_marks, mark_points_mm

    marks = caliper_marks(layout) if hasattr(layout, "bits") else {}
    points = mark_points_mm(layout, marks) if marks else {}
    s = float(layout.square_mm)
    w, h = (float(v) for v in layout.size_mm)
    out = []
    for spec in specs:
        if spec.marks is not None:
            continue
        f = Fields({}, source, f"routine.joint.scale_references[{spec.index}]")
        if spec.along is not None:
            a, b = ((0.0, h / 2), (w, h / 2)) if spec.along == "x" else ((w / 2, 0.0), (w / 2, h))
            label = f"steel rule along {spec.along}"
        else:
            xy, names = [], []
            for end in spec.ends or ():     # set whenever along is not
                if isinstance(end, str):
                    if end not in points:
                        have = ", ".join(points) if points else "none (the board has no room for a 150-300 mm span)"
                        raise f.error("between", f"no caliper cross {end!r} on this board: its "
                                                 f"crosses are {have}")
                    xy.append(points[end])
                    names.append(end)
                else:
                    i, j = end
                    if not (1 <= i <= layout.rows - 1 and 1 <= j <= layout.cols - 1):
                        raise f.error("between", f"inner corner [{i}, {j}] is off the board: "
                                                 f"expected i in 1..{layout.rows - 1}, j in 1..{layout.cols - 1}")
                    xy.append((j * s, i * s))
                    names.append(f"[{i}, {j}]")
            a, b = xy
            label = f"{spec.kind.replace('_', ' ')} {names[0]}-{names[1]}"
        ref = ScaleReference(spec.kind, label, a, b, spec.distance_mm, spec.sigma_mm)
        off = ref.distance_mm / ref.nominal_mm - 1.0
        if abs(off) > MAX_OFF_FRACTION:
            raise f.error("distance_mm", f"{ref.distance_mm:g} mm is {100 * off:+.2f} % off the "
                                         f"layout's {ref.nominal_mm:g} mm for the {label}: expected "
                                         f"within {100 * MAX_OFF_FRACTION:g} % (another pair of points?)")
        out.append(ref)
    return tuple(out)
