"""``armcal solve --poses`` end to end: rendered ChArUco views written as PNG files and read
back through OpenCV, flange poses in a CSV, both setups; the transforms recovered within
their standard errors, the outputs, and the bad inputs and hand-eye mistakes it refuses."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from armcal.calibration.joint.pose_model import SETUPS
from armcal.calibration.joint.pose_synthetic import PoseTruth, synthetic_pose_views
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.target_files import target_png
from armcal.cell_config import load_yaml
from armcal.drivers.sim.target_render import render_print_view
from armcal.tools.measure import load_target
from armcal.tools.solve import main

BOARD = "boards/charuco-5x7.yaml"
CAMERA = CameraModel((1280, 960), [[1100, 0, 639.5], [0, 1100, 479.5], [0, 0, 1]], [0, 0, 0, 0, 0])


def _record(folder, setup, seed=3, n=14):
    """Render ``n`` views of the shipped ChArUco target; write obs.csv (rotation vectors)."""
    target = load_target(BOARD)
    png, origin, ppm = target_png(target, 8)
    rng = np.random.default_rng(seed)
    truth = PoseTruth.draw(setup, CAMERA, rng)
    points = target.object_points()
    data, T_true = synthetic_pose_views(truth, points, n, rng, pose_noise_mm=0.2, pose_noise_deg=0.02,
                                        pixel_noise_px=0.0, distance_mm=(350, 550), tilt_deg=25,
                                        min_points=len(points))
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for v in range(n):
        if setup == "eye-in-hand":
            T_cam_target = truth.T_L @ np.linalg.inv(T_true[v]) @ truth.T_R
        else:
            T_cam_target = truth.T_L @ T_true[v] @ truth.T_R
        img = render_print_view(png, ppm, origin, CAMERA.camera_matrix, np.linalg.inv(T_cam_target),
                                CAMERA.image_size, blur_px=0.6, noise_sigma=1.5,
                                rng=np.random.default_rng(100 + v))
        assert cv2.imwrite(str(folder / f"v{v:02d}.png"), img)
        T = data.T_base_flange[v]
        rows.append([f"v{v:02d}.png", *T[:3, 3], *np.rad2deg(Rotation.from_matrix(T[:3, :3]).as_rotvec())])
    _write(folder / "obs.csv", ["image", "x", "y", "z", "rx", "ry", "rz"], rows)
    return truth, data.T_base_flange


def _write(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


# The tests read the module's ``recorded`` views: under xdist (make test) they run on one worker,
# which renders them once per setup.
pytestmark = pytest.mark.xdist_group("solve_poses_recorded")


@pytest.fixture(scope="module", params=SETUPS)
def recorded(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(request.param)
    truth, T = _record(folder, request.param)
    return request.param, folder, truth, T


def _args(folder, obs, out, setup, *extra):
    return ["--poses", "--setup", setup, "--board", BOARD, "--observations", str(obs), "--out", str(out),
            "--holdout-folds", "2", *extra]


def test_solve_poses_recovers_the_setups_transforms(recorded, tmp_path, capsys):
    setup, folder, truth, _ = recorded
    out = tmp_path / "out"
    assert main(_args(folder, folder / "obs.csv", out, setup, "--holdout-folds", "3")) == 0
    printed = capsys.readouterr().out
    sol = load_yaml(out / "solution.yaml")
    names = ("T_flange_cam", "T_base_target") if setup == "eye-in-hand" else ("T_base_cam", "T_flange_target")
    true = {names[0]: np.linalg.inv(truth.T_L), names[1]: truth.T_R}
    for name in names:
        assert name in printed
        entry = sol[name]
        T = np.array(entry["matrix"])
        np.testing.assert_allclose(T[:3, 3], entry["translation_mm"])
        err = T[:3, 3] - true[name][:3, 3]
        sd = np.array(entry["std_translation_mm"])
        assert np.all(np.abs(err) < 4 * sd + 0.05), (name, err, sd)
        rot = np.rad2deg(np.linalg.norm(Rotation.from_matrix(true[name][:3, :3].T @ T[:3, :3]).as_rotvec()))
        assert rot < 4 * np.linalg.norm(entry["std_rotation_deg"]) + 0.02, (name, rot, entry["std_rotation_deg"])
    cam = CameraModel.from_dict(load_yaml(out / "camera.yaml"), "camera.yaml")
    assert cam.fx == pytest.approx(1100, rel=3e-3)
    held = sol["held_out"]
    assert held["folds"] == 3 and 0 < held["rms_px"] < 5
    assert 0.5 < held["predicted_rms_px"] / held["rms_px"] < 2.0
    with open(out / "views.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 14
    assert (out / "report.md").read_text().startswith("# armcal solve --poses")
    assert "held-out views" in printed


def _rewrite(folder, name, edit):
    with open(folder / "obs.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, rows = edit(rows[0], rows[1:])
    _write(folder / name, header, rows)
    return folder / name


def test_the_full_pose_error_model_is_an_option(recorded, tmp_path):
    setup, folder, truth, _ = recorded
    out = tmp_path / "full"
    assert main(_args(folder, folder / "obs.csv", out, setup, "--pose-error-model", "full")) == 0
    sol = load_yaml(out / "solution.yaml")
    assert sol["provenance"]["pose_error_model"] == "full"
    name = "T_flange_cam" if setup == "eye-in-hand" else "T_base_cam"
    T = np.array(sol[name]["matrix"])
    rot = np.rad2deg(np.linalg.norm(Rotation.from_matrix(np.linalg.inv(truth.T_L)[:3, :3].T @ T[:3, :3]).as_rotvec()))
    assert rot < 4 * np.linalg.norm(sol[name]["std_rotation_deg"]) + 0.02


def test_metres_and_inverted_poses_are_named_and_refused(recorded, tmp_path, capsys):
    setup, folder, _, T = recorded

    def metres(header, rows):
        return header, [[r[0], *(float(v) / 1000 for v in r[1:4]), *r[4:]] for r in rows]

    def inverted(header, rows):
        out = []
        for r, Tv in zip(rows, T, strict=True):
            Ti = np.linalg.inv(Tv)
            out.append([r[0], *Ti[:3, 3], *np.rad2deg(Rotation.from_matrix(Ti[:3, :3]).as_rotvec())])
        return header, out

    for edit, word in ((metres, "metres"), (inverted, "T_flange_base")):
        obs = _rewrite(folder, f"{edit.__name__}.csv", edit)
        assert main(_args(folder, obs, tmp_path / edit.__name__, setup)) == 2
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / edit.__name__).exists()


def test_quaternion_rows_are_read_and_a_non_unit_one_is_refused(recorded, tmp_path, capsys):
    setup, folder, _, T = recorded
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()              # x, y, z, w

    def quats(header, rows, scale=1.0):
        out = [[r[0], *r[1:4], *(scale * q[k, [3, 0, 1, 2]])] for k, r in enumerate(rows)]
        return ["image", "x", "y", "z", "qw", "qx", "qy", "qz"], out

    obs = _rewrite(folder, "quat.csv", quats)
    assert main(_args(folder, obs, tmp_path / "q", setup)) == 0
    bad = _rewrite(folder, "quat-bad.csv", lambda h, r: quats(h, r, 1.01))
    assert main(_args(folder, bad, tmp_path / "qb", setup)) == 2
    assert "not a rotation" in capsys.readouterr().err


def test_mixed_columns_and_a_target_not_seen_are_input_errors(recorded, tmp_path, capsys):
    setup, folder, _, _ = recorded
    mixed = _rewrite(folder, "mixed.csv", lambda h, r: (h + ["q1"], [row + ["0"] for row in r]))
    assert main(_args(folder, mixed, tmp_path / "m", setup)) == 2
    assert "both joint columns" in capsys.readouterr().err
    blank = folder / "blank"
    blank.mkdir(exist_ok=True)
    for k in range(4):
        cv2.imwrite(str(blank / f"b{k}.png"), np.full((960, 1280), 128, np.uint8))
    _write(blank / "obs.csv", ["image", "x", "y", "z", "rx", "ry", "rz"],
           [[f"b{k}.png", 0, 0, 500, 0, 0, 0] for k in range(4)])
    assert main(_args(blank, blank / "obs.csv", tmp_path / "b", setup)) == 2
    err = capsys.readouterr().err
    assert "detected in only 0 of 4 images" in err


def test_joint_rows_with_pose_columns_are_refused(tmp_path, capsys):
    obs = tmp_path / "obs.csv"
    _write(obs, ["image", *(f"q{i}" for i in range(1, 7)), "x"], [["a.png", 0, 0, 0, 0, 0, 0, 1]])
    code = main(["--robot", "robots/edv6007.yaml", "--board", "boards/default.yaml", "--observations", str(obs),
                 "--out", str(tmp_path / "o")])
    assert code == 2
    assert "both joint columns" in capsys.readouterr().err


def test_solution_yaml_is_plain_yaml(recorded, tmp_path):
    setup, folder, _, _ = recorded
    out = tmp_path / "plain"
    assert main(_args(folder, folder / "obs.csv", out, setup)) == 0
    text = (out / "solution.yaml").read_text()
    assert "!!python" not in text
    assert yaml.safe_load(text)["setup"] == setup
