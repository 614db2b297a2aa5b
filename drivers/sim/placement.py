"""Where a simulated cell puts the arm, the board and the camera when the cell does not say.

A simulated cell may name any robot file (a shipped arm or one from ``armcal robot import``).
Its ``simulation`` section may then leave out ``start_joints_deg``, ``board_centre_base_mm`` and
``flange_cam``: :func:`derive_placement` chooses them for that arm, from its reach, as an
integrator would set up the cell:

- the camera mount (``flange_cam``): 40 mm off the flange axis and 50 mm out, looking along the
  flange's outward axis (+z or -z of the robot file's flange frame: the side the flange faces,
  from the wrist centre to the flange origin);
- the start pose: the camera straight down, ``distance_mm`` above the board, at the candidate
  place in front of the arm (horizontal distance 35-65 % of the reach, height -20 to +40 % of
  the reach about the shoulder) where the routine's sphere of views (``radius_mm``, tilted and
  rolled as ``routine.sphere`` asks) is reachable best: most views solved within the limits,
  then the largest distance to the joint limits, then the best-conditioned arm;
- the board: level below the camera, its centre where the optical axis meets it.

Everything is deterministic (fixed candidate grid, no random IK restarts). The placement is
made in the robot file's own base and flange frames (``base:`` and ``flange:`` applied: z of
the base up, as the vendors and ROS-Industrial define it); :meth:`Placement.in_chain_frames`
gives what the simulated world, which works in the MDH chain's frames 0 and 6, needs.
``T_a_b`` maps b to a, mm.

Synopsis::

    p = derive_placement(robot, distance_mm=300, radius_mm=75)     # robot with its fixed ends
    p.q_start_rad, p.board_centre_base_mm, p.T_flange_cam, p.reach_mm
    T_frame0_base, T_frame6_cam = p.in_chain_frames(robot)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armcal.calibration.ik import solve_ik_each
from armcal.calibration.kinematics import chain_frames, fk_robot
from armcal.calibration.pose_design import fibonacci_sphere
from armcal.calibration.robot_model import RobotModel
from armcal.cell_config.errors import ConfigError

MOUNT_OFFSET_MM = 40.0
"""The camera's optical axis this far from the flange axis (a bracket beside the tool)."""
MOUNT_STANDOFF_MM = 50.0
"""The camera's centre this far out from the flange face."""
REACH_FRACTIONS = (0.35, 0.45, 0.55, 0.65)
"""Horizontal distances of the start pose's camera from the base axis tried, x reach."""
HEIGHT_FRACTIONS = (-0.2, 0.0, 0.2, 0.4)
"""Heights of the start pose's camera tried, x reach, about the shoulder (joint 2's origin)."""
CHECK_VIEWS = 26
"""Views of the sphere whose reachability scores a candidate (evenly spread)."""
CHECK_TILT_DEG = 15.0
"""Each checked view looks at the board's centre from its sphere point, rolled by up to this."""
LIMIT_MARGIN_DEG = 10.0
"""A checked solution closer than this to a joint limit counts as unreachable."""


@dataclass(frozen=True)
class Placement:
    """A derived cell layout (see the module docstring), in the robot file's frames.

    Attributes:
        q_start_rad: (6,) start joints (the camera straight down over the board's centre).
        board_centre_base_mm: (3,) centre of the board's squares area, base frame (z up).
        T_flange_cam: (4, 4) camera mount in the flange frame, mm.
        reach_mm: the arm's horizontal reach (largest distance of the flange from the base's
            z axis over the joint ranges).
        reachable_views: of :data:`CHECK_VIEWS` sphere views checked, how many are reachable.
        heading_deg: direction of "in front of the arm" about the base's z (the camera's image
            x at the start; a board laid out for this cell has its x axis along it).
    """

    q_start_rad: np.ndarray
    board_centre_base_mm: np.ndarray
    T_flange_cam: np.ndarray
    reach_mm: float
    reachable_views: int
    heading_deg: float

    def in_chain_frames(self, robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
        """(T_frame0_base, T_frame6_cam): the base frame in MDH frame 0 (maps a board pose
        given in the base frame into the chain's) and the camera mount on MDH frame 6."""
        T0 = np.eye(4) if robot.T_base_frame0 is None else robot.T_base_frame0
        T6 = np.eye(4) if robot.T_frame6_flange is None else robot.T_frame6_flange
        return np.linalg.inv(T0), T6 @ self.T_flange_cam


def _home(robot: RobotModel) -> np.ndarray:
    return np.zeros(robot.n_joints) if robot.home is None else np.asarray(robot.home, float)


def horizontal_reach_mm(robot: RobotModel, samples: int = 4000) -> float:
    """Largest distance of the flange origin from the base's z axis over the joint ranges
    (a seeded uniform sample), mm."""
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(robot.limits[:, 0], -np.pi), np.minimum(robot.limits[:, 1], np.pi)
    p = fk_robot(robot, rng.uniform(lo, hi, (samples, robot.n_joints)))[1]
    return float(np.max(np.hypot(p[:, 0], p[:, 1])))


def _wrist_and_flange(robot: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wrist centre (chain frame 5's origin) and flange origin and z axis, base frame, at q."""
    _, o = chain_frames(robot.params, q[None])
    T0 = np.eye(4) if robot.T_base_frame0 is None else robot.T_base_frame0
    wrist = T0[:3, :3] @ o[0, -2] + T0[:3, 3]
    R, p = fk_robot(robot, q[None])
    return wrist, p[0], R[0][:, 2]


def flange_outward_sign(robot: RobotModel) -> float:
    """+1 when the flange faces along +z of the flange frame, -1 along -z: the sign of the
    flange origin's offset from the wrist centre along the flange's z (+1 when under 1 mm)."""
    wrist, p, z = _wrist_and_flange(robot, _home(robot))
    return -1.0 if float((p - wrist) @ z) < -1.0 else 1.0


def default_mount(robot: RobotModel) -> np.ndarray:
    """(4, 4) T_flange_cam: the camera beside the flange axis, looking out of the flange."""
    s = flange_outward_sign(robot)
    T = np.eye(4)
    if s < 0:                                     # camera z = flange -z: 180 deg about x
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [MOUNT_OFFSET_MM, 0.0, s * MOUNT_STANDOFF_MM]
    return T


def _front(robot: RobotModel) -> np.ndarray:
    """Unit horizontal direction from the base axis to the flange at home (base x if none)."""
    p = fk_robot(robot, _home(robot)[None])[1][0]
    h = np.array([p[0], p[1], 0.0])
    return h / np.linalg.norm(h) if np.linalg.norm(h) > 1.0 else np.array([1.0, 0.0, 0.0])


def _camera_looking_down(p_cam: np.ndarray, front: np.ndarray) -> np.ndarray:
    """(4, 4) T_base_cam at ``p_cam``: optical axis down (-z of the base), image x ``front``."""
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([front, np.cross(z, front), z])
    T[:3, 3] = p_cam
    return T


def _views_around(T_base_cam: np.ndarray, aim: np.ndarray, radius_mm: float, front: np.ndarray
                  ) -> np.ndarray:
    """(CHECK_VIEWS, 4, 4) camera poses on the sphere around the start, each looking at ``aim``,
    image x near ``front`` rolled by a fixed pattern up to :data:`CHECK_TILT_DEG`."""
    centre = T_base_cam[:3, 3]
    out = np.empty((CHECK_VIEWS, 4, 4))
    rolls = np.deg2rad(CHECK_TILT_DEG) * np.sin(np.arange(CHECK_VIEWS) * 2.4)
    for k, (u, roll) in enumerate(zip(fibonacci_sphere(CHECK_VIEWS), rolls, strict=True)):
        p = centre + radius_mm * u
        z = aim - p
        z /= np.linalg.norm(z)
        x = np.cos(roll) * front + np.sin(roll) * np.array([-front[1], front[0], 0.0])
        x -= (x @ z) * z
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = p
        out[k] = T
    return out


def _seeds(robot: RobotModel) -> np.ndarray:
    """A few deterministic IK seeds: home, then shoulder/elbow/wrist variants inside the limits."""
    variants = [_home(robot) + np.deg2rad(d) for d in
                ([0, 0, 0, 0, 0, 0], [0, -45, 45, 0, 45, 0], [0, 45, -45, 0, -45, 0],
                 [0, -90, 90, 0, 90, 0], [0, -90, -90, -90, 90, 0], [0, 30, 60, 0, 60, 0],
                 [0, -30, 120, 0, -60, 0], [180, -120, -60, 0, 120, 0])]
    return np.clip(np.array(variants), robot.limits[:, 0], robot.limits[:, 1])


def _margin_deg(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """(N,) least distance of each configuration (N, 6) rad to a joint limit, deg."""
    return np.rad2deg(np.min(np.minimum(q - robot.limits[:, 0], robot.limits[:, 1] - q), axis=1))


def _centres(robot: RobotModel, T_base_flange: np.ndarray) -> list[np.ndarray | None]:
    """Per candidate (C, 4, 4): the start joints from the first of :func:`_seeds` that reaches
    it at least twice :data:`LIMIT_MARGIN_DEG` clear of the limits, or None (one batched IK)."""
    seeds = _seeds(robot)
    C, S = len(T_base_flange), len(seeds)
    q, solved, _, _ = solve_ik_each(robot, np.repeat(T_base_flange, S, axis=0), np.tile(seeds, (C, 1)),
                                    restarts=0)
    good = (solved & (_margin_deg(robot, q) >= 2 * LIMIT_MARGIN_DEG)).reshape(C, S)
    q = q.reshape(C, S, -1)
    return [q[c, np.flatnonzero(good[c])[0]] if good[c].any() else None for c in range(C)]


def _scores(robot: RobotModel, views: np.ndarray, q_centres: np.ndarray) -> list[tuple[int, float, float]]:
    """Per candidate: (reachable views, their least distance to a joint limit in deg, |sin q5|
    at the centre: away from the wrist singularity). ``views`` (C, V, 4, 4) flange poses, each
    solved from its candidate's centre (C, 6) and kept on that branch (no joint over 120 deg
    from it)."""
    C, V = views.shape[:2]
    seed = np.repeat(q_centres, V, axis=0)
    q, solved, _, _ = solve_ik_each(robot, views.reshape(-1, 4, 4), seed, restarts=0)
    margin = _margin_deg(robot, q)
    ok = (solved & (margin >= LIMIT_MARGIN_DEG)
          & (np.max(np.abs(q - seed), axis=1) < np.deg2rad(120.0))).reshape(C, V)
    margin = margin.reshape(C, V)
    return [(int(ok[c].sum()), float(margin[c][ok[c]].min()) if ok[c].any() else 0.0,
             abs(float(np.sin(q_centres[c][4])))) for c in range(C)]


def derive_placement(robot: RobotModel, *, distance_mm: float = 300.0, radius_mm: float = 75.0,
                     T_flange_cam: np.ndarray | None = None) -> Placement:
    """The start pose, board centre and mount for ``robot`` (see the module docstring).

    Args:
        robot: the nominal robot with its fixed ends (``base:``, ``flange:``), if any.
        distance_mm, radius_mm: the routine's sphere (``routine.sphere``).
        T_flange_cam: the mount to plan with (flange frame), or None for :func:`default_mount`.

    Raises:
        ConfigError: no candidate place lets the arm reach the start pose.
    """
    mount = default_mount(robot) if T_flange_cam is None else np.asarray(T_flange_cam, float)
    reach = horizontal_reach_mm(robot)
    front = _front(robot)
    T0 = np.eye(4) if robot.T_base_frame0 is None else robot.T_base_frame0
    shoulder_z = float((T0[:3, :3] @ chain_frames(robot.params, _home(robot)[None])[1][0, 2])[2]
                       + T0[2, 3])
    cam_flange = np.linalg.inv(mount)
    T_cams = np.array([_camera_looking_down(rho * reach * front
                                            + np.array([0.0, 0.0, shoulder_z + height * reach]), front)
                       for rho in REACH_FRACTIONS for height in HEIGHT_FRACTIONS])
    q_centres = _centres(robot, T_cams @ cam_flange)
    usable = [c for c, q in enumerate(q_centres) if q is not None]
    if not usable:
        raise ConfigError(f"simulation: no start pose found for {robot.name}: set "
                          f"simulation.start_joints_deg, board_centre_base_mm and flange_cam")
    starts = np.array([q_centres[c] for c in usable])
    aims = [T_cams[c][:3, 3] - np.array([0.0, 0.0, distance_mm]) for c in usable]
    views = np.array([_views_around(T_cams[c], aim, radius_mm, front) @ cam_flange
                      for c, aim in zip(usable, aims, strict=True)])
    scores = _scores(robot, views, starts)
    k = max(range(len(usable)), key=lambda i: scores[i])
    return Placement(starts[k], aims[k], mount, reach, scores[k][0],
                     float(np.rad2deg(np.arctan2(front[1], front[0]))))


_CACHE: dict[tuple, Placement] = {}


def cached_placement(robot: RobotModel, distance_mm: float, radius_mm: float,
                     T_flange_cam: np.ndarray | None) -> Placement:
    """:func:`derive_placement`, remembered per geometry and settings for the process (a run
    builds its simulated world more than once; the result depends only on these inputs)."""
    ends = [b"" if T is None else np.asarray(T, float).tobytes()
            for T in (robot.T_base_frame0, robot.T_frame6_flange, T_flange_cam)]
    key = (robot.params.tobytes(), robot.limits.tobytes(), _home(robot).tobytes(), *ends,
           distance_mm, radius_mm)
    if key not in _CACHE:
        _CACHE[key] = derive_placement(robot, distance_mm=distance_mm, radius_mm=radius_mm,
                                       T_flange_cam=T_flange_cam)
    return _CACHE[key]
