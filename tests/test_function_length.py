"""No function in the shipped packages is over 100 lines (issue 19, "Done when"): a function that
long does more than one thing, and its parts cannot be named, read or tested alone.

Counted from the ``def`` line to the last line of the body, docstring and comments included
(decorators not), for every function and method, nested ones too.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("calibration", "drivers", "tools", "cell_config")
MAX_LINES = 100


def long_functions(root: Path = ROOT) -> list[tuple[str, str, int, int]]:
    """(file relative to root, function name, first line, lines) of every function over
    MAX_LINES in PACKAGES."""
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_LINES:
                        found.append((path.relative_to(root).as_posix(), node.name, node.lineno, lines))
    return found


def test_no_function_is_over_100_lines():
    over = long_functions()
    assert not over, "functions over 100 lines (split them): " + ", ".join(
        f"{path}:{line} {name} ({lines} lines)" for path, name, line, lines in over)


def test_the_count_sees_a_long_function(tmp_path):
    """The check itself: a 101-line function in a package is found, a 100-line one is not."""
    for package in PACKAGES:
        (tmp_path / package).mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(99))
    method_body = "\n".join(f"        x{i} = {i}" for i in range(99))
    (tmp_path / "tools" / "long.py").write_text(
        f"def ok():\n{body}\n\n\nclass A:\n    def too_long(self):\n{method_body}\n        return 1\n")
    found = long_functions(tmp_path)
    assert [(f[1], f[3]) for f in found] == [("too_long", 101)]
