"""The error tree drawn in cell_config/errors.py is the tree of classes it defines."""

from __future__ import annotations

import re

from armcal.cell_config import errors


def _drawn() -> dict[str, tuple[str | None, list[str], int | None]]:
    """{class: (drawn parent, drawn built-in mix-ins, drawn exit code)} from the docstring."""
    out: dict[str, tuple[str | None, list[str], int | None]] = {}
    stack: list[tuple[int, str]] = []
    for line in errors.__doc__.splitlines():
        m = re.match(r"^(\s*[│ ]*(?:[├└]── )?)([A-Z]\w+)(?:\(([\w, ]+)\))?\s*(\d)?\s", line + " ")
        if not m or not m.group(2).endswith(("Error", "Violation", "Fault", "Stop", "Mismatch", "Divergence")):
            continue
        depth = len(m.group(1))
        while stack and stack[-1][0] >= depth:
            stack.pop()
        mixins = [b.strip() for b in m.group(3).split(",")] if m.group(3) else []
        out[m.group(2)] = (stack[-1][1] if stack else None, mixins, int(m.group(4)) if m.group(4) else None)
        stack.append((depth, m.group(2)))
    return out


def test_the_diagram_shows_every_class_with_its_parent_mixins_and_exit_code():
    defined = {n: c for n, c in vars(errors).items() if isinstance(c, type) and issubclass(c, errors.ArmcalError)}
    drawn = _drawn()
    assert set(drawn) == set(defined)
    assert drawn.pop("ArmcalError")[0] is None                 # the root
    for name, (parent, mixins, code) in drawn.items():
        cls = defined[name]
        bases = [b.__name__ for b in cls.__bases__]
        assert bases[0] == parent, name
        assert bases[1:] == mixins, name
        if code is not None:
            assert cls.exit_code == code, name
        else:
            assert cls.exit_code == defined[parent].exit_code, name
