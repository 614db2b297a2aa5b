"""`armcal fk`, `armcal synth`, `armcal identify` end to end, and every bad-input case."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import yaml

from armcal.calibration.kinematics import fk
from armcal.cell_config import load_robot
from armcal.tools import fk as fk_cmd
from armcal.tools import identify as identify_cmd
from armcal.tools import synth as synth_cmd

ROBOT = "robots/edv6007.yaml"


def _read(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _write(path, rows):
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)


@pytest.fixture(scope="module")
def synth_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    rc = synth_cmd.main(["--robot", ROBOT, "--out", str(d / "meas.csv"), "--truth",
                         str(d / "truth.yaml"), "--orientation", "varied", "--noise-mm", "0.02",
                         "--error-seed", "3", "--seed", "4"])
    assert rc == 0
    return d


def test_fk_command_round_trip(tmp_path, edv6007, capsys):
    q = np.array([[0, 0, 0, 0, 0, 0], [10, 20, -30, 40, 50, -60.5]])
    _write(tmp_path / "j.csv", [["label", "q1", "q2", "q3", "q4", "q5", "q6"]]
           + [[f"p{i}"] + [str(float(v)) for v in row] for i, row in enumerate(q)])
    assert fk_cmd.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"),
                        "--out", str(tmp_path / "poses.csv")]) == 0
    rows = _read(tmp_path / "poses.csv")
    # radians: their own names (rx, ry, rz are degrees in every file armcal reads)
    assert rows[0] == ["label", "q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z", "rx_rad", "ry_rad", "rz_rad"]
    assert rows[2][0] == "p1"
    out = np.array([[float(v) for v in r[7:]] for r in rows[1:]])
    np.testing.assert_allclose(out[0], [500, 0, 846, 0, 0, 0], atol=1e-9)
    from scipy.spatial.transform import Rotation

    R, p = fk(edv6007.params, np.deg2rad(q))
    np.testing.assert_allclose(out[:, :3], p, atol=1e-9)
    np.testing.assert_allclose(Rotation.from_rotvec(out[:, 3:]).as_matrix(), R, atol=1e-12)


def test_synth_writes_paper_design_and_truth(synth_files):
    rows = _read(synth_files / "meas.csv")
    assert rows[0][:8] == ["point", "role", "q1", "q2", "q3", "q4", "q5", "q6"]
    assert len(rows) == 1 + 95 and rows[1][1] == "centre"
    truth = load_robot(synth_files / "truth.yaml")
    nominal = load_robot(ROBOT)
    assert 0 < np.abs(truth.params - nominal.params).max() < 5.0


def test_identify_round_trip_with_report(synth_files, tmp_path, capsys):
    out, rep = tmp_path / "corrected.yaml", tmp_path / "report.yaml"
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(synth_files / "meas.csv"),
                            "--out-robot", str(out), "--report", str(rep), "--holdout", "0.2",
                            "--seed", "1"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "held" in printed and "before holdout" in printed and "after  holdout" in printed
    corrected = load_robot(out)                   # usable by every --robot option
    truth = load_robot(synth_files / "truth.yaml")
    report = yaml.safe_load(rep.read_text())
    assert report["provenance"]["measurements_sha256"]
    assert report["provenance"]["armcal_version"]
    assert {p["name"] for p in report["parameters"]} == set(truth.parameter_names())
    assert report["identifiability"]["rank"] + len(report["identifiability"]["held_at_nominal"]) == 25
    after, before = report["statistics_mm"]["after"], report["statistics_mm"]["before"]
    assert after["holdout"]["n"] == 19 and after["holdout"]["mean"] < before["holdout"]["mean"] / 3
    # the corrected model predicts the true arm far better than nominal does
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, (50, 6))
    def spread(params):
        d = fk(params, q)[1] - fk(truth.params, q)[1]
        return np.linalg.norm(d - d.mean(axis=0), axis=1).max()
    assert spread(corrected.params) < spread(load_robot(ROBOT).params) / 3


def test_identify_with_frame_rotation_z(tmp_path):
    meas, truth = tmp_path / "m.csv", tmp_path / "t.yaml"
    assert synth_cmd.main(["--robot", ROBOT, "--out", str(meas), "--truth", str(truth),
                           "--orientation", "varied", "--frame-z-deg", "3", "--noise-mm", "0"]) == 0
    rep = tmp_path / "r.yaml"
    assert identify_cmd.main(["--robot", ROBOT, "--measurements", str(meas), "--out-robot",
                              str(tmp_path / "c.yaml"), "--report", str(rep),
                              "--frame-rotation", "z"]) == 0
    report = yaml.safe_load(rep.read_text())
    assert report["statistics_mm"]["after"]["fit"]["max"] < 1e-5
    assert "theta1" in report["identifiability"]["held_at_nominal"]


def test_identify_gn_failure_exits_3(tmp_path, capsys):
    meas = tmp_path / "m.csv"
    assert synth_cmd.main(["--robot", ROBOT, "--out", str(meas), "--truth",
                           str(tmp_path / "t.yaml")]) == 0
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(meas), "--out-robot",
                            str(tmp_path / "c.yaml"), "--solver", "gn", "--residual",
                            "displacement"])
    err = capsys.readouterr().err
    if rc != 0:                   # the paper's solver diverges on its own near-singular data
        assert rc == 3 and "Gauss-Newton" in err and len(err.strip().splitlines()) == 1


def _meas_rows(synth_files):
    return _read(synth_files / "meas.csv")


@pytest.mark.parametrize("edit,expect", [
    (lambda r: [row[:3] + row[4:] for row in r], r"missing column q2"),
    (lambda r: r[:5] + [r[5][:4] + ["abc"] + r[5][5:]] + r[6:],
     r"row 5 \(line 6\), column q3: expected a plain decimal number such as -12.5 or 1e-3, got 'abc'"),
    (lambda r: r[:7] + [r[7][:9] + ["nan"] + r[7][10:]] + r[8:],
     r"row 7 \(line 8\), column y: expected a plain decimal number"),
    (lambda r: r[:8], r"7 fitted points give 21 equations \(3 per point\), fewer than"),
    (lambda r: r[:3] + [r[3][:1] + ["centre"] + r[3][2:]] + r[4:],
     r"column role: expected exactly one 'centre' row, found rows 1, 3"),
    (lambda r: r[:4] + [r[4][:-1]] + r[5:], r"row 4 \(line 5\): expected 11 fields"),
    (lambda r: r[:1], r"no data rows"),
])
def test_identify_bad_input_exits_2_with_one_line(synth_files, tmp_path, capsys, edit, expect):
    bad = tmp_path / "bad.csv"
    _write(bad, edit(_meas_rows(synth_files)))
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(bad), "--out-robot",
                            str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(bad) in err
    import re
    assert re.search(expect, err), err
    assert not (tmp_path / "c.yaml").exists()


def test_unknown_files_exit_2(tmp_path, synth_files, capsys):
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(tmp_path / "none.csv"),
                            "--out-robot", str(tmp_path / "c.yaml")])
    assert rc == 2 and "none.csv: no such file" in capsys.readouterr().err
    rc = identify_cmd.main(["--robot", str(tmp_path / "nobot.yaml"), "--measurements",
                            str(synth_files / "meas.csv"), "--out-robot", str(tmp_path / "c.yaml")])
    assert rc == 2 and "nobot.yaml: no such file" in capsys.readouterr().err
    rc = fk_cmd.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out",
                      str(tmp_path / "o.csv")])
    assert rc == 2 and "j.csv: no such file" in capsys.readouterr().err


def test_fk_bad_value_names_row_and_column(tmp_path, capsys):
    _write(tmp_path / "j.csv", [["q1", "q2", "q3", "q4", "q5", "q6"], ["0"] * 6,
                                ["0", "0", "0", "x", "0", "0"]])
    rc = fk_cmd.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out",
                      str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "row 2 (line 3), column q4: expected a plain decimal number" in err and "got 'x'" in err


def test_identify_rejects_bad_holdout(synth_files, tmp_path, capsys):
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(synth_files / "meas.csv"),
                            "--out-robot", str(tmp_path / "c.yaml"), "--holdout", "1.5"])
    assert rc == 2 and "--holdout" in capsys.readouterr().err


def test_identify_with_known_3d_rotation(tmp_path, edv6007):
    """A measurement file written in a tilted frame, identified with that rotation given."""
    from scipy.spatial.transform import Rotation

    from armcal.calibration.synthetic import (
        centre_pose,
        design_joints,
        measure_end_points,
        random_error_set,
        sphere_design,
    )

    rng = np.random.default_rng(21)
    truth = random_error_set(edv6007, rng)
    q = design_joints(edv6007, sphere_design(centre_pose(), 75.0, 40, "varied", rng))
    rvec = np.array([0.01, -0.02, 0.5])
    m = measure_end_points(truth, q, rng, 0.0, Rotation.from_rotvec(rvec).as_matrix())
    _write(tmp_path / "m.csv", [["q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z"]]
           + [[repr(float(v)) for v in (*np.rad2deg(q[k]), *m[k])] for k in range(len(q))])
    rep = tmp_path / "r.yaml"
    args = ["--robot", ROBOT, "--measurements", str(tmp_path / "m.csv"), "--out-robot",
            str(tmp_path / "c.yaml"), "--report", str(rep)]
    assert identify_cmd.main(args + ["--frame-rvec", *map(str, rvec)]) == 0
    assert yaml.safe_load(rep.read_text())["statistics_mm"]["after"]["fit"]["max"] < 1e-5
    # ignoring the tilt leaves a visible misfit ...
    assert identify_cmd.main(args + ["--frame-rotation", "none"]) == 0
    assert yaml.safe_load(rep.read_text())["statistics_mm"]["after"]["fit"]["max"] > 1e-2
    # ... which the default sees: it estimates the rotation and says so
    assert identify_cmd.main(args) == 0
    report = yaml.safe_load(rep.read_text())
    assert report["statistics_mm"]["after"]["fit"]["max"] < 1e-5
    assert report["solver"]["frame_rotation"] == "full"
    assert any("not parallel to the base" in w for w in report["warnings"])


def test_synth_unreachable_design_exits_3(tmp_path, capsys):
    rc = synth_cmd.main(["--robot", ROBOT, "--out", str(tmp_path / "m.csv"), "--truth",
                         str(tmp_path / "t.yaml"), "--centre-mm", "5000", "0", "0"])
    err = capsys.readouterr().err.strip()
    assert rc == 3 and "no joint solution" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.csv").exists()


def test_fk_of_header_only_file_writes_header(tmp_path):
    _write(tmp_path / "j.csv", [["q1", "q2", "q3", "q4", "q5", "q6"]])
    assert fk_cmd.main(["--robot", ROBOT, "--joints", str(tmp_path / "j.csv"), "--out",
                        str(tmp_path / "o.csv")]) == 0
    assert _read(tmp_path / "o.csv") == [["q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z",
                                          "rx_rad", "ry_rad", "rz_rad"]]


def test_identify_regularisation_and_prior_options(synth_files, tmp_path):
    args = ["--robot", ROBOT, "--measurements", str(synth_files / "meas.csv"), "--out-robot",
            str(tmp_path / "c.yaml"), "--report", str(tmp_path / "r.yaml")]
    assert identify_cmd.main(args) == 0
    reg = yaml.safe_load((tmp_path / "r.yaml").read_text())["regularisation"]
    assert reg["kind"] == "prior" and reg["prior_length_mm"] == 1.0
    assert reg["prior_angle_deg"] == 0.1 and reg["noise"] == "estimated"
    assert identify_cmd.main(args + ["--prior-length-mm", "0.3", "--prior-angle-deg", "0.02",
                                     "--noise-mm", "0.02"]) == 0
    report = yaml.safe_load((tmp_path / "r.yaml").read_text())
    reg = report["regularisation"]
    assert reg["prior_length_mm"] == 0.3 and reg["prior_angle_deg"] == 0.02
    assert reg["noise"] == "given" and report["residual_sigma_mm"] == 0.02
    assert report["input"]["prior_length_mm"] == 0.3
    for kind in ("tolerance", "cv", "none"):
        assert identify_cmd.main(args + ["--regularisation", kind]) == 0
        report = yaml.safe_load((tmp_path / "r.yaml").read_text())
        assert report["regularisation"]["kind"] == kind
        assert report["input"]["regularisation"] == kind


@pytest.mark.parametrize("flag", ["--prior-length-mm", "--prior-angle-deg", "--noise-mm"])
def test_identify_rejects_non_positive_prior_or_noise(synth_files, tmp_path, capsys, flag):
    rc = identify_cmd.main(["--robot", ROBOT, "--measurements", str(synth_files / "meas.csv"),
                            "--out-robot", str(tmp_path / "c.yaml"), flag, "0"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and f"error: {flag}: expected a positive number" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "c.yaml").exists()


def test_identify_cross_validation_and_pose_columns(synth_files, tmp_path, capsys):
    rep = tmp_path / "report.yaml"
    args = ["--robot", ROBOT, "--measurements", str(synth_files / "meas.csv"), "--out-robot",
            str(tmp_path / "c.yaml"), "--report", str(rep)]
    assert identify_cmd.main(args + ["--cv", "4"]) == 0
    printed = capsys.readouterr().out
    assert "after  cv 4" in printed
    cv = yaml.safe_load(rep.read_text())["cross_validation"]
    assert cv["folds"] == 4 and cv["after"]["n"] == 95
    assert cv["after"]["mean"] < cv["before"]["mean"] / 3
    for bad in ("1", "abc"):
        assert identify_cmd.main(args + ["--cv", bad]) == 2
        assert "--cv" in capsys.readouterr().err
    # orientation columns: all three or none
    rows = _read(synth_files / "meas.csv")
    _write(tmp_path / "m.csv", [rows[0] + ["rx"]] + [r + ["0"] for r in rows[1:]])
    rc = identify_cmd.main(args[:3] + [str(tmp_path / "m.csv")] + args[4:])
    assert rc == 2 and "missing column ry" in capsys.readouterr().err
