"""Property-based fuzzing of armcal's readers (hypothesis): whatever bytes a CSV, a YAML file
or a session directory holds, reading it gives a valid object or armcal's own error
(ArmcalError: one line, an exit code), never another exception (docs/reliability.md).

Example counts are modest so the suite stays fast; the counts and what they cover are in
docs/reliability.md. Each test draws raw bytes and also inputs built from the format's own
tokens (commas and quotes, YAML indicators, JSON values in real session events), which reach
much deeper into a parser than uniform noise.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armcal.cell_config import load_yaml, parse_yaml
from armcal.cell_config.errors import ArmcalError, ConfigError, InputDataError, SessionFormatError
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt
from armcal.tools.csvio import read_table

# ARMCAL_FUZZ_SCALE=20 runs twenty times as many examples (a longer hunt than `make test`'s).
SCALE = float(os.environ.get("ARMCAL_FUZZ_SCALE", "1"))
FAST = settings(max_examples=int(150 * SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow])
FEW = settings(max_examples=int(60 * SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow])

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2 ** 70, 2 ** 70) | st.floats(allow_nan=False)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


def _tmpdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="armcal-fuzz-"))


# ------------------------------------------------------------------ CSV

CSV_TOKENS = st.lists(st.sampled_from(["q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z", "role",
                                       "centre", ",", "\n", "\r\n", '"', "1", "-0.5", "1e308", "nan",
                                       "inf", "1_0", " ", "\x00", "\ufeff", "é", "1e999", "--1"]),
                      max_size=60).map("".join)


def _read_csv(data: bytes) -> None:
    d = _tmpdir()
    try:
        path = d / "t.csv"
        path.write_bytes(data)
        try:
            table = read_table(path, ["q1", "q2"])
            q = table.numbers(["q1", "q2"])
            assert q.shape == (len(table.rows), 2) and np.all(np.isfinite(q))
        except InputDataError as exc:
            assert "\n" not in str(exc)
    finally:
        shutil.rmtree(d)


@FAST
@given(st.binary(max_size=400))
def test_csv_reader_on_any_bytes(data):
    _read_csv(data)


@FAST
@given(CSV_TOKENS)
def test_csv_reader_on_csv_like_text(text):
    _read_csv(text.encode("utf-8"))


# ------------------------------------------------------------------ YAML

YAML_TOKENS = st.lists(st.sampled_from([
    "a", "b", ":", ": ", "- ", "\n", "  ", "[", "]", "{", "}", ",", "&x ", "*x", "&y ", "*y", "!!set ",
    "!!binary ", "!!python/object:os.system ", "? ", "|", ">", "'", '"', "#", "---", "...", "1",
    "2020-13-45", "9" * 30, "0x1f", "1e999", ".nan", "~", "true", "<<: ", "%YAML 1.1\n", "\t",
    "\x00", "\ufeff", "\U0001f600"]), max_size=50).map("".join)


def _read_yaml(data: bytes) -> None:
    d = _tmpdir()
    try:
        path = d / "f.yaml"
        path.write_bytes(data)
        try:
            value = load_yaml(path)
        except ConfigError as exc:
            assert str(exc).startswith(str(path)) and len(str(exc)) < 600 and "\n" not in str(exc)
            return
        json.dumps(value, allow_nan=True)  # plain JSON types only, no cycles
    finally:
        shutil.rmtree(d)


@FAST
@given(st.binary(max_size=400))
def test_yaml_reader_on_any_bytes(data):
    _read_yaml(data)


@FAST
@given(YAML_TOKENS)
def test_yaml_reader_on_yaml_like_text(text):
    _read_yaml(text.encode("utf-8"))


@FEW
@given(st.dictionaries(st.sampled_from(["name", "robot", "camera", "board", "controller", "safety",
                                        "routine", "simulation", "extra"]), JSON_VALUES, max_size=6))
def test_cell_top_level_check_on_any_mapping(cell):
    import yaml

    from armcal.cell_config.cell import check_top

    try:
        check_top(parse_yaml(yaml.safe_dump(cell), "cell.yaml"), "cell.yaml")
    except ConfigError as exc:
        assert str(exc).startswith("cell.yaml")


# ------------------------------------------------------------------ sessions

def _image(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(12, 16), dtype=np.uint8)


def _template() -> Path:
    """A small genuine session: the shipped simulated cell (files embedded), two frames."""
    from armcal.drivers.cell import read_cell_data

    d = _tmpdir() / "s"
    cell, source = read_cell_data("cells/sim-edv6007.yaml")
    rec = SessionRecorder.create(d, cell, cell_path=source, fsync="never")
    rec.record_controller("read_joints", {}, {"joints_deg": [0.0] * 6})
    rec.record_frame({"frame_number": 0, "step": "a/0", "settings": {}}, _image(0))
    rec.record_event("observation", {"step": "a", "label": "0"})
    rec.record_frame({"frame_number": 1, "step": "b/0", "settings": {}}, _image(1))
    rec.close()
    return d


TEMPLATE = _template()
# made at import (every xdist worker imports the module): removed when the worker exits
atexit.register(shutil.rmtree, TEMPLATE.parent, ignore_errors=True)


def _read_session(session: Path) -> None:
    """Everything replay reads: manifest, events, every image, the materialised cell."""
    try:
        reader = SessionReader(session)
        for e in reader.frames():
            img = reader.image(e)
            assert img.dtype == np.uint8
        reader.materialise_cell(session.parent / "out")
    except SessionFormatError as exc:
        assert "\n" not in str(exc)
    except ArmcalError as exc:  # pragma: no cover - any other armcal error is a finding too
        raise AssertionError(f"not a SessionFormatError: {type(exc).__name__}: {exc}") from exc


def _copy() -> Path:
    d = _tmpdir() / "s"
    shutil.copytree(TEMPLATE, d)
    return d


@FAST
@given(st.binary(max_size=300), st.binary(max_size=300))
def test_session_reader_on_any_manifest_and_log_bytes(manifest, events):
    d = _copy()
    try:
        (d / fmt.MANIFEST).write_bytes(manifest)
        (d / fmt.EVENTS).write_bytes(events)
        _read_session(d)
    finally:
        shutil.rmtree(d.parent)


@FAST
@given(st.sampled_from(["manifest", "events"]), st.data())
def test_session_reader_on_tampered_json_fields(which, data):
    """Real sessions with one value anywhere in the manifest or an event replaced."""
    d = _copy()
    try:
        if which == "manifest":
            doc = json.loads((d / fmt.MANIFEST).read_text())
            _replace_somewhere(doc, data)
            (d / fmt.MANIFEST).write_text(json.dumps(doc))
        else:
            lines = [json.loads(x) for x in (d / fmt.EVENTS).read_text().splitlines()]
            i = data.draw(st.integers(0, len(lines) - 1))
            _replace_somewhere(lines[i], data)
            (d / fmt.EVENTS).write_text("".join(json.dumps(x) + "\n" for x in lines))
        _read_session(d)
    finally:
        shutil.rmtree(d.parent)


def _replace_somewhere(doc, data) -> None:
    """Replace (or delete) one value at a random path inside the JSON document ``doc``."""
    node = doc
    while True:
        keys = list(node.keys()) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            return
        key = data.draw(st.sampled_from(keys))
        child = node[key]
        if isinstance(child, (dict, list)) and child and data.draw(st.booleans()):
            node = child
            continue
        if isinstance(node, dict) and data.draw(st.booleans()):
            del node[key]
        else:
            node[key] = data.draw(JSON_VALUES)
        return


@FEW
@given(st.integers(0, 2000), st.binary(min_size=1, max_size=40))
def test_session_reader_on_a_log_cut_or_garbled_anywhere(cut, garbage):
    d = _copy()
    try:
        data = (d / fmt.EVENTS).read_bytes()
        cut = min(cut, len(data))
        (d / fmt.EVENTS).write_bytes(data[:cut] + garbage + data[cut + len(garbage):])
        _read_session(d)
    finally:
        shutil.rmtree(d.parent)


# ------------------------------------------------- session folders: the files' kinds and places

def _session_entries(session: Path) -> list[str]:
    """Every path inside a session folder, relative (files and folders)."""
    return sorted(str(p.relative_to(session)) for p in session.rglob("*"))


ENTRY_DAMAGE = st.sampled_from(["folder", "empty file", "bytes", "removed", "link to itself",
                                "link outside"])


def _damage(path: Path, how: str, junk: bytes) -> None:
    """Replace ``path`` (a file or a folder) by another kind of entry."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)
    if how == "folder":
        path.mkdir()
        (path / "x").write_bytes(junk)
    elif how == "empty file":
        path.write_bytes(b"")
    elif how == "bytes":
        path.write_bytes(junk)
    elif how == "link to itself":
        path.symlink_to(path.name)
    elif how == "link outside":
        path.symlink_to("/dev/null")


@FEW
@given(st.data(), st.binary(max_size=60))
def test_session_reader_and_resume_on_entries_of_the_wrong_kind(data, junk):
    """Any one or two entries of a real session (the manifest, the log, ``images/``, an image,
    ``session.lock``) turned into a folder, an empty file, noise, nothing or a symbolic link:
    reading it for replay and opening it for resume give armcal's one-line error or work,
    never another exception (folder-for-file: issue 23)."""
    d = _copy()
    try:
        entries = _session_entries(d)
        picked = data.draw(st.lists(st.sampled_from(entries), min_size=1, max_size=2, unique=True))
        for name in sorted(picked, key=len, reverse=True):          # inner entries first
            if (d / name).exists() or (d / name).is_symlink():
                _damage(d / name, data.draw(ENTRY_DAMAGE), junk)
        _read_session(d)
        try:
            SessionRecorder.resume(d, fsync="never").close()
        except ArmcalError as exc:
            assert "\n" not in str(exc)
    finally:
        shutil.rmtree(d.parent)
