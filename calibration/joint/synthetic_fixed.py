"""Synthetic corner data of an eye-to-hand cell (camera fixed, board on the flange), no rendering.

The true cell: an arm off its nominal model, a camera fixed in the base frame at
``T_base_cam``, a (scaled, bowed, twisted) print on the flange at ``T_flange_board``. Board
points are projected with OpenCV's ``projectPoints`` (independent of :mod:`.model`)::

    truth = FixedCameraTruth.default(robot, rng, camera, layout)
    q = design_fixed_camera_joints(truth, layout, 40, rng)
    data = fixed_camera_views(truth, layout, q, rng, noise_px=0.03)

Units: mm, rad, px. ``T_a_b`` maps points from b to a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..ik import solve_ik
from ..kinematics import fk_matrix
from ..pose_design import centre_pose, sphere_camera_poses
from ..poses import look_at, transform_from_rotvec_deg
from ..robot_model import RobotModel
from .model import CornerData
from .synthetic import SyntheticTruth, board_corners, in_image, true_arm


def board_on_flange(size_mm, standoff_mm: float = 20.0) -> np.ndarray:
    """(4, 4) T_flange_board of a board on a plate ``standoff_mm`` along flange -z, its
    squares' centre on the flange axis, axes along the flange's: the printed face looks along
    flange -z, where the eye-in-hand mount looks (a camera facing the print looks along board
    +z, the convention of pose_design's ``centre_pose``)."""
    T = np.eye(4)
    T[:3, 3] = [-size_mm[0] / 2, -size_mm[1] / 2, -standoff_mm]
    return T


def camera_looking_up(position_base_mm, yaw_deg: float = 0.0) -> np.ndarray:
    """(4, 4) T_base_cam of a camera at ``position_base_mm`` looking straight up (+z base)."""
    p = np.asarray(position_base_mm, float)
    x = np.array([np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg)), 0.0])
    return look_at(p, p + np.array([0.0, 0.0, 1.0]), up=np.cross(x, [0.0, 0.0, 1.0]))


@dataclass
class FixedCameraTruth:
    """The true eye-to-hand cell. Geometry: scale_x, scale_y (relative), bow_x, bow_y, twist (mm)."""

    robot: RobotModel
    nominal: RobotModel
    T_base_cam: np.ndarray
    T_flange_board: np.ndarray
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    geometry: np.ndarray = field(default_factory=lambda: np.zeros(5))

    @classmethod
    def default(cls, nominal: RobotModel, rng: np.random.Generator, camera, layout,
                camera_base_mm=(500.0, 0.0, 476.0), length_sigma_mm: float = 0.8,
                angle_sigma_deg: float = 0.1,
                geometry=(0.0015, -0.0004, 0.2, -0.15, 0.1)) -> FixedCameraTruth:
        """A camera looking up from ``camera_base_mm`` (350 mm under the board at the
        EDV6007's zero pose), the board on the flange facing down, with a random error set
        (the last link's offsets at nominal: :func:`.synthetic.true_arm`)."""
        true = true_arm(nominal, rng, length_sigma_mm, angle_sigma_deg)
        T_bc = camera_looking_up(camera_base_mm, 1.0)
        T_bc[:3, :3] = T_bc[:3, :3] @ transform_from_rotvec_deg([0, 0, 0], [0.3, -0.2, 0.0])[:3, :3]
        return cls(true, nominal, T_bc, board_on_flange(layout.size_mm),
                   np.array(camera.camera_matrix, float), np.array(camera.dist_coeffs, float),
                   camera.image_size, np.asarray(geometry, float))

    def board_points(self, X: np.ndarray, Y: np.ndarray, size_mm) -> np.ndarray:
        """(N, 3) true print positions of nominal board points (X, Y) mm."""
        return SyntheticTruth.board_points(self, X, Y, size_mm)  # type: ignore[arg-type]


def fixed_camera_board_poses(T_base_cam: np.ndarray, layout, n_views: int, seed: int,
                             distance_mm: float = 350.0, radius_mm: float = 75.0,
                             max_tilt_deg: float = 25.0, max_roll_deg: float = 40.0) -> np.ndarray:
    """(V, 4, 4) wanted T_base_board: the board where the varied sphere of an eye-in-hand run
    would put the camera relative to it (pose_design's ``sphere_camera_poses``), seen from
    the fixed camera: T_base_board = T_base_cam @ inv(T_board_cam)."""
    w, h = layout.size_mm
    aim = np.array([w / 2, h / 2, 0.0])
    T_board_cam = sphere_camera_poses(centre_pose(aim, distance_mm), n_views, radius_mm, "varied",
                                      aim_board_mm=aim, max_tilt_deg=max_tilt_deg,
                                      max_roll_deg=max_roll_deg, seed=seed)
    return T_base_cam @ np.linalg.inv(T_board_cam)


def design_fixed_camera_joints(truth: FixedCameraTruth, layout, n_views: int,
                               rng: np.random.Generator, **kw) -> np.ndarray:
    """(V, 6) joint readings (rad) putting the board of the TRUE cell at
    :func:`fixed_camera_board_poses`, solved on the TRUE arm."""
    T_bb = fixed_camera_board_poses(truth.T_base_cam, layout, n_views,
                                    int(rng.integers(1 << 30)), **kw)
    targets = T_bb @ np.linalg.inv(truth.T_flange_board)
    seed_q = solve_ik(truth.robot, targets[0], np.deg2rad([0, 0, 0, 0, -30, 0]))
    return solve_ik(truth.robot, targets, np.broadcast_to(seed_q, (n_views, 6)).copy())


def fixed_camera_views(truth: FixedCameraTruth, layout, q_read: np.ndarray,
                       rng: np.random.Generator, noise_px: float = 0.03,
                       joint_noise_deg: float = 0.0, border_px: float = 5.0) -> CornerData:
    """Corners of every view of the board on the flange seen by the fixed camera.

    q_read: (V, 6) joint readings (rad); the link angles add N(0, joint_noise_deg) per joint
    and view. noise_px: Gaussian corner noise per coordinate. Only corners inside the image
    (``border_px`` from its edge) and in front of the camera are kept."""
    q_link = q_read + np.deg2rad(joint_noise_deg) * rng.normal(size=np.shape(q_read))
    T_cam_board = np.linalg.inv(truth.T_base_cam) @ fk_matrix(truth.robot.params, q_link) \
        @ truth.T_flange_board
    i, j, P_board = board_corners(layout, truth.board_points)
    views, ijs, pix = [], [], []
    for v, T in enumerate(T_cam_board):
        Pc = P_board @ T[:3, :3].T + T[:3, 3]
        sel, uv = in_image(Pc, Pc[:, 2] > 50.0, truth.camera_matrix, truth.dist_coeffs,
                           truth.image_size, border_px)
        uv = uv + noise_px * rng.normal(size=uv.shape)
        views.append(np.full(len(sel), v))
        ijs.append(np.stack([i[sel], j[sel]], axis=1))
        pix.append(uv)
    return CornerData(q_read, np.concatenate(views), np.concatenate(ijs), np.concatenate(pix))
