"""Export a :class:`RobotModel` as URDF text (metres, radians), exactly reproducing its FK.

Synopsis::

    text = robot_to_urdf(robot)                  # str; writing the file is the caller's job
    text = robot_to_urdf(corrected, name="EDV6007_calibrated")

Mapping (proof in ``docs/urdf.md``). MDH link ``i`` is::

    T_{i-1}_{i} = RotZ(q_i + theta_i) · TransZ(d_i) · TransX(a_i) · RotX(alpha_i) · RotY(beta_i)

URDF gives a joint's child the pose ``Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll) · Rot(axis, q)``
in its parent. Each MDH link becomes up to three URDF joints, each origin using at most one
non-zero rpy angle (so no Euler-order subtlety can creep in):

==============  ==========  =========================  =====================================
URDF joint      type        origin (xyz; rpy)          transform contributed
==============  ==========  =========================  =====================================
``joint{i}``    revolute z  ``0 0 0``; ``0 0 theta``   RotZ(theta) RotZ(q) = RotZ(q + theta)
``joint{i}_dh`` fixed       ``a 0 d``; ``alpha 0 0``   Trans(a,0,d) RotX(alpha)
                                                       = TransZ(d) TransX(a) RotX(alpha)
``joint{i}_beta`` fixed     ``0 0 0``; ``0 beta 0``    RotY(beta) (only where ``has_beta``)
==============  ==========  =========================  =====================================

Links: ``base_link`` is the robot's base: MDH frame 0, or, when the robot has a fixed base
transform, the parent of ``frame0`` through the fixed ``base_joint``; ``link{i}`` is the body
joint ``i`` moves (its frame sits at the origin of frame i-1, rotated by q_i + theta_i);
``frame{i}`` is MDH frame i (with ``frame{i}_alpha`` between the two fixed joints where beta
exists); a last fixed joint ``flange_joint`` leads to ``flange``, the end point frame: MDH
frame 6, or the robot's flange transform from it. Joint names
``joint1..joint6`` carry the joint readings q (same zero as armcal's joints CSV).

Limits: ``lower``/``upper`` are the robot's joint limits (rad). ``velocity`` is ``max_speed``
(rad/s), or :data:`UNLIMITED_VELOCITY` where the robot file gives none; ``effort`` is 0
(armcal has no dynamics). Links carry no inertia or geometry.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from armcal.cell_config.numbers import plain_number

from .robot_model import RobotModel

MM_PER_M = 1000.0
UNLIMITED_VELOCITY = 1000.0
"""rad/s written where the robot has no speed limit (URDF requires a number)."""


def robot_to_urdf(robot: RobotModel, name: str | None = None) -> str:
    """URDF text of ``robot``'s MDH chain from ``base_link`` to ``flange``.

    Args:
        robot: the model; ``params`` in rad/mm, ``limits`` in rad.
        name: the URDF ``<robot name>``; defaults to ``robot.name``.

    Returns:
        The URDF document as a string (UTF-8 XML with declaration, lengths in metres).
    """
    root = ET.Element("robot", name=name or robot.name)
    root.append(ET.Comment(
        " armcal export of a 5-parameter MDH chain: joint{i} is RotZ(q + theta), "
        "joint{i}_dh is TransZ(d) TransX(a) RotX(alpha), joint{i}_beta is RotY(beta). "
        "Metres and radians. "))
    if robot.compliance_rad_per_m is not None:
        # URDF has no element for a joint's gravity sag: say so where the reader will look
        c = np.rad2deg(robot.compliance_rad_per_m)
        root.append(ET.Comment(
            " NOT in this file: the model's gravity compliance (joint2 "
            f"{c[1]:.6g}, joint3 {c[2]:.6g} deg per m of the wrist centre's lever); "
            "the armcal robot YAML carries it. "))
    _link(root, "base_link")
    parent = "base_link"
    if robot.T_base_frame0 is not None:
        _link(root, "frame0")
        _joint(root, "base_joint", "fixed", "base_link", "frame0", *_origin(robot.T_base_frame0))
        parent = "frame0"
    for i in range(robot.n_joints):
        theta, d, a, alpha, beta = robot.params[i]
        n = i + 1
        body = f"link{n}"
        frame = f"frame{n}"
        _link(root, body)
        joint = _joint(root, f"joint{n}", "revolute", parent, body, (0.0, 0.0, 0.0),
                       (0.0, 0.0, theta))
        ET.SubElement(joint, "axis", xyz="0 0 1")
        speed = robot.max_speed[i]
        ET.SubElement(joint, "limit", lower=str(plain_number(robot.limits[i, 0])),
                      upper=str(plain_number(robot.limits[i, 1])), effort="0",
                      velocity=str(plain_number(speed if np.isfinite(speed) else UNLIMITED_VELOCITY)))
        twist_child = f"frame{n}_alpha" if robot.has_beta[i] else frame
        _link(root, twist_child)
        _joint(root, f"joint{n}_dh", "fixed", body, twist_child,
               (a / MM_PER_M, 0.0, d / MM_PER_M), (alpha, 0.0, 0.0))
        if robot.has_beta[i]:
            _link(root, frame)
            _joint(root, f"joint{n}_beta", "fixed", twist_child, frame, (0.0, 0.0, 0.0),
                   (0.0, beta, 0.0))
        parent = frame
    _link(root, "flange")
    _joint(root, "flange_joint", "fixed", parent, "flange", *_origin(robot.T_frame6_flange))
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _origin(T: np.ndarray | None) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """URDF origin (xyz in m, rpy in rad) of a fixed (4, 4) transform in mm; None: identity.

    rpy is URDF's Rz(yaw) Ry(pitch) Rx(roll), from scipy's intrinsic "ZYX" angles; at
    pitch = +-90 deg the split between roll and yaw is arbitrary but the rotation is exact."""
    if T is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    import warnings

    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # gimbal lock: still the same rotation
        yaw, pitch, roll = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")
    x, y, z = (float(v) / MM_PER_M for v in T[:3, 3])
    return (x, y, z), (float(roll), float(pitch), float(yaw))


def _link(root: ET.Element, name: str) -> None:
    ET.SubElement(root, "link", name=name)


def _joint(root: ET.Element, name: str, kind: str, parent: str, child: str,
           xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> ET.Element:
    joint = ET.SubElement(root, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=" ".join(str(plain_number(v)) for v in xyz),
                  rpy=" ".join(str(plain_number(v)) for v in rpy))
    return joint
