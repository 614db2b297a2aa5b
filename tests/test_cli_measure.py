"""``armcal measure`` on real image files: one row per image, bad ones are rows, not crashes."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.cell_config import ROOT, load_yaml, save_yaml
from armcal.drivers.sim.render import look_at, render_view
from armcal.tools.measure import COLUMNS, main

CAMERA = str(ROOT / "cameras" / "sim-1080p-120.yaml")
BOARD = "boards/default.yaml"


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("img")
    layout = board_from_dict(load_yaml(ROOT / "boards" / "default.yaml"), "default.yaml")
    camera = CameraModel.from_dict(load_yaml(CAMERA), CAMERA)
    T = look_at([500.0, 330.0, -290.0], [560.0, 380.0, 0.0])
    good = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(4))
    cv2.imwrite(str(d / "good.png"), good)
    cv2.imwrite(str(d / "blank.png"), np.zeros((1080, 1920), np.uint8))
    cv2.imwrite(str(d / "small.png"), good[:480, :640])
    cv2.imwrite(str(d / "colour.jpg"), cv2.cvtColor(good, cv2.COLOR_GRAY2BGR), [cv2.IMWRITE_JPEG_QUALITY, 98])
    (d / "broken.png").write_bytes(b"not an image at all")
    return d, T


def read_rows(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == COLUMNS
    return [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]


@pytest.mark.parametrize("method, tol_mm", [("window", 0.3), ("all", 0.02)])
def test_rows_for_good_and_bad_images(images, tmp_path, capsys, method, tol_mm):
    d, T = images
    names = ["good.png", "blank.png", "small.png", "broken.png", "missing.png", "colour.jpg"]
    out = tmp_path / "poses.csv"
    rc = main(["--camera", CAMERA, "--board", BOARD, "--out", str(out), "--method", method]
              + [str(d / n) for n in names])
    assert rc == 0
    rows = read_rows(out)
    assert [r["image"] for r in rows] == [str(d / n) for n in names]
    by = {n: r for n, r in zip(names, rows, strict=True)}
    good = by["good.png"]
    assert good["ok"] == "1" and good["reason"] == ""
    xyz = np.array([float(good[k]) for k in "xyz"])
    assert np.linalg.norm(xyz - T[:3, 3]) < tol_mm
    R = cv2.Rodrigues(np.array([float(good[k]) for k in ("rx_rad", "ry_rad", "rz_rad")]))[0]
    assert np.allclose(R, T[:3, :3], atol=2e-4)
    assert int(good["corners"]) >= 50 and 0 < float(good["rms_px"]) < 0.2
    assert by["colour.jpg"]["ok"] == "1"
    for name, words in (("blank.png", "corners"), ("small.png", "640x480"),
                        ("broken.png", "unreadable"), ("missing.png", "no such file")):
        row = by[name]
        assert row["ok"] == "0" and words in row["reason"], (name, row)
        assert row["x"] == "" and row["corners"] == ""
    text = capsys.readouterr()
    assert "2 of 6 images measured" in text.out


def test_bad_camera_yaml_is_one_line_exit_2(images, tmp_path, capsys):
    d, _ = images
    bad = tmp_path / "cam.yaml"
    save_yaml({"image_size": [1920, 1080], "camera_matrix": [[554, 0, 960], [0, 554, 540]],
               "dist_coeffs": [0, 0, 0, 0, 0]}, bad)
    rc = main(["--camera", str(bad), "--board", BOARD, "--out", str(tmp_path / "o.csv"), str(d / "good.png")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "cam.yaml" in err and "camera_matrix" in err
    assert not (tmp_path / "o.csv").exists()


def test_bad_board_yaml_is_one_line_exit_2(images, tmp_path, capsys):
    d, _ = images
    bad = tmp_path / "board.yaml"
    save_yaml({"square_mm": 20, "rows": 37, "cols": 57, "window": [9, 4]}, bad)
    rc = main(["--camera", CAMERA, "--board", str(bad), "--out", str(tmp_path / "o.csv"), str(d / "good.png")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "board.yaml" in err and "window" in err


def test_missing_output_folder(images, tmp_path, capsys):
    d, _ = images
    rc = main(["--camera", CAMERA, "--board", BOARD, "--out", str(tmp_path / "no" / "o.csv"), str(d / "good.png")])
    assert rc == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_dispatch_knows_measure():
    from armcal.tools.cli import COMMANDS

    assert COMMANDS["measure"][0] == "armcal.tools.measure"


def test_a_camera_model_that_does_not_fit_is_warned_about(images, tmp_path, capsys):
    """The model an earlier casual calibration leaves (docs/solve.md): fx, fy +0.3 %, cx +1.5 px,
    k1 -0.035 -> -0.033. The poses are still written, with a warning line."""
    d, _ = images
    model = load_yaml(CAMERA)
    model["camera_matrix"][0][0] *= 1.003
    model["camera_matrix"][1][1] *= 1.003
    model["camera_matrix"][0][2] += 1.5
    model["dist_coeffs"][0] = -0.033
    off = tmp_path / "off.yaml"
    save_yaml(model, off)
    for cam, warned in ((CAMERA, False), (str(off), True)):
        out = tmp_path / "poses.csv"
        assert main(["--camera", cam, "--board", BOARD, "--out", str(out), "--method", "all",
                     str(d / "good.png")]) == 0
        err = capsys.readouterr().err
        assert ("camera model does not fit" in err) == warned, err


def test_default_method_is_all_corners(images, tmp_path, capsys):
    """Without --method, every decoded corner goes into the PnP, as in the routine."""
    d, T = images
    out = tmp_path / "poses.csv"
    assert main(["--camera", CAMERA, "--board", BOARD, "--out", str(out), str(d / "good.png")]) == 0
    (row,) = read_rows(out)
    assert row["ok"] == "1" and int(row["corners"]) > 500
    assert np.linalg.norm(np.array([float(row[k]) for k in "xyz"]) - T[:3, 3]) < 0.02
    assert "(all)" in capsys.readouterr().out
