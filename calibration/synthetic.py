"""Synthetic truth, pose designs and measurements, for trying identification without hardware.

The paper's design (Sec. 3): a centre pose with the camera (on the flange, looking down -z of
the flange) 300 mm above a level board, and 94 points spread evenly on a 75 mm sphere around
the centre, all with the centre's orientation ("fixed") or with a tilt and spin per point
("varied"). Joint angles come from IK with the *nominal* model (what a user would command);
the measured end points come from the *true* model, expressed in a measurement frame whose
axes are ``R_meas_base`` and whose origin is arbitrary, plus Gaussian noise.

Synopsis::

    rng = np.random.default_rng(1)
    true_params = random_error_set(robot, rng, length_sigma_mm=0.5, angle_sigma_deg=0.05)
    T = sphere_design(centre_pose(), radius_mm=75, n=94, orientation="fixed")
    q = design_joints(robot, T)                                    # (95, 6) rad, row 0 = centre
    m = measure_end_points(true_params, q, rng, noise_mm=0.02)     # (95, 3) mm
"""

from __future__ import annotations

import numpy as np

from .ik import solve_ik
from .kinematics import fk, fk_robot
from .poses import rotation_about, so3_exp
from .robot_model import RobotModel

DEFAULT_CENTRE_MM = (650.0, 0.0, 450.0)
"""Flange position of the default centre pose (base frame, mm): in front of the EDV6007."""


def sphere_points(centre: np.ndarray, radius_mm: float, n: int) -> np.ndarray:
    """(n, 3) points spread evenly on a sphere (Fibonacci lattice), mm."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    unit = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return np.asarray(centre, float) + radius_mm * unit


def centre_pose(position_mm=DEFAULT_CENTRE_MM) -> np.ndarray:
    """(4, 4) T_base_flange of the centre: flange axes parallel to the base, tool pointing down.

    The board lies level ``distance_mm`` below this point (it does not enter the kinematics;
    the measurement frame's origin is arbitrary).
    """
    T = np.eye(4)
    T[:3, 3] = position_mm
    return T


def random_error_set(robot: RobotModel, rng: np.random.Generator, length_sigma_mm: float = 0.5,
                     angle_sigma_deg: float = 0.05) -> np.ndarray:
    """(n, 5) "true" params: nominal plus Gaussian errors on every existing parameter.

    Lengths (d, a) get sigma ``length_sigma_mm``; angles (theta, alpha, beta) get
    ``angle_sigma_deg``; betas that do not exist stay zero.
    """
    params = robot.params.copy()
    n = robot.n_joints
    params[:, 1:3] += rng.normal(0.0, length_sigma_mm, (n, 2))
    angle_cols = [0, 3, 4]
    params[:, angle_cols] += np.deg2rad(rng.normal(0.0, angle_sigma_deg, (n, 3)))
    params[~robot.has_beta, 4] = 0.0
    return params


def sphere_design(T_centre: np.ndarray, radius_mm: float = 75.0, n: int = 94,
                  orientation: str = "fixed", rng: np.random.Generator | None = None,
                  tilt_deg: float = 15.0, spin_deg: float = 30.0) -> np.ndarray:
    """(n + 1, 4, 4) target flange poses: row 0 the centre, then n points on the sphere.

    ``orientation="fixed"`` keeps the centre's orientation (the paper); ``"varied"`` tilts
    each pose by up to ``tilt_deg`` about a random horizontal axis and spins it by up to
    ``spin_deg`` about the tool axis (uniform), keeping the board roughly in view.
    """
    if orientation not in ("fixed", "varied"):
        raise ValueError(f"orientation must be 'fixed' or 'varied', got {orientation!r}")
    T_centre = np.asarray(T_centre, float)
    pts = sphere_points(T_centre[:3, 3], radius_mm, n)
    T = np.broadcast_to(T_centre, (n + 1, 4, 4)).copy()
    T[1:, :3, 3] = pts
    if orientation == "varied":
        rng = np.random.default_rng(0) if rng is None else rng
        axis_angle = rng.uniform(0, 2 * np.pi, n)
        tilt = np.deg2rad(tilt_deg) * np.sqrt(rng.uniform(0, 1, n))
        spin = np.deg2rad(rng.uniform(-spin_deg, spin_deg, n))
        tilt_vec = np.stack([np.cos(axis_angle), np.sin(axis_angle), np.zeros(n)], 1) * tilt[:, None]
        R_delta = so3_exp(tilt_vec) @ rotation_about((0.0, 0.0, 1.0), spin)
        T[1:, :3, :3] = T_centre[:3, :3] @ R_delta
    return T


def design_joints(robot: RobotModel, T_targets: np.ndarray, q_seed: np.ndarray | None = None,
                  seed: int = 0) -> np.ndarray:
    """(N, n) joint readings (rad) reaching the target poses with the NOMINAL model.

    Solves the first target (the centre) from ``q_seed`` (default: an elbow-up, wrist-down
    configuration found from the home pose), then every other target from the centre's
    solution, so all points lie on one branch. Raises KinematicsError if any is unreachable.
    """
    T_targets = np.asarray(T_targets, float)
    seed_q = _default_seed(robot) if q_seed is None else q_seed
    q_c = solve_ik(robot, T_targets[0], seed_q, seed=seed)
    q = solve_ik(robot, T_targets, q_c, seed=seed)
    return q


def _default_seed(robot: RobotModel) -> np.ndarray:
    """A seed on the usual branch: shoulder forward, elbow up, wrist pointing down."""
    seed = np.deg2rad([0.0, 30.0, 0.0, 0.0, 30.0, 0.0])
    return np.clip(seed, robot.limits[:, 0], robot.limits[:, 1])


def measure_end_points(true_params: np.ndarray | RobotModel, q: np.ndarray, rng: np.random.Generator,
                       noise_mm: float = 0.0, R_meas_base: np.ndarray | None = None,
                       t_meas_base_mm: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) end points of the TRUE geometry in the measurement frame, plus Gaussian noise.

    ``true_params``: the (n, 5) parameters (the chain's flange, frame 6 in frame 0), or the true
    RobotModel (its fixed ends applied: the flange in the base frame).
    ``m = R_meas_base @ p_base + t_meas_base + noise``: ``R_meas_base`` (3, 3) default identity
    (axes parallel to the base), ``t_meas_base_mm`` (3,) default zero; noise iid per axis, mm.
    """
    _, p = fk_robot(true_params, q) if isinstance(true_params, RobotModel) else fk(true_params, q)
    R = np.eye(3) if R_meas_base is None else np.asarray(R_meas_base, float)
    t = np.zeros(3) if t_meas_base_mm is None else np.asarray(t_meas_base_mm, float)
    m = p @ R.T + t
    if noise_mm > 0:
        m = m + rng.normal(0.0, noise_mm, m.shape)
    return m
