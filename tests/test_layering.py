"""Imports point one way: errors and fields <- calibration <- drivers <- tools.routine <- commands.

``cell_config/errors.py`` and ``cell_config/fields.py`` are the base every layer may import;
the rest of ``cell_config`` reads configuration files into core objects, so it may import
the core but nothing above it. Walks the source of every module (no import is executed) and
checks what each layer reaches for, that the numerical core does no file I/O, and that it
makes no images: the renderer is the simulated world's (drivers/sim/render.py).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_OF_FOLDER = {"calibration": "armcal.calibration", "drivers": "armcal.drivers",
                     "tools": "armcal.tools", "cell_config": "armcal.cell_config"}

# What the modules under a path may not import (prefixes of the imported module's name).
FORBIDDEN = {
    "cell_config/errors.py": ("armcal.calibration", "armcal.drivers", "armcal.tools"),
    "cell_config/fields.py": ("armcal.calibration", "armcal.drivers", "armcal.tools"),
    "cell_config": ("armcal.drivers", "armcal.tools"),
    "calibration": ("armcal.drivers", "armcal.tools"),
    "drivers": ("armcal.tools",),
}
# Calls that read or write files; the core receives arrays and returns arrays.
FILE_IO_CALLS = {"open", "read_text", "write_text", "read_bytes", "write_bytes", "imread",
                 "imwrite", "savetxt", "loadtxt", "savez", "mkdir", "unlink", "rename",
                 "safe_load", "safe_dump", "VideoCapture", "savefig", "fsync"}
# A module, function or class of the core whose name says it renders: images are made in the
# simulated world (drivers/sim/render.py, drivers/sim/target_scene.py), which may import the
# core, never the other way round.
RENDERER_WORD = "render"


def _modules(where: str):
    folder = where.split("/")[0]
    paths = [ROOT / where] if where.endswith(".py") else sorted((ROOT / folder).rglob("*.py"))
    for path in paths:
        rel = path.relative_to(ROOT / folder).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        yield path, ".".join([PACKAGE_OF_FOLDER[folder], *parts])


def _imports(path: Path, module: str):
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            yield node.lineno, base
            for alias in node.names:  # `from armcal import drivers` names a module too
                yield node.lineno, f"{base}.{alias.name}"


@pytest.mark.parametrize("where", sorted(FORBIDDEN))
def test_no_layer_imports_a_layer_above_it(where):
    bad = [f"{path.relative_to(ROOT)}:{line}: imports {name}"
           for path, module in _modules(where)
           for line, name in _imports(path, module)
           if name.startswith(FORBIDDEN[where])]
    assert not bad, "\n".join(bad)


def test_numerical_core_does_no_file_io():
    bad = []
    for path, _module in _modules("calibration"):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                if name in FILE_IO_CALLS:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: calls {name}()")
    assert not bad, "\n".join(bad)


def test_the_walk_sees_a_forbidden_import(tmp_path):
    """The checker itself must catch a relative import that climbs into another layer."""
    pkg = tmp_path / "x.py"
    pkg.write_text("from ...drivers import cell\nimport armcal.tools.run\n")
    names = [n for _, n in _imports(pkg, "armcal.calibration.vision.x")]
    assert "armcal.drivers.cell" in names and "armcal.tools.run" in names



def _renderers(path: Path) -> list[str]:
    """Where the module at ``path`` is, or defines, a renderer: "file:line: what" for a module
    file or a function or class (at any depth) whose name contains ``RENDERER_WORD``."""
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    found = []
    if RENDERER_WORD in path.stem.lower():
        found.append(f"{shown}:1: module {path.stem}")
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if (isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                and RENDERER_WORD in node.name.lower()):
            found.append(f"{shown}:{node.lineno}: defines {node.name}")
    return found


def test_the_measuring_core_has_no_renderer():
    bad = [hit for path, _module in _modules("calibration") for hit in _renderers(path)]
    assert not bad, "the renderer belongs to drivers/sim/, not the core:\n" + "\n".join(bad)


def test_the_renderer_check_sees_a_renderer(tmp_path):
    """The check itself must catch a render module, and a render function or class at any depth."""
    (tmp_path / "render.py").write_text("X = 1\n")
    (tmp_path / "shapes.py").write_text("class Cache:\n    def render_band(self):\n        return 0\n\n\n"
                                        "class SceneRenderer:\n    pass\n")
    (tmp_path / "clean.py").write_text("def detect(image):\n    return image\n")
    assert [hit.rsplit(": ", 1)[1] for hit in _renderers(tmp_path / "render.py")] == ["module render"]
    assert sorted(hit.rsplit(": ", 1)[1] for hit in _renderers(tmp_path / "shapes.py")) == [
        "defines SceneRenderer", "defines render_band"]
    assert _renderers(tmp_path / "clean.py") == []
