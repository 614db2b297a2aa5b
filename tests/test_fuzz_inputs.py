"""Property-based fuzzing of cells, robot files, a circle grid spec, CSV numbers and output names (hypothesis;
issue 23): types, ranges, duplicate keys, unicode digits, a folder given for a file.

Whatever value lands in a shipped file's key, reading it is the file's object or one
ConfigError / InputDataError; a number outside its documented range (docs/inputs.md) is never
accepted. Example counts are modest (the suite runs on 2 cores); ARMCAL_FUZZ_SCALE multiplies
them as in test_fuzz_readers.py.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armcal.cell_config import ROOT, load_robot, parse_yaml
from armcal.cell_config.errors import ArmcalError, ConfigError, InputDataError
from armcal.cell_config.fields import recording_ranges

SCALE = float(os.environ.get("ARMCAL_FUZZ_SCALE", "1"))
FEW = settings(max_examples=int(40 * SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow])
SOME = settings(max_examples=int(100 * SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow])

UNICODE_DIGITS = "\u0660\u0661\u06f1\u0967\uff11\u2460\u00b9"
VALUES = (st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e308, -1e308, 1e9, -1e9, 0.0, 1e-300])
          | st.integers(-2 ** 62, 2 ** 62) | st.booleans() | st.none()
          | st.text(alphabet=st.sampled_from("0123456789.-e_" + UNICODE_DIGITS), max_size=6)
          | st.lists(st.floats(allow_nan=True), max_size=3))


def _leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _leaves(v, path + (i,))
    else:
        yield path


def _set(data, path, value):
    for p in path[:-1]:
        data = data[p]
    data[path[-1]] = value


def _absolute_files(cell: dict) -> None:
    cell["robot"], cell["board"] = str(ROOT / cell["robot"]), str(ROOT / cell["board"])
    for key in ("model", "simulated_model"):
        if key in cell.get("camera", {}):
            cell["camera"][key] = str(ROOT / cell["camera"][key])
    for key in ("map", "protocol"):
        if key in cell.get("controller", {}):
            cell["controller"][key] = str(ROOT / cell["controller"][key])


CELLS = {name: yaml.safe_load((ROOT / "cells" / name).read_text())
         for name in ("sim-edv6007.yaml", "example-serial.yaml", "sim-edv6007-ur.yaml")}
CELL_LEAVES = [(name, path) for name, cell in CELLS.items() for path in _leaves(cell)
               if path[0] in ("camera", "controller", "safety", "routine", "simulation")]


def _value_within_its_range(reads, source: str, path: tuple, value) -> None:
    """An accepted number lies in the range its reader declared for that key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    key = ".".join(str(p) for p in path if not isinstance(p, int))
    for src, read_key, _kind, lo, hi in reads:
        if src == source and read_key == key:
            assert lo is not None and hi is not None and lo <= value <= hi, (key, value, lo, hi)


@FEW
@given(leaf=st.sampled_from(CELL_LEAVES), value=VALUES)
def test_any_value_in_any_cell_key_is_read_or_one_config_error(leaf, value):
    import copy

    from armcal.tools.run import _check_cell

    name, path = leaf
    cell = copy.deepcopy(CELLS[name])
    _absolute_files(cell)
    _set(cell, path, value)
    with tempfile.TemporaryDirectory() as d:
        file = Path(d) / "cell.yaml"
        file.write_text(yaml.safe_dump(cell, sort_keys=False))
        try:
            with recording_ranges() as reads:
                _check_cell(str(file))
        except ArmcalError as exc:
            assert isinstance(exc, (ConfigError, InputDataError)) and "\n" not in str(exc), exc
            assert str(exc).startswith(str(file)) or "yaml" in str(exc), exc
            return
    assert not (isinstance(value, float) and not math.isfinite(value)), f"{path} = {value} accepted"
    _value_within_its_range(reads, str(file), path, value)


ROBOT = yaml.safe_load((ROOT / "robots" / "edv6007.yaml").read_text())
JOINT_KEYS = ("a", "d", "alpha", "theta_offset", "max_speed")
ROBOT_BOUNDS = {"a": 1e4, "d": 1e4, "alpha": 720.0, "theta_offset": 720.0, "max_speed": 3600.0}


@SOME
@given(joint=st.integers(0, 5), key=st.sampled_from(JOINT_KEYS), value=VALUES)
def test_any_value_in_a_robot_joint_is_read_within_its_range_or_refused(joint, key, value):
    import copy

    robot = copy.deepcopy(ROBOT)
    robot["joints"][joint][key] = value
    with tempfile.TemporaryDirectory() as d:
        file = Path(d) / "robot.yaml"
        file.write_text(yaml.safe_dump(robot, sort_keys=False))
        try:
            load_robot(file)
        except ConfigError as exc:
            assert f"joints[{joint}]" in str(exc) or "invalid YAML" in str(exc), exc
            return
    if key == "max_speed" and value is None:
        return  # no speed limit given
    assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{key} = {value!r} accepted"
    assert math.isfinite(value) and abs(value) <= ROBOT_BOUNDS[key], f"{key} = {value!r} accepted"


# YAML 1.1 reads these as booleans or null, not strings: a key spelled so is refused as "a mapping
# key must be a string or an integer" before any duplicate is looked for
YAML_WORDS = {"y", "n", "yes", "no", "on", "off", "true", "false", "null"}


@SOME
@given(keys=st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True).filter(lambda k: k not in YAML_WORDS),
                     min_size=1, max_size=6, unique=True),
       again=st.integers(0, 5), nested=st.booleans())
def test_a_repeated_key_anywhere_is_refused_naming_both_lines(keys, again, nested):
    repeated = keys[again % len(keys)]
    lines = [f"{k}: {i}" for i, k in enumerate(keys)] + [f"{repeated}: 99"]
    text = ("top:\n" if nested else "") + "".join(("  " if nested else "") + line + "\n" for line in lines)
    try:
        parse_yaml(text, "f.yaml")
    except ConfigError as exc:
        first = keys.index(repeated) + 1 + nested
        assert f"duplicate key {repeated!r} (first on line {first}, again on line {len(lines) + nested})" \
            in str(exc), exc
        return
    raise AssertionError(f"{text!r} read with a duplicate key")


@SOME
@given(text=st.text(alphabet=st.sampled_from("0123456789+-.eE_ \t" + UNICODE_DIGITS + "\u00a0x"), max_size=8))
def test_a_csv_number_reads_only_as_plain_ascii_decimal(text):
    import re

    from armcal.tools.csvio import Table

    plain = re.fullmatch(r"[ \t]*[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?[ \t]*", text)
    try:
        value = Table("t.csv", ["c"], [[text]]).numbers(["c"])[0, 0]
    except InputDataError as exc:
        assert "row 1 (line 2), column c: expected" in str(exc) and "\n" not in str(exc)
        assert not plain or not abs(float(text)) <= 1e9
        return
    assert plain, f"{text!r} read as {value}"
    assert value == float(text)


@SOME
@given(name=st.from_regex(r"[A-Za-z0-9._-]{1,20}", fullmatch=True), slashes=st.integers(1, 3))
def test_an_output_file_given_as_a_folder_is_refused(tmp_path_factory, name, slashes):
    from armcal.tools.common import check_outputs

    d = tmp_path_factory.mktemp("out")
    out = str(d / name) + "/" * slashes
    try:
        check_outputs({"--out": out})
    except InputDataError as exc:
        assert "--out" in str(exc)
    else:
        raise AssertionError(f"{out} accepted as a file")
    assert list(d.iterdir()) == []


CIRCLES_ORIGIN = {"type": "circles", "cols": 10, "rows": 10, "spacing_mm": 20, "diameter_mm": 10,
                  "origin_diameter_mm": 20}


@SOME
@given(key=st.sampled_from(sorted(CIRCLES_ORIGIN.keys() - {"type"})), value=VALUES)
def test_any_value_in_a_circle_grid_spec_with_an_origin_disc_is_a_valid_target_or_one_error(key, value):
    """Whatever lands in a key of rct's modified circle grid, the spec is a target whose origin
    disc is 1.5 x diameter_mm to spacing_mm and whose other discs 0.1 to 0.8 x spacing_mm, or
    one ConfigError naming the file and the key (or the diameter the changed key bounds)."""
    from armcal.calibration.vision.targets import CirclesTarget, target_from_dict

    spec = {**CIRCLES_ORIGIN, key: value}
    try:
        target = target_from_dict(spec, "grid.yaml")
    except ArmcalError as exc:
        assert isinstance(exc, ConfigError) and "\n" not in str(exc), exc
        # the key, or a diameter whose bounds the changed spacing or diameter moves
        named = {key} | ({"diameter_mm", "origin_diameter_mm"} if key in ("spacing_mm", "diameter_mm") else set())
        assert any(str(exc).startswith(f"grid.yaml: {k}:") for k in named), exc
        return
    assert isinstance(target, CirclesTarget) and target.origin_diameter_mm is not None
    assert all(math.isfinite(v) for v in (target.spacing_mm, target.diameter_mm, target.origin_diameter_mm))
    assert 1.5 * target.diameter_mm <= target.origin_diameter_mm <= target.spacing_mm
    assert 0.1 * target.spacing_mm <= target.diameter_mm <= 0.8 * target.spacing_mm
    assert target.diameters_mm()[0] == target.origin_diameter_mm and target.n_points == target.cols * target.rows
