"""Outputs never destroy inputs, and a bad output place fails before any work, and a
closed stdout pipe ends quietly (docs/inputs.md).

Every command that writes is tried with an output that names one of its inputs (the same
path, another spelling of it, a hard link), with an output in a missing folder, a folder
given as a file name and an unwritable place: each is a one-line error, exit 2, with the
inputs byte-identical afterwards and no output or temporary file left behind.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armcal.cell_config import ROOT
from armcal.tools import board, camera, compensate, fk, identify, measure, replay, run, sim_controller, synth

ROBOT = str(ROOT / "robots" / "edv6007.yaml")
SIM_CELL = ROOT / "cells" / "sim-edv6007.yaml"
UNWRITABLE = "/sys/armcal-test"   # sysfs refuses new files even to root


@pytest.fixture
def files(tmp_path):
    """Small valid inputs of every command, in tmp_path."""
    import cv2

    d = tmp_path
    shutil.copy(ROBOT, d / "robot.yaml")
    (d / "joints.csv").write_text("q1,q2,q3,q4,q5,q6\n0,10,-10,0,20,0\n")
    (d / "targets.csv").write_text("x,y,z,rx_rad,ry_rad,rz_rad\n600,0,400,3.14159,0,0\n")
    assert synth.main(["--robot", ROBOT, "--out", str(d / "meas.csv"), "--truth", str(d / "truth.yaml"),
                       "--points", "20"]) == 0
    cv2.imwrite(str(d / "view.png"), np.full((48, 64), 128, np.uint8))
    shutil.copy(ROOT / "boards" / "default.yaml", d / "spec.yaml")
    shutil.copy(SIM_CELL, d / "cell.yaml")
    return d


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


# (command module, argv builder with the clash) for "an output names an input"
CLASHES = {
    "fk --out = --joints": (fk, lambda d: ["--robot", ROBOT, "--joints", f"{d}/joints.csv",
                                           "--out", f"{d}/joints.csv"]),
    "fk --out = --joints, other spelling": (fk, lambda d: ["--robot", ROBOT, "--joints", f"{d}/joints.csv",
                                                           "--out", f"{d}/./sub/../joints.csv"]),
    "fk --out = hard link of --joints": (fk, lambda d: ["--robot", ROBOT, "--joints", f"{d}/joints.csv",
                                                        "--out", f"{d}/link.csv"]),
    "fk --out = --robot": (fk, lambda d: ["--robot", f"{d}/robot.yaml", "--joints", f"{d}/joints.csv",
                                          "--out", f"{d}/robot.yaml"]),
    "identify --out-robot = --measurements": (identify, lambda d: [
        "--robot", ROBOT, "--measurements", f"{d}/meas.csv", "--out-robot", f"{d}/meas.csv"]),
    "identify --out-robot = --robot": (identify, lambda d: [
        "--robot", f"{d}/robot.yaml", "--measurements", f"{d}/meas.csv", "--out-robot", f"{d}/robot.yaml"]),
    "identify --report = --out-robot": (identify, lambda d: [
        "--robot", ROBOT, "--measurements", f"{d}/meas.csv", "--out-robot", f"{d}/c.yaml", "--report", f"{d}/c.yaml"]),
    "synth --truth = --robot": (synth, lambda d: ["--robot", f"{d}/robot.yaml", "--out", f"{d}/m2.csv",
                                                  "--truth", f"{d}/robot.yaml"]),
    "synth --out = --truth": (synth, lambda d: ["--robot", ROBOT, "--out", f"{d}/x.csv", "--truth", f"{d}/x.csv"]),
    "compensate --out = --targets": (compensate, lambda d: [
        "--robot", ROBOT, "--nominal", ROBOT, "--targets", f"{d}/targets.csv", "--out", f"{d}/targets.csv"]),
    "compensate --out = --nominal": (compensate, lambda d: [
        "--robot", ROBOT, "--nominal", f"{d}/robot.yaml", "--targets", f"{d}/targets.csv", "--out", f"{d}/robot.yaml"]),
    "measure --out = an image": (measure, lambda d: [
        "--camera", "cameras/sim-1080p-120.yaml", "--board", "boards/default.yaml", "--out", f"{d}/view.png",
        f"{d}/view.png"]),
    "camera calibrate --out = an image": (camera, lambda d: [
        "calibrate", "--board", "boards/default.yaml", "--out", f"{d}/view.png", f"{d}/view.png"]),
    "board generate --out holds the spec": (board, lambda d: [
        "generate", "--spec", f"{d}/layout.yaml", "--out", str(d)]),
    "run --session holds the cell": (run, lambda d: ["--cell", f"{d}/cell.yaml", "--session", str(d)]),
    "sim-controller --serial-link = --cell": (sim_controller, lambda d: [
        "--cell", f"{d}/cell.yaml", "--no-modbus", "--serial-link", f"{d}/cell.yaml", "--duration", "0"]),
}


@pytest.mark.parametrize("what", sorted(CLASHES))
def test_an_output_that_names_an_input_is_refused(files, what, capsys):
    module, argv = CLASHES[what]
    os.link(files / "joints.csv", files / "link.csv")
    shutil.copy(files / "spec.yaml", files / "layout.yaml")
    before = _snapshot(files)
    assert module.main(argv(files)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and ("input" in err[0] or "also" in err[0]), err
    assert _snapshot(files) == before


def _outputs(d, place):
    """argv of every command with its (first) output at ``place``."""
    return {
        "fk": (fk, ["--robot", ROBOT, "--joints", f"{d}/joints.csv", "--out", place]),
        "identify --out-robot": (identify, ["--robot", ROBOT, "--measurements", f"{d}/meas.csv", "--out-robot", place]),
        "identify --report": (identify, ["--robot", ROBOT, "--measurements", f"{d}/meas.csv",
                                         "--out-robot", f"{d}/c.yaml", "--report", place]),
        "synth --out": (synth, ["--robot", ROBOT, "--out", place, "--truth", f"{d}/t2.yaml"]),
        "synth --truth": (synth, ["--robot", ROBOT, "--out", f"{d}/m3.csv", "--truth", place]),
        "compensate": (compensate, ["--robot", ROBOT, "--nominal", ROBOT, "--targets", f"{d}/targets.csv",
                                    "--out", place]),
        "measure": (measure, ["--camera", "cameras/sim-1080p-120.yaml", "--board", "boards/default.yaml",
                              "--out", place, f"{d}/view.png"]),
        "camera calibrate": (camera, ["calibrate", "--board", "boards/default.yaml", "--out", place, f"{d}/view.png"]),
    }


@pytest.mark.parametrize("place", ["missing folder", "a folder", "unwritable"])
@pytest.mark.parametrize("command", sorted(_outputs("D", "P")))
def test_a_bad_output_place_fails_first_and_leaves_nothing(files, command, place, capsys):
    target = {"missing folder": f"{files}/nosuch/out.x", "a folder": str(files),
              "unwritable": f"{UNWRITABLE}/out.x"}[place]
    module, argv = _outputs(files, target)[command]
    before = _snapshot(files)
    assert module.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("armcal ") and target in err[0], err
    assert _snapshot(files) == before   # no partial output, no *.tmp


@pytest.mark.parametrize("place", ["a file", "unwritable"])
@pytest.mark.parametrize("command", ["board generate --out", "run --session", "replay --out",
                                     "sim-controller --serial-link"])
def test_a_bad_output_folder_fails_first_and_leaves_nothing(files, tmp_path_factory, command, place, capsys):
    from armcal.drivers.session import SessionRecorder

    session = tmp_path_factory.mktemp("sessions") / "s"
    SessionRecorder.create(session, {"name": "x"}, fsync="never").close()
    target = {"a file": f"{files}/joints.csv", "unwritable": f"{UNWRITABLE}/out"}[place]
    if command == "sim-controller --serial-link" and place == "a file":
        target = str(files)  # a folder where the link should be
    module, argv = {
        "board generate --out": (board, ["generate", "--out", target]),
        "run --session": (run, ["--cell", str(SIM_CELL), "--session", target, "--quiet"]),
        "replay --out": (replay, [str(session), "--out", target, "--quiet"]),
        "sim-controller --serial-link": (sim_controller, ["--cell", str(SIM_CELL), "--no-modbus",
                                                          "--serial-link", target, "--duration", "0"]),
    }[command]
    before = _snapshot(files)
    assert module.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and target in err[0], err
    assert _snapshot(files) == before


def test_a_failed_write_leaves_no_temporary_file(tmp_path):
    from armcal.cell_config import save_yaml
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.csvio import write_table

    (tmp_path / "dir.csv").mkdir()
    with pytest.raises(InputDataError, match="cannot write"):
        write_table(tmp_path / "dir.csv", ["a"], [[1]])
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(InputDataError, match="cannot write"):
        save_yaml({"a": 1}, tmp_path / "dir.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.csv", "dir.yaml"]


def test_compensate_refuses_an_input_column_it_would_replace(files, capsys):
    (files / "t.csv").write_text("x,y,z,rx_rad,ry_rad,rz_rad,ok\n600,0,400,3.14159,0,0,mine\n")
    assert compensate.main(["--robot", ROBOT, "--nominal", ROBOT, "--targets", f"{files}/t.csv",
                            "--out", f"{files}/o.csv"]) == 2
    err = capsys.readouterr().err
    assert "column ok would be overwritten" in err and not (files / "o.csv").exists()


def test_a_closed_stdout_pipe_ends_quietly(files):
    """`armcal fk ... | head -c 1`: no BrokenPipeError traceback, the output file complete."""
    rows = "".join(f"0,{i % 60},-10,0,20,0\n" for i in range(4000))
    (files / "many.csv").write_text("q1,q2,q3,q4,q5,q6\n" + rows)
    code = ("import sys; from armcal.tools.cli import main; sys.exit(main(sys.argv[1:]))")
    for argv in (["fk", "--robot", ROBOT, "--joints", f"{files}/many.csv", "--out", f"{files}/p.csv"],
                 ["--help"]):
        proc = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        proc.stdout.close()   # the reader goes away before the command prints
        err = proc.stderr.read().decode()
        rc = proc.wait()
        assert "Traceback" not in err and "BrokenPipe" not in err, err
        assert rc == 141
    assert len((files / "p.csv").read_text().splitlines()) == 4001


def test_plain_turns_numpy_and_nonfinite_values_into_plain_data():
    """One converter for every YAML and JSON output: numpy types become Python ones, tuples
    lists, keys strings, and a non-finite float text (YAML) or null (strict JSON)."""
    import json

    import numpy as np

    from armcal.cell_config import plain

    data = {1: (np.float64(0.5), np.int32(3), np.bool_(True)), "a": np.array([[1.0, np.nan]]),
            "b": [float("inf"), -np.inf]}
    assert plain(data) == {"1": [0.5, 3, True], "a": [[1.0, "nan"]], "b": ["inf", "-inf"]}
    strict = plain(data, nonfinite="null")
    assert strict["a"] == [[1.0, None]] and strict["b"] == [None, None]
    assert json.loads(json.dumps(strict, allow_nan=False)) == strict
    assert type(plain(np.float32(2.0))) is float and type(plain(np.int64(2))) is int
    with pytest.raises(ValueError, match="nonfinite"):
        plain(1.0, nonfinite="drop")
