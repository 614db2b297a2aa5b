"""The repository's documents stand on their own: nothing points outside the clone, the README's
front page says what armcal is before the quick start, and the architecture map names files and
functions that exist."""

from __future__ import annotations

import fnmatch
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve().relative_to(REPO).as_posix()
NOT_SOURCE = (".git", ".venv*", "build", "dist", "*.egg-info", "sessions", ".cache", "out",
              "__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache")
OUTSIDE = (
    (re.compile(r"\.\./+shared\b"), "a folder beside the clone (../shared)"),
    (re.compile(r"(?<![\w.~-])/work/"), "an absolute path of a development machine (/work/...)"),
    (re.compile(r"(?<![\w.-])shared/(seed|REALISM)"), "a file of a folder outside the clone"),
)


def tracked_files() -> list[str]:
    """The files a clone has: git's list, or (no git, e.g. an unpacked sdist) the source tree."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z"], capture_output=True, check=True)
        names = [n for n in out.stdout.decode().split("\0") if n]
        if names:
            return names
    except (OSError, subprocess.CalledProcessError):
        pass
    names = []
    for path in REPO.rglob("*"):
        rel = path.relative_to(REPO)
        if path.is_file() and not any(fnmatch.fnmatch(part, pat) for part in rel.parts for pat in NOT_SOURCE):
            names.append(rel.as_posix())
    return names


def _text(name: str) -> str | None:
    path = REPO / name
    if not path.is_file():          # deleted in the work tree, not yet committed
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None                 # binary
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def test_the_outside_patterns_catch_what_they_are_for():
    hits = [why for why_re, why in OUTSIDE for text in
            ("see ../shared/NOTES.md", "(`/work/main/docs/x.md`)", "in shared/seed/METHOD.md")
            if why_re.search(text)]
    assert len(hits) == 3
    assert not any(r.search("docs/simulation.md, framework/work/, sessions/../x") for r, _ in OUTSIDE)


def test_no_tracked_file_points_outside_the_repository():
    """A user's clone has only the repository: every pointer must resolve inside it."""
    found = []
    for name in tracked_files():
        if name == THIS:
            continue
        text = _text(name)
        if text is None:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            for pattern, why in OUTSIDE:
                if pattern.search(line):
                    found.append(f"{name}:{lineno}: {why}: {line.strip()[:120]}")
    assert not found, "\n".join(found)


def _readme() -> str:
    return (REPO / "README.md").read_text(encoding="utf-8")


def test_readme_says_what_armcal_is_before_the_quick_start():
    lines = _readme().splitlines()
    start = lines.index("## Quick start")
    assert start <= 12, f"{start} lines before the quick start (at most 12)"
    front = " ".join(lines[:start])
    # the one figure, with its conditions: simulated, which sources, against the TRUE arm
    for needed in ("simulated", "TRUE error", "any flange point", "docs/simulation.md", "docs/benchmarks.md"):
        assert needed in front, needed
    # ... and it is docs/benchmarks.md's headline, not a figure of its own
    import re

    nominal, corrected = re.search(r"\*\*([0-9.]+) mm nominal -> ([0-9.]+) mm\*\*", front).groups()
    bench = (REPO / "docs" / "benchmarks.md").read_text(encoding="utf-8")
    assert f"| the calibrated region, nominal -> corrected | **{nominal} -> {corrected}** |" in bench


def test_readme_quick_start_is_exactly_make_demo_and_make_test():
    text = _readme().split("## Quick start", 1)[1]
    block = text.split("```sh\n", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]


def test_readme_lists_the_architecture_map():
    docs = _readme().split("## Documentation", 1)[1]
    assert "docs/architecture.md" in docs


ARCH = REPO / "docs" / "architecture.md"


def _named_places() -> list[tuple[str, str | None]]:
    """(file, function or None) for every `path.py` `function` pair the map names."""
    text = ARCH.read_text(encoding="utf-8")
    out = []
    for m in re.finditer(r"`([\w/]+\.py)`(?:\s+`([\w.]+)`)?", text):
        out.append((m.group(1), m.group(2)))
    return out


def test_the_architecture_map_names_places_that_exist():
    places = _named_places()
    assert len(places) >= 15
    missing = []
    for path, func in places:
        source = REPO / path
        if not source.is_file():
            missing.append(path)
            continue
        if func:
            name = func.rsplit(".", 1)[-1]
            if not re.search(rf"^\s*(def|class) {re.escape(name)}\b", source.read_text(), re.M):
                missing.append(f"{path}: {func}")
    assert not missing, missing


@pytest.mark.parametrize("stage", ["camera check", "intrinsics", "hand-eye", "board frame", "sphere",
                                   "identification", "joint estimate", "report"])
def test_the_architecture_map_places_every_stage_of_a_run(stage):
    rows = [line for line in ARCH.read_text(encoding="utf-8").splitlines()
            if line.startswith("|") and stage in line.lower()]
    assert any(re.search(r"`[\w/]+\.py`", row) for row in rows), stage
