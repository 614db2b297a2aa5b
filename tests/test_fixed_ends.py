"""A robot file's fixed base and flange transforms (``base:``, ``flange:``) are honoured by the
file format, fk_robot, the tool kinematics (identification), IK and chain_only."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration import tool_kinematics as tk
from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.ik import solve_ik
from armcal.calibration.kinematics import fk, fk_matrix, fk_robot
from armcal.calibration.poses import so3_exp
from armcal.calibration.robot_model import RobotModel, Tool
from armcal.cell_config import load_robot
from armcal.cell_config.errors import ConfigError


def _T(rv, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.asarray(rv, float))
    T[:3, 3] = t
    return T


BASE = _T([0.3, -2.0, 0.4], [120.0, -40.0, 15.0])
FLANGE = _T([0.2, 0.1, -1.1], [5.0, -7.0, 60.0])


def _robot(tool: Tool | None = None) -> RobotModel:
    r = load_robot("robots/edv6007.yaml")
    r.T_base_frame0, r.T_frame6_flange, r.tool = BASE.copy(), FLANGE.copy(), tool
    return r


def _q(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (n, 6))


def test_fk_robot_is_base_chain_flange():
    r, q = _robot(), _q(20)
    R, p = fk_robot(r, q)
    T = BASE @ fk_matrix(r.params, q) @ FLANGE
    assert np.allclose(R, T[:, :3, :3], atol=1e-14) and np.allclose(p, T[:, :3, 3], atol=1e-10)
    plain = load_robot("robots/edv6007.yaml")          # no ends: fk_robot is fk
    assert np.array_equal(fk_robot(plain, q)[1], fk(plain.params, q)[1])


def test_the_file_holds_them_and_refuses_unknown_keys():
    r = _robot(Tool([1.0, 2.0, 3.0]))
    again = RobotModel.from_dict(r.to_dict(), "r.yaml")
    assert np.allclose(again.T_base_frame0, BASE, atol=1e-12)
    assert np.allclose(again.T_frame6_flange, FLANGE, atol=1e-12)
    d = r.to_dict()
    d["flange"]["scale"] = 2
    with pytest.raises(ConfigError, match=r"r.yaml: flange.scale: unknown key"):
        RobotModel.from_dict(d, "r.yaml")
    assert "base" not in load_robot("robots/edv6007.yaml").to_dict()


@pytest.mark.parametrize("tool", [None, Tool([10.0, -5.0, 80.0]),
                                  Tool([10.0, -5.0, 80.0], so3_exp([0.1, 0.2, -0.3]))])
def test_tool_kinematics_applies_the_ends_and_its_jacobian_is_right(tool):
    r, q = _robot(tool), _q(5, 1)
    kin = tk.nominal_vector(r)
    R, p = tk.forward(r, kin, q)
    R_f, p_f = fk_robot(r, q)
    if tool is None:
        assert np.allclose(p, p_f) and np.allclose(R, R_f)
    else:
        assert np.allclose(p, p_f + np.einsum("nij,j->ni", R_f, tool.position_mm))
    R0, p0, Jp, Jw = tk.forward_jacobian(r, kin, q)
    assert np.allclose(p0, p) and np.allclose(R0, R)
    h = 1e-6
    for k in range(len(kin)):
        dk = np.zeros_like(kin)
        dk[k] = h
        Rp, pp = tk.forward(r, kin + dk, q)
        Rm, pm = tk.forward(r, kin - dk, q)
        assert np.allclose((pp - pm) / (2 * h), Jp[:, :, k], atol=1e-5)
        W = (Rp - Rm) / (2 * h) @ np.swapaxes(R, 1, 2)          # [w]x
        assert np.allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1), Jw[:, :, k], atol=1e-7)


def test_ik_reaches_targets_given_in_the_base_and_flange_frames():
    r = _robot()
    q = np.deg2rad([[10, 20, -30, 40, 50, -60], [-20, 40, 10, -30, 60, 20]])
    R, p = fk_robot(r, q)
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, p
    q_ik = solve_ik(r, T, q + 0.05)
    R2, p2 = fk_robot(r, q_ik)
    assert np.allclose(p2, p, atol=1e-5) and np.allclose(R2, R, atol=1e-8)


def test_chain_only_and_back_keep_the_tool_on_the_arm():
    tool = Tool([10.0, -5.0, 80.0], so3_exp([0.1, 0.2, -0.3]))
    r, q = _robot(tool), _q(4, 2)
    chain = r.chain_only()
    assert not chain.has_fixed_ends
    R_t, p_t = tk.forward(r, tk.nominal_vector(r), q)
    R_c, p_c = tk.forward(chain, tk.nominal_vector(chain), q)     # tool pose in frame 0
    assert np.allclose(p_t, p_c @ BASE[:3, :3].T + BASE[:3, 3]) and np.allclose(R_t, BASE[:3, :3] @ R_c)
    back = chain.with_fixed_ends(r.T_base_frame0, r.T_frame6_flange)
    assert np.allclose(back.tool.position_mm, tool.position_mm) and np.allclose(back.tool.R_flange_tool,
                                                                                tool.R_flange_tool)


def test_identification_fits_points_measured_at_the_robot_files_flange():
    """Noise-free points of the nominal arm with ends: the nominal model already fits (the
    ends are applied); without them it would be millimetres off."""
    r, q = _robot(), _q(40, 3) * 0.6
    _, p = fk_robot(r, q)
    res = identify(r, q, p, IdentifySettings(regularisation="none", frame_rotation="none"))
    assert res.stats["after"]["fit"]["max"] < 1e-6
    assert np.allclose(res.robot.T_frame6_flange, FLANGE) and np.allclose(res.robot.T_base_frame0, BASE)
