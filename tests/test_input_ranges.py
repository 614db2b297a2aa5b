"""Every number armcal reads from a file has a range, and docs/inputs.md lists it (issue 23).

The ranges live in the code, at the ``Fields.number`` / ``integer`` / ``numbers`` call that
reads each key; ``armcal.cell_config.fields.recording_ranges`` collects them while every
shipped cell (all its sections, as ``armcal run`` checks them before creating anything),
robot, camera model, board and controller file is read. The tests then hold the code and the
table in docs/inputs.md ("Every key of the files") to each other, bound for bound.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from armcal.cell_config import ROOT, load_robot, load_yaml
from armcal.cell_config.fields import recording_ranges

DOC = Path(__file__).resolve().parents[1] / "docs" / "inputs.md"
KINDS = {"cells": "cell", "robots": "robot", "cameras": "camera model", "boards": "board",
         "controllers": "controller map"}


def _read_everything() -> dict[tuple[str, str], tuple[str, float | None, float | None]]:
    """{(file kind, key path): (number/integer, min, max)} over every shipped file."""
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.calibration.vision.targets import target_from_dict
    from armcal.drivers.controller.line_protocol import load_line_protocol
    from armcal.drivers.controller.modbus_map import load_register_map
    from armcal.tools.run import _check_cell

    found: dict[tuple[str, str], tuple[str, float | None, float | None]] = {}
    kind_of = {str(p): KINDS[p.parent.name] for p in ROOT.rglob("*.yaml")}
    for p in ROOT.glob("boards/*.yaml"):     # the board types read different keys
        kind = load_yaml(p).get("type", "coded")
        kind_of[str(p)] = "board" if kind == "coded" else f"board {kind}"
    with recording_ranges() as reads:
        for path in sorted(ROOT.glob("cells/*.yaml")):
            _check_cell(str(path))
        for path in sorted(ROOT.glob("robots/*.yaml")):
            load_robot(path)
        for path in sorted(ROOT.glob("cameras/*.yaml")):
            CameraModel.from_dict(load_yaml(path), str(path))
        for path in sorted(ROOT.glob("boards/*.yaml")):
            target_from_dict(load_yaml(path), str(path))
        load_register_map(ROOT / "controllers" / "default-modbus.yaml")
        load_line_protocol(ROOT / "controllers" / "default-serial.yaml")
    for source, key, kind, lo, hi in reads:
        file_kind = kind_of.get(str(Path(source)), kind_of.get(str(Path(source).resolve())))
        assert file_kind is not None, f"a number read from {source}, not a shipped file"
        assert found.setdefault((file_kind, key), (kind, lo, hi)) == (kind, lo, hi), \
            f"{file_kind}: {key} is read with two ranges: {found[(file_kind, key)]} and {(kind, lo, hi)}"
    return found


@pytest.fixture(scope="module")
def reads():
    return _read_everything()


def _bound(text: str) -> float | None:
    text = text.strip().replace("\u2212", "-")
    if text in ("", "-"):
        return None
    text = text.replace("2^63 - 1", str(2 ** 63 - 1)).replace("2^63", str(2 ** 63))
    return float(text)


def _doc_table() -> dict[tuple[str, str], tuple[float | None, float | None]]:
    """{(file kind, key): (min, max)} from docs/inputs.md's key table (`| kind | `key` | unit | [a, b] | why |`)."""
    text = DOC.read_text()
    start = text.index("## Every key of the files")
    section = text[start:text.index("\n## ", start + 3)]
    table = {}
    for line in section.splitlines():
        m = re.match(r"\| ([a-z ]+) \| `([^`]+)` \| [^|]* \| \[([^,\]]*), ([^\]]*)\] \|", line)
        if m:
            table[(m.group(1), m.group(2))] = (_bound(m.group(3)), _bound(m.group(4)))
    return table


def test_every_number_read_from_a_file_has_both_bounds(reads):
    open_ended = sorted(f"{kind}: {key} [{lo}, {hi}]" for (kind, key), (_, lo, hi) in reads.items()
                        if lo is None or hi is None)
    assert not open_ended, "numbers read without a lower or upper bound:\n" + "\n".join(open_ended)


def test_docs_inputs_lists_every_key_with_the_codes_bounds(reads):
    table = _doc_table()
    missing = sorted(f"| {kind} | `{key}` | ... | [{lo}, {hi}] |" for (kind, key), (_, lo, hi) in reads.items()
                     if (kind, key) not in table)
    assert not missing, "docs/inputs.md lacks:\n" + "\n".join(missing)
    differ = []
    for (kind, key), (_, lo, hi) in sorted(reads.items()):
        doc_lo, doc_hi = table[(kind, key)]
        if not (math.isclose(doc_lo, lo, rel_tol=1e-12) and math.isclose(doc_hi, hi, rel_tol=1e-12)):
            differ.append(f"{kind}: {key}: code [{lo}, {hi}], docs [{doc_lo}, {doc_hi}]")
    assert not differ, "\n".join(differ)


def test_docs_inputs_lists_no_key_the_code_does_not_read(reads):
    stale = sorted(f"{kind}: {key}" for kind, key in _doc_table() if (kind, key) not in reads)
    assert not stale, "docs/inputs.md lists keys no reader reads:\n" + "\n".join(stale)


def test_every_field_read_in_the_source_names_both_bounds():
    """Static complement of the shipped-file test: a backend or key no shipped file uses
    (a URDF chain, a V4L2 camera, a serial line) carries its range too. CSV columns
    (``table.numbers``) have theirs in tools/csvio.py COLUMN_RANGES."""
    import ast

    root = Path(__file__).resolve().parents[1]
    open_ended = []
    for package in ("calibration", "drivers", "tools", "cell_config"):
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr in ("number", "integer", "numbers")):
                    continue
                if isinstance(node.func.value, ast.Name) and node.func.value.id == "table":
                    continue
                if not {"min", "max"} <= {k.arg for k in node.keywords}:
                    open_ended.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)[:80]}")
    assert not open_ended, "\n".join(open_ended)


def test_every_numeric_command_line_flag_is_in_the_flags_table():
    """Each ``--flag`` a command parses as a number (type=float or int) has a row in
    docs/inputs.md's "Command-line flags" table (issue 23: every command-line number has a
    documented range)."""
    import re

    root = Path(__file__).resolve().parent.parent
    docs = (root / "docs" / "inputs.md").read_text()
    table = docs[docs.index("## Command-line flags"):docs.index("## YAML files")]
    missing = []
    for path in sorted((root / "tools").rglob("*.py")):
        for flag in re.findall(r'add_argument\(\s*"(--[a-z0-9-]+)"[^)]*type=(?:float|int)\b', path.read_text()):
            if f"`{flag}" not in table:
                missing.append(f"{path.name}: {flag}")
    assert not missing, missing
