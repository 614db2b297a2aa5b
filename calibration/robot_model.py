"""The robot description: a 5-parameter MDH chain (Hayati / Samad), as in the paper's Sec. 1.1.

One link transform, joint ``i`` (1-based in documents, 0-based in arrays)::

    T_{i-1}_{i} = RotZ(q_i + theta_i) · TransZ(d_i) · TransX(a_i) · RotX(alpha_i) · RotY(beta_i)

``beta_i`` exists only where the joint axes i and i+1 are nominally parallel, i.e. where the
nominal ``alpha_i`` is 0 or 180 deg for i < 6 (on the EDV6007 that is joint 2 only). A file
records it: a joint carries beta exactly when its entry has a ``beta`` key (written for every
such joint), so an identified model whose alphas moved still loads with the same parameters.
Only a file with no ``beta`` key at all (a hand-written nominal) has it derived from the
geometry, by :func:`beta_joints`; never hard-coded to a joint number.

An optional tool (:class:`Tool`) sits on the flange: a tool point, or a full tool frame.

Two optional fixed transforms close the chain at its ends (``base:`` and ``flange:`` in the
file, e.g. from ``armcal robot import`` of a URDF): ``T_base_frame0``, MDH frame 0 in the
robot's base frame, and ``T_frame6_flange``, the flange in MDH frame 6. Absent, each is the
identity (the base is frame 0 and the flange is frame 6, as in every file before them)::

    T_base_flange(q) = T_base_frame0 · T_0_1(q_1) · ... · T_5_6(q_6) · T_frame6_flange

``params`` and every function that takes a parameter array (``kinematics.fk``, the Jacobians)
describe the chain from frame 0 to frame 6 only; what takes a :class:`RobotModel` and speaks of
the base or the flange (``kinematics.fk_robot``, ``tool_kinematics``, identification, IK, the
URDF export) applies the two ends.

Inside armcal lengths are millimetres and angles radians; the YAML file uses millimetres and
degrees. ``params`` is an array of shape (n_joints, 5) with columns ``PARAM_KINDS``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armcal.cell_config.fields import Fields

from .kinematics import COMPLIANCE_JOINTS, gravity_levers_m
from .poses import rotation_from_rotvec_deg, rotvec_deg_from_rotation

PARAM_KINDS = ("theta", "d", "a", "alpha", "beta")
"""Column order of :attr:`RobotModel.params`; theta is the joint's zero offset."""

ANGLE_KINDS = frozenset({"theta", "alpha", "beta"})
PARALLEL_TOL_DEG = 1.0
"""Nominal twists within this of 0 or 180 deg mark a parallel pair of axes (beta applies)."""

BETA_MAX_TWIST_DEG = 20.0
"""A ``beta`` key is refused on a joint whose twist is further than this from 0 or 180 deg
(there it is not the parallel-axes parameter but a redundant one). Identification never moves
a twist this far, so this never rejects a written model."""

_JOINT_KEYS = {"a", "alpha", "d", "theta_offset", "beta", "limits", "max_speed"}

# The range of every number of a robot file (docs/inputs.md): beyond any arm, far below where
# the kinematics overflow (a: 1e308 made identify's linear algebra fail and fk print -1.7e308).
MAX_LENGTH_MM = 10000.0      # |a|, |d|, base/flange/tool offsets: 10 m
MAX_ANGLE_DEG = 720.0        # theta_offset, alpha, beta, rotation vectors: two turns (an identified
                             # alpha of 360.05 deg is written as such, not wrapped)
MAX_JOINT_DEG = 3600.0       # joint limits and home: ten turns (as the CSV joint columns)
MAX_SPEED_DEG_S = 3600.0     # ten turns a second
MAX_COMPLIANCE_DEG_PER_M = 10.0  # gravity compliance: 10 deg of sag per metre of lever (a real
                                 # arm's is ~0.01-0.1; far beyond, the model is not an arm's sag)
_ROBOT_KEYS = {"name", "model", "joints", "description", "units", "home", "tool", "base", "flange",
               "compliance"}
_TOOL_KEYS = {"position_mm", "rotation_deg"}
_END_KEYS = {"position_mm", "rotation_deg"}
TOOL_POSITION_NAMES = ("tool_x", "tool_y", "tool_z")
TOOL_ROTATION_NAMES = ("tool_rx", "tool_ry", "tool_rz")


def beta_joints(alpha_rad: np.ndarray) -> np.ndarray:
    """Which joints carry a beta parameter, from the nominal twists (shape (n,) -> bool (n,)).

    Axis i+1 is parallel to axis i when alpha_i is 0 or pi; the last link has no next joint.
    """
    alpha = np.asarray(alpha_rad, dtype=float)
    tol = np.deg2rad(PARALLEL_TOL_DEG)
    parallel = np.abs(np.sin(alpha)) < np.sin(tol)
    parallel[-1] = False
    return parallel


@dataclass
class Tool:
    """A tool on the flange: the tool point and, for a full tool frame, its axes.

    Attributes:
        position_mm: (3,) tool point in the flange frame, mm.
        R_flange_tool: (3, 3) axes of the tool frame in the flange frame, or None when only the
            point is known (a tool point: its orientation is the flange's).
    """

    position_mm: np.ndarray
    R_flange_tool: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.position_mm = np.array(self.position_mm, dtype=float).reshape(3)
        if self.R_flange_tool is not None:
            self.R_flange_tool = np.array(self.R_flange_tool, dtype=float).reshape(3, 3)

    @property
    def is_frame(self) -> bool:
        return self.R_flange_tool is not None

    def parameter_names(self) -> list[str]:
        """``tool_x, tool_y, tool_z`` (mm) and, for a frame, ``tool_rx, tool_ry, tool_rz``."""
        return list(TOOL_POSITION_NAMES) + (list(TOOL_ROTATION_NAMES) if self.is_frame else [])

    def copy(self) -> Tool:
        return Tool(self.position_mm.copy(),
                    None if self.R_flange_tool is None else self.R_flange_tool.copy())

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"position_mm": [_r(v) for v in self.position_mm]}
        if self.R_flange_tool is not None:
            out["rotation_deg"] = [_r(v) for v in rotvec_deg_from_rotation(self.R_flange_tool)]
        return out


@dataclass
class RobotModel:
    """A serial arm's MDH geometry and joint limits.

    Attributes:
        name: human-readable model name.
        params: (n, 5) array, columns ``PARAM_KINDS``: theta offset (rad), d (mm), a (mm),
            alpha (rad), beta (rad; zero and unused where ``has_beta`` is false).
        has_beta: (n,) bool, which joints carry a beta parameter.
        limits: (n, 2) joint limits [min, max] in radians, on the joint reading q.
        max_speed: (n,) joint speed limits in rad/s (inf where not given).
        home: (n,) a safe joint configuration in radians (zeros if not given).
        tool: the tool on the flange, or None (the end point is the flange).
        T_base_frame0: (4, 4) MDH frame 0 in the base frame (mm), or None: identity.
        T_frame6_flange: (4, 4) the flange in MDH frame 6 (mm), or None: identity.
        compliance_rad_per_m: (n,) gravity compliance of each joint, rad per metre of the
            wrist centre's horizontal lever about its axis (non-zero on joints 2 and 3 only:
            :func:`~armcal.calibration.kinematics.gravity_levers_m`), or None: a rigid arm.
            An identified model carries what the joint estimate fitted
            (``routine.joint.compliance``), so every use of the model applies the same sag.
    """

    name: str
    params: np.ndarray
    has_beta: np.ndarray
    limits: np.ndarray
    max_speed: np.ndarray = field(default_factory=lambda: np.full(6, np.inf))
    home: np.ndarray = None  # type: ignore[assignment]  # None: zeros, set in __post_init__
    description: str = ""
    tool: Tool | None = None
    T_base_frame0: np.ndarray | None = None
    T_frame6_flange: np.ndarray | None = None
    compliance_rad_per_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.compliance_rad_per_m is not None:
            c = np.array(self.compliance_rad_per_m, dtype=float).reshape(-1)
            rigid = [j for j in range(len(c)) if j not in COMPLIANCE_JOINTS]
            if c.shape != (len(self.params),) or np.any(c[rigid]):
                raise ValueError(f"compliance_rad_per_m: expected ({len(self.params)},) with non-zero "
                                 f"entries on joints {[j + 1 for j in COMPLIANCE_JOINTS]} only, got {c}")
            self.compliance_rad_per_m = c if c.any() else None
        self.T_base_frame0 = _fixed_transform(self.T_base_frame0)
        self.T_frame6_flange = _fixed_transform(self.T_frame6_flange)
        self.params = np.array(self.params, dtype=float)
        self.has_beta = np.array(self.has_beta, dtype=bool)
        self.limits = np.array(self.limits, dtype=float)
        self.max_speed = np.array(self.max_speed, dtype=float)
        self.home = np.zeros(self.n_joints) if self.home is None else np.array(self.home, float)
        self.params[~self.has_beta, 4] = 0.0

    def effective_joints(self, q: np.ndarray) -> np.ndarray:
        """(..., n) joint readings (rad) -> the joint angles the links take under gravity.

        ``q_j + c_j * lever_j(q)`` on the joints with a compliance term, the lever evaluated on
        this model's own geometry; the readings themselves when the arm is rigid."""
        q = np.asarray(q, dtype=float)
        if self.compliance_rad_per_m is None:
            return q
        q2 = np.array(np.atleast_2d(q))
        lever = gravity_levers_m(self.params, q2)
        for k, j in enumerate(COMPLIANCE_JOINTS):
            q2[:, j] += self.compliance_rad_per_m[j] * lever[:, k]
        return q2.reshape(q.shape)

    @property
    def n_joints(self) -> int:
        return self.params.shape[0]

    def parameter_names(self) -> list[str]:
        """Names of every existing parameter, in ``params`` row-major order (``a2``, ``beta2``)."""
        return [name for name, _ in self.parameter_index()]

    def parameter_index(self) -> list[tuple[str, tuple[int, int]]]:
        """(name, (joint, column)) for every existing parameter; beta only where it exists."""
        out = []
        for j in range(self.n_joints):
            for k, kind in enumerate(PARAM_KINDS):
                if kind == "beta" and not self.has_beta[j]:
                    continue
                out.append((f"{kind}{j + 1}", (j, k)))
        return out

    def with_params(self, params: np.ndarray, name: str | None = None) -> RobotModel:
        """A copy with other geometry (same limits, same beta structure)."""
        return RobotModel(name or self.name, params, self.has_beta.copy(), self.limits.copy(),
                          self.max_speed.copy(), self.home.copy(), self.description,
                          None if self.tool is None else self.tool.copy(),
                          self.T_base_frame0, self.T_frame6_flange,
                          None if self.compliance_rad_per_m is None else self.compliance_rad_per_m.copy())

    def with_compliance(self, compliance_rad_per_m: np.ndarray | None) -> RobotModel:
        """A copy with another gravity compliance ((n,) rad per m of lever, or None: rigid)."""
        return dataclasses.replace(self.with_params(self.params), compliance_rad_per_m=compliance_rad_per_m)

    @property
    def has_fixed_ends(self) -> bool:
        """Whether a base or a flange transform differs from the identity."""
        return self.T_base_frame0 is not None or self.T_frame6_flange is not None

    def chain_only(self) -> RobotModel:
        """A copy whose base is MDH frame 0 and whose flange is frame 6 (no fixed ends).

        A tool keeps its place on the arm: its pose moves from the flange into frame 6.
        :meth:`with_fixed_ends` puts the ends back (exactly; the tool returns to the flange).
        """
        out = self.with_params(self.params)
        out.T_base_frame0 = out.T_frame6_flange = None
        if self.tool is not None and self.T_frame6_flange is not None:
            out.tool = _moved_tool(self.tool, self.T_frame6_flange)
        return out

    def with_fixed_ends(self, T_base_frame0: np.ndarray | None,
                        T_frame6_flange: np.ndarray | None) -> RobotModel:
        """A copy of a chain-only model (:meth:`chain_only`) with these ends; a tool given in
        frame 6 moves onto the new flange."""
        out = self.with_params(self.params)
        out.T_base_frame0 = _fixed_transform(T_base_frame0)
        out.T_frame6_flange = _fixed_transform(T_frame6_flange)
        if self.tool is not None and out.T_frame6_flange is not None:
            out.tool = _moved_tool(self.tool, np.linalg.inv(out.T_frame6_flange))
        return out

    def with_tool(self, tool: Tool | None) -> RobotModel:
        """A copy with another tool (or none)."""
        out = self.with_params(self.params)
        out.tool = None if tool is None else tool.copy()
        return out

    def within_limits(self, q: np.ndarray) -> np.ndarray:
        """(..., n) joint readings (rad) -> (...) bool, true where every joint is in its limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.limits[:, 0]) & (q <= self.limits[:, 1]), axis=-1)

    # --- YAML mapping -------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Any, source: str = "robot") -> RobotModel:
        """Build and validate a model from a parsed robot YAML; errors name ``source`` and key."""
        top = Fields(data, source)
        top.unknown_keys(_ROBOT_KEYS)
        name = top.text("name")
        model = top.text("model", choices=("mdh",))
        del model
        joints = top.items("joints")
        if len(joints) != 6:
            raise top.error("joints", f"expected 6 joints, got {len(joints)}")
        rows, limits, speeds, explicit_beta = [], [], [], []
        for i in range(len(joints)):
            j = top.sub("joints", i)
            j.unknown_keys(_JOINT_KEYS)
            lo, hi = j.numbers("limits", length=2, min=-MAX_JOINT_DEG, max=MAX_JOINT_DEG)
            if not lo < hi:
                raise j.error("limits", f"expected [min, max] with min < max, got [{lo}, {hi}]")
            speed = j.number("max_speed", None, min=0.0, max=MAX_SPEED_DEG_S)
            rows.append([np.deg2rad(j.number("theta_offset", min=-MAX_ANGLE_DEG, max=MAX_ANGLE_DEG)),
                         j.number("d", min=-MAX_LENGTH_MM, max=MAX_LENGTH_MM),
                         j.number("a", min=-MAX_LENGTH_MM, max=MAX_LENGTH_MM),
                         np.deg2rad(j.number("alpha", min=-MAX_ANGLE_DEG, max=MAX_ANGLE_DEG)),
                         np.deg2rad(j.number("beta", 0.0, min=-MAX_ANGLE_DEG, max=MAX_ANGLE_DEG))])
            explicit_beta.append(j.has("beta"))
            limits.append(np.deg2rad([lo, hi]))
            speeds.append(np.inf if speed is None else np.deg2rad(speed))
        params = np.array(rows)
        if any(explicit_beta):
            # The file records which joints carry beta; never re-derived from (identified)
            # twists, which may have moved off 0/180 deg by more than any threshold.
            has_beta = np.array(explicit_beta, dtype=bool)
            near = np.abs(np.sin(params[:, 3])) < np.sin(np.deg2rad(BETA_MAX_TWIST_DEG))
            for i, given in enumerate(explicit_beta):
                if given and (i == len(joints) - 1 or not near[i]):
                    raise top.sub("joints", i).error(
                        "beta", "beta is only defined where the axes of joints i and i+1 are "
                                "nominally parallel (alpha near 0 or 180 deg, not the last "
                                "joint)")
        else:
            has_beta = beta_joints(params[:, 3])
        home = (np.deg2rad(top.numbers("home", length=6, min=-MAX_JOINT_DEG, max=MAX_JOINT_DEG))
                if top.has("home") else np.zeros(len(params)))
        tool = _tool_from(top.sub("tool")) if top.has("tool") else None
        base, flange = [_end_from(top.sub(key)) if top.has(key) else None for key in ("base", "flange")]
        robot = cls(name, params, has_beta, np.array(limits), np.array(speeds), home,
                    top.text("description", ""), tool, T_base_frame0=base, T_frame6_flange=flange,
                    compliance_rad_per_m=(_compliance_from(top.sub("compliance"), len(params))
                                          if top.has("compliance") else None))
        if not robot.within_limits(robot.home):
            raise top.error("home", "home configuration is outside the joint limits")
        return robot

    def to_dict(self) -> dict:
        """The YAML mapping of this model (mm, deg), loadable by :meth:`from_dict`."""
        joints = []
        for j in range(self.n_joints):
            theta, d, a, alpha, beta = self.params[j]
            entry: dict[str, Any] = {"a": _r(a), "alpha": _r(np.rad2deg(alpha)), "d": _r(d),
                     "theta_offset": _r(np.rad2deg(theta))}
            if self.has_beta[j]:
                entry["beta"] = _r(np.rad2deg(beta))
            entry["limits"] = [_r(v) for v in np.rad2deg(self.limits[j])]
            if np.isfinite(self.max_speed[j]):
                entry["max_speed"] = _r(np.rad2deg(self.max_speed[j]))
            joints.append(entry)
        out: dict[str, Any] = {"name": self.name, "model": "mdh"}
        if self.description:
            out["description"] = self.description
        out["joints"] = joints
        out["home"] = [_r(v) for v in np.rad2deg(self.home)]
        for key, T in (("base", self.T_base_frame0), ("flange", self.T_frame6_flange)):
            if T is not None:
                out[key] = {"position_mm": [_r(v) for v in T[:3, 3]],
                            "rotation_deg": [_r(v) for v in rotvec_deg_from_rotation(T[:3, :3])]}
        if self.tool is not None:
            out["tool"] = self.tool.to_dict()
        if self.compliance_rad_per_m is not None:
            out["compliance"] = {f"joint{j + 1}": _r(np.rad2deg(self.compliance_rad_per_m[j]))
                                 for j in COMPLIANCE_JOINTS}
        return out


def _compliance_from(f: Fields, n_joints: int) -> np.ndarray:
    """``compliance: {joint2: deg/m, joint3: deg/m}`` -> (n,) rad per m of lever."""
    keys = {f"joint{j + 1}" for j in COMPLIANCE_JOINTS}
    f.unknown_keys(keys)
    c = np.zeros(n_joints)
    for j in COMPLIANCE_JOINTS:
        c[j] = np.deg2rad(f.number(f"joint{j + 1}", 0.0, min=-MAX_COMPLIANCE_DEG_PER_M,
                                   max=MAX_COMPLIANCE_DEG_PER_M))
    return c


def _fixed_transform(T: np.ndarray | None) -> np.ndarray | None:
    """A (4, 4) rigid transform as a float array, or None for the identity (or None)."""
    if T is None:
        return None
    T = np.array(T, dtype=float).reshape(4, 4)
    return None if np.array_equal(T, np.eye(4)) else T


def _moved_tool(tool: Tool, T_new_old: np.ndarray) -> Tool:
    """The same tool described in another frame of the same body: T_new_old maps the frame the
    tool is given in ("old") into the new one (mm)."""
    R, t = T_new_old[:3, :3], T_new_old[:3, 3]
    R_tool = None if tool.R_flange_tool is None else R @ tool.R_flange_tool
    return Tool(R @ tool.position_mm + t, R_tool)


def _end_from(f: Fields) -> np.ndarray:
    """``base:`` or ``flange:``: position_mm (default 0) and rotation_deg (rotation vector,
    default 0) -> (4, 4)."""
    f.unknown_keys(_END_KEYS)
    T = np.eye(4)
    if f.has("position_mm"):
        T[:3, 3] = f.numbers("position_mm", length=3, min=-MAX_LENGTH_MM, max=MAX_LENGTH_MM)
    if f.has("rotation_deg"):
        T[:3, :3] = rotation_from_rotvec_deg(f.numbers("rotation_deg", length=3, min=-MAX_ANGLE_DEG,
                                                          max=MAX_ANGLE_DEG))
    return T


def _tool_from(f: Fields) -> Tool:
    f.unknown_keys(_TOOL_KEYS)
    position = f.numbers("position_mm", length=3, min=-MAX_LENGTH_MM, max=MAX_LENGTH_MM)
    R = None
    if f.has("rotation_deg"):
        R = rotation_from_rotvec_deg(f.numbers("rotation_deg", length=3, min=-MAX_ANGLE_DEG,
                                                  max=MAX_ANGLE_DEG))
    return Tool(np.array(position), R)


def _r(value: float) -> float:
    """A float for YAML: full precision, but no numpy scalar types and no -0.0."""
    v = float(value)
    return 0.0 if v == 0.0 else v
