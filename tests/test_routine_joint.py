"""The routine's final identification is the joint estimate: on the simulated cell with the
camera model handed to the routine off by what an earlier calibration leaves (docs/solve.md), the
run says the model does not fit, refines it, and the corrected arm beats nominal on TRUE
errors; replay stays byte-identical."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from armcal.calibration.kinematics import fk_matrix
from armcal.cell_config import ROOT, load_robot, load_yaml
from armcal.tools import replay as replay_cli
from armcal.tools.routine.live import LiveSession
from armcal.tools.routine.progress import Progress
from armcal.tools.routine.report import CORRECTED_YAML, RESULTS


class Said(Progress):
    def __init__(self):
        super().__init__(quiet=True)
        self.lines = []

    def say(self, text):
        self.lines.append(text)
        super().say(text)


# The tests that read ``off_camera_run`` run on one xdist worker (make test), which records it once.
ON_OFF_CAMERA_RUN = pytest.mark.xdist_group("joint_off_camera_run")


# The truth is the shipped camera at half resolution (conftest.py's at_half_resolution: f 277.13,
# principal point (479.5, 269.5), k1 -0.035); the model the routine is handed is that camera off
# by what an earlier calibration leaves (at 1080p: f +0.3 %, cx +1.5 px, k1 -0.033).
TRUE_F, TRUE_CX, TRUE_K1 = 554.26 / 2, 479.5, -0.035


@pytest.fixture(scope="module")
def off_camera_run(tmp_path_factory, at_half_resolution):
    tmp = tmp_path_factory.mktemp("joint")
    from .conftest import with_fast_arm

    cell = with_fast_arm(load_yaml(ROOT / "cells" / "sim-edv6007-ideal.yaml"))
    cell["robot"] = str(ROOT / "robots" / "edv6007.yaml")
    cell["board"] = str(ROOT / "boards" / "default.yaml")
    cell["camera"]["model"] = cell["camera"]["simulated_model"] = str(ROOT / "cameras" / "sim-1080p-120.yaml")
    cell["controller"]["map"] = str(ROOT / "controllers" / "default-modbus.yaml")
    cell["routine"]["hand_eye"] = {"joint6_deg": [-60, -30, 0, 30, 60], "joint5_deg": [-45, -20, 0, 20, 45]}
    cell["routine"]["board_frame"] = {"travel_mm": 100, "steps": 5}
    cell["routine"]["sphere"]["points"] = 30
    cell["routine"]["verification_points"] = 6
    path = tmp / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    at_half_resolution(path)
    cell = load_yaml(path)
    cam = load_yaml(Path(cell["camera"]["simulated_model"]))
    assert cam["camera_matrix"][0][0] == TRUE_F and cam["camera_matrix"][0][2] == TRUE_CX
    cam["camera_matrix"][0][0] *= 1.003
    cam["camera_matrix"][1][1] *= 1.003
    cam["camera_matrix"][0][2] += 0.75
    cam["dist_coeffs"][0] = -0.033
    (tmp / "off.yaml").write_text(yaml.safe_dump(cam))
    cell["camera"]["model"] = str(tmp / "off.yaml")
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    progress = Said()
    live = LiveSession.open(str(path), str(tmp / "session"), progress=progress)
    with live:
        result, paths = live.run()
    return {"result": result, "paths": paths, "world": live.sim.world, "said": progress.lines,
            "session": tmp / "session", "tmp": tmp}


@ON_OFF_CAMERA_RUN
def test_off_camera_model_is_said_and_refined(off_camera_run):
    result = off_camera_run["result"]
    data = result.to_dict()
    fit = data["camera_model_fit"]
    assert not fit["fits"] and fit["median_view_rms_px"] > 0.3
    assert any("camera model does not fit" in line for line in off_camera_run["said"])
    intr = data["joint"]["intrinsics"]
    assert abs(intr["fx"]["value"] - TRUE_F) < 0.1         # was 277.96
    assert abs(intr["cx"]["value"] - TRUE_CX) < 0.1        # was 480.25
    assert abs(intr["k1"]["value"] - TRUE_K1) < 1e-3       # was -0.033
    assert data["joint"]["residuals"]["rms_px"] < 0.03
    assert not result.contradicted


@ON_OFF_CAMERA_RUN
def test_joint_estimate_is_the_written_calibration_and_beats_nominal(off_camera_run):
    result, paths, world = off_camera_run["result"], off_camera_run["paths"], off_camera_run["world"]
    corrected = load_robot(paths["corrected_yaml"])
    np.testing.assert_allclose(corrected.params, result.joint.robot.params, rtol=0, atol=1e-12)  # deg round trip
    # TRUE error on fresh configurations: the camera position (gauge-free: the flange point and
    # the mount are one transform no camera data splits), after the best rigid alignment
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    q0 = np.deg2rad(np.array(result.to_dict()["q_start_deg"]))
    q = q0 + np.deg2rad(rng.normal(0, 4, (200, 6)))
    est = (fk_matrix(corrected.params, q) @ result.joint.T_flange_cam)[:, :3, 3]
    nom = (fk_matrix(world.robot.params, q) @ world.T_flange_cam)[:, :3, 3]   # nominal arm, true mount
    true = (fk_matrix(world.true_robot.params, q) @ world.T_flange_cam)[:, :3, 3]

    def err(p):
        a, b = p - p.mean(0), true - true.mean(0)
        R = Rotation.align_vectors(b, a)[0].as_matrix()
        return float(np.linalg.norm(a @ R.T - b, axis=1).mean())
    e_est, e_nom = err(est), err(nom)
    assert e_est < 0.5 * e_nom, (e_est, e_nom)
    assert e_est < 2.0 * result.joint.predicted["p95_mm"], (e_est, result.joint.predicted)
    vj = result.to_dict()["verification_joint"]
    assert vj["points"] == 6 and vj["after_mm"]["mean"] < result.to_dict()["verification"]["before_mm"]["mean"]
    assert vj["improved"]          # what `armcal run` decides its exit status by (the deployed model)
    text = Path(paths["report"]).read_text()
    assert "## The joint estimate from pixels" in text and "residuals_image.png" in text


@ON_OFF_CAMERA_RUN
def test_replay_of_the_joint_run_is_byte_identical(off_camera_run):
    session, tmp = off_camera_run["session"], off_camera_run["tmp"]
    out = tmp / "replayed"
    assert replay_cli.main([str(session), "--out", str(out), "--quiet"]) == 0
    assert (out / RESULTS).read_bytes() == (session / "results" / RESULTS).read_bytes()
    assert (out / CORRECTED_YAML).read_bytes() == (session / "results" / CORRECTED_YAML).read_bytes()


@pytest.mark.parametrize("joint, expected", [
    ({"board_measured_mm": [1140.2]}, "routine.joint.board_measured_mm"),
    ({"board_measured_mm": [1140.2, -740]}, "item 1: expected a number in"),
    ({"compliance": "yes"}, "routine.joint.compliance: expected true, false or a list of joints"),
    ({"compliance": [4]}, "a list of joints among 2 and 3"),
    ({"compliance": [2, 2]}, "a list of joints among 2 and 3"),
    ({"compliance": []}, "a list of joints among 2 and 3"),
    ({"corner_noise": 0.1}, "corner_noise"),
])
def test_bad_joint_settings_name_the_key(joint, expected):
    from armcal.cell_config.errors import ConfigError
    from armcal.drivers.cell import parse_cell

    cell = load_yaml(ROOT / "cells" / "sim-edv6007.yaml")
    cell["routine"]["joint"] = joint
    with pytest.raises(ConfigError, match=expected.replace(".", r"\.")):
        parse_cell(cell, str(ROOT / "cells" / "cell.yaml"))


def test_joint_settings_reach_the_routine():
    from armcal.drivers.cell import parse_cell

    cell = load_yaml(ROOT / "cells" / "sim-edv6007.yaml")
    cell["routine"]["joint"] = {"board_measured_mm": [1140.2, 739.8], "board_measured_sigma_mm": 0.3,
                                "compliance": True, "corner_noise_px": 0.05}
    st = parse_cell(cell, str(ROOT / "cells" / "cell.yaml")).require_routine()
    assert st.board_measured_mm == (1140.2, 739.8) and st.board_measured_sigma_mm == 0.3
    assert st.compliance is True and st.corner_noise_px == 0.05
    cell["routine"]["joint"] = {"compliance": [3, 2]}
    assert parse_cell(cell, str(ROOT / "cells" / "cell.yaml")).require_routine().compliance == (2, 3)
