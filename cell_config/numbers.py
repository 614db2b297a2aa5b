"""The one reading of a number written in a text file armcal reads (CSV cells, URDF attributes),
and the one writing of a number into a file armcal writes (YAML, JSON, URDF attributes).

Plain ASCII decimal or scientific notation, nothing else. Python's ``float()`` also takes
``"1_0"`` (10), ``"\\u0661"`` (an Arabic-Indic 1), ``"nan"``, ``"inf"`` and surrounding
whitespace of any script; a measurement or robot file holding those is corrupt, not a number.
"""

from __future__ import annotations

import math
import re

NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)


def parse_number(text: str) -> float | None:
    """``text`` (already stripped) as a float when it matches :data:`NUMBER`, else None."""
    return float(text) if NUMBER.fullmatch(text) else None


EXACT_INTEGER_LIMIT = 2.0**53
"""Whole numbers below this magnitude are written as integers: every integer up to it is a double."""


def plain_number(value: float) -> int | float | str:
    """``value`` as the plainest scalar that YAML, JSON and a URDF attribute (``str()`` of it)
    write and read back as the same double: a whole number as an int (``2``, not ``2.0``; -0 as
    ``0``), any other finite number as a float (Python's shortest round-trip text), and the
    non-finite as the strings ``"inf"``, ``"-inf"`` and ``"nan"`` (JSON has none of them)."""
    v = float(value)
    if not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if v.is_integer() and abs(v) < EXACT_INTEGER_LIMIT:
        return int(v)
    return v
