"""``armcal solve`` through main(argv): rendered images of a known cell, real files."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
import yaml

from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints
from armcal.calibration.kinematics import fk, fk_matrix
from armcal.drivers.sim.render import render_view
from armcal.tools.solve import main

ROBOT = "robots/edv6007.yaml"
CAMERA = "cameras/sim-1080p-120.yaml"
BOARD = "boards/default.yaml"
MOUNT = "35,5,-45,180,0,0"


# The tests read the module's ``recorded`` views: under xdist (make test) they run on one worker,
# which renders them once.
pytestmark = pytest.mark.xdist_group("cli_solve_recorded")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, layout, camera):
    """12 rendered views of a perfect print at known joints: OBS.csv and PNGs in one folder."""
    from armcal.cell_config import ROOT, load_robot

    robot = load_robot(ROOT / ROBOT)
    rng = np.random.default_rng(4)
    truth = SyntheticTruth.default(robot, rng, camera, layout, geometry=(0, 0, 0, 0, 0))
    q = design_joints(truth, layout, 12, rng, max_tilt_deg=30, max_roll_deg=60)
    folder = tmp_path_factory.mktemp("views")
    T_board_cam = np.linalg.inv(truth.T_base_board) @ fk_matrix(truth.robot.params, q) \
        @ truth.T_flange_cam
    with open(folder / "obs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image", "q1", "q2", "q3", "q4", "q5", "q6", "note"])
        for k, (T, qk) in enumerate(zip(T_board_cam, q, strict=True)):
            img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=1.0,
                              rng=np.random.default_rng(k))
            cv2.imwrite(str(folder / f"v{k:02d}.png"), img)
            w.writerow([f"v{k:02d}.png"] + [repr(float(v)) for v in np.rad2deg(qk)] + ["x"])
    return folder, truth, robot, q


def _copy_csv(src, dst, edit):
    rows = list(csv.reader(open(src)))
    edit(rows)
    with open(dst, "w", newline="") as f:
        csv.writer(f).writerows(rows)


def _args(folder, obs, out, *extra):
    return ["--robot", ROBOT, "--camera", CAMERA, "--board", BOARD, "--observations", str(obs),
            "--out", str(out), "--mount-guess", MOUNT, *extra]


def test_solve_writes_a_loadable_calibration(recorded, tmp_path, capsys):
    folder, truth, robot, q = recorded
    out = tmp_path / "out"
    assert main(_args(folder, folder / "obs.csv", out, "--board-measured-mm", "1140.1,739.9",
                      "--board-measured-sigma-mm", "0.3")) == 0
    for name in ("corrected.yaml", "camera.yaml", "solution.yaml", "report.md",
                 "residuals_per_view.png", "residuals_image.png", "residuals_board.png"):
        assert (out / name).is_file(), name
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_robot, load_yaml

    corrected = load_robot(out / "corrected.yaml")
    cam = CameraModel.from_dict(load_yaml(out / "camera.yaml"), "camera.yaml")
    assert abs(cam.fx - 554.26) < 1.0
    sol = yaml.safe_load((out / "solution.yaml").read_text())
    assert sol["residuals"]["rms_px"] < 0.1
    assert sol["predicted_position_error_mm"]["p95_mm"] > 0
    assert set(sol["T_flange_cam"]) >= {"translation_mm", "rotation_deg", "std_error_translation_mm"}
    assert len(sol["residuals"]["per_view_rms_px"]) == 12
    # the corrected arm moves the camera like the true one (relative camera positions)
    T_est = fk_matrix(corrected.params, q)[:, :3, 3]
    T_true = fk_matrix(truth.robot.params, q)[:, :3, 3]
    T_nom = fk(robot.params, q)[1]
    def spread(a, b):
        return np.linalg.norm((a - a.mean(0)) - (b - b.mean(0)), axis=1).mean()
    assert spread(T_est, T_true) < spread(T_nom, T_true)
    text = capsys.readouterr().out
    assert "predicted position error" in text and "reprojection RMS" in text


@pytest.mark.parametrize("edit, expected", [
    (lambda rows: rows[0].__setitem__(3, "qq3"), "header: missing column q3"),
    (lambda rows: rows[3].__setitem__(2, "abc"), "row 3 (line 4), column q2: expected a plain decimal number"),
    (lambda rows: rows[2].__setitem__(0, "missing.png"), "row 2 (line 3), column image"),
    (lambda rows: rows[5].__setitem__(4, "400"), "row 5 (line 6), column q4"),
    (lambda rows: rows[4].__setitem__(1, "nan"), "row 4 (line 5), column q1: expected a plain decimal number"),
])
def test_bad_observations_name_file_row_and_column(recorded, tmp_path, capsys, edit, expected):
    folder, *_ = recorded
    obs = folder / f"bad-{abs(hash(expected))}.csv"
    _copy_csv(folder / "obs.csv", obs, edit)
    assert main(_args(folder, obs, tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert str(obs) in err and expected in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("extra, expected", [
    (["--board-measured-mm", "1140"], "--board-measured-mm: expected 2"),
    (["--board-measured-mm", "1190,790"], "more than 5 % off"),
    (["--board-measured-mm", "1140,740", "--board-measured-sigma-mm", "0"], "expected a positive"),
    (["--board-measured-sigma-mm", "0.3"], "needs --board-measured-mm"),
])
def test_bad_options_are_refused(recorded, tmp_path, capsys, extra, expected):
    folder, *_ = recorded
    assert main(_args(folder, folder / "obs.csv", tmp_path / "out", *extra)) == 2
    assert expected in capsys.readouterr().err


def test_compliance_takes_the_joints_to_fit(capsys):
    from armcal.tools.solve import _parser

    need = ["--board", "b.yaml", "--observations", "obs.csv", "--out", "out"]
    assert _parser().parse_args(need).compliance is None
    assert _parser().parse_args([*need, "--compliance"]).compliance == (2, 3)
    assert _parser().parse_args([*need, "--compliance", "2"]).compliance == (2,)
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args([*need, "--compliance", "2,4"])
    assert exc.value.code == 2 and "expected joints among 2 and 3" in capsys.readouterr().err


def test_bad_mount_guess(recorded, tmp_path, capsys):
    folder, *_ = recorded
    args = _args(folder, folder / "obs.csv", tmp_path / "out")
    args[args.index("--mount-guess") + 1] = "1,2,3"
    assert main(args) == 2
    assert "--mount-guess: expected 6" in capsys.readouterr().err


def test_a_disturbed_view_is_exit_3_and_named(recorded, tmp_path, capsys):
    folder, *_ = recorded

    def bump(rows):                     # row 7's joint 2 reading 0.1 deg off what was imaged
        rows[7][2] = repr(float(rows[7][2]) + 0.1)
    obs = folder / "bumped.csv"
    _copy_csv(folder / "obs.csv", obs, bump)
    out = tmp_path / "out"
    assert main(_args(folder, obs, out)) == 3
    err = capsys.readouterr().err
    assert "contradicts the corner noise" in err and "view 6 = row 7" in err, err
    assert not out.exists()
