"""A cell with a fixed camera (``camera.mount: fixed``, eye-to-hand): its parse, its errors and
the simulated world it builds (docs/cell-format.md, docs/simulation.md)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.poses import transform_from_rotvec_deg
from armcal.cell_config import ROOT
from armcal.cell_config.errors import ConfigError
from armcal.drivers.cell import load_cell, parse_cell, read_cell_data

CELL = "cells/sim-edv6007-eye-to-hand.yaml"


def test_the_shipped_cell_has_a_fixed_camera_and_its_guesses():
    cell = load_cell(CELL)
    assert cell.fixed_camera and cell.camera.mount == "fixed" and cell.camera.setup == "eye-to-hand"
    settings = cell.require_routine()
    np.testing.assert_allclose(settings.camera_guess_T_base_cam[:3, 3], [500.0, 0.0, 476.0])
    np.testing.assert_allclose(settings.board_mount_guess_T_flange_board[:3, 3], [-150.0, -100.0, -20.0])
    assert settings.mount_guess_T_flange_cam is None
    assert load_cell("cells/sim-edv6007.yaml").camera.mount == "flange"      # the default


def test_the_world_sees_the_board_on_the_flange_from_the_fixed_camera():
    """T_board_cam(q) = inv(T_base_flange(q) @ T_flange_board) @ T_base_cam with the TRUE arm
    and the cell's true poses; the rendered frame detects where the true camera projects."""
    from armcal.calibration.vision.grid_board import detect_grid
    from armcal.drivers.sim.target_scene import render_target_scene
    from armcal.drivers.sim.world import SimulatedWorld

    cell = load_cell(CELL)
    world = SimulatedWorld.from_cell(cell)
    sim = cell.data["simulation"]
    T_bc = transform_from_rotvec_deg(sim["base_cam"]["translation_mm"], sim["base_cam"]["rotation_deg"])
    T_fb = transform_from_rotvec_deg(sim["flange_board"]["translation_mm"], sim["flange_board"]["rotation_deg"])
    q = np.deg2rad([[8.0, 4.0, -6.0, 12.0, 10.0, 25.0]])
    T_bf = fk_matrix(world.true_robot.params, q)[0]
    expected = np.linalg.inv(T_bf @ T_fb) @ T_bc
    np.testing.assert_allclose(world.T_board_cam_at(q[0]), expected, atol=1e-9)
    assert world.T_base_board is None and world.T_flange_cam is None
    # the nominal arm would put the board elsewhere: the error set is in it
    T_nominal = np.linalg.inv(fk_matrix(world.robot.params, q)[0] @ T_fb) @ T_bc
    assert np.linalg.norm(T_nominal[:3, 3] - expected[:3, 3]) > 0.1
    # the sample's truth: the camera stays where it is, the board moves with the flange
    s = world.sample(np.deg2rad([[0, 0, 0, 0, 0, 0], [10, 0, 5, 0, -10, 30]]))
    np.testing.assert_allclose(s.T_base_cam[0], T_bc)
    np.testing.assert_allclose(s.T_base_cam[1], T_bc)
    np.testing.assert_allclose(s.T_board_cam, np.linalg.inv(s.T_base_flange @ T_fb) @ T_bc, atol=1e-9)
    # the renderer draws it, bent and scaled, and the detector finds every corner where the
    # true camera projects the true print
    T = world.T_board_cam_at(q[0])
    image = render_target_scene(world.layout, world.render_camera, T, blur_px=0.6,
                                print_shape=world.print_shape)
    det = detect_grid(np.clip(image, 0, 255).astype(np.uint8), world.layout)
    ids, uv = world.corner_pixels(T)
    assert len(ids) == world.layout.n_inner_corners == len(det.ids)
    i, j = world.layout.inner_corner_ij(ids)
    where = {(int(a), int(b)): p for a, b, p in zip(i, j, uv, strict=True)}
    err = [np.linalg.norm(det.pixels[k] - where[tuple(map(int, det.ids[k]))]) for k in range(len(det.ids))]
    assert np.median(err) < 0.1 and max(err) < 0.3
    # every error source of a realistic cell stays
    src = world.sources()
    assert src["print"] is not None and src["geometry"]["length_rms_mm"] > 0.1
    assert src["arm"]["repeatability_deg"] == pytest.approx(0.00125)
    given = cell.camera.simulated_model.camera_matrix
    assert world.render_camera.camera_matrix[0, 0] == pytest.approx(given[0, 0] * 1.003)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["camera"].update(mount="ceiling"),
     r"camera.mount: expected one of flange, fixed, got 'ceiling'"),
    (lambda d: d["simulation"].pop("base_cam"),
     r"simulation.base_cam: missing: camera.mount is fixed, so the simulated world needs"),
    (lambda d: d["simulation"].update(flange_cam={"translation_mm": [0, 0, 0], "rotation_deg": [0, 0, 0]}),
     r"simulation.flange_cam: places a camera on the flange, but camera.mount is fixed"),
    (lambda d: d["simulation"]["flange_board"].update(rotation_deg=[0, 0]),
     r"simulation.flange_board.rotation_deg: expected a list of 3 items, got 2"),
    (lambda d: d["routine"].update(mount_guess={"translation_mm": [0, 0, 0], "rotation_deg": [0, 0, 0]}),
     r"routine.mount_guess: is the rough pose of a camera on the flange, but camera.mount is fixed"),
    (lambda d: d["routine"].update(pose_design={"method": "d-optimal"}),
     r"routine.pose_design.method: d-optimal is not available with a fixed camera"),
    (lambda d: d["camera"].pop("mount"),
     r"simulation.base_cam: is for a fixed camera \(camera.mount: fixed\), but the camera is on the flange"),
])
def test_a_fixed_camera_cell_with_the_wrong_keys_is_refused_in_one_line(change, message):
    data, source = read_cell_data(CELL)
    change(data)
    with pytest.raises(ConfigError, match=rf"^{source}: {message}") as info:
        parse_cell(data, source)
    assert "\n" not in str(info.value)


def test_a_flange_camera_cell_refuses_a_fixed_cameras_guess():
    data, source = read_cell_data("cells/sim-edv6007.yaml")
    data["routine"]["camera_guess"] = {"translation_mm": [0, 0, 0], "rotation_deg": [0, 0, 0]}
    with pytest.raises(ConfigError, match=rf"^{source}: routine.camera_guess: is for a fixed camera"):
        parse_cell(data, source)


def test_a_run_without_the_fixed_cameras_guesses_stops_in_one_line_before_moving(tmp_path):
    data, _ = read_cell_data(CELL)
    del data["routine"]["camera_guess"]
    for key in ("robot", "board"):
        data[key] = str(load_cell(CELL).data[key])
    cell_file = tmp_path / "no-guess.yaml"
    cell_file.write_text(yaml.safe_dump(data))
    # the cell's relative files resolve among the shipped ones
    proc = subprocess.run([sys.executable, "-m", "armcal.tools.cli", "run", "--cell", str(cell_file),
                           "--session", str(tmp_path / "s"), "--yes"], capture_output=True, text=True)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines == [f"armcal run: error: {cell_file}: routine.camera_guess: missing: the fixed camera's rough pose "
                     f"in the base frame (translation_mm, rotation_deg), needed to plan the first views"], proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_fixed_camera_dry_run_plans_within_the_cells_limits_and_never_moves(tmp_path, capsys):
    """Every view of the fixed-camera plans (step 0's, the sphere's, the verification's) keeps
    to the cell's safety limits, narrower than the robot's on joint 6; the views that would
    need more are dropped with the reason; nothing moves."""
    from armcal.tools import run
    from armcal.tools.routine.live import LiveSession
    from armcal.tools.routine.progress import Progress

    data, _ = read_cell_data(CELL)
    data["robot"] = str(load_cell(CELL).robot_file)
    data["board"] = str(load_cell(CELL).board_file)
    data["camera"]["simulated_model"] = str(load_cell(CELL).camera.simulated_model_file)
    data["controller"]["map"] = str(ROOT / data["controller"]["map"])
    data["safety"]["joint_limits_deg"] = [[-170, 170], [-90, 150], [-150, 150], [-180, 180], [-125, 125],
                                          [-25, 25]]
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    assert run.main(["--cell", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    for name in ("intrinsics", "centre", "sphere", "verification"):
        assert f"== {name}:" in out
    q6 = [float(line.split("q = [")[1].split("]")[0].split(",")[5]) for line in out.splitlines() if "q = [" in line]
    assert len(q6) > 60 and max(abs(v) for v in q6) <= 25 - 2 + 1e-9   # the limit less the margin
    assert "joint 6 would be at" in out                                 # the rolled views dropped, said why
    with LiveSession.open(str(path), None, dry_run=True, progress=Progress(quiet=True)) as live:
        live.dry_run()
        assert live.sim.arm.move_count == 0
