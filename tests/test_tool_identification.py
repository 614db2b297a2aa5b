"""Tool point / tool frame, pose (orientation) measurements, cross-validation, and robot files
that always load: proven against synthetic truth and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration import tool_kinematics as tk
from armcal.calibration.cross_validation import cross_validate, make_folds
from armcal.calibration.identification import _Problem, frame_rotation_matrix, identify
from armcal.calibration.identify_settings import IdentifySettings, PriorTolerances
from armcal.calibration.poses import so3_exp, so3_log
from armcal.calibration.robot_model import Tool
from armcal.calibration.synthetic import centre_pose, design_joints, random_error_set, sphere_design
from armcal.cell_config import load_robot, save_robot
from armcal.cell_config.errors import InputDataError

H = 1e-6


@pytest.fixture(scope="module")
def robot():
    return load_robot("robots/edv6007.yaml")


@pytest.fixture(scope="module")
def varied_q(robot):
    rng = np.random.default_rng(3)
    return design_joints(robot, sphere_design(centre_pose(), 75.0, 40, "varied", rng))


def _tool_robot(robot, frame: bool):
    R = so3_exp(np.deg2rad([20.0, -10.0, 95.0])) if frame else None
    return robot.with_tool(Tool([30.0, -20.0, 120.0], R))


@pytest.mark.parametrize("frame", [False, True])
def test_tool_forward_jacobian_matches_finite_differences(robot, frame):
    model = _tool_robot(robot, frame)
    rng = np.random.default_rng(0)
    kin = tk.nominal_vector(model) + rng.normal(0, 0.01, len(tk.nominal_vector(model)))
    q = rng.uniform(-1, 1, (5, 6))
    _, _, Jp, Jw = tk.forward_jacobian(model, kin, q)
    for k in range(len(kin)):
        kp, km = kin.copy(), kin.copy()
        kp[k] += H
        km[k] -= H
        (Rp, pp), (Rm, pm) = tk.forward(model, kp, q), tk.forward(model, km, q)
        np.testing.assert_allclose(Jp[:, :, k], (pp - pm) / (2 * H), atol=1e-5)
        dw = so3_log(Rp @ np.swapaxes(Rm, 1, 2)) / (2 * H)
        np.testing.assert_allclose(Jw[:, :, k], dw, atol=1e-7)


def test_problem_jacobian_with_orientation_rows_matches_finite_differences(robot, varied_q):
    model = _tool_robot(robot, True)
    q = varied_q[:6]
    rng = np.random.default_rng(1)
    kin_true = tk.nominal_vector(model) + rng.normal(0, 0.02, len(tk.nominal_vector(model)))
    R_mb = frame_rotation_matrix(np.eye(3), np.deg2rad([3.0, -2.0, 40.0]))
    R_t, p = tk.forward(model, kin_true, q)
    m = p @ R_mb.T + [1.0, 2.0, 3.0]
    R_meas = R_mb @ R_t @ so3_exp(rng.normal(0, 0.01, (len(q), 3)))
    K = len(tk.nominal_vector(model))
    prob = _Problem(model, q, m, 0, "absolute", "full", np.eye(3), np.arange(K), R_meas, 500.0)
    x = np.concatenate([kin_true + 0.003, np.deg2rad([2.0, -1.0, 39.0]), [0.5, 1.5, 2.0]])
    J = prob.jacobian(x)
    assert J.shape == (6 * len(q), K + 6)
    for k in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[k] += H
        xm[k] -= H
        fd = (prob.residual(xp) - prob.residual(xm)) / (2 * H)
        np.testing.assert_allclose(J[:, k], fd, atol=2e-5 * max(1.0, np.abs(fd).max()))


def test_tool_point_is_identified_with_its_own_prior(robot, varied_q):
    """The nominal says the tool point is 10 mm off; the data (noise 0.01 mm) put it right."""
    rng = np.random.default_rng(5)
    truth = robot.with_params(random_error_set(robot, rng, 0.5, 0.05))
    truth.tool = Tool([0.0, 0.0, 120.0])
    nominal = robot.with_tool(Tool([0.0, 8.0, 126.0]))
    _, p = tk.forward(truth, tk.nominal_vector(truth), varied_q)
    m = p + [100.0, -50.0, 20.0] + rng.normal(0, 0.01, p.shape)
    res = identify(nominal, varied_q, m, IdentifySettings(frame_rotation="none", holdout=0.25, seed=2))
    assert res.names[-3:] == ["tool_x", "tool_y", "tool_z"]
    assert res.robot.tool is not None
    assert res.stats["after"]["holdout"]["mean"] < 0.05
    assert res.stats["before"]["holdout"]["mean"] > 1.0
    # held to the arm's tolerance (1 mm), the same tool error cannot be explained
    tight = identify(nominal, varied_q, m, IdentifySettings(
        frame_rotation="none", holdout=0.25, seed=2, prior=PriorTolerances(tool_mm=0.1, length_mm=0.1),
        widen_prior=False))
    assert tight.stats["after"]["holdout"]["mean"] > 10 * res.stats["after"]["holdout"]["mean"]


def test_pose_measurements_add_orientation_rows(robot, varied_q):
    """Orientation measured too: a tool frame is added (started from the data), the frame's
    tilted rotation is found by default, and held-out orientation errors reach the noise."""
    rng = np.random.default_rng(7)
    truth = robot.with_params(random_error_set(robot, rng, 0.5, 0.05))
    truth.tool = Tool([10.0, 0.0, 80.0], so3_exp(np.deg2rad([0.0, 30.0, 0.0])))
    R_mb = frame_rotation_matrix(np.eye(3), np.deg2rad([0.0, 20.0, 90.0]))
    R_t, p = tk.forward(truth, tk.nominal_vector(truth), varied_q)
    m = p @ R_mb.T + [500.0, 0.0, 0.0] + rng.normal(0, 0.02, p.shape)
    R_meas = R_mb @ R_t @ so3_exp(rng.normal(0, np.deg2rad(0.01), p.shape))
    nominal = robot.with_tool(Tool([10.0, 0.0, 80.0]))
    res = identify(nominal, varied_q, m, IdentifySettings(holdout=0.25, seed=1), R_meas_tool=R_meas)
    assert res.solver["frame_rotation"] == "full"
    assert res.robot.tool.is_frame and "tool_rz" in res.names
    st = res.stats["after"]
    assert st["holdout"]["mean"] < 0.1
    assert st["holdout_orientation_deg"]["mean"] < 0.05
    assert res.orientation["noise"] == "estimated"
    assert 0.003 < res.orientation["noise_deg"] < 0.03          # truth: 0.01 deg per axis
    np.testing.assert_allclose(res.robot.tool.R_flange_tool, truth.tool.R_flange_tool, atol=2e-3)
    with pytest.raises(InputDataError, match="orientations"):
        identify(nominal, varied_q, m, R_meas_tool=R_meas[:3])


def test_cross_validation_holds_out_every_row_once(robot, varied_q):
    assert sorted(np.concatenate(make_folds(23, 5, seed=1)).tolist()) == list(range(23))
    assert [f.tolist() for f in make_folds(3, "loo")] == [[0], [1], [2]]
    with pytest.raises(InputDataError, match="folds"):
        make_folds(5, 1)
    rng = np.random.default_rng(9)
    truth = random_error_set(robot, rng, 0.5, 0.05)
    from armcal.calibration.kinematics import fk

    m = fk(truth, varied_q)[1] + rng.normal(0, 0.01, (len(varied_q), 3))
    cv = cross_validate(robot, varied_q, m, folds=4, settings=IdentifySettings(frame_rotation="none"))
    assert cv["after"]["n"] == len(varied_q) and cv["before"]["n"] == len(varied_q)
    assert cv["after"]["mean"] < 0.1 * cv["before"]["mean"]
    assert np.all(np.isfinite(cv["per_point_after_mm"]))


def test_identified_robots_always_load(robot, tmp_path):
    """Randomised identified parameters (twists moved by up to 3 deg, betas, tools) round-trip
    through the robot file with the same parameters: which joints carry beta is recorded."""
    rng = np.random.default_rng(11)
    for trial in range(30):
        params = robot.params.copy()
        params[:, 0] += np.deg2rad(rng.uniform(-3, 3, 6))
        params[:, 1:3] += rng.uniform(-5, 5, (6, 2))
        params[:, 3] += np.deg2rad(rng.uniform(-3, 3, 6))
        params[:, 4] = np.deg2rad(rng.uniform(-3, 3, 6))
        model = robot.with_params(params, f"trial {trial}")
        if trial % 3:
            R = so3_exp(rng.normal(0, 1, 3)) if trial % 3 == 2 else None
            model.tool = Tool(rng.normal(0, 100, 3), R)
        save_robot(model, tmp_path / "r.yaml")
        back = load_robot(tmp_path / "r.yaml")
        assert back.has_beta.tolist() == robot.has_beta.tolist()
        np.testing.assert_allclose(back.params, model.params, atol=1e-12)
        assert back.parameter_names() == robot.parameter_names()
        if model.tool is None:
            assert back.tool is None
        else:
            np.testing.assert_allclose(back.tool.position_mm, model.tool.position_mm, atol=1e-12)
            assert back.tool.is_frame == model.tool.is_frame
            if model.tool.is_frame:
                np.testing.assert_allclose(back.tool.R_flange_tool, model.tool.R_flange_tool,
                                           atol=1e-12)


def test_fit_far_above_the_stated_noise_is_reported(robot, varied_q):
    rng = np.random.default_rng(13)
    truth = random_error_set(robot, rng, 0.5, 0.05)
    from armcal.calibration.kinematics import fk

    m = fk(truth, varied_q)[1] + rng.normal(0, 0.05, (len(varied_q), 3))
    quiet = identify(robot, varied_q, m, IdentifySettings(frame_rotation="none", noise_mm=0.05))
    assert not quiet.warnings
    loud = identify(robot, varied_q, m, IdentifySettings(frame_rotation="none", noise_mm=0.002))
    assert any("times the stated noise" in w for w in loud.warnings)


def test_fk_command_adds_tool_columns_and_keeps_the_flange(tmp_path, robot):
    from armcal.calibration.kinematics import fk
    from armcal.tools import fk as fk_cmd

    model = _tool_robot(robot, True)
    save_robot(model, tmp_path / "tool.yaml")
    q = np.array([[0, 0, 0, 0, 0, 0], [10, 20, -30, 40, 50, -60.5]])
    (tmp_path / "j.csv").write_text("q1,q2,q3,q4,q5,q6\n" + "\n".join(
        ",".join(str(float(v)) for v in row) for row in q) + "\n")
    assert fk_cmd.main(["--robot", str(tmp_path / "tool.yaml"), "--joints",
                        str(tmp_path / "j.csv"), "--out", str(tmp_path / "p.csv")]) == 0
    lines = (tmp_path / "p.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[6:] == ["x", "y", "z", "rx_rad", "ry_rad", "rz_rad", "tool_x", "tool_y", "tool_z",
                          "tool_rx_rad", "tool_ry_rad", "tool_rz_rad"]
    values = np.array([[float(v) for v in line.split(",")[6:]] for line in lines[1:]])
    R_f, p_f = fk(robot.params, np.deg2rad(q))
    np.testing.assert_allclose(values[:, :3], p_f, atol=1e-9)          # the flange, as before
    R_t, p_t = tk.forward(model, tk.nominal_vector(model), np.deg2rad(q))
    np.testing.assert_allclose(values[:, 6:9], p_t, atol=1e-9)
    np.testing.assert_allclose(so3_exp(values[:, 9:12]), R_t, atol=1e-9)
    np.testing.assert_allclose(p_t, p_f + np.einsum("nij,j->ni", R_f, [30.0, -20.0, 120.0]),
                               atol=1e-9)


def test_every_command_shares_log_level_and_one_help_text():
    import importlib

    from armcal.tools.cli import COMMANDS

    for name, (module, text) in COMMANDS.items():
        mod = importlib.import_module(module)
        parser = (mod._parser if hasattr(mod, "_parser") else mod.build_parser)()
        assert parser.description == text, name
        assert any("--log-level" in a.option_strings for a in parser._actions), name


@pytest.mark.parametrize("true_scale", [1.0, 10.0])
def test_evidence_scales_recover_the_prior_size_of_a_linear_problem(true_scale):
    """y = A d + J n + e with d ~ N(0, (s * sd)^2): empirical Bayes finds s for the kind that
    is off and leaves the other at 1; the gain is large only when the stated size is wrong."""
    from armcal.calibration.prior_fit import EVIDENCE_GAIN_MIN, evidence_scales

    rng = np.random.default_rng(4)
    m, F = 600, 12
    A = rng.normal(size=(m, F))
    J = rng.normal(size=(m, 3))
    groups = ["length"] * 6 + ["offset"] * 6
    sd = np.ones(F)
    d = rng.normal(size=F) * sd * np.where(np.arange(F) < 6, true_scale, 1.0)
    y = A @ d + J @ rng.normal(size=3) * 100 + rng.normal(0, 0.5, m)
    out = evidence_scales(A, y, J, groups, lambda s: np.diag(1.0 / (sd * s) ** 2), None)
    assert out["sigma_mm"] == pytest.approx(0.5, rel=0.15)
    assert out["scales"]["offset"] < 2.0
    if true_scale == 1.0:
        assert out["log_evidence_gain"] < EVIDENCE_GAIN_MIN
        assert out["scales"]["length"] < 2.0
    else:
        assert out["log_evidence_gain"] > EVIDENCE_GAIN_MIN
        assert 4.0 < out["scales"]["length"] < 25.0       # 6 draws: a wide but honest band
