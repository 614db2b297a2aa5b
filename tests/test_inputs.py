"""Bad input, numbers and YAML (docs/inputs.md): every value outside its
documented range (docs/inputs.md) is one line naming the file, field or flag, exit 2.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import ConfigError
from armcal.tools import compensate, fk, identify, run, sim_controller, synth

ROBOT = str(ROOT / "robots" / "edv6007.yaml")
SIM_CELL = ROOT / "cells" / "sim-edv6007.yaml"


def _bomb(levels: int) -> str:
    """A "billion laughs" document: 9 ** levels strings from a few lines."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ YAML

BAD_YAML = {
    "date": ("name: 2020-13-45\n", "date"),
    "valid date": ("name: 2020-01-05\n", "date"),
    "400-digit integer": ("n: " + "9" * 400 + "\n", "digits"),
    "integer beyond 2^63": ("n: 99999999999999999999\n", "out of range"),
    "100000 nested lists": ("[" * 100000 + "]" * 100000, "nested deeper"),
    "deep block mappings": ("".join("  " * i + "a:\n" for i in range(100)), "nested deeper"),
    "mixed int/str keys": ("1: a\nb: c\n", "mix"),
    "alias bomb 9 levels": (_bomb(9), "alias bomb"),
    "recursive alias": ("&a [*a]\n", "contains it"),
    "set": ("!!set {a, b}\n", "set"),
    "binary": ("!!binary aGVsbG8=\n", "binary"),
    "python tag": ("!!python/object/apply:os.system ['true']\n", "not accepted"),
    "list key": ("? [a]\n: 1\n", "key"),
}


@pytest.mark.parametrize("what", sorted(BAD_YAML))
def test_bad_yaml_is_a_short_config_error_naming_the_file(tmp_path, what):
    text, words = BAD_YAML[what]
    path = tmp_path / "f.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_yaml(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and words in message and len(message) < 300, message
    assert "\n" not in message


def test_six_level_alias_bomb_in_a_cell_is_refused_with_one_short_line(tmp_path, capsys):
    cell = yaml.safe_load(SIM_CELL.read_text())
    text = yaml.safe_dump(cell, sort_keys=False) + "extra:\n" + "".join(
        "  " + line + "\n" for line in _bomb(6).splitlines())
    (tmp_path / "cell.yaml").write_text(text)
    session = tmp_path / "session"
    assert run.main(["--cell", str(tmp_path / "cell.yaml"), "--session", str(session), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "extra: unknown key" in err[0] and len(err[0]) < 400, err
    assert not session.exists()


def test_nine_level_alias_bomb_in_a_cell_is_refused_at_once(tmp_path, capsys):
    (tmp_path / "cell.yaml").write_text(SIM_CELL.read_text() + "extra:\n" + "".join(
        "  " + line + "\n" for line in _bomb(9).splitlines()))
    assert run.main(["--cell", str(tmp_path / "cell.yaml"), "--session", str(tmp_path / "s"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "alias bomb" in err and len(err) < 400
    assert not (tmp_path / "s").exists()


def test_huge_value_in_a_field_gives_a_short_message(tmp_path):
    from armcal.cell_config.fields import Fields

    with pytest.raises(ConfigError) as info:
        Fields({"points": list(range(100000))}, "c.yaml").integer("points")
    assert len(str(info.value)) < 200


def test_shipped_yaml_reads_through_the_bounded_loader():
    for path in ROOT.rglob("*.yaml"):
        assert isinstance(load_yaml(path), dict), path


# ------------------------------------------------------------------ the cell file

def _cell(tmp_path, change) -> Path:
    cell = yaml.safe_load(SIM_CELL.read_text())
    change(cell)
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def test_unknown_top_level_cell_key_is_refused(tmp_path, capsys):
    path = _cell(tmp_path, lambda c: c.update({"simulaton": {}}))
    assert run.main(["--cell", str(path), "--dry-run", "--quiet"]) == 2
    assert "simulaton: unknown key" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["/abs/path", "../../escape", "..", "a/../../b", "x\\y", ""])
def test_cell_name_becomes_a_safe_session_folder(name):
    from armcal.drivers.cell import parse_cell
    from armcal.tools.routine.live import default_session_dir

    path = default_session_dir(parse_cell({"name": name}, "cell.yaml"))
    assert path.parent == Path("sessions") and "/" not in path.name and not path.name.startswith(".")
    assert ".." not in path.parts


def test_cell_name_must_be_a_string(tmp_path, capsys):
    path = _cell(tmp_path, lambda c: c.update({"name": ["a"]}))
    assert run.main(["--cell", str(path), "--dry-run", "--quiet"]) == 2
    assert "name: expected a string" in capsys.readouterr().err


@pytest.mark.parametrize("value, words", [(100000000, "routine.sphere.points: expected an integer <= 5000"),
                                          (10 ** 30, "invalid YAML: integer")])
def test_sphere_points_are_capped(tmp_path, capsys, value, words):
    path = _cell(tmp_path, lambda c: c["routine"]["sphere"].update({"points": value}))
    assert run.main(["--cell", str(path), "--dry-run", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert words in err
    if value > 2 ** 63:     # the line of the points key in the dumped cell
        line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if "points:" in t and str(value) in t)
        assert f"line {line}: invalid YAML" in err


# ------------------------------------------------------------------ numbers

@pytest.fixture(scope="module")
def meas(tmp_path_factory):
    d = tmp_path_factory.mktemp("meas")
    assert synth.main(["--robot", ROBOT, "--out", str(d / "meas.csv"), "--truth", str(d / "t.yaml"),
                       "--points", "20"]) == 0
    return d / "meas.csv"


FLAGS = {
    "identify --frame-z-deg inf": (identify, ["--frame-z-deg", "inf"]),
    "identify --frame-z-deg nan": (identify, ["--frame-z-deg", "nan"]),
    "identify --frame-rvec 1e308": (identify, ["--frame-rvec", "1e308", "0", "0"]),
    "identify --prior-length-mm 1e308": (identify, ["--prior-length-mm", "1e308"]),
    "identify --prior-angle-deg inf": (identify, ["--prior-angle-deg", "inf"]),
    "identify --noise-mm 1e308": (identify, ["--noise-mm", "1e308"]),
    "identify --seed -1": (identify, ["--seed", "-1"]),
    "synth --centre-mm nan": (synth, ["--centre-mm", "nan", "0", "400"]),
    "synth --centre-mm 1e308": (synth, ["--centre-mm", "1e308", "0", "400"]),
    "synth --frame-z-deg inf": (synth, ["--frame-z-deg", "inf"]),
    "synth --length-sigma-mm 1e308": (synth, ["--length-sigma-mm", "1e308"]),
    "synth --angle-sigma-deg 1e308": (synth, ["--angle-sigma-deg", "1e308"]),
    "synth --points 50000000": (synth, ["--points", "50000000"]),
    "synth --seed -5": (synth, ["--seed", "-5"]),
    "synth --error-seed -1": (synth, ["--error-seed", "-1"]),
    "synth --radius-mm 1e308": (synth, ["--radius-mm", "1e308"]),
    "sim-controller --duration nan": (sim_controller, ["--duration", "nan"]),
    "sim-controller --duration -1": (sim_controller, ["--duration", "-1"]),
    "sim-controller --duration inf": (sim_controller, ["--duration", "inf"]),
    "sim-controller --time-scale inf": (sim_controller, ["--time-scale", "inf"]),
}


@pytest.mark.parametrize("what", sorted(FLAGS))
def test_a_flag_outside_its_range_is_exit_2_naming_it(tmp_path, meas, what, capsys):
    module, extra = FLAGS[what]
    flag = extra[0]
    base = {identify: ["--robot", ROBOT, "--measurements", str(meas), "--out-robot", str(tmp_path / "c.yaml")],
            synth: ["--robot", ROBOT, "--out", str(tmp_path / "m.csv"), "--truth", str(tmp_path / "t.yaml")],
            sim_controller: ["--cell", str(SIM_CELL), "--no-modbus", "--serial-link", str(tmp_path / "tty")],
            }[module]
    assert module.main(base + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"error: {flag}: expected" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("column, value", [("q2", "1e308"), ("q1", "-1e5"), ("q6", "inf")])
def test_fk_csv_value_outside_its_range(tmp_path, column, value, capsys):
    cells = {f"q{i}": "0" for i in range(1, 7)}
    cells[column] = value
    (tmp_path / "j.csv").write_text(",".join(cells) + "\n" + ",".join(cells.values()) + "\n")
    assert fk.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert f"row 1 (line 2), column {column}: expected a" in err
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("column", ["x", "rx_rad"])
def test_compensate_csv_value_outside_its_range(tmp_path, column, capsys):
    cells = {"x": "600", "y": "0", "z": "400", "rx_rad": "3.14159", "ry_rad": "0", "rz_rad": "0"}
    cells[column] = "1e308"
    (tmp_path / "t.csv").write_text(",".join(cells) + "\n" + ",".join(cells.values()) + "\n")
    assert compensate.main(["--robot", ROBOT, "--nominal", ROBOT, "--targets", str(tmp_path / "t.csv"),
                            "--out", str(tmp_path / "o.csv")]) == 2
    assert f"column {column}: expected a number in" in capsys.readouterr().err


def test_identify_csv_value_outside_its_range(tmp_path, meas, capsys):
    lines = meas.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[2].split(",")
    row[header.index("z")] = "1e308"
    lines[2] = ",".join(row)
    (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    assert identify.main(["--robot", ROBOT, "--measurements", str(tmp_path / "m.csv"),
                          "--out-robot", str(tmp_path / "c.yaml")]) == 2
    assert "row 2 (line 3), column z: expected a number in" in capsys.readouterr().err
