"""Strict readers and checked names (issue 23, the input half; docs/inputs.md).

Each test here failed on the tree before its fix: duplicate YAML keys were read with the last
one winning, CSV numbers were read with Python's float() (``1_0`` = 10, Arabic-Indic digits),
``identify --holdout 0.99`` was a traceback, a long output name an OSError traceback (or, at
exactly 255 bytes, a failure after the work), and ``--out newdir/`` wrote a file ``newdir``.
"""

from __future__ import annotations

import pytest

from armcal.cell_config import ROOT, parse_yaml
from armcal.cell_config.errors import ConfigError
from armcal.tools import fk, identify, replay, synth

ROBOT = str(ROOT / "robots" / "edv6007.yaml")
SIM_CELL = ROOT / "cells" / "sim-edv6007.yaml"
JOINTS = "q1,q2,q3,q4,q5,q6\n"


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


# ------------------------------------------------------------------ duplicate YAML keys

@pytest.mark.parametrize("text, key, first, again", [
    ("{a: 180.0, a: 190.0}\n", "a", 1, 1),
    ("joints:\n  - a: 180.0\n    d: 0\n    a: 190.0\n", "a", 2, 4),
    ("name: x\nrobot: r.yaml\nname: y\n", "name", 1, 3),
    ("'a': 1\na: 2\n", "a", 1, 2),              # quoting does not make it another key
    ("1: a\n0x1: b\n", "0x1", 1, 2),            # integer keys compare by value
])
def test_a_duplicate_yaml_key_is_an_error_naming_both_lines(text, key, first, again):
    with pytest.raises(ConfigError) as info:
        parse_yaml(text, "f.yaml")
    message = str(info.value)
    assert message.startswith(f"f.yaml: line {again}: ") and f"duplicate key {key!r}" in message, message
    assert f"first on line {first}, again on line {again}" in message, message


def test_distinct_keys_still_read():
    assert parse_yaml("a: 1\nb: 2\nc: {a: 3}\n", "f.yaml") == {"a": 1, "b": 2, "c": {"a": 3}}


def test_a_duplicate_key_in_a_cell_is_exit_2_before_anything_is_created(tmp_path, capsys, monkeypatch):
    from armcal.tools import run

    text = SIM_CELL.read_text()
    assert "\nrobot:" in text
    cell = tmp_path / "cell.yaml"
    cell.write_text(text.replace("\nrobot:", "\nrobot: robots/ur5e.yaml\nrobot:", 1))
    monkeypatch.chdir(tmp_path)
    assert run.main(["--cell", str(cell), "--yes", "--quiet"]) == 2
    assert "duplicate key 'robot'" in _one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cell.yaml"]


# ------------------------------------------------------------------ CSV numbers

@pytest.mark.parametrize("text", ["1_0", "\u0661", "\u0661\u0660", "\uff11", "nan", "inf", "-infinity",
                                  "0x10", "1e", ".", "+", "1.2.3", "1 0", "\u00a01"])
def test_a_csv_number_is_plain_ascii_decimal(tmp_path, capsys, text):
    (tmp_path / "j.csv").write_text(JOINTS + f"{text},0,0,0,0,0\n", encoding="utf-8")
    assert fk.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out", str(tmp_path / "o.csv")]) == 2
    assert "row 1 (line 2), column q1: expected a plain decimal number" in _one_error_line(capsys)
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("text, value", [("10", 10.0), ("-1.5", -1.5), ("+.5", 0.5), ("1.", 1.0),
                                         ("1e1", 10.0), ("-2.5E-1", -0.25), (" 3 ", 3.0)])
def test_plain_csv_numbers_still_read(text, value):
    from armcal.tools.csvio import Table

    assert Table("t.csv", ["q1"], [[text]]).numbers(["q1"])[0, 0] == value


# ------------------------------------------------------------------ identify --holdout

def test_identify_holdout_that_leaves_nothing_to_fit_is_one_line(tmp_path, capsys):
    meas = tmp_path / "m.csv"
    assert synth.main(["--robot", ROBOT, "--out", str(meas), "--truth", str(tmp_path / "t.yaml"),
                       "--points", "41"]) == 0
    capsys.readouterr()
    assert identify.main(["--robot", ROBOT, "--measurements", str(meas), "--out-robot",
                          str(tmp_path / "c.yaml"), "--holdout", "0.99"]) == 2
    line = _one_error_line(capsys)
    assert "holdout fraction 0.99 of 42 points holds out 42" in line and "at most 39" in line, line
    assert not (tmp_path / "c.yaml").exists()


# ------------------------------------------------------------------ output and input names

def _fk(tmp_path, out: str) -> int:
    (tmp_path / "j.csv").write_text(JOINTS + "0,0,0,0,0,0\n")
    return fk.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out", out])


@pytest.mark.parametrize("length", [256, 300, 255, 251])
def test_an_output_name_too_long_for_its_temporary_file_fails_before_the_work(tmp_path, capsys, length):
    """The temporary file .NAME.tmp is 5 bytes longer: 251..255-byte names used to pass the
    check and fail after the work; longer ones were an OSError traceback."""
    assert _fk(tmp_path, str(tmp_path / ("a" * length))) == 2
    line = _one_error_line(capsys)
    assert "--out: name 'aaaa" in line and f"is {length} bytes" in line and "allows 255" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j.csv"]


def test_the_longest_output_name_that_fits_is_written(tmp_path):
    out = tmp_path / ("a" * 250)
    assert _fk(tmp_path, str(out)) == 0
    assert out.read_text().startswith("q1,")


def test_a_folder_name_too_long_in_an_output_path_is_one_line(tmp_path, capsys):
    assert _fk(tmp_path, str(tmp_path / ("d" * 300) / "p.csv")) == 2
    assert "--out: folder name 'dddd" in _one_error_line(capsys)


@pytest.mark.parametrize("args", [["--robot", "e" * 300], ["--joints", "e" * 300]])
def test_an_input_name_too_long_is_one_line(tmp_path, capsys, args):
    (tmp_path / "j.csv").write_text(JOINTS + "0,0,0,0,0,0\n")
    argv = {"--robot": ROBOT, "--joints": str(tmp_path / "j.csv"), "--out": str(tmp_path / "o.csv")}
    argv[args[0]] = str(tmp_path / args[1])
    assert fk.main([x for kv in argv.items() for x in kv]) == 2
    assert "eeee" in _one_error_line(capsys)


def test_a_session_name_too_long_is_one_line(tmp_path, capsys):
    assert replay.main([str(tmp_path / ("s" * 300))]) == 2
    assert "SESSION: name 'ssss" in _one_error_line(capsys)


def test_an_output_file_with_a_trailing_slash_is_refused(tmp_path, capsys, monkeypatch):
    """``--out newdir/`` means a folder; it used to write a file named ``newdir``."""
    monkeypatch.chdir(tmp_path)
    assert _fk(tmp_path, "newdir/") == 2
    assert "--out newdir/: ends with a slash, so it names a folder" in _one_error_line(capsys)
    assert not (tmp_path / "newdir").exists()


def test_an_input_file_with_a_trailing_slash_is_refused(tmp_path, capsys):
    assert _fk_robot(tmp_path, ROBOT + "/") == 2
    assert "ends with a slash, so it names a folder" in _one_error_line(capsys)


def _fk_robot(tmp_path, robot: str) -> int:
    (tmp_path / "j.csv").write_text(JOINTS + "0,0,0,0,0,0\n")
    return fk.main(["--robot", robot, "--joints", str(tmp_path / "j.csv"), "--out", str(tmp_path / "o.csv")])


# ------------------------------------------------------------------ the whole cell first

def _bad_cell(tmp_path, section: str, key: str, value) -> str:
    """The shipped simulated cell with ``section.key = value``, its files by absolute path."""
    import yaml

    cell = yaml.safe_load(SIM_CELL.read_text())
    cell["robot"], cell["board"] = ROBOT, str(ROOT / "boards" / "default.yaml")
    cell["camera"]["simulated_model"] = str(ROOT / "cameras" / "sim-1080p-120.yaml")
    cell["controller"]["map"] = str(ROOT / "controllers" / "default-modbus.yaml")
    target = cell[section]
    *parents, last = key.split(".")
    for p in parents:
        target = target[p]
    target[last] = value
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return str(path)


LATE = {  # each was caught after the session folder existed, or not at all (issue 23: 4, 5, 11)
    "safety.max_step_deg 0": ("safety", "max_step_deg", 0, "expected a number >= 0.001"),
    "safety.max_joint_speed_deg_s 0.001": ("safety", "max_joint_speed_deg_s", 0.001, "expected a number >= 0.1"),
    "safety.move_timeout_s 1e9": ("safety", "move_timeout_s", 1e9, "<= 3600"),
    "controller.port 70000": ("controller", "port", 70000, "expected an integer <= 65535"),
    "controller.timeout_s nan": ("controller", "timeout_s", float("nan"), "expected a finite number"),
    "controller.poll_period_s 1e9": ("controller", "poll_period_s", 1e9, "<= 1.0"),
    "controller.extra nan": ("controller", "reconnect_attempts", [float("nan")], "expected"),
    "camera.settings.width 100000": ("camera", "settings.width", 100000, "expected an integer <= 16384"),
    "camera.settings.width 1280": ("camera", "settings.width", 1280, "differ from the simulated sensor's 1920x1080"),
    "camera.capture_timeout_s 1e9": ("camera", "capture_timeout_s", 1e9, "<= 60"),
    "simulation.board_yaw_deg nan": ("simulation", "board_yaw_deg", float("nan"), "expected a finite number"),
    "simulation.image.blur_px nan": ("simulation", "image.blur_px", float("nan"), "expected a finite number"),
    "simulation.time_scale 1e9": ("simulation", "time_scale", 1e9, "<= 10000"),
    "routine.settle_s 1e9": ("routine", "settle_s", 1e9, "expected a number <= 60"),
    "routine.sphere.radius_mm 1e9": ("routine", "sphere.radius_mm", 1e9, "<= 2000"),
    "routine.sphere.distance_mm 1e9": ("routine", "sphere.distance_mm", 1e9, "<= 5000"),
}


@pytest.mark.parametrize("what", sorted(LATE))
def test_a_bad_cell_value_is_exit_2_before_anything_is_created(tmp_path, capsys, monkeypatch, what):
    from armcal.tools import run

    section, key, value, words = LATE[what]
    cell = _bad_cell(tmp_path, section, key, value)
    monkeypatch.chdir(tmp_path)
    assert run.main(["--cell", cell, "--yes", "--quiet"]) == 2
    line = _one_error_line(capsys)          # one line: no "session is kept", no --resume hint
    assert f"{section}." in line and words in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cell.yaml"]


# ------------------------------------------------------------------ robot files

@pytest.mark.parametrize("key, value", [("a", 1e308), ("d", -1e5), ("alpha", 1e6), ("theta_offset", 1e308)])
def test_a_robot_number_outside_its_range_is_one_line_for_every_command(tmp_path, capsys, key, value):
    """a: 1e308 was a LinAlgError traceback in identify, synth and compensate, and fk wrote
    x = -1.7e308 with exit 0 (issue 23: 6)."""
    import yaml

    from armcal.tools import compensate

    robot = yaml.safe_load(open(ROBOT).read())
    robot["joints"][1][key] = value
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(robot, sort_keys=False))
    (tmp_path / "j.csv").write_text(JOINTS + "0,0,0,0,0,0\n")
    (tmp_path / "t.csv").write_text("x,y,z,rx_rad,ry_rad,rz_rad\n600,0,400,3.14159,0,0\n")
    out = str(tmp_path / "out")
    for module, argv in ((fk, ["--robot", str(bad), "--joints", str(tmp_path / "j.csv"), "--out", out]),
                         (synth, ["--robot", str(bad), "--out", out, "--truth", out + ".yaml"]),
                         (compensate, ["--robot", str(bad), "--nominal", ROBOT, "--targets", str(tmp_path / "t.csv"),
                                       "--out", out])):
        assert module.main(argv) == 2, module
        assert f"bad.yaml: joints[1].{key}: expected a number" in _one_error_line(capsys)
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir())


@pytest.mark.parametrize("row, col, value, words", [
    (0, 0, 1e9, "fx = 1e+09 px: expected a value in [1, 1e+06]"),
    (1, 1, 0.5, "fy = 0.5 px"),
    (0, 2, 5000.0, "cx = 5000 px: expected a value in [-640, 1280]"),
    (1, 2, -900.0, "cy = -900 px"),
    (0, 1, 2000.0, "skew = 2000 px"),
])
def test_a_camera_matrix_entry_outside_its_range_names_it(row, col, value, words):
    """fx, fy, cx, cy and the skew each have a range (docs/inputs.md): a focal length in the
    millions of px or a principal point outside the image is a unit mistake, not a camera."""
    from armcal.calibration.vision.camera_model import CameraModel

    data = {"image_size": [640, 480], "camera_matrix": [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0, 0, 1]],
            "dist_coeffs": [0.0] * 5}
    data["camera_matrix"][row][col] = value
    with pytest.raises(ConfigError) as err:
        CameraModel.from_dict(data, "cam.yaml")
    assert str(err.value).startswith("cam.yaml: camera_matrix: ") and words in str(err.value), str(err.value)
