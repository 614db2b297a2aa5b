"""URDF export: the exported chain, composed independently with numpy, equals armcal's FK.

The composer below follows the URDF specification only (child pose in parent =
Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll) · Rot(axis, q)); it knows nothing of MDH.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.robot_model import RobotModel
from armcal.calibration.urdf import UNLIMITED_VELOCITY, robot_to_urdf


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    ex, ey, ez = np.eye(3)
    return _rot(ez, y) @ _rot(ey, p) @ _rot(ex, r)


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def _chain(urdf: str) -> list[dict]:
    """Joints from the root link to ``flange``, in order, parsed from the URDF text."""
    root = ET.fromstring(urdf)
    by_child = {}
    for j in root.findall("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        by_child[j.find("child").get("link")] = {
            "name": j.get("name"), "type": j.get("type"), "parent": j.find("parent").get("link"),
            "xyz": _floats(origin.get("xyz")), "rpy": _floats(origin.get("rpy")),
            "axis": _floats(axis.get("xyz")) if axis is not None else None,
            "limit": j.find("limit"),
        }
    chain, link = [], "flange"
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link]["parent"]
    assert link == "base_link"
    return chain[::-1]


def _compose(chain: list[dict], q: np.ndarray) -> np.ndarray:
    """T_base_flange (4, 4) in metres for joint values ``q`` given to the revolute joints."""
    T = np.eye(4)
    k = 0
    for j in chain:
        step = np.eye(4)
        step[:3, :3] = _rpy(*j["rpy"])
        step[:3, 3] = j["xyz"]
        if j["type"] == "revolute":
            motion = np.eye(4)
            motion[:3, :3] = _rot(j["axis"], q[k])
            step = step @ motion
            k += 1
        else:
            assert j["type"] == "fixed"
        T = T @ step
    assert k == len(q)
    return T


def _perturbed(robot: RobotModel, seed: int) -> RobotModel:
    """Realistic but non-trivial errors on every parameter, beta included."""
    rng = np.random.default_rng(seed)
    scale = np.array([np.deg2rad(0.5), 2.0, 2.0, np.deg2rad(0.5), np.deg2rad(0.5)])
    return robot.with_params(robot.params + rng.normal(size=robot.params.shape) * scale)


@pytest.mark.parametrize("variant", ["nominal", "perturbed"])
def test_urdf_chain_reproduces_fk(edv6007, variant):
    robot = edv6007 if variant == "nominal" else _perturbed(edv6007, seed=3)
    if variant == "perturbed":
        assert abs(robot.params[1, 4]) > 1e-4  # beta2 is really exercised
    chain = _chain(robot_to_urdf(robot))
    rng = np.random.default_rng(7)
    q = rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(50, 6))
    expected = fk_matrix(robot.params, q)
    for n in range(len(q)):
        T = _compose(chain, q[n])
        np.testing.assert_allclose(T[:3, 3] * 1000.0, expected[n, :3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], expected[n, :3, :3], rtol=0, atol=1e-12)


def test_urdf_at_zero_puts_flange_at_the_documented_pose(edv6007):
    T = _compose(_chain(robot_to_urdf(edv6007)), np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [0.5, 0.0, 0.846], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_beta_on_other_joints_is_exported():
    """A model whose beta sits on joint 3 (parallel axes 3 and 4), not only joint 2."""
    params = np.array([
        [0.1, 300.0, 50.0, np.pi / 2, 0.0],
        [0.2, 0.0, 400.0, 0.0, 0.01],
        [-0.3, 0.0, 350.0, 0.0, -0.02],
        [0.0, 100.0, 0.0, np.pi / 2, 0.0],
        [0.0, 0.0, 0.0, -np.pi / 2, 0.0],
        [0.0, 80.0, 0.0, 0.0, 0.0],
    ])
    has_beta = np.array([False, True, True, False, False, False])
    robot = RobotModel("parallel<&>arm", params, has_beta, np.tile([-3.0, 3.0], (6, 1)))
    text = robot_to_urdf(robot)
    root = ET.fromstring(text)
    assert root.get("name") == "parallel<&>arm"
    names = [j.get("name") for j in root.findall("joint")]
    assert "joint2_beta" in names and "joint3_beta" in names and "joint1_beta" not in names
    chain = _chain(text)
    q = np.random.default_rng(1).uniform(-3.0, 3.0, size=(20, 6))
    expected = fk_matrix(robot.params, q)
    for n in range(len(q)):
        T = _compose(chain, q[n])
        np.testing.assert_allclose(T[:3, 3] * 1000.0, expected[n, :3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], expected[n, :3, :3], rtol=0, atol=1e-12)


def test_joint_limits_names_and_speeds(edv6007):
    robot = edv6007.with_params(edv6007.params)
    robot.max_speed[5] = np.inf
    chain = _chain(robot_to_urdf(robot, name="edv-cal"))
    revolute = [j for j in chain if j["type"] == "revolute"]
    assert [j["name"] for j in revolute] == [f"joint{i}" for i in range(1, 7)]
    for i, j in enumerate(revolute):
        np.testing.assert_array_equal(j["axis"], [0.0, 0.0, 1.0])
        limit = j["limit"]
        assert float(limit.get("lower")) == robot.limits[i, 0]
        assert float(limit.get("upper")) == robot.limits[i, 1]
        speed = robot.max_speed[i] if np.isfinite(robot.max_speed[i]) else UNLIMITED_VELOCITY
        assert float(limit.get("velocity")) == speed
    assert chain[-1]["name"] == "flange_joint"


def test_name_defaults_to_robot_name(edv6007):
    assert ET.fromstring(robot_to_urdf(edv6007)).get("name") == edv6007.name


def test_fixed_base_and_flange_transforms_are_exported():
    """base: and flange: (docs/robot-format.md) become the fixed joints base_joint and
    flange_joint, with full rpy; the composed URDF still equals fk_robot."""
    from armcal.calibration.kinematics import fk_robot
    from armcal.calibration.poses import so3_exp
    from armcal.cell_config import load_robot

    robot = load_robot("robots/edv6007.yaml")
    for attr, rv, t in (("T_base_frame0", [0.3, -2.0, 0.4], [120.0, -40.0, 15.0]),
                        ("T_frame6_flange", [np.pi / 2, 0.0, 0.0], [5.0, -7.0, 60.0])):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = so3_exp(np.array(rv)), t
        setattr(robot, attr, T)
    chain = _chain(robot_to_urdf(robot))
    assert [j["name"] for j in chain][0] == "base_joint" and chain[-1]["name"] == "flange_joint"
    q = np.random.default_rng(5).uniform(-2, 2, (30, 6))
    R, p = fk_robot(robot, q)
    for k in range(len(q)):
        T = _compose(chain, q[k])
        assert np.allclose(T[:3, 3] * 1000.0, p[k], atol=1e-9) and np.allclose(T[:3, :3], R[k], atol=1e-12)
