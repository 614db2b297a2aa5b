"""Synthetic corner data with known truth, for tests and benchmarks (no rendering).

Board points of a (scaled, bowed, twisted) print are projected through a known arm, mount,
board pose and camera with OpenCV's ``projectPoints`` (an implementation independent of
:mod:`.model`), then noise and outliers are added::

    truth = SyntheticTruth.default(robot, rng)                 # true arm, mount, board, print
    q, data = synthetic_views(truth, layout, n_views=60, rng=rng, noise_px=0.03)

Joint readings are what a controller reports: the link angles are the readings plus the
gravity compliance of :func:`armcal.calibration.joint.model.torque_proxy` and per-view
repeatability noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..ik import solve_ik
from ..kinematics import fk_matrix
from ..pose_design import centre_pose, sphere_camera_poses
from ..poses import rotation_about, transform_from_rotvec_deg
from ..robot_model import RobotModel
from ..synthetic import random_error_set
from .model import COMPLIANCE_JOINTS, CornerData, torque_proxy


def earlier_calibration(camera, focal_rel: float = 0.003, cx_px: float = 1.5,
                        k1_delta: float = 0.002):
    """The camera model as a casual earlier calibration leaves it (docs/simulation.md): fx and fy
    off by ``focal_rel`` (relative), cx by ``cx_px`` (px), k1 by ``k1_delta``. Returns a new
    :class:`~armcal.calibration.vision.camera_model.CameraModel` named "given"."""
    from ..vision.camera_model import CameraModel

    K = camera.camera_matrix.copy()
    K[0, 0] *= 1 + focal_rel
    K[1, 1] *= 1 + focal_rel
    K[0, 2] += cx_px
    D = camera.dist_coeffs.copy()
    D[0] += k1_delta
    return CameraModel(camera.image_size, K, D, "given")


def true_arm(nominal: RobotModel, rng: np.random.Generator, length_sigma_mm: float,
             angle_sigma_deg: float) -> RobotModel:
    """The true arm of a synthetic cell, named "truth": a random error set on ``nominal``
    (:func:`armcal.calibration.synthetic.random_error_set`, sigmas in mm and deg).

    The last link's offsets (theta6, d6, a6, alpha6) are left at nominal: they are the same as
    moving the camera (or the board) on the flange, so they define where "the flange" is (no
    camera data can tell them from the mount), and a flange-position error against a truth
    with other values would only measure that convention."""
    err = random_error_set(nominal, rng, length_sigma_mm, angle_sigma_deg)
    err[5, :4] = nominal.params[5, :4]
    return nominal.with_params(err, name="truth")


def board_corners(layout, board_points: Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every inner corner of ``layout``: its row i (N,) and column j (N,) (ids in order) and its
    true print position (N, 3) mm in the board frame, from a truth's ``board_points``."""
    ids = np.arange(layout.n_inner_corners)
    i, j = layout.inner_corner_ij(ids)
    X, Y = (j * layout.square_mm).astype(float), (i * layout.square_mm).astype(float)
    return i, j, board_points(X, Y, layout.size_mm)


def in_image(P_cam: np.ndarray, ok: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray,
             image_size: tuple[int, int], border_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The corners a camera sees: the points P_cam (N, 3) mm (camera frame) selected by ``ok``
    (N,) bool, projected with OpenCV's ``projectPoints`` (independent of :mod:`.model`) and kept
    where they land inside the image, ``border_px`` from its edge.

    Returns (indices into P_cam (M,), their pixels (M, 2), noise-free)."""
    import cv2

    uv, _ = cv2.projectPoints(P_cam[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                              camera_matrix, dist_coeffs)
    uv = uv.reshape(-1, 2)
    width, height = image_size
    inside = ((uv[:, 0] >= border_px) & (uv[:, 0] <= width - 1 - border_px)
              & (uv[:, 1] >= border_px) & (uv[:, 1] <= height - 1 - border_px))
    return np.flatnonzero(ok)[inside], uv[inside]


def level_board(centre_base_mm, yaw_deg: float, tilt_deg: float, size_mm) -> np.ndarray:
    """(4, 4) T_base_board of a board lying face up (z down), squares' centre at
    ``centre_base_mm``."""
    R = (rotation_about((0.0, 0.0, 1.0), np.deg2rad(yaw_deg))
         @ rotation_about((1.0, 0.0, 0.0), np.deg2rad(tilt_deg))) @ np.diag([1.0, -1, -1])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre_base_mm, float) - R @ np.array([size_mm[0] / 2, size_mm[1] / 2, 0])
    return T


@dataclass
class SyntheticTruth:
    """The true cell. Geometry: scale_x, scale_y (relative), bow_x, bow_y, twist (mm)."""

    robot: RobotModel
    nominal: RobotModel
    T_base_board: np.ndarray
    T_flange_cam: np.ndarray
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    geometry: np.ndarray = field(default_factory=lambda: np.zeros(5))
    compliance_rad_per_m: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @classmethod
    def default(cls, nominal: RobotModel, rng: np.random.Generator, camera, layout,
                length_sigma_mm: float = 0.8, angle_sigma_deg: float = 0.1,
                geometry=(0.0015, -0.0004, 0.35, -0.2, 0.12),
                compliance_deg_per_m=(0.0, 0.0)) -> SyntheticTruth:
        """The simulated cell's layout (board 500 mm in front at z 496, 1.5 deg yaw, camera
        40 mm off the flange axis looking down) with a random error set.

        The last link's offsets are left at nominal (:func:`true_arm`).
        """
        true = true_arm(nominal, rng, length_sigma_mm, angle_sigma_deg)
        return cls(true, nominal, level_board([500.0, 0.0, 496.0], 1.5, 0.02, layout.size_mm),
                   transform_from_rotvec_deg([40.0, 0.0, -50.0], [180.0, 0.0, 0.0]),
                   np.array(camera.camera_matrix, float), np.array(camera.dist_coeffs, float),
                   camera.image_size, np.asarray(geometry, float),
                   np.deg2rad(np.asarray(compliance_deg_per_m, float)))

    def board_points(self, X: np.ndarray, Y: np.ndarray, size_mm) -> np.ndarray:
        """(N, 3) true print positions of nominal board points (X, Y) mm."""
        g = self.geometry
        u = (X - size_mm[0] / 2) / (size_mm[0] / 2)
        w = (Y - size_mm[1] / 2) / (size_mm[1] / 2)
        z = g[2] * (1 - u**2) + g[3] * (1 - w**2) + g[4] * u * w
        return np.stack([X * (1 + g[0]), Y * (1 + g[1]), z], axis=1)

    def link_angles(self, q_read: np.ndarray) -> np.ndarray:
        """(V, 6) true link angles for readings (compliance only)."""
        q = np.array(q_read, float)
        tau = torque_proxy(self.nominal, q)
        for k, j in enumerate(COMPLIANCE_JOINTS):
            q[:, j] += self.compliance_rad_per_m[k] * tau[:, k]
        return q


def design_joints(truth: SyntheticTruth, layout, n_views: int, rng: np.random.Generator,
                  distance_mm: float = 300.0, radius_mm: float = 75.0,
                  max_tilt_deg: float = 25.0, max_roll_deg: float = 40.0) -> np.ndarray:
    """(V, 6) joint readings (rad) of views on a sphere around a centre pose over the board,
    tilted and rolled (pose_design's varied sphere), solved on the TRUE arm."""
    w, h = layout.size_mm
    aim = np.array([w / 2, h / 2, 0.0])
    Tc = centre_pose(aim, distance_mm)
    T_board_cam = sphere_camera_poses(Tc, n_views, radius_mm, "varied", aim_board_mm=aim,
                                      max_tilt_deg=max_tilt_deg, max_roll_deg=max_roll_deg,
                                      seed=int(rng.integers(1 << 30)))
    targets = truth.T_base_board @ T_board_cam @ np.linalg.inv(truth.T_flange_cam)
    seed_q = solve_ik(truth.robot, truth.T_base_board @ Tc @ np.linalg.inv(truth.T_flange_cam),
                      np.deg2rad([0, 0, 0, 0, -30, 0]))
    return solve_ik(truth.robot, targets, np.broadcast_to(seed_q, (n_views, 6)).copy())


def synthetic_views(truth: SyntheticTruth, layout, q_read: np.ndarray, rng: np.random.Generator,
                    noise_px: float = 0.03, joint_noise_deg: float = 0.0,
                    outlier_fraction: float = 0.0, outlier_px: float = 8.0,
                    border_px: float = 5.0, max_corners: int | None = None) -> CornerData:
    """Corners of every view seen through the true cell.

    Args:
        q_read: (V, 6) joint readings (rad); the link angles add compliance and
            N(0, joint_noise_deg) per joint and view.
        noise_px: Gaussian corner noise per coordinate. outlier_fraction: share of corners
            moved by a uniform offset of up to ``outlier_px`` in each coordinate.
        max_corners: keep at most this many corners per view (those nearest the image centre).
    """
    q_link = truth.link_angles(q_read)
    q_link = q_link + np.deg2rad(joint_noise_deg) * rng.normal(size=q_link.shape)
    T_base_cam = fk_matrix(truth.robot.params, q_link) @ truth.T_flange_cam
    i, j, P_board = board_corners(layout, truth.board_points)
    P_base = P_board @ truth.T_base_board[:3, :3].T + truth.T_base_board[:3, 3]
    width, height = truth.image_size
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    views, ijs, pix = [], [], []
    for v, T in enumerate(T_base_cam):
        Pc = (P_base - T[:3, 3]) @ T[:3, :3]
        xn = Pc[:, :2] / Pc[:, 2:3]
        ok = (Pc[:, 2] > 50.0) & (np.hypot(xn[:, 0], xn[:, 1]) < 2.2)
        sel, uv = in_image(Pc, ok, truth.camera_matrix, truth.dist_coeffs, truth.image_size, border_px)
        if max_corners is not None and len(sel) > max_corners:
            order = np.argsort(np.hypot(*(uv - centre).T), kind="stable")[:max_corners]
            order.sort()
            sel, uv = sel[order], uv[order]
        uv = uv + noise_px * rng.normal(size=uv.shape)
        if outlier_fraction > 0:
            bad = rng.random(len(uv)) < outlier_fraction
            uv[bad] += rng.uniform(-outlier_px, outlier_px, (int(bad.sum()), 2))
        views.append(np.full(len(sel), v))
        ijs.append(np.stack([i[sel], j[sel]], axis=1))
        pix.append(uv)
    return CornerData(q_read, np.concatenate(views), np.concatenate(ijs), np.concatenate(pix))
