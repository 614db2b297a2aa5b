"""URDF import: the converted MDH model's FK equals the URDF chain's, on every shipped arm.

The reference is this file's own chain product, written from the URDF specification only
(child pose in parent = Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll) · Rot(axis, q)) over the
joints as the chain data lists them; it shares no code with the converter. The chain data of
the shipped arms (tests/data/urdf_chains/, extracted with ``armcal robot chain``, docs/urdf.md)
is the URDFs' own numbers, since the URDFs themselves are not in the repository.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armcal.calibration.kinematics import fk_robot
from armcal.calibration.urdf_import import chain_from_dict, chain_to_dict, chain_to_robot, parse_urdf, urdf_chain
from armcal.cell_config import load_robot
from armcal.cell_config.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CHAINS = sorted((REPO / "tests" / "data" / "urdf_chains").glob("*.json"))
ROBOTS = REPO / "cell_config" / "robots"
N_CONFIGURATIONS = 1000
TOL_MM = 1e-6
TOL_RAD = 1e-9


# ------------------------------------------------------------ the independent URDF product

def _axis_angle(axis, angle: float) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _origin(xyz, rpy) -> np.ndarray:
    roll, pitch, yaw = rpy
    T = np.eye(4)
    T[:3, :3] = _axis_angle([0, 0, 1], yaw) @ _axis_angle([0, 1, 0], pitch) @ _axis_angle([1, 0, 0], roll)
    T[:3, 3] = np.asarray(xyz, float) * 1000.0        # m -> mm
    return T


def urdf_pose(joints: list[dict], q: np.ndarray) -> np.ndarray:
    """T_base_tip (N, 4, 4) in mm for configurations q (N, 6), following the chain data."""
    q = np.atleast_2d(q)
    T = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    k = 0
    for j in joints:
        step = np.broadcast_to(_origin(j["xyz"], j["rpy"]), (len(q), 4, 4)).copy()
        if j["type"] in ("revolute", "continuous"):
            motion = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
            motion[:, :3, :3] = [_axis_angle(j["axis"], angle) for angle in q[:, k]]
            step = step @ motion
            k += 1
        T = T @ (np.linalg.inv(step) if j.get("inverse") else step)
    return T


def _limits(joints: list[dict]) -> np.ndarray:
    return np.array([j["limits"] or [-2 * np.pi, 2 * np.pi] for j in joints
                     if j["type"] in ("revolute", "continuous")])


def _deviation(robot, joints: list[dict], n: int, seed: int = 0) -> tuple[float, float]:
    lim = _limits(joints)
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, 6))
    R, p = fk_robot(robot, q)
    T = urdf_pose(joints, q)
    dp = float(np.max(np.linalg.norm(p - T[:, :3, 3], axis=1)))
    dR = float(np.max(np.linalg.norm(R - T[:, :3, :3], axis=(1, 2)) / math.sqrt(2)))   # ~ the angle
    return dp, dR


def _chain(path: Path):
    data = json.loads(path.read_text(encoding="utf-8"))
    steps, meta = chain_from_dict(data, path.name)
    return data, steps, meta


# ------------------------------------------------------------ the shipped arms

def test_every_shipped_arm_but_the_papers_has_its_chain():
    shipped = {p.stem for p in ROBOTS.glob("*.yaml")} - {"edv6007"}
    assert shipped == {p.stem for p in CHAINS}
    assert len(shipped) >= 14


@pytest.mark.parametrize("path", CHAINS, ids=[p.stem for p in CHAINS])
def test_converted_and_shipped_fk_equal_the_urdf_chain(path):
    data, steps, meta = _chain(path)
    converted = chain_to_robot(steps, meta["robot"], continuous_limit_rad=2 * np.pi)
    shipped = load_robot(f"robots/{path.stem}.yaml")
    for robot in (converted, shipped):
        dp, dR = _deviation(robot, data["joints"], N_CONFIGURATIONS)
        assert dp <= TOL_MM and dR <= TOL_RAD, (robot.name, dp, dR)
    # the shipped file is what the converter makes of the committed chain (reproducible)
    assert np.allclose(shipped.params, converted.params, rtol=0, atol=1e-12)
    assert np.array_equal(shipped.has_beta, converted.has_beta)
    for a, b in ((shipped.T_base_frame0, converted.T_base_frame0),
                 (shipped.T_frame6_flange, converted.T_frame6_flange)):
        assert (a is None) == (b is None) and (a is None or np.allclose(a, b, rtol=0, atol=1e-12))
    moving = [j for j in data["joints"] if j["type"] in ("revolute", "continuous")]
    for k, j in enumerate(moving):
        if j["limits"] is not None:
            assert np.allclose(shipped.limits[k], j["limits"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("path", CHAINS, ids=[p.stem for p in CHAINS])
def test_shipped_files_name_their_source_and_licence(path):
    source = json.loads(path.read_text(encoding="utf-8"))["source"]
    for key in ("repository", "commit", "path", "licence"):
        assert source.get(key), key
    assert len(source["commit"]) == 40
    header = [line for line in (ROBOTS / f"{path.stem}.yaml").read_text().splitlines() if line.startswith("#")]
    text = " ".join(header)
    for needed in (source["repository"], source["commit"], source["licence"], "tool0"):
        assert needed in text, needed


def test_known_geometry_ur10e_is_urs_dh_table_and_kuka_turns_its_base():
    ur = load_robot("robots/ur10e.yaml")
    # UR's published DH: d1 0.1807, a2 -0.6127, a3 -0.57155, d4 0.17415, d5 0.11985, d6 0.11655 m
    assert np.allclose(ur.params[:, 1], [180.7, 0, 0, 174.15, 119.85, 116.55], atol=1e-9)
    assert np.allclose(ur.params[:, 2], [0, -612.7, -571.55, 0, 0, 0], atol=1e-9)
    assert ur.T_base_frame0 is None and ur.T_frame6_flange is None
    assert list(np.flatnonzero(ur.has_beta) + 1) == [2, 3]
    kuka = load_robot("robots/kuka_kr16_2.yaml")
    assert np.allclose(kuka.T_base_frame0[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-15)


# ------------------------------------------------------------ random chains, every case

def _random_urdf(seed: int, parallel: tuple[int, ...] = (), tip_on_axis: bool = False,
                 tilt: float = 0.0) -> str:
    """A URDF whose 6 joints have random origins and axes (axes of joints k, k+1 parallel for k
    in ``parallel``), a fixed joint in the middle, a base link beside the chain and a random tip."""
    rng = np.random.default_rng(seed)

    def origin(scale=0.4):
        xyz = " ".join(repr(float(v)) for v in rng.uniform(-scale, scale, 3))
        rpy = " ".join(repr(float(v)) for v in rng.uniform(-math.pi, math.pi, 3))
        return f'<origin xyz="{xyz}" rpy="{rpy}"/>'

    lines = ['<robot name="random">'] + [f'<link name="l{i}"/>' for i in range(9)] + ['<link name="base"/>']
    lines.append(f'<joint name="mount" type="fixed"><parent link="l0"/><child link="base"/>{origin()}</joint>')
    axis = rng.normal(size=3)
    for i in range(6):
        if i - 1 not in parallel:
            axis = rng.normal(size=3)
        o = origin() if i - 1 not in parallel else \
            f'<origin xyz="{rng.uniform(-0.4, 0.4)} 0.1 0.2" rpy="0 {tilt} 0"/>'
        lines.append(f'<joint name="j{i + 1}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>{o}'
                     f'<axis xyz="{" ".join(repr(float(v)) for v in axis)}"/>'
                     f'<limit lower="-3" upper="3" effort="0" velocity="2"/></joint>')
    tip = '<origin xyz="0.1 0 0"/>' if tip_on_axis else origin()
    lines.append(f'<joint name="tip" type="fixed"><parent link="l6"/><child link="l7"/>{tip}</joint>')
    lines.append('</robot>')
    return "\n".join(lines)


def _joints_of(steps) -> list[dict]:
    return chain_to_dict(steps, "r", "base", "l7")["joints"]


@pytest.mark.parametrize("seed,parallel", [(1, ()), (2, (1,)), (3, (1, 2)), (4, (0, 3)), (5, (1, 2, 3))])
def test_random_chains_with_fixed_ends_and_parallel_axes(seed, parallel):
    urdf = parse_urdf(_random_urdf(seed, parallel), "random.urdf")
    steps = urdf_chain(urdf, "base", "l7", "random.urdf")
    assert steps[0].inverse and steps[0].joint.name == "mount"
    robot = chain_to_robot(steps, "random")
    assert robot.T_base_frame0 is not None and robot.T_frame6_flange is not None
    assert [k + 1 for k in np.flatnonzero(robot.has_beta)] == [k + 1 for k in sorted(parallel)]
    dp, dR = _deviation(robot, _joints_of(steps), 200, seed)
    assert dp <= TOL_MM and dR <= TOL_RAD
    # the robot file holds it: written and read back, the same FK
    from armcal.calibration.robot_model import RobotModel

    again = RobotModel.from_dict(robot.to_dict(), "random.yaml")
    dp, dR = _deviation(again, _joints_of(steps), 50, seed)
    assert dp <= TOL_MM and dR <= TOL_RAD


def test_near_parallel_axes_take_beta_and_stay_exact():
    text = _random_urdf(6, (1, 3), tilt=0.004)      # 0.23 deg: within the 1 deg of "parallel"
    steps = urdf_chain(parse_urdf(text, "r.urdf"), "base", "l7", "r.urdf")
    robot = chain_to_robot(steps, "r")
    assert list(np.flatnonzero(robot.has_beta) + 1) == [2, 4]
    assert np.all(np.abs(robot.params[[1, 3], 4]) > 1e-4)
    dp, dR = _deviation(robot, _joints_of(steps), 100)
    assert dp <= TOL_MM and dR <= TOL_RAD


# ------------------------------------------------------------ what armcal cannot model

def _serial(n: int = 6, kinds: dict | None = None, extra: str = "") -> str:
    kinds = kinds or {}
    out = ['<robot name="s">'] + [f'<link name="l{i}"/>' for i in range(n + 1)]
    for i in range(1, n + 1):
        kind = kinds.get(i, "revolute")
        limit = '' if kind == "continuous" else '<limit lower="-1" upper="1" effort="0" velocity="1"/>'
        out.append(f'<joint name="j{i}" type="{kind}"><parent link="l{i - 1}"/><child link="l{i}"/>'
                   f'<origin xyz="0 0 0.1" rpy="{0.5 * i} 0 0"/><axis xyz="0 0 1"/>{limit}</joint>')
    return "\n".join(out + [extra, "</robot>"])


@pytest.mark.parametrize("text,base,tip,words", [
    (_serial(7), "l0", "l7", ["'j7'", "axis 7", "6-axis"]),
    (_serial(5), "l0", "l5", ["5 revolute joints", "'j1'"]),
    (_serial(kinds={3: "prismatic"}), "l0", "l6", ["'j3'", "prismatic"]),
    (_serial(kinds={6: "continuous"}), "l0", "l6", ["'j6'", "continuous joint without limits"]),
    (_serial(extra='<link name="side"/><joint name="arm2" type="revolute"><parent link="l2"/>'
                   '<child link="side"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="0" '
                   'velocity="1"/></joint>'), "side", "l6", ["'arm2'", "branch"]),
    (_serial(), "l0", "nowhere", ["tip link 'nowhere'", "no such link"]),
    (_serial().replace('<child link="l4"/>', '<child link="l44"/>'), "l0", "l3", ["'j4'", "'l44' is missing"]),
    (_serial(extra='<joint name="again" type="fixed"><parent link="l0"/><child link="l3"/></joint>'),
     "l0", "l6", ["'again'", "already has the parent"]),
    ('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:include filename="x"/></robot>', "a", "b",
     ["xacro", "expand"]),
    ("<robot><link name='a'>", "a", "b", ["invalid XML"]),
])
def test_what_armcal_cannot_model_is_one_line_naming_the_element(text, base, tip, words):
    with pytest.raises(ConfigError) as err:
        steps = urdf_chain(parse_urdf(text, "bad.urdf"), base, tip, "bad.urdf")
        chain_to_robot(steps, "bad", source="bad.urdf")
    message = str(err.value)
    assert message.startswith("bad.urdf: ") and "\n" not in message
    for w in words:
        assert w in message, (w, message)


@pytest.mark.parametrize("old,new,words", [
    ('xyz="0 0 0.1"', 'xyz="0 0 0_1"', ["<origin xyz='0 0 0_1'>", "3 finite numbers"]),
    ('xyz="0 0 0.1"', 'xyz="0 0 \u0661"', ["3 finite numbers"]),
    ('upper="1"', 'upper="1_0"', ["<limit upper='1_0'>", "finite number"]),
    ('upper="1"', 'upper="nan"', ["<limit upper='nan'>"]),
])
def test_urdf_numbers_are_plain_ascii_decimal(old, new, words):
    """Python's float() reads '1_0' as 10 and an Arabic-Indic digit as a digit: a URDF holding
    those is corrupt, and says so (issue 23, the readers' one number syntax)."""
    text = _serial().replace(old, new, 1)
    with pytest.raises(ConfigError) as err:
        urdf_chain(parse_urdf(text, "n.urdf"), "l0", "l6", "n.urdf")
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_mimic_is_refused():
    text = _serial().replace('velocity="1"/></joint>', 'velocity="1"/><mimic joint="j1"/></joint>', 1)
    steps = urdf_chain(parse_urdf(text, "m.urdf"), "l0", "l6", "m.urdf")
    with pytest.raises(ConfigError, match=r"m.urdf: joint 'j1': mimics joint 'j1'"):
        chain_to_robot(steps, "m", source="m.urdf")


def test_continuous_joint_takes_the_given_limits():
    steps = urdf_chain(parse_urdf(_serial(kinds={6: "continuous"}), "c.urdf"), "l0", "l6", "c.urdf")
    robot = chain_to_robot(steps, "c", continuous_limit_rad=2 * np.pi)
    assert np.allclose(robot.limits[5], [-2 * np.pi, 2 * np.pi])


# ------------------------------------------------------------ the command

def _armcal(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "armcal.tools.cli", "robot", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_robot_import_and_chain_commands(tmp_path):
    urdf = tmp_path / "random.urdf"
    urdf.write_text(_random_urdf(7, (1, 2)))
    out = tmp_path / "r.yaml"
    r = _armcal("import", urdf, "--base", "base", "--tip", "l7", "--out", out, "--comment", "from a test")
    assert r.returncode == 0, r.stderr
    assert "FK against the URDF chain" in r.stdout and out.read_text().startswith("# from a test\n")
    chain = tmp_path / "c.json"
    r = _armcal("chain", urdf, "--base", "base", "--tip", "l7", "--out", chain, "--source", "licence=MIT")
    assert r.returncode == 0, r.stderr
    assert json.loads(chain.read_text())["source"] == {"licence": "MIT"}
    again = tmp_path / "again.yaml"
    assert _armcal("import", chain, "--out", again).returncode == 0
    a, b = load_robot(out), load_robot(again)
    assert np.array_equal(a.params, b.params) and np.array_equal(a.T_frame6_flange, b.T_frame6_flange)


@pytest.mark.parametrize("args,words", [
    (["--base", "base", "--tip", "l9"], ["tip link 'l9'"]),
    (["--base", "base"], ["needs --base and --tip"]),
])
def test_robot_import_errors_are_one_line_exit_2(tmp_path, args, words):
    urdf = tmp_path / "random.urdf"
    urdf.write_text(_random_urdf(8))
    r = _armcal("import", urdf, *args, "--out", tmp_path / "r.yaml")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and str(urdf) in r.stderr
    for w in words:
        assert w in r.stderr
    assert not (tmp_path / "r.yaml").exists()
