"""The robot description: a 5-parameter MDH chain (Hayati / Samad), as in the paper's Sec. 1.1.

One link transform, joint ``i`` (1-based in documents, 0-based in arrays)::

    T_{i-1}_{i} = RotZ(q_i + theta_i) · TransZ(d_i) · TransX(a_i) · RotX(alpha_i) · RotY(beta_i)

``beta_i`` exists only where the joint axes i and i+1 are nominally parallel, i.e. where the
nominal ``alpha_i`` is 0 or 180 deg for i < 6 (on the EDV6007 that is joint 2 only). It is
derived from the nominal geometry in :func:`beta_joints`, never hard-coded.

Inside armcal lengths are millimetres and angles radians; the YAML file uses millimetres and
degrees. ``params`` is an array of shape (n_joints, 5) with columns ``PARAM_KINDS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields

PARAM_KINDS = ("theta", "d", "a", "alpha", "beta")
"""Column order of :attr:`RobotModel.params`; theta is the joint's zero offset."""

ANGLE_KINDS = frozenset({"theta", "alpha", "beta"})
PARALLEL_TOL_DEG = 1.0
"""Nominal twists within this of 0 or 180 deg mark a parallel pair of axes (beta applies)."""

_JOINT_KEYS = {"a", "alpha", "d", "theta_offset", "beta", "limits", "max_speed"}
_ROBOT_KEYS = {"name", "model", "joints", "description", "units", "home"}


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
    """

    name: str
    params: np.ndarray
    has_beta: np.ndarray
    limits: np.ndarray
    max_speed: np.ndarray = field(default_factory=lambda: np.full(6, np.inf))
    home: np.ndarray | None = None
    description: str = ""

    def __post_init__(self) -> None:
        self.params = np.array(self.params, dtype=float)
        self.has_beta = np.array(self.has_beta, dtype=bool)
        self.limits = np.array(self.limits, dtype=float)
        self.max_speed = np.array(self.max_speed, dtype=float)
        self.home = np.zeros(self.n_joints) if self.home is None else np.array(self.home, float)
        self.params[~self.has_beta, 4] = 0.0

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

    def with_params(self, params: np.ndarray, name: str | None = None) -> "RobotModel":
        """A copy with other geometry (same limits, same beta structure)."""
        return RobotModel(name or self.name, params, self.has_beta.copy(), self.limits.copy(),
                          self.max_speed.copy(), self.home.copy(), self.description)

    def within_limits(self, q: np.ndarray) -> np.ndarray:
        """(..., n) joint readings (rad) -> (...) bool, true where every joint is in its limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.limits[:, 0]) & (q <= self.limits[:, 1]), axis=-1)

    # --- YAML mapping -------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Any, source: str = "robot") -> "RobotModel":
        """Build and validate a model from a parsed robot YAML; errors name ``source`` and key."""
        top = Fields(data, source)
        top.unknown_keys(_ROBOT_KEYS)
        name = top.str("name")
        model = top.str("model", choices=("mdh",))
        del model
        joints = top.list("joints")
        if len(joints) != 6:
            raise top.error("joints", f"expected 6 joints, got {len(joints)}")
        rows, limits, speeds, explicit_beta = [], [], [], []
        for i in range(len(joints)):
            j = top.sub("joints", i)
            j.unknown_keys(_JOINT_KEYS)
            lo, hi = j.numbers("limits", length=2)
            if not lo < hi:
                raise j.error("limits", f"expected [min, max] with min < max, got [{lo}, {hi}]")
            speed = j.number("max_speed", None, min=0.0)
            rows.append([np.deg2rad(j.number("theta_offset")), j.number("d"), j.number("a"),
                         np.deg2rad(j.number("alpha")), np.deg2rad(j.number("beta", 0.0))])
            explicit_beta.append(j.has("beta"))
            limits.append(np.deg2rad([lo, hi]))
            speeds.append(np.inf if speed is None else np.deg2rad(speed))
        params = np.array(rows)
        has_beta = beta_joints(params[:, 3])
        for i, given in enumerate(explicit_beta):
            if given and not has_beta[i] and params[i, 4] != 0.0:
                raise top.sub("joints", i).error(
                    "beta", "beta is only defined where the axes of joints i and i+1 are "
                            "nominally parallel (alpha 0 or 180 deg)")
        home = None
        if top.has("home"):
            home = np.deg2rad(top.numbers("home", length=6))
        robot = cls(name, params, has_beta, np.array(limits), np.array(speeds), home,
                    top.str("description", ""))
        if not robot.within_limits(robot.home):
            raise top.error("home", "home configuration is outside the joint limits")
        return robot

    def to_dict(self) -> dict:
        """The YAML mapping of this model (mm, deg), loadable by :meth:`from_dict`."""
        joints = []
        for j in range(self.n_joints):
            theta, d, a, alpha, beta = self.params[j]
            entry = {"a": _r(a), "alpha": _r(np.rad2deg(alpha)), "d": _r(d),
                     "theta_offset": _r(np.rad2deg(theta))}
            if self.has_beta[j]:
                entry["beta"] = _r(np.rad2deg(beta))
            entry["limits"] = [_r(v) for v in np.rad2deg(self.limits[j])]
            if np.isfinite(self.max_speed[j]):
                entry["max_speed"] = _r(np.rad2deg(self.max_speed[j]))
            joints.append(entry)
        out = {"name": self.name, "model": "mdh"}
        if self.description:
            out["description"] = self.description
        out["joints"] = joints
        out["home"] = [_r(v) for v in np.rad2deg(self.home)]
        return out


def _r(value: float) -> float:
    """A float for YAML: full precision, but no numpy scalar types and no -0.0."""
    v = float(value)
    return 0.0 if v == 0.0 else v
