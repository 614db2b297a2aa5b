"""Import a URDF serial chain of 6 revolute joints as armcal's 5-parameter MDH robot model.

Synopsis::

    urdf = parse_urdf(text, "ur10e.urdf")                # URDF XML text -> Urdf (no file I/O)
    steps = urdf_chain(urdf, "base", "tool0")            # the joints from base to tip, in order
    robot = chain_to_robot(steps, "UR10e")               # RobotModel (mm, rad inside)
    T = chain_pose(steps, q)                             # (N, 4, 4) T_base_tip by URDF's rules, mm
    data = chain_to_dict(steps, ...); steps = chain_from_dict(data, "ur10e.json")

URDF gives a child link's pose in its parent as ``Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll) ·
Rot(axis, q)``. :func:`chain_to_robot` evaluates the chain at q = 0, takes each joint's axis
as a line in the base frame, and builds the MDH frames on those lines (docs/urdf.md,
"Import"): frame i-1's z is joint i's axis (the URDF's direction, so q keeps the URDF's sign
and zero); where the axes of joints i and i+1 are within ``PARALLEL_TOL_DEG`` of parallel
the link is Hayati's (d_i = 0 and beta_i), elsewhere the common normal's (beta_i = 0). What
the six links cannot hold is kept exactly in the robot's fixed ends: ``T_base_frame0`` (MDH
frame 0 in the base link) and ``T_frame6_flange`` (the tip link in frame 6), each None where
it is the identity. So ``fk_robot(robot, q)`` equals the URDF's ``T_base_tip(q)`` to rounding.

Errors are :class:`ConfigError` naming the source and the element (joint or link): one line.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from armcal.cell_config.errors import ConfigError
from armcal.cell_config.numbers import parse_number

from .poses import so3_exp, so3_log
from .robot_model import PARALLEL_TOL_DEG, RobotModel

MM_PER_M = 1000.0
N_JOINTS = 6
CHAIN_FORMAT = "armcal-urdf-chain-1"
"""``format`` of the chain data :func:`chain_to_dict` writes (``armcal robot chain``)."""

MOVING = ("revolute", "continuous")
KNOWN_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_IDENTITY_TOL_MM = 1e-9
_IDENTITY_TOL_RAD = 1e-12
"""A fixed end within these of the identity is dropped (it moves no point by 1e-9 mm)."""
_LENGTH_EPS_M = 1e-12
"""Lengths below this (m) count as zero when a direction is taken from them."""


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` as URDF defines it (metres, radians).

    Attributes:
        name, kind (URDF ``type``), parent, child: as in the file.
        xyz_m, rpy_rad: the ``<origin>`` (defaults 0).
        axis: the ``<axis xyz>`` as written (default 1 0 0), not normalised.
        limits_rad: (lower, upper) of ``<limit>``, or None without one (or without both
            lower and upper on a continuous joint).
        velocity_rad_s: ``<limit velocity>``, or None.
        mimic: the joint named by ``<mimic joint>``, or None.
    """

    name: str
    kind: str
    parent: str
    child: str
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    limits_rad: tuple[float, float] | None = None
    velocity_rad_s: float | None = None
    mimic: str | None = None

    def origin(self) -> np.ndarray:
        """(4, 4) Trans(xyz) · Rz(yaw) Ry(pitch) Rx(roll), translation in mm."""
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(*self.rpy_rad)
        T[:3, 3] = np.asarray(self.xyz_m, float) * MM_PER_M
        return T

    def unit_axis(self) -> np.ndarray:
        a = np.asarray(self.axis, float)
        return a / np.linalg.norm(a)


@dataclass(frozen=True)
class Urdf:
    """A parsed URDF: the robot's name, its link names, its joints (file order)."""

    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]


@dataclass(frozen=True)
class ChainStep:
    """One joint on the path from base to tip; ``inverse``: crossed from child to parent
    (only fixed joints: a frame such as ROS-Industrial's ``base`` beside the chain)."""

    joint: UrdfJoint
    inverse: bool = False


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) Rz(yaw) · Ry(pitch) · Rx(roll), URDF's fixed-axis roll, pitch, yaw (rad)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by ``angle`` (N,) rad about the unit ``axis`` (3,) (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


# ----------------------------------------------------------------------------- parsing

def parse_urdf(text: str, source: str) -> Urdf:
    """Parse URDF XML text (xml.etree; no file I/O, no xacro). ConfigError naming ``source``."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError(f"{source}: invalid XML: {exc}") from None
    if _is_xacro(root):
        raise ConfigError(f"{source}: is a xacro file (xacro elements or ${{...}} expressions): expand "
                          f"it first, e.g. `xacro {source} > robot.urdf` (docs/urdf.md)")
    if root.tag != "robot":
        raise ConfigError(f"{source}: root element <{root.tag}>: expected <robot>")
    links: list[str] = []
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise ConfigError(f"{source}: <link> without a name")
        if name in links:
            raise ConfigError(f"{source}: link {name!r}: defined twice")
        links.append(name)
    joints = [_parse_joint(el, source) for el in root.findall("joint")]
    seen: set[str] = set()
    for j in joints:
        if j.name in seen:
            raise ConfigError(f"{source}: joint {j.name!r}: defined twice")
        seen.add(j.name)
    return Urdf(root.get("name", ""), tuple(links), tuple(joints))


def _is_xacro(root: ET.Element) -> bool:
    for el in root.iter():
        if "xacro" in el.tag or any("${" in v or "$(" in v for v in el.attrib.values()):
            return True
    return False


def _parse_joint(el: ET.Element, source: str) -> UrdfJoint:
    name = el.get("name") or ""
    where = f"{source}: joint {name!r}"
    if not name:
        raise ConfigError(f"{source}: <joint> without a name")
    kind = el.get("type") or ""
    if kind not in KNOWN_TYPES:
        raise ConfigError(f"{where}: type {kind!r}: expected one of {', '.join(KNOWN_TYPES)}")
    links = []
    for tag in ("parent", "child"):
        sub = el.find(tag)
        if sub is None or not sub.get("link"):
            raise ConfigError(f"{where}: <{tag} link=...> missing")
        links.append(sub.get("link") or "")
    origin = el.find("origin")
    xyz = _vector(origin, "xyz", (0.0, 0.0, 0.0), where)
    rpy = _vector(origin, "rpy", (0.0, 0.0, 0.0), where)
    axis = _vector(el.find("axis"), "xyz", (1.0, 0.0, 0.0), where)
    if kind in MOVING + ("prismatic",) and not np.linalg.norm(axis) > 0:
        raise ConfigError(f"{where}: <axis xyz> is the zero vector")
    limits, velocity = _limits(el.find("limit"), kind, where)
    mimic = el.find("mimic")
    return UrdfJoint(name, kind, links[0], links[1], xyz, rpy, axis, limits, velocity,
                     None if mimic is None else (mimic.get("joint") or "?"))


def _vector(el: ET.Element | None, attr: str, default: tuple, where: str) -> tuple:
    if el is None or el.get(attr) is None:
        return default
    text = el.get(attr) or ""
    parsed = [parse_number(v) for v in text.split()]
    values = tuple(v for v in parsed if v is not None)
    if len(parsed) != 3 or len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{where}: <{el.tag} {attr}={text[:60]!r}>: expected 3 finite numbers")
    return values


def _number(el: ET.Element, attr: str, where: str) -> float | None:
    text = el.get(attr)
    if text is None:
        return None
    parsed = parse_number(text.strip())
    value = math.nan if parsed is None else parsed
    if not math.isfinite(value):
        raise ConfigError(f"{where}: <limit {attr}={text[:40]!r}>: expected a finite number")
    return value


def _limits(el: ET.Element | None, kind: str, where: str):
    """(limits_rad or None, velocity or None) of a ``<limit>``; URDF's lower/upper default 0."""
    if el is None:
        if kind == "revolute":
            raise ConfigError(f"{where}: revolute joint without <limit>")
        return None, None
    lower, upper = _number(el, "lower", where), _number(el, "upper", where)
    velocity = _number(el, "velocity", where)
    if kind == "continuous" and (lower is None or upper is None):
        return None, velocity
    return (lower or 0.0, upper or 0.0), velocity


# ----------------------------------------------------------------------------- the chain

def urdf_chain(urdf: Urdf, base: str, tip: str, source: str) -> list[ChainStep]:
    """The joints from link ``base`` to link ``tip``, in order.

    Down from the base to the tip every joint is crossed parent -> child. A base beside the
    chain (a frame fixed to one of its links, such as ROS-Industrial's ``base``) is allowed:
    the path may first climb from the base through FIXED joints to the common ancestor.
    ConfigError for a missing link, a link with two parents, a tip not below the base.
    """
    for role, link in (("base", base), ("tip", tip)):
        if link not in urdf.links:
            raise ConfigError(f"{source}: {role} link {link!r}: no such link in the URDF "
                              f"({len(urdf.links)} links: {', '.join(urdf.links[:12])}"
                              f"{' ...' if len(urdf.links) > 12 else ''})")
    if base == tip:
        raise ConfigError(f"{source}: base and tip are the same link {base!r}")
    by_child: dict[str, UrdfJoint] = {}
    for j in urdf.joints:
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in urdf.links:
                raise ConfigError(f"{source}: joint {j.name!r}: {role} link {link!r} is missing")
        if j.child in by_child:
            raise ConfigError(f"{source}: joint {j.name!r}: link {j.child!r} already has the parent "
                              f"joint {by_child[j.child].name!r} (not a tree)")
        by_child[j.child] = j
    up_from_tip = _ancestors(tip, by_child, source)
    up_from_base = _ancestors(base, by_child, source)
    tip_links = [tip] + [j.parent for j in up_from_tip]
    climb: list[UrdfJoint] = []
    for j in up_from_base:
        if j.child in tip_links:
            break
        climb.append(j)
    meet = climb[-1].parent if climb else base
    if meet not in tip_links:
        raise ConfigError(f"{source}: base {base!r} and tip {tip!r} are not connected")
    down = up_from_tip[:tip_links.index(meet)][::-1]
    for j in climb:
        if j.kind != "fixed":
            raise ConfigError(f"{source}: joint {j.name!r} ({j.kind}) lies on a branch between base "
                              f"{base!r} and tip {tip!r}: the tip is not below the base; armcal "
                              f"needs one serial chain from base down to tip")
    return [ChainStep(j, True) for j in climb] + [ChainStep(j) for j in down]


def _ancestors(link: str, by_child: dict[str, UrdfJoint], source: str) -> list[UrdfJoint]:
    """The joints from ``link`` up to the root, nearest first (a cycle is refused)."""
    out: list[UrdfJoint] = []
    seen = {link}
    while link in by_child:
        j = by_child[link]
        out.append(j)
        link = j.parent
        if link in seen:
            raise ConfigError(f"{source}: joint {j.name!r}: the links form a cycle")
        seen.add(link)
    return out


def chain_pose(steps: list[ChainStep], q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_base_tip (mm) by URDF's rules for (N, 6) joint values q (rad) of the
    moving joints in path order: the straightforward product the converter must reproduce."""
    q = np.atleast_2d(np.asarray(q, float))
    T = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    k = 0
    for step in steps:
        j = step.joint
        if step.inverse:
            T = T @ np.linalg.inv(j.origin())
            continue
        T = T @ j.origin()
        if j.kind in MOVING:
            M = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
            M[:, :3, :3] = axis_rotation(j.unit_axis(), q[:, k])
            T = T @ M
            k += 1
    return T


# ----------------------------------------------------------------------------- conversion

def moving_joints(steps: list[ChainStep], source: str) -> list[UrdfJoint]:
    """The 6 revolute (or limited continuous) joints of the chain, base first; ConfigError
    naming the joint for anything armcal cannot model (prismatic, mimic, floating, planar,
    a seventh axis, fewer than six)."""
    moving = []
    for step in steps:
        j = step.joint
        where = f"{source}: joint {j.name!r}"
        if j.kind in ("prismatic", "floating", "planar"):
            raise ConfigError(f"{where}: {j.kind} joint between base and tip: armcal models "
                              f"revolute joints only")
        if j.kind == "fixed":
            continue
        if j.mimic is not None:
            raise ConfigError(f"{where}: mimics joint {j.mimic!r}: armcal needs {N_JOINTS} "
                              f"independent joints")
        moving.append(j)
        if len(moving) > N_JOINTS:
            raise ConfigError(f"{where}: is axis {len(moving)} between base and tip: armcal "
                              f"models {N_JOINTS}-axis arms")
    if len(moving) < N_JOINTS:
        names = ", ".join(repr(j.name) for j in moving) or "none"
        raise ConfigError(f"{source}: {len(moving)} revolute joints between base and tip ({names}): "
                          f"armcal models {N_JOINTS}-axis arms")
    return moving


def joint_limits(joints: list[UrdfJoint], source: str,
                 continuous_limit_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(6, 2) limits (rad) and (6,) speeds (rad/s, inf where none) of the moving joints.

    A continuous joint without lower/upper gets +-``continuous_limit_rad``, or is refused.
    """
    limits, speeds = [], []
    for j in joints:
        where = f"{source}: joint {j.name!r}"
        lim = j.limits_rad
        if lim is None:
            if continuous_limit_rad is None:
                raise ConfigError(f"{where}: continuous joint without limits: armcal needs joint "
                                  f"limits (give them with --continuous-limit-deg)")
            lim = (-continuous_limit_rad, continuous_limit_rad)
        if not lim[0] < lim[1]:
            raise ConfigError(f"{where}: <limit lower={lim[0]} upper={lim[1]}>: expected lower < upper")
        limits.append(lim)
        v = j.velocity_rad_s
        speeds.append(v if v is not None and v > 0 else np.inf)
    return np.array(limits, float), np.array(speeds, float)


def chain_to_robot(steps: list[ChainStep], name: str, *, source: str = "URDF",
                   continuous_limit_rad: float | None = None, description: str = "") -> RobotModel:
    """The MDH robot model (mm, rad) whose ``fk_robot`` equals ``chain_pose(steps, q)``.

    Args:
        steps: the path from base to tip (:func:`urdf_chain` or :func:`chain_from_dict`).
        name: the model's name.
        source: names the URDF in errors.
        continuous_limit_rad: limits +-this for a continuous joint without lower/upper.
        description: the model's description (where it came from).
    """
    joints = moving_joints(steps, source)
    limits, speeds = joint_limits(joints, source, continuous_limit_rad)
    lines, T_base_tip = _zero_pose_axes(steps)
    T_base_frame0 = _frame0(*lines[0])
    params, has_beta, frames = _links(lines, T_base_frame0, [j.name for j in joints], source)
    params[5], T_frame6 = _last_link(frames[-1], T_base_tip)
    T_frame6_flange = np.linalg.inv(T_frame6) @ T_base_tip
    home = np.clip(0.0, limits[:, 0], limits[:, 1])
    return RobotModel(name, params, has_beta, limits, speeds, home, description, None,
                      _unless_identity(T_base_frame0), _unless_identity(_clean_transform(T_frame6_flange)))


def check_conversion(robot: RobotModel, steps: list[ChainStep], n: int = 1000,
                     seed: int = 0) -> tuple[float, float]:
    """Largest position (mm) and rotation (rad) difference between ``fk_robot(robot, q)`` and
    :func:`chain_pose` over ``n`` random configurations uniform in the joint limits."""
    from scipy.spatial.transform import Rotation

    from .kinematics import fk_robot

    q = np.random.default_rng(seed).uniform(robot.limits[:, 0], robot.limits[:, 1], (n, N_JOINTS))
    T = chain_pose(steps, q)
    R, p = fk_robot(robot, q)
    dp = float(np.max(np.linalg.norm(p - T[:, :3, 3], axis=1)))
    dR = float(np.max(Rotation.from_matrix(np.swapaxes(R, 1, 2) @ T[:, :3, :3]).magnitude()))
    return dp, dR


def _zero_pose_axes(steps: list[ChainStep]) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """Each moving joint's axis at q = 0 as (unit direction, point) in the base frame (mm),
    and T_base_tip at q = 0."""
    T = np.eye(4)
    lines = []
    for step in steps:
        j = step.joint
        if step.inverse:
            T = T @ np.linalg.inv(j.origin())
            continue
        T = T @ j.origin()
        if j.kind in MOVING:
            lines.append((T[:3, :3] @ j.unit_axis(), T[:3, 3].copy()))
    return lines, T


def _frame0(u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """T_base_frame0: z on joint 1's axis (u through c), origin at the foot of the base origin
    on it, x the base's x made perpendicular (the base's y where x is the axis)."""
    o = c - (c @ u) * u
    x = np.array([1.0, 0.0, 0.0]) - u[0] * u
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - u[1] * u
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(u, x), u])
    T[:3, 3] = o
    return T


def _unless_identity(T: np.ndarray) -> np.ndarray | None:
    angle = np.linalg.norm(T[:3, :3] - np.eye(3))
    return None if (angle < _IDENTITY_TOL_RAD and np.linalg.norm(T[:3, 3]) < _IDENTITY_TOL_MM) else T


def mdh_transform(theta: float, d: float, a: float, alpha: float, beta: float) -> np.ndarray:
    """(4, 4) RotZ(theta) TransZ(d) TransX(a) RotX(alpha) RotY(beta) (rad, mm): one MDH link."""
    ct, st, ca, sa, cb, sb = (math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha),
                              math.cos(beta), math.sin(beta))
    Rz = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Rx @ Ry
    T[:3, 3] = [a * ct, a * st, d]
    return T


def _twist(theta: float, u_local: np.ndarray) -> tuple[float, float]:
    """(alpha, beta) that turn z onto ``u_local`` (frame i-1 coordinates) after RotZ(theta):
    RotX(alpha) RotY(beta) e_z = (sin b, -sin a cos b, cos a cos b)."""
    c, s = math.cos(theta), math.sin(theta)
    ux, uy, uz = c * u_local[0] + s * u_local[1], -s * u_local[0] + c * u_local[1], u_local[2]
    return math.atan2(-uy, uz), math.atan2(ux, math.hypot(uy, uz))


def _link_to(u: np.ndarray, c: np.ndarray, source: str, names: tuple[str, str]):
    """(theta, d, a, alpha, beta, parallel) of the link from a frame whose z is one axis (through
    the origin) to the next axis (direction u through point c, both in that frame, mm).

    Parallel axes (within PARALLEL_TOL_DEG): Hayati's link, d = 0 and the next origin where the
    next axis crosses the plane z = 0. Otherwise: along the common normal, beta = 0. The sign of
    x_i is the one nearer x_{i-1} (|theta| <= 90 deg); a is signed."""
    parallel = math.hypot(u[0], u[1]) < math.sin(math.radians(PARALLEL_TOL_DEG))
    if parallel:
        t = -c[2] / u[2]
        p = c + t * u
        d, a = 0.0, math.hypot(p[0], p[1])
        n = p[:2] / a if a > _LENGTH_EPS_M * MM_PER_M else np.array([1.0, 0.0])
    else:
        n = np.array([-u[1], u[0]]) / math.hypot(u[0], u[1])
        t = (c[2] * u[2] - c @ u) / (1.0 - u[2] ** 2)
        d = c[2] + t * u[2]
        p = c + t * u
        a = float(p[0] * n[0] + p[1] * n[1])
        if not np.all(np.isfinite([d, a])):
            raise ConfigError(f"{source}: joints {names[0]!r} and {names[1]!r}: degenerate axes")
    if n[0] < 0 or (n[0] == 0 and n[1] < 0):
        n, a = -n, -a
    theta = math.atan2(n[1], n[0])
    alpha, beta = _twist(theta, u)
    return theta, d, a, alpha, (beta if parallel else 0.0), parallel


def _links(lines, T_base_frame0: np.ndarray, names: list[str], source: str):
    """MDH rows of links 1..5 (row 6 left zero), has_beta, and the frames T_base_frame{0..5}."""
    params = np.zeros((N_JOINTS, 5))
    has_beta = np.zeros(N_JOINTS, bool)
    frames = [T_base_frame0]
    for i in range(N_JOINTS - 1):
        F = frames[-1]
        u, c = lines[i + 1]
        u_l = F[:3, :3].T @ u
        c_l = F[:3, :3].T @ (c - F[:3, 3])
        *row, has_beta[i] = _link_to(u_l, c_l, source, (names[i], names[i + 1]))
        row = _clean(row)
        params[i] = row
        frames.append(F @ mdh_transform(*row))
    return params, has_beta, frames


def _last_link(T_base_frame5: np.ndarray, T_base_tip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row 6 (theta, d, a, alpha, 0) putting frame 6 on the tip as far as one link can, and
    T_base_frame6 at q = 0. Exact when the tip's x is perpendicular to joint 6's axis and points
    away from it (or the tip's origin is on the axis): the usual ``tool0``; the rest is
    ``T_frame6_flange``."""
    T = np.linalg.inv(T_base_frame5) @ T_base_tip
    o, x_t, z_t = T[:3, 3], T[:3, 0], T[:3, 2]
    rho = o[:2]
    if math.hypot(*rho) > _LENGTH_EPS_M * MM_PER_M:
        n = rho / math.hypot(*rho)
        if n @ x_t[:2] < 0:
            n = -n
    else:
        n = next(v[:2] / math.hypot(*v[:2]) for v in (x_t, z_t, T[:3, 1]) if math.hypot(*v[:2]) > 1e-6)
    a = float(rho @ n)
    theta = math.atan2(n[1], n[0])
    alpha, _ = _twist(theta, z_t)
    row = _clean([theta, o[2], a, alpha, 0.0])
    return np.array(row), T_base_frame5 @ mdh_transform(*row)


def _clean_transform(T: np.ndarray) -> np.ndarray:
    """A fixed end with its rounding noise removed (as :func:`_clean`): translation entries
    under 1e-9 mm and rotation-vector entries under 1e-12 rad become 0."""
    rv = so3_log(T[:3, :3])
    rv[np.abs(rv) < _IDENTITY_TOL_RAD] = 0.0
    out = np.eye(4)
    out[:3, :3] = so3_exp(rv)
    out[:3, 3] = np.where(np.abs(T[:3, 3]) < _IDENTITY_TOL_MM, 0.0, T[:3, 3])
    return out


def _clean(row: list[float]) -> list[float]:
    """A link's (theta, d, a, alpha, beta) with rounding noise removed: lengths under 1e-9 mm
    become 0 and angles within 1e-12 rad of a multiple of 90 deg become it. That moves no point
    by more than ~1e-9 mm, and the frames after it are built from the cleaned values."""
    out = list(row)
    for k in (1, 2):
        if abs(out[k]) < _IDENTITY_TOL_MM:
            out[k] = 0.0
    for k in (0, 3, 4):
        m = round(out[k] / (math.pi / 2)) * (math.pi / 2)
        if abs(out[k] - m) < _IDENTITY_TOL_RAD:
            out[k] = m + 0.0
    return out


# ----------------------------------------------------------------------------- chain data

_CHAIN_KEYS = {"format", "robot", "base", "tip", "source", "joints"}
_STEP_KEYS = {"name", "type", "parent", "child", "inverse", "xyz", "rpy", "axis", "limits",
              "velocity", "mimic"}


def chain_to_dict(steps: list[ChainStep], robot: str, base: str, tip: str,
                  source: dict | None = None) -> dict:
    """The chain as plain data (URDF's own numbers: m, rad), what ``armcal robot chain`` writes
    and :func:`chain_from_dict` reads; ``source`` (repository, commit, path, licence) is kept
    as given."""
    joints = []
    for step in steps:
        j = step.joint
        joints.append({"name": j.name, "type": j.kind, "parent": j.parent, "child": j.child,
                       "inverse": step.inverse, "xyz": list(j.xyz_m), "rpy": list(j.rpy_rad),
                       "axis": list(j.axis), "limits": None if j.limits_rad is None else list(j.limits_rad),
                       "velocity": j.velocity_rad_s, "mimic": j.mimic})
    out: dict = {"format": CHAIN_FORMAT, "robot": robot, "base": base, "tip": tip}
    if source:
        out["source"] = dict(source)
    out["joints"] = joints
    return out


def chain_from_dict(data: object, source: str) -> tuple[list[ChainStep], dict]:
    """Chain data (:func:`chain_to_dict`) -> (steps, {"robot", "base", "tip", "source"}).

    Every step must continue the path from ``base`` to ``tip``; ConfigError names the joint."""
    from armcal.cell_config.fields import Fields

    top = Fields(data, source)
    top.unknown_keys(_CHAIN_KEYS)
    top.text("format", choices=(CHAIN_FORMAT,))
    meta = {"robot": top.text("robot", ""), "base": top.text("base"), "tip": top.text("tip"),
            "source": top.raw("source", None)}
    link = meta["base"]
    steps = []
    for i in range(len(top.items("joints"))):
        f = top.sub("joints", i)
        f.unknown_keys(_STEP_KEYS)
        kind = f.text("type", choices=KNOWN_TYPES)
        # URDF units (m, rad, rad/s); the bounds as a robot file's: 10 m, ten turns (docs/inputs.md)
        limits = f.numbers("limits", length=2, min=-20 * math.pi, max=20 * math.pi) \
            if f.raw("limits", None) is not None else None
        velocity = f.number("velocity", None, min=0.0, max=20 * math.pi)
        mimic = f.raw("mimic", None)
        xyz, rpy, axis = (f.numbers(key, length=3, min=-10.0, max=10.0) if key == "xyz" else
                          f.numbers(key, length=3, min=-2 * math.pi, max=2 * math.pi) if key == "rpy" else
                          f.numbers(key, length=3, min=-1000.0, max=1000.0) for key in ("xyz", "rpy", "axis"))
        joint = UrdfJoint(f.text("name"), kind, f.text("parent"), f.text("child"),
                          (xyz[0], xyz[1], xyz[2]), (rpy[0], rpy[1], rpy[2]), (axis[0], axis[1], axis[2]),
                          None if limits is None else (limits[0], limits[1]), velocity,
                          None if mimic is None else f.text("mimic"))
        inverse = f.flag("inverse", False)
        if kind in MOVING + ("prismatic",) and not np.linalg.norm(joint.axis) > 0:
            raise f.error("axis", "is the zero vector")
        if inverse and kind != "fixed":
            raise f.error("inverse", f"joint {joint.name!r} is {kind}: only fixed joints may be crossed upwards")
        start, end = (joint.child, joint.parent) if inverse else (joint.parent, joint.child)
        if start != link:
            raise f.error("", f"joint {joint.name!r} starts at link {start!r}, the path is at {link!r}")
        link = end
        steps.append(ChainStep(joint, inverse))
    if link != meta["tip"]:
        raise top.error("joints", f"the path ends at link {link!r}, not at the tip {meta['tip']!r}")
    return steps, meta
