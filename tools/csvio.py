"""CSV tables for the commands: read with errors naming file, row and column; write atomically.

Rows are counted from 1 after the header (``row 3`` is the file's line 4)::

    table = read_table("meas.csv", required=["q1", "x"])
    q = table.numbers(["q1", "q2"])        # (N, 2) floats; InputDataError names file/row/column
    write_table("out.csv", table.header + ["x"], rows)
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armcal.cell_config.errors import InputDataError
from armcal.cell_config.numbers import parse_number

# The range of every number a CSV column may hold (docs/inputs.md). Far beyond any real value,
# far below where the arithmetic overflows: a value outside is a typo or a corrupt file.
JOINT_RANGE_DEG = (-3600.0, 3600.0)      # ten turns
POSITION_RANGE_MM = (-1e6, 1e6)          # a kilometre from the base or the measurement origin
ROTVEC_RANGE_DEG = (-3600.0, 3600.0)     # rx, ry, rz: degrees in every file (identify, solve)
ROTVEC_RANGE_RAD = (-1e3, 1e3)           # rx_rad, ry_rad, rz_rad: radians (fk, compensate, measure)
DEFAULT_RANGE = (-1e9, 1e9)
COLUMN_RANGES = {**{f"q{i}": JOINT_RANGE_DEG for i in range(1, 7)},
                 **{c: POSITION_RANGE_MM for c in ("x", "y", "z")},
                 **{c: ROTVEC_RANGE_DEG for c in ("rx", "ry", "rz")},
                 **{c: ROTVEC_RANGE_RAD for c in ("rx_rad", "ry_rad", "rz_rad")}}

@dataclass
class Table:
    path: str
    header: list[str]
    rows: list[list[str]]

    def column(self, name: str) -> list[str]:
        i = self.header.index(name)
        return [row[i] for row in self.rows]

    def numbers(self, names: list[str]) -> np.ndarray:
        """(N, len(names)) finite floats within each column's range (COLUMN_RANGES); the first
        bad cell raises InputDataError naming file, row and column."""
        idx = [self.header.index(n) for n in names]
        ranges = [COLUMN_RANGES.get(n, DEFAULT_RANGE) for n in names]
        out = np.empty((len(self.rows), len(names)))
        for r, row in enumerate(self.rows):
            for c, (i, name) in enumerate(zip(idx, names, strict=True)):
                text = row[i].strip(" \t")
                value = parse_number(text)
                if value is None:
                    raise InputDataError(f"{self.path}: row {r + 1} (line {r + 2}), column {name}: "
                                         f"expected a plain decimal number such as -12.5 or 1e-3, "
                                         f"got {text[:40]!r}")
                if not math.isfinite(value):
                    raise InputDataError(f"{self.path}: row {r + 1} (line {r + 2}), column {name}: "
                                         f"expected a finite number, got {text[:40]!r}")
                lo, hi = ranges[c]
                if not lo <= value <= hi:
                    raise InputDataError(f"{self.path}: row {r + 1} (line {r + 2}), column {name}: "
                                         f"expected a number in [{lo:g}, {hi:g}], got {text[:40]!r}")
                out[r, c] = value
        return out


def _cut(text: str, limit: int = 200) -> str:
    """Text for a one-line message: control characters escaped, at most ``limit`` characters."""
    text = text.encode("unicode_escape").decode("ascii")
    return text if len(text) <= limit else text[:limit] + "..."


def read_table(path: str | Path, required: list[str]) -> Table:
    """Read a CSV with a header row; every ``required`` column must be present."""
    path = str(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            lines = list(csv.reader(f))
    except FileNotFoundError:
        raise InputDataError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputDataError(f"{path}: cannot read: {exc}") from None
    lines = [line for line in lines if any(cell.strip() for cell in line)]
    if not lines:
        raise InputDataError(f"{path}: empty file (expected a header with {', '.join(required)})")
    header = [h.strip() for h in lines[0]]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise InputDataError(f"{path}: header: column {dup[0][:40]!r} appears more than once")
    missing = [name for name in required if name not in header]
    if missing:
        raise InputDataError(f"{path}: header: missing column {missing[0]} "
                             f"(expected {', '.join(required)}; found {_cut(', '.join(header))})")
    rows = lines[1:]
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise InputDataError(f"{path}: row {r + 1} (line {r + 2}): expected {len(header)} "
                                 f"fields as in the header, got {len(row)}")
    return Table(path, header, rows)


def write_table(path: str | Path, header: list[str], rows: list[list]) -> None:
    """Write a CSV (header + rows) atomically: a reader never sees half a file, a failed
    write leaves no temporary file (InputDataError naming the file)."""
    import io

    from armcal.cell_config import write_file_atomic

    buf = io.StringIO(newline="")
    writer = csv.writer(buf)
    writer.writerow(header)
    writer.writerows(rows)
    write_file_atomic(path, buf.getvalue().encode("utf-8"))


def fmt(value: float) -> str:
    """A float as text that reads back to the same double."""
    v = float(value)
    return repr(0.0 if v == 0.0 else v)
