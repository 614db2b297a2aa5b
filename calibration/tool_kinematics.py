"""The measured point and frame of an arm with its tool, and their parameter Jacobians.

What identification fits is one vector ``kin`` per model: the existing MDH parameters in
``RobotModel.parameter_index()`` order (mm, rad), then, when the robot has a tool, the tool
point ``tool_x, tool_y, tool_z`` (mm, flange frame) and, for a full tool frame, a rotation
``tool_rx, tool_ry, tool_rz`` (rad) applied on the flange side of the nominal tool axes::

    p_base_tool = p_base_flange + R_base_flange @ tool_xyz
    R_base_tool = R_base_flange @ Exp(tool_r) @ R_flange_tool_nominal

so the nominal tool rotation is ``tool_r = 0`` however large the nominal rotation is. The
robot's fixed ends (``T_base_frame0``, ``T_frame6_flange``) are applied: "base" and "flange"
here are the robot file's, and the tool sits on that flange.

Synopsis::

    kin = nominal_vector(robot)                       # (K,)
    R, p = forward(robot, kin, q)                     # (N, 3, 3), (N, 3) mm
    R, p, Jp, Jw = forward_jacobian(robot, kin, q)    # Jp, Jw: (N, 3, K)
    model = model_from_vector(robot, kin)             # RobotModel with those values

``Jw`` is the tool frame's angular velocity in the base frame per unit of each parameter.
"""

from __future__ import annotations

import numpy as np

from .jacobians import params_to_vector, pose_jacobian_params, vector_to_params
from .kinematics import apply_fixed_ends, fk
from .poses import left_jacobian, so3_exp
from .robot_model import ANGLE_KINDS, TOOL_ROTATION_NAMES, RobotModel, Tool


def parameter_names(robot: RobotModel) -> list[str]:
    """MDH parameter names, then the tool's (``tool_x`` ..., ``tool_rx`` ... for a frame)."""
    return robot.parameter_names() + ([] if robot.tool is None else robot.tool.parameter_names())


def is_angle(name: str) -> bool:
    """Whether a parameter named so is an angle (rad inside, deg outside)."""
    return name in TOOL_ROTATION_NAMES or name.rstrip("0123456789") in ANGLE_KINDS


def nominal_vector(robot: RobotModel) -> np.ndarray:
    """(K,) the model's own values: MDH vector, tool point, zero tool rotation."""
    x = params_to_vector(robot.params, robot.has_beta)
    if robot.tool is None:
        return x
    parts = [x, robot.tool.position_mm]
    if robot.tool.is_frame:
        parts.append(np.zeros(3))
    return np.concatenate(parts)


def _n_mdh(robot: RobotModel) -> int:
    return int(robot.n_joints * 4 + np.sum(robot.has_beta))


def model_from_vector(robot: RobotModel, kin: np.ndarray) -> RobotModel:
    """A copy of ``robot`` whose parameters (MDH and tool) are ``kin``."""
    P = _n_mdh(robot)
    model = robot.with_params(vector_to_params(kin[:P], robot.params, robot.has_beta))
    if robot.tool is not None:
        R = None
        if robot.tool.is_frame:
            R = so3_exp(kin[P + 3:P + 6]) @ robot.tool.R_flange_tool
        model.tool = Tool(np.array(kin[P:P + 3], float), R)
    return model


def forward(robot: RobotModel, kin: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_base_tool (N, 3, 3) and p_base_tool (N, 3) mm for parameter vector ``kin``."""
    P = _n_mdh(robot)
    R_f, p_f = fk(vector_to_params(kin[:P], robot.params, robot.has_beta), q)
    R_f, p_f = apply_fixed_ends(R_f, p_f, robot.T_base_frame0, robot.T_frame6_flange)
    if robot.tool is None:
        return R_f, p_f
    p = p_f + R_f @ kin[P:P + 3]
    if robot.tool.is_frame:
        R_f = R_f @ (so3_exp(kin[P + 3:P + 6]) @ robot.tool.R_flange_tool)
    return R_f, p


def forward_jacobian(robot: RobotModel, kin: np.ndarray, q: np.ndarray):
    """(R_base_tool, p_base_tool, Jp, Jw): pose and its (N, 3, K) derivatives w.r.t. ``kin``.

    Jp in mm per parameter unit; Jw the tool frame's base-frame angular velocity, rad per unit.
    """
    P = _n_mdh(robot)
    params = vector_to_params(kin[:P], robot.params, robot.has_beta)
    R_f, p_f = fk(params, q)
    Jp, Jw = pose_jacobian_params(params, q, robot.has_beta)
    R_f, p_f, Jp, Jw = _with_fixed_ends(robot, R_f, p_f, Jp, Jw)
    if robot.tool is None:
        return R_f, p_f, Jp, Jw
    N = len(p_f)
    v = R_f @ kin[P:P + 3]
    Jp = Jp + np.cross(Jw, v[:, :, None], axisa=1, axisb=1, axisc=1)
    Jp_parts, Jw_parts = [Jp, R_f], [Jw, np.zeros((N, 3, 3))]
    R = R_f
    if robot.tool.is_frame:
        delta = kin[P + 3:P + 6]
        Jp_parts.append(np.zeros((N, 3, 3)))
        Jw_parts.append(R_f @ left_jacobian(delta))
        R = R_f @ (so3_exp(delta) @ robot.tool.R_flange_tool)
    return R, p_f + v, np.concatenate(Jp_parts, axis=2), np.concatenate(Jw_parts, axis=2)


def _with_fixed_ends(robot: RobotModel, R: np.ndarray, p: np.ndarray, Jp: np.ndarray,
                     Jw: np.ndarray):
    """Pose and Jacobians of frame 6 in frame 0 -> of the flange in the base frame.

    The flange offset moves the point: dp += w x (R_0_6 t_6f); the base rotation turns every
    vector (positions and angular velocities alike)."""
    F, B = robot.T_frame6_flange, robot.T_base_frame0
    if F is not None:
        v = R @ F[:3, 3]
        Jp = Jp + np.cross(Jw, v[:, :, None], axisa=1, axisb=1, axisc=1)
    R, p = apply_fixed_ends(R, p, B, F)
    if B is not None:
        Jp = np.einsum("ij,njk->nik", B[:3, :3], Jp)
        Jw = np.einsum("ij,njk->nik", B[:3, :3], Jw)
    return R, p, Jp, Jw
