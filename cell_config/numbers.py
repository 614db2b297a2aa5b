"""The one reading of a number written in a text file armcal reads (CSV cells, URDF attributes).

Plain ASCII decimal or scientific notation, nothing else. Python's ``float()`` also takes
``"1_0"`` (10), ``"\\u0661"`` (an Arabic-Indic 1), ``"nan"``, ``"inf"`` and surrounding
whitespace of any script; a measurement or robot file holding those is corrupt, not a number.
"""

from __future__ import annotations

import re

NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)


def parse_number(text: str) -> float | None:
    """``text`` (already stripped) as a float when it matches :data:`NUMBER`, else None."""
    return float(text) if NUMBER.fullmatch(text) else None
