"""The joint estimate with a fixed camera (eye-to-hand: board on the flange): Jacobians,
gauge, recovery of known parameters from synthetic pixels."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.jacobians import params_to_vector
from armcal.calibration.joint.model import JointModel
from armcal.calibration.joint.synthetic_fixed import FixedCameraTruth, design_fixed_camera_joints, fixed_camera_views
from armcal.calibration.vision.grid_board import routine_board
from armcal.cell_config import ROOT, load_yaml


@pytest.fixture(scope="module")
def flange_board():
    """The 14 x 9 chessboard (300 x 200 mm) a flange carries."""
    path = ROOT / "boards" / "chessboard-14x9-s20.yaml"
    return routine_board(load_yaml(path), str(path))


def _model_at_truth(robot, truth, board, data, free, compliance=False, view_noise=True):
    m = JointModel(robot, free, 5, 0.0, board.square_mm, board.size_mm, data,
                   truth.T_flange_board[:3, :3], truth.T_base_cam[:3, :3],
                   compliance=compliance, view_noise=view_noise, setup="eye-to-hand")
    x = np.zeros(m.n_total)
    x[m.s_mdh] = params_to_vector(truth.robot.params, robot.has_beta)[free]
    x[m.s_mount_t] = truth.T_flange_board[:3, 3]
    x[m.s_board_t] = truth.T_base_cam[:3, 3]
    x[m.s_intr] = np.concatenate([[truth.camera_matrix[0, 0], truth.camera_matrix[1, 1],
                                   truth.camera_matrix[0, 2], truth.camera_matrix[1, 2]],
                                  truth.dist_coeffs[:5]])
    x[m.s_geom] = truth.geometry
    return m, x


def test_fixed_camera_model_reproduces_the_synthetic_pixels(edv6007, camera, flange_board):
    rng = np.random.default_rng(3)
    truth = FixedCameraTruth.default(edv6007, rng, camera, flange_board)
    q = design_fixed_camera_joints(truth, flange_board, 8, rng)
    data = fixed_camera_views(truth, flange_board, q, rng, noise_px=0.0)
    assert np.all(np.bincount(data.view, minlength=8) == flange_board.n_inner_corners)
    m, x = _model_at_truth(edv6007, truth, flange_board, data, np.arange(25), view_noise=False)
    # the model's own chain against OpenCV's projection of the true cell
    assert np.abs(m.residuals(x)).max() < 1e-6
    # and a wrong setup does not: the chain really is the fixed camera's
    m_hand = JointModel(edv6007, np.arange(25), 5, 0.0, flange_board.square_mm, flange_board.size_mm,
                        data, truth.T_flange_board[:3, :3], truth.T_base_cam[:3, :3])
    assert np.nanmax(np.abs(m_hand.residuals(x))) > 10.0


def test_every_fixed_camera_jacobian_column_matches_finite_differences(edv6007, camera, flange_board,
                                                                     joint_model_derivatives_hold):
    rng = np.random.default_rng(1)
    truth = FixedCameraTruth.default(edv6007, rng, camera, flange_board)
    q = design_fixed_camera_joints(truth, flange_board, 5, rng)
    data = fixed_camera_views(truth, flange_board, q, rng)
    data = data.subset(np.arange(len(data.view)) % 5 == 0)
    m, x = _model_at_truth(edv6007, truth, flange_board, data, np.arange(25), compliance=True)
    x[m.s_mount_w] = [0.01, -0.02, 0.03]             # away from the reference: J_r matters
    x[m.s_board_w] = [0.02, 0.01, -0.01]
    x[m.s_intr.start + 4:m.s_intr.stop] = [-0.03, 0.004, 0.0003, -0.0002, 0.001]
    x[m.s_comp] = np.deg2rad([0.02, -0.01])
    x[m.n:] = 1e-4 * rng.normal(size=m.n_total - m.n)
    assert "flange_board_tx_mm" in m.names and "base_cam_rz_rad" in m.names
    joint_model_derivatives_hold(m, x, rng)


def test_fixed_camera_gauge_is_the_eye_in_hand_one(edv6007, camera, flange_board):
    """The pixels of a fixed camera see no rigid motion of the base (it goes with T_base_cam)
    nor of the flange frame (with T_flange_board), and no overall scale: the MDH columns
    of the eye-to-hand model lose exactly gauge_free's held parameters and the scale."""
    from armcal.calibration.joint.solve import gauge_free

    rng = np.random.default_rng(5)
    truth = FixedCameraTruth.default(edv6007, rng, camera, flange_board)
    q = design_fixed_camera_joints(truth, flange_board, 16, rng)
    data = fixed_camera_views(truth, flange_board, q, rng)
    free, held = gauge_free(edv6007)

    def deficiency(cols):
        m, x = _model_at_truth(edv6007, truth, flange_board, data, cols, view_noise=False)
        J = m.dense_jacobian(x)
        s = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
        return int(np.sum(s < 1e-7 * s[0])), s

    all_mdh = np.arange(len(edv6007.parameter_names()))
    d_all, s_all = deficiency(all_mdh)
    d_free, s_free = deficiency(free)
    assert set(held) == {"theta1", "d1", "theta6", "d6", "a6", "alpha6", "d3"}
    assert d_all == len(held) + 1, s_all[-10:]
    assert d_free == 1, s_free[-4:]          # the overall scale, which the priors decide
    assert s_free[-2] > 1e-4 * s_free[0]     # and the rest clearly determined


@pytest.fixture(scope="module")
def fixed_camera_solved(flange_board):
    """One eye-to-hand world, the camera model off, solved from pixels."""
    from armcal.calibration.joint.solve import JointPriors, solve_joint
    from armcal.calibration.joint.synthetic import earlier_calibration
    from armcal.calibration.poses import transform_from_rotvec_deg
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_robot

    robot = load_robot(ROOT / "robots" / "edv6007.yaml")
    cam = CameraModel.from_dict(load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
    rng = np.random.default_rng(11)
    truth = FixedCameraTruth.default(robot, rng, cam, flange_board)
    q = design_fixed_camera_joints(truth, flange_board, 40, rng)
    data = fixed_camera_views(truth, flange_board, q, rng, noise_px=0.03, joint_noise_deg=0.001)
    guess = truth.T_flange_board @ transform_from_rotvec_deg([3.0, -2.0, 4.0], [1.0, -1.5, 2.0])
    w, h = flange_board.size_mm
    measured = (w * (1 + truth.geometry[0]) + 0.1, h * (1 + truth.geometry[1]) - 0.1)
    res = solve_joint(robot, earlier_calibration(cam), flange_board, data, mount_guess=guess,
                      priors=JointPriors.from_measurement(flange_board, measured, 0.1),
                      setup="eye-to-hand")
    fresh = design_fixed_camera_joints(truth, flange_board, 60, np.random.default_rng(99))
    return robot, cam, truth, data, res, fresh


def test_fixed_camera_solve_recovers_the_camera_print_and_arm(fixed_camera_solved):
    from armcal.calibration.kinematics import fk, fk_matrix

    robot, cam, truth, data, res, fresh = fixed_camera_solved
    K = cam.camera_matrix
    assert res.setup == "eye-to-hand"
    assert abs(res.value("fx") - K[0, 0]) < 0.3 and abs(res.value("fy") - K[1, 1]) < 0.3
    assert abs(res.value("cx") - K[0, 2]) < 0.3 and abs(res.value("cy") - K[1, 2]) < 0.3
    assert abs(res.value("k1") - cam.dist_coeffs[0]) < 1e-3
    for name, true in zip(("bow_x_mm", "bow_y_mm", "twist_mm"), truth.geometry[2:], strict=True):
        assert abs(res.value(name) - true) < 0.05, name
    assert 0.025 < res.sigma_px < 0.04
    assert not res.problems
    # the flange in the fixed camera's frame at fresh poses (the camera frame is physical:
    # no gauge) and the TRUE flange error after rigid alignment, far better than nominal
    T_est = np.linalg.inv(res.T_base_cam) @ fk_matrix(res.robot.params, fresh)
    T_true = np.linalg.inv(truth.T_base_cam) @ fk_matrix(truth.robot.params, fresh)
    in_camera = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1)
    assert in_camera.mean() < 0.1, in_camera.mean()
    _, pt = fk(truth.robot.params, fresh)
    e_nom = _aligned(fk(robot.params, fresh)[1], pt).mean()
    e_fit = _aligned(fk(res.robot.params, fresh)[1], pt).mean()
    assert e_fit < 0.05 and e_fit < 0.15 * e_nom, (e_fit, e_nom)
    # the to_dict names the transforms by their frames
    d = res.to_dict()
    assert d["setup"] == "eye-to-hand" and "T_base_cam" in d and "T_flange_cam" not in d
    np.testing.assert_allclose(d["T_flange_board"]["matrix"], res.T_flange_board, atol=1e-12)


def _aligned(p_model, p_true):
    """Per-point |p_model - p_true| after the best rigid alignment (Kabsch)."""
    from scipy.spatial.transform import Rotation

    a, b = p_model - p_model.mean(0), p_true - p_true.mean(0)
    R = Rotation.align_vectors(b, a)[0].as_matrix()
    return np.linalg.norm(a @ R.T - b, axis=1)


def test_armcal_solve_from_joint_rows_fits_a_fixed_camera(tmp_path, capsys):
    """`armcal solve --setup eye-to-hand` with joint rows (q1..q6): rendered views of a small
    coded board on the flange seen by the eye-to-hand cell's fixed camera at half resolution.
    --setup used to be read only with --poses: the joint rows were fitted as a camera on the
    flange, which these images contradict."""
    import cv2
    import yaml

    from armcal.calibration.fixed_camera_design import fixed_camera_sphere_plan
    from armcal.calibration.vision.board import board_from_dict
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.drivers.cell import load_cell
    from armcal.drivers.sim.render import render_scene
    from armcal.drivers.sim.world import SimulatedWorld
    from armcal.tools import solve

    spec = {"name": "small-16x11-s20", "square_mm": 20, "rows": 11, "cols": 16, "window": [4, 9],
            "polynomial": [9, 4, 0], "mark_radius": 0.3, "margin_mm": 25, "px_per_mm": 4}
    (tmp_path / "board.yaml").write_text(yaml.safe_dump(spec))
    small = board_from_dict(spec, "small")
    world = SimulatedWorld.from_cell(load_cell("cells/sim-edv6007-eye-to-hand.yaml"), layout=small)
    full = world.render_camera
    K = full.camera_matrix.copy()
    K[:2] *= 0.5
    K[0, 2], K[1, 2] = 479.5, 269.5
    camera = CameraModel((960, 540), K, full.dist_coeffs, "half")
    (tmp_path / "camera.yaml").write_text(yaml.safe_dump(camera.to_dict()))
    aim = np.array([0.5 * small.size_mm[0], 0.5 * small.size_mm[1], 0.0])
    _, plan = fixed_camera_sphere_plan(world.robot, world.T_base_cam, world.T_flange_board, camera, aim,
                                       np.zeros(6), points=10, radius_mm=60.0, seed=3)
    rows = ["image,q1,q2,q3,q4,q5,q6"]
    for k, q in enumerate(plan.q):
        image = render_scene(small, camera, world.T_board_cam_at(q), blur_px=0.5)
        cv2.imwrite(str(tmp_path / f"v{k}.png"), np.clip(image, 0, 255).astype(np.uint8))
        rows.append(f"v{k}.png," + ",".join(f"{v:.6f}" for v in np.rad2deg(q)))
    (tmp_path / "obs.csv").write_text("\n".join(rows) + "\n")
    args = ["--robot", "robots/edv6007.yaml", "--camera", str(tmp_path / "camera.yaml"),
            "--board", str(tmp_path / "board.yaml"), "--observations", str(tmp_path / "obs.csv"),
            "--out", str(tmp_path / "out"), "--setup", "eye-to-hand"]
    assert solve.main(args) == 0, capsys.readouterr()
    solution = yaml.safe_load((tmp_path / "out" / "solution.yaml").read_text())
    joint = solution.get("joint", solution)
    assert joint["setup"] == "eye-to-hand" and "T_base_cam" in joint and "T_flange_board" in joint
    assert joint["residuals"]["rms_px"] < 0.1 and joint["residuals"]["views"] == len(plan) >= 8
