"""CSV tables for the commands: read with errors naming file, row and column; write atomically.

Rows are counted from 1 after the header (``row 3`` is the file's line 4)::

    table = read_table("meas.csv", required=["q1", "x"])
    q = table.numbers(["q1", "q2"])        # (N, 2) floats; InputDataError names file/row/column
    write_table("out.csv", table.header + ["x"], rows)
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armcal.cell_config.errors import InputDataError


@dataclass
class Table:
    path: str
    header: list[str]
    rows: list[list[str]]

    def column(self, name: str) -> list[str]:
        i = self.header.index(name)
        return [row[i] for row in self.rows]

    def numbers(self, names: list[str]) -> np.ndarray:
        """(N, len(names)) finite floats; the first bad cell raises InputDataError."""
        idx = [self.header.index(n) for n in names]
        out = np.empty((len(self.rows), len(names)))
        for r, row in enumerate(self.rows):
            for c, (i, name) in enumerate(zip(idx, names)):
                text = row[i].strip()
                try:
                    value = float(text)
                except ValueError:
                    raise InputDataError(f"{self.path}: row {r + 1} (line {r + 2}), column {name}: "
                                         f"expected a number, got {text!r}") from None
                if not math.isfinite(value):
                    raise InputDataError(f"{self.path}: row {r + 1} (line {r + 2}), column {name}: "
                                         f"expected a finite number, got {text!r}")
                out[r, c] = value
        return out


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
        raise InputDataError(f"{path}: header: column {dup[0]} appears more than once")
    missing = [name for name in required if name not in header]
    if missing:
        raise InputDataError(f"{path}: header: missing column {missing[0]} "
                             f"(expected {', '.join(required)}; found {', '.join(header)})")
    rows = lines[1:]
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise InputDataError(f"{path}: row {r + 1} (line {r + 2}): expected {len(header)} "
                                 f"fields as in the header, got {len(row)}")
    return Table(path, header, rows)


def write_table(path: str | Path, header: list[str], rows: list[list]) -> None:
    """Write a CSV (header + rows) atomically: a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    os.replace(tmp, path)


def fmt(value: float) -> str:
    """A float as text that reads back to the same double."""
    v = float(value)
    return repr(0.0 if v == 0.0 else v)
