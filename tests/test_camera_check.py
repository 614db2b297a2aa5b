"""The camera setup check: its figures on renders with known truth, the pre-flight of
``armcal run`` refusing a camera that cannot support the calibration, and ``armcal camera check``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.setup_check import Thresholds, check_frame, corner_noise_px, edge_widths, grid_neighbours
from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import RoutineError
from armcal.drivers.session.reader import SessionReader
from armcal.drivers.sim.render import orbit_view, render_view
from armcal.tools import camera as camera_cli
from armcal.tools.routine.camera_check import CAMERA_CHECK
from armcal.tools.routine.live import ABORTED, LiveSession
from armcal.tools.routine.progress import Progress
from armcal.tools.routine.replay import replay_session

SIM_CELL = ROOT / "cells" / "sim-edv6007-ideal.yaml"   # a camera model that fits: the ideal world
T_VIEW = orbit_view((570.0, 370.0, 0.0), 300.0, 15.0, 30.0, 20.0)


def render(layout, camera, *, blur=0.6, exposure=1.0, T=T_VIEW, seed=1):
    return render_view(layout, camera, T, blur_px=blur, noise_sigma=2.0, vignetting=0.15,
                       exposure=exposure, rng=np.random.default_rng(seed))


def scaled_focal(camera, factor):
    K = camera.camera_matrix.copy()
    K[0, 0] *= factor
    K[1, 1] *= factor
    return CameraModel(camera.image_size, K, camera.dist_coeffs, name="wrong")


# --- the figures -----------------------------------------------------------------------------


def test_edge_width_grows_with_blur(layout, camera):
    """Sharpness is monotonic in the simulated blur over 0.3-3 px (and its step is resolved)."""
    blurs = [0.3, 0.6, 1.0, 1.5, 2.0, 2.5, 3.0]
    widths = [check_frame(render(layout, camera, blur=b), layout, camera)[0].edge_width_px for b in blurs]
    assert np.all(np.diff(widths) > 0.2), widths
    assert 1.0 < widths[0] < 2.0 and widths[-1] > 6.0
    thr = Thresholds().max_edge_width_px
    assert widths[1] < thr < widths[-1]


def test_edge_profile_levels_are_the_squares(layout, camera):
    """The renderer's black and white prints (30 and 220 grey, vignetting 0.15 towards the
    corners) are what the profiles' plateaus read."""
    img = render(layout, camera)
    c, extras = check_frame(img, layout, camera)
    assert 26 <= c.black_level <= 31 and 195 <= c.white_level <= 221
    e = extras["edges"]
    assert e.valid.sum() > 500 and np.all(e.bright[e.valid] > e.dark[e.valid])


def test_corner_noise_matches_the_true_corner_error(layout, camera):
    """The model-free noise figure agrees with the corners' true error (renderer truth)."""
    img = render(layout, camera)
    c, extras = check_frame(img, layout, camera)
    det = extras["detection"]
    pts = np.c_[det.ids[:, 1] * layout.square_mm, det.ids[:, 0] * layout.square_mm, np.zeros(len(det.ids))]
    true = np.sqrt(np.mean(np.sum((det.pixels - camera.project(T_VIEW, pts)) ** 2, axis=1)))
    assert 0.6 * true < c.corner_noise_px < 1.6 * true, (c.corner_noise_px, true)
    assert c.model_fits and c.rms_px < 2 * c.corner_noise_px


def test_corner_noise_on_a_synthetic_grid():
    """Perspective grid plus N(0, 0.05 px) per coordinate: vector RMS 0.0707 px recovered."""
    rng = np.random.default_rng(3)
    i, j = np.meshgrid(np.arange(1, 25), np.arange(1, 40), indexing="ij")
    ids = np.stack([i.ravel(), j.ravel()], 1)
    H = np.array([[30.0, 3.0, 100.0], [-2.0, 28.0, 80.0], [0.004, 0.002, 1.0]])
    p = np.c_[ids[:, 1], ids[:, 0], np.ones(len(ids))] @ H.T
    px = p[:, :2] / p[:, 2:] + rng.normal(0, 0.05, (len(ids), 2))
    noise, blocks = corner_noise_px(ids, px)
    assert blocks > 100
    assert noise == pytest.approx(0.05 * np.sqrt(2), rel=0.12)
    assert len(grid_neighbours(ids)) == 24 * 38 + 23 * 39


def test_overexposure_is_clipped(layout, camera):
    c, _ = check_frame(render(layout, camera, exposure=1.6), layout, camera)
    assert c.clipped_fraction > 0.2 and c.white_level >= 250
    assert not c.ready and any(p.startswith("clipped") for p in c.problems)
    good, _ = check_frame(render(layout, camera), layout, camera)
    assert good.clipped_fraction == 0.0 and good.ready, good.problems


def test_wrong_model_does_not_fit(layout, camera):
    img = render(layout, camera)
    c, _ = check_frame(img, layout, scaled_focal(camera, 1.01))
    assert c.model_fits is False and any("does not fit" in p for p in c.problems)
    none, _ = check_frame(img, layout, None)
    assert none.model_fits is None and none.ready


def test_board_out_of_view(layout, camera):
    T = orbit_view((-3000.0, 370.0, 0.0), 300.0)          # looking at the table beside the board
    c, _ = check_frame(render(layout, camera, T=T), layout, camera)
    assert not c.ready and c.corners_decoded == 0 and c.problems[0].startswith("board not decoded")


def test_edges_of_a_tiny_grid_are_measured(layout, camera):
    img = render(layout, camera)
    c, extras = check_frame(img, layout, camera)
    det = extras["detection"]
    e = edge_widths(img, det.ids[:40], det.pixels[:40])
    assert len(e.width_px) > 0 and e.valid.any()


# --- the pre-flight of armcal run --------------------------------------------------------------


def _refused(session: Path, prepare, cell=SIM_CELL, match: str = ""):
    """Run the routine with ``prepare(live)`` applied; it must refuse at the camera check,
    before any motion, record the check, and replay the same way."""
    with LiveSession.open(str(cell), str(session), progress=Progress(quiet=True)) as live:
        prepare(live)
        with pytest.raises(RoutineError, match="pre-flight camera check: " + match) as refused:
            live.run(confirm=lambda summary: None)
        live.aborted(refused.value)
        assert live.sim.arm.move_count == 0
    events = SessionReader(session).events
    checks = [e["payload"] for e in events if e["kind"] == CAMERA_CHECK]
    assert len(checks) == 1 and checks[0]["ready"] is False and checks[0]["problems"]
    assert "move" not in [e.get("op") for e in events if e["kind"] == "controller"]
    assert replay_session(session, session.parent / (session.name + "-replay")).runs == [ABORTED]
    return checks[0]


def test_preflight_refuses_a_blurred_camera(tmp_path):
    got = _refused(tmp_path / "s", lambda live: live.camera.render_options.update(blur_px=3.0), match="blurred")
    assert got["edge_width_px"] > Thresholds().max_edge_width_px


def test_preflight_refuses_an_overexposed_camera(tmp_path):
    got = _refused(tmp_path / "s", lambda live: live.camera.render_options.update(exposure=1.6), match="clipped")
    assert got["clipped_fraction"] > 0.2


def test_preflight_refuses_a_board_out_of_view(tmp_path):
    def away(live):
        live.sim.arm.sim_set_joints(np.deg2rad([90.0, 0, 0, 0, 90.0, 0]))  # looking away

    got = _refused(tmp_path / "s", away, match="board not decoded")
    assert got["corners_decoded"] == 0


def test_preflight_says_a_wrong_camera_model_and_goes_on(tmp_path, camera, run_to_confirmation):
    """A camera model that does not fit is said and recorded, but the run goes on: its joint
    estimate refines the model (tests/test_routine_joint.py runs one to the end)."""
    wrong = scaled_focal(camera, 1.02).to_dict()
    (tmp_path / "wrong-camera.yaml").write_text(yaml.safe_dump(wrong))
    cell = load_yaml(SIM_CELL)
    cell["camera"]["model"] = "wrong-camera.yaml"   # the images are still rendered with the true one
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    said, moves = run_to_confirmation(path, tmp_path / "s")
    (got,) = [e["payload"] for e in SessionReader(tmp_path / "s").events if e["kind"] == CAMERA_CHECK]
    assert got["model_fits"] is False and got["rms_px"] > 3 * got["corner_noise_px"]
    assert any("camera model does not fit" in line and "refines" in line for line in said)
    assert moves == 0


def test_preflight_refuses_a_camera_model_far_off(tmp_path, camera):
    """A model of another camera (fx 5 % off, fy right: reprojection RMS about 10 px, beyond
    max_model_rms_px) is refused before any motion, not refined, and replays refused."""
    K = camera.camera_matrix.copy()
    K[0, 0] *= 1.05
    wrong = CameraModel(camera.image_size, K, camera.dist_coeffs, name="another camera")
    (tmp_path / "wrong-camera.yaml").write_text(yaml.safe_dump(wrong.to_dict()))
    cell = load_yaml(SIM_CELL)
    cell["camera"]["model"] = "wrong-camera.yaml"
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    got = _refused(tmp_path / "s", lambda live: None, cell=path, match="camera model far off")
    assert got["model_fits"] is False and got["rms_px"] > Thresholds().max_model_rms_px


def test_preflight_passes_a_good_camera_and_is_recorded(tmp_path, run_to_confirmation):
    run_to_confirmation(SIM_CELL, tmp_path / "s")
    (check,) = [e["payload"] for e in SessionReader(tmp_path / "s").events if e["kind"] == CAMERA_CHECK]
    assert check["ready"] is True and check["model_fits"] is True and check["corners_decoded"] > 500


# --- armcal camera check ---------------------------------------------------------------------


def test_cli_check_ready_writes_the_picture(tmp_path, capsys):
    assert camera_cli.main(["check", "--cell", str(SIM_CELL), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "READY for a run" in out and "edge width" in out and "model fits" in out
    png = cv2.imread(str(tmp_path / "o" / "camera-check.png"))
    assert png.shape == (1080, 1920, 3)
    figures = load_yaml(tmp_path / "o" / "camera-check.yaml")
    assert figures["ready"] is True and figures["window"] is not None


def test_cli_check_not_ready_exit_1(tmp_path, capsys):
    cell = load_yaml(SIM_CELL)
    cell["simulation"]["start_joints_deg"] = [90, 0, 0, 0, 90, 0]      # board out of view
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    assert camera_cli.main(["check", "--cell", str(path)]) == 1
    out = capsys.readouterr().out
    assert "NOT READY" in out and "board not decoded" in out


def test_cli_check_needs_no_routine_section(tmp_path, capsys):
    """A cell with a camera and a board, and no routine (no mount guess): the check runs (it
    reads only the print's measurement, when there is one). It asked for routine.mount_guess
    and exited 2 before (found by the real-kernel V4L2 test, whose cell has no routine)."""
    cell = load_yaml(SIM_CELL)
    del cell["routine"]
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    assert camera_cli.main(["check", "--cell", str(path)]) == 0
    assert "READY for a run" in capsys.readouterr().out


def test_cli_watch_prints_one_line_per_frame(capsys):
    assert camera_cli.main(["check", "--cell", str(SIM_CELL), "--watch", "--frames", "3"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("[")]
    assert len(lines) == 3 and all("edge" in ln and "READY" in ln for ln in lines)


def test_cli_watch_stops_cleanly_on_ctrl_c(tmp_path, sigint_as_in_a_terminal):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "camera", "check", "--cell", str(SIM_CELL),
                             "--watch", "--out", str(tmp_path / "o")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=sigint_as_in_a_terminal)
    try:
        seen = 0
        deadline = time.monotonic() + 120
        while seen < 2 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            seen += line.startswith("[")
        assert seen == 2
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "(stopped)" in out and "READY for a run" in out
    assert (tmp_path / "o" / "camera-check.png").is_file()


def test_cli_bad_frames_option(capsys):
    assert camera_cli.main(["check", "--cell", str(SIM_CELL), "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err


# --- the print or the lens ---------------------------------------------------------------------

OFFICE_PRINT = dict(scale_x=0.0025, scale_y=-0.0015, bow_x_mm=0.3, bow_y_mm=-0.2, twist_mm=0.25,
                    wave_amplitude_mm=0.03, wave_wavelength_mm=250.0)
"""The realistic cell's print (cell_config/cells/sim-edv6007.yaml, simulation.print)."""


def _lens_off(camera, focal=1.01, k1=1.2):
    """The brief's wrong model: fx and fy 1 % off, k1 20 % off."""
    K, D = camera.camera_matrix.copy(), camera.dist_coeffs.copy()
    K[0, 0] *= focal
    K[1, 1] *= focal
    D[0] *= k1
    return CameraModel(camera.image_size, K, D, name="wrong")


def _check_print(layout, model, truth_camera, shape=None, **kw):
    from armcal.calibration.vision.print_shape import PrintShape

    bent = None if shape is None else PrintShape(layout.size_mm, **shape)
    img = render_view(layout, truth_camera, T_VIEW, blur_px=0.6, noise_sigma=2.0, vignetting=0.15,
                      rng=np.random.default_rng(1), print_shape=bent)
    return check_frame(img, layout, model, **kw)[0]


def test_an_exact_model_on_a_bent_print_is_the_print(layout, camera):
    """Exact lens, office print: the flat layout misfits (about 1 px) but with the print's
    scales and bows fitted the corners reproject at their noise: the print is named, the lens
    passes; with the print's measurement the scales themselves come out, without it their
    difference."""
    from armcal.calibration.vision.setup_check import print_scale_prior

    w, h = layout.size_mm
    measured = print_scale_prior(layout, (w * 1.0025, h * 0.9985), 0.3)
    c = _check_print(layout, camera, camera, OFFICE_PRINT, scale_prior=measured)
    assert c.rms_px > 10 * c.corner_noise_px                      # the flat layout does not fit
    assert c.rms_print_px < 3 * c.corner_noise_px
    assert c.model_fits is True and c.print_off is True and c.ready, c.problems
    f = c.print_fit
    assert abs(f["bow_x_mm"] - 0.3) < 0.03 and abs(f["bow_y_mm"] + 0.2) < 0.03 and abs(f["twist_mm"] - 0.25) < 0.03
    assert abs(f["scale_x"] - 0.0025) < 3e-4 and abs(f["scale_y"] + 0.0015) < 3e-4
    (warning,) = c.warnings
    assert warning.startswith("the print is not flat or not to scale (scale x +0.2")
    assert "measure it (docs/board.md), the lens model is fine" in warning
    unmeasured = _check_print(layout, camera, camera, OFFICE_PRINT)
    assert unmeasured.print_off and "scale x - y +0.4" in unmeasured.warnings[0]
    assert abs(unmeasured.print_fit["scale_x"] - unmeasured.print_fit["scale_y"] - 0.004) < 3e-4


def test_a_wrong_model_on_a_flat_print_is_the_lens(layout, camera):
    """fx 1 % and k1 20 % off, a flat exact print: the print's terms cannot make it fit (the
    bow they would need is not a print's): refused, and the print is not blamed."""
    c = _check_print(layout, _lens_off(camera), camera)
    assert c.model_fits is False and c.print_off is False
    assert c.rms_print_px > 3 * c.corner_noise_px
    (problem,) = [p for p in c.problems if p.startswith("camera model does not fit")]
    assert "with the print's scale and bow fitted" in problem and "print is also" not in problem
    assert not c.warnings


def test_a_wrong_model_on_a_bent_print_is_both(layout, camera):
    """fx 1 % off on the office print: the print's terms take most of the misfit and look like
    a print, yet the corners still misfit: the lens is refused and the print named too."""
    c = _check_print(layout, _lens_off(camera, k1=1.0), camera, OFFICE_PRINT)
    assert c.model_fits is False and c.print_off is True
    (problem,) = [p for p in c.problems if p.startswith("camera model does not fit")]
    assert "calibrate the camera" in problem
    assert "; the print is also not flat or not to scale (scale x - y +0.4" in problem


def _realistic_cell(tmp_path, model):
    """The shipped realistic cell (bent, scaled office print; the print measured) with its
    images rendered by the exact nominal intrinsics (simulation.camera_error removed) and
    ``model`` as camera.model."""
    cell = load_yaml(ROOT / "cells" / "sim-edv6007.yaml")
    del cell["simulation"]["camera_error"]
    cell["camera"]["model"] = model
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def test_cli_check_names_the_print_on_the_realistic_cell_and_passes(tmp_path, capsys):
    """Issue 24's case: the exact model on the realistic cell was refused (1.180 px against
    0.016 px: calibrate the camera); now it passes with the print named."""
    path = _realistic_cell(tmp_path, "cameras/sim-1080p-120.yaml")
    assert camera_cli.main(["check", "--cell", str(path)]) == 0
    out = capsys.readouterr().out
    assert "READY for a run" in out and "(model fits)" in out
    assert ("WARNING: the print is not flat or not to scale (scale x +0.26 %, y -0.14 %, bow 0.30 / -0.20 mm, "
            "twist 0.25 mm): measure it (docs/board.md), the lens model is fine") in out


@pytest.mark.parametrize("bent", [False, True])
def test_cli_check_refuses_a_wrong_model_on_a_flat_or_bent_print(tmp_path, capsys, camera, bent):
    (tmp_path / "wrong-camera.yaml").write_text(yaml.safe_dump(_lens_off(camera).to_dict()))
    if bent:
        path = _realistic_cell(tmp_path, "wrong-camera.yaml")
    else:
        cell = load_yaml(SIM_CELL)
        cell["camera"]["model"] = "wrong-camera.yaml"
        path = tmp_path / "cell.yaml"
        path.write_text(yaml.safe_dump(cell, sort_keys=False))
    assert camera_cli.main(["check", "--cell", str(path)]) == 1
    out = capsys.readouterr().out
    assert "NOT READY" in out and "lens model is fine" not in out
    assert "camera model does not fit" in out or "camera model far off" in out
