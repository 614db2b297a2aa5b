"""Camera intrinsics from rendered views of the coded board recover the render's camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import detect_board
from armcal.calibration.vision.intrinsics import MODELS, calibrate_from_images, calibrate_intrinsics
from armcal.cell_config import load_yaml
from armcal.cell_config.errors import VisionError
from armcal.drivers.sim.render import orbit_view, render_view

CENTRE = np.array([570.0, 370.0, 0.0])


def view(dist_mm, tilt_deg, azimuth_deg, roll_deg, target=CENTRE):
    return orbit_view(target, dist_mm, tilt_deg, azimuth_deg, roll_deg)


# partial views: the board is larger than every one of them at these distances and tilts
POSES = [(300, 0, 0, 0), (280, 35, 0, 20), (320, 35, 90, -30), (300, 35, 180, 60),
         (260, 35, 270, 200), (350, 25, 45, 120)]


@pytest.fixture(scope="module")
def images(layout, camera):
    return [render_view(layout, camera, view(*p), blur_px=0.6, noise_sigma=2.0,
                        rng=np.random.default_rng(k)) for k, p in enumerate(POSES)]


@pytest.fixture(scope="module")
def result(images, layout):
    return calibrate_from_images(images, layout)


def test_recovers_the_render_intrinsics(result, camera):
    res, dets = result
    K, K0 = res.camera.camera_matrix, camera.camera_matrix
    assert res.views_used == list(range(len(POSES)))
    assert abs(K[0, 0] - K0[0, 0]) < 0.2 and abs(K[1, 1] - K0[1, 1]) < 0.2      # 0.04 % of fx
    assert abs(K[0, 2] - K0[0, 2]) < 0.3 and abs(K[1, 2] - K0[1, 2]) < 0.3
    assert np.allclose(res.camera.dist_coeffs[:4], camera.dist_coeffs[:4], atol=[4e-4, 2e-4, 5e-5, 5e-5])
    assert res.rms_px < 0.3
    assert res.n_corners == sum(len(d.ids) for d in dets)
    # image points of every corner over the whole field of view: the estimated model
    # projects like the true one to well under a tenth of a pixel at 300 mm
    T = view(300, 0, 0, 0)
    ids = np.array([(i, j) for i in range(1, 37) for j in range(1, 57)])
    pts = np.c_[ids[:, 1] * 20.0, ids[:, 0] * 20.0, np.zeros(len(ids))]
    diff = np.linalg.norm(res.camera.project(T, pts) - camera.project(T, pts), axis=1)
    assert np.median(diff) < 0.1


def test_uncertainty_is_reported_and_plausible(result, camera):
    res, _ = result
    assert set(res.std) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert all(np.isfinite(v) and v > 0 for v in res.std.values())
    # the error is within a handful of sigmas (the corners' errors are not all random)
    assert abs(res.camera.fx - camera.fx) < 8 * res.std["fx"] + 0.02
    prov = res.provenance()
    assert prov["views"] == len(POSES) and prov["rms_px"] == pytest.approx(res.rms_px)


def test_model_choice_changes_the_parameters(result, layout):
    res, dets = result
    k1k2 = calibrate_intrinsics(dets, layout, (1920, 1080), model="k1k2")
    assert k1k2.camera.dist_coeffs[2] == 0 and k1k2.camera.dist_coeffs[3] == 0
    assert "p1" not in k1k2.std and "k3" not in k1k2.std
    assert k1k2.rms_px >= res.rms_px - 1e-9


def test_needs_three_views(result, layout):
    _, dets = result
    with pytest.raises(VisionError, match="at least 3 views"):
        calibrate_intrinsics(dets[:2], layout, (1920, 1080))
    blank = detect_board(np.zeros((1080, 1920), np.uint8), layout)
    with pytest.raises(VisionError, match="0 of 3"):
        calibrate_intrinsics([blank] * 3, layout, (1920, 1080))


def test_unknown_model(result, layout):
    with pytest.raises(VisionError, match="unknown camera model"):
        calibrate_intrinsics(result[1], layout, (1920, 1080), model="fisheye")


def test_cli_model_names_match():
    from armcal.tools.camera import DEFAULT_MODEL, MODEL_CHOICES

    assert set(MODEL_CHOICES) == set(MODELS) and DEFAULT_MODEL in MODELS


def test_cli_calibrate_then_measure(images, camera, tmp_path, capsys):
    """`armcal camera calibrate` writes a camera YAML that `armcal measure` uses."""
    from armcal.tools.camera import main as camera_main
    from armcal.tools.measure import main as measure_main

    paths = []
    for k, img in enumerate(images):
        p = tmp_path / f"v{k}.png"
        cv2.imwrite(str(p), img)
        paths.append(str(p))
    (tmp_path / "junk.png").write_bytes(b"junk")
    out = tmp_path / "cam.yaml"
    rc = camera_main(["calibrate", "--board", "boards/default.yaml", "--out", str(out),
                      *paths, str(tmp_path / "junk.png")])
    assert rc == 0
    text = capsys.readouterr()
    assert "reprojection RMS" in text.out and "fx =" in text.out and "+-" in text.out
    assert "junk.png: skipped" in text.err
    data = load_yaml(out)
    cam = CameraModel.from_dict(data, str(out))
    assert abs(cam.fx - camera.fx) < 0.2
    assert data["provenance"]["images"] == paths
    assert "fx" in data["provenance"]["std"]
    poses = tmp_path / "poses.csv"
    assert measure_main(["--camera", str(out), "--board", "boards/default.yaml", "--out", str(poses),
                         "--method", "all", paths[0]]) == 0
    row = poses.read_text().splitlines()[1].split(",")
    assert row[1] == "1"
    assert np.linalg.norm(np.array(row[2:5], float) - view(*POSES[0])[:3, 3]) < 0.2


def test_cli_calibrate_with_no_readable_image(tmp_path, capsys):
    from armcal.tools.camera import main as camera_main

    (tmp_path / "a.png").write_bytes(b"junk")
    rc = camera_main(["calibrate", "--board", "boards/default.yaml", "--out", str(tmp_path / "c.yaml"),
                      str(tmp_path / "a.png")])
    assert rc == 2
    assert "no readable image" in capsys.readouterr().err
