"""Synthetic truth for the flange-pose joint estimate: views of a planar target through known
transforms, intrinsics and print, with robot pose noise and corner noise (for tests and
benchmarks; no rendering)::

    truth = PoseTruth.draw("eye-in-hand", camera, rng)
    views, T_true = synthetic_pose_views(truth, points, 25, rng,
                                         pose_noise_mm=0.3, pose_noise_deg=0.03, pixel_noise_px=0.1)

The reported flange pose of view v is the true one times the inverse of a pose error ``E_v``
at the flange (drawn per axis with the given sigmas, zero mean and symmetric), so the solver's
per-view effect has that distribution; the corners are the true projections plus Gaussian noise, those outside the
image dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..poses import camera_facing, invert_transform, so3_exp, transform, transform_from_rotvec_deg
from ..vision.camera_model import CameraModel
from ..vision.projection import project
from .pose_model import PoseViews


@dataclass
class PoseTruth:
    """The true world of a synthetic flange-pose data set (mm, rad, px)."""

    setup: str
    camera: CameraModel            # the pixels obey it
    T_L: np.ndarray                # (4, 4) T_cam_flange (eye-in-hand) or T_cam_base
    T_R: np.ndarray                # (4, 4) T_base_target (eye-in-hand) or T_flange_target
    geometry: np.ndarray           # (5,) scale_x, scale_y, bow_x_mm, bow_y_mm, twist_mm

    @classmethod
    def draw(cls, setup: str, camera: CameraModel, rng: np.random.Generator,
             geometry=(0.002, -0.001, 0.3, -0.2, 0.1)) -> PoseTruth:
        """A plausible cell: camera ~100 mm off the flange (eye-in-hand) or ~1 m from the
        base (eye-to-hand), target ~0.6 m from the base or ~80 mm off the flange."""
        mount = transform_from_rotvec_deg(rng.normal([0, 60, 90], 10), rng.normal([0, 0, 90], 5))
        if setup == "eye-in-hand":
            T_R = transform_from_rotvec_deg(rng.normal([600, 0, 0], 20), rng.normal([180, 0, 0], 3))
            return cls(setup, camera, np.linalg.inv(mount), T_R, np.asarray(geometry, float))
        T_base_cam = transform_from_rotvec_deg(rng.normal([900, 0, 600], 20), rng.normal([0, -130, 0], 3))
        return cls(setup, camera, np.linalg.inv(T_base_cam), mount, np.asarray(geometry, float))


def _shaped(truth: PoseTruth, points: np.ndarray) -> np.ndarray:
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    c, h = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-9)
    u, w = (points[:, 0] - c[0]) / h[0], (points[:, 1] - c[1]) / h[1]
    g = truth.geometry
    return np.stack([points[:, 0] * (1 + g[0]), points[:, 1] * (1 + g[1]),
                     points[:, 2] + g[2] * (1 - u * u) + g[3] * (1 - w * w) + g[4] * u * w], axis=1)


def synthetic_pose_views(truth: PoseTruth, points: np.ndarray, n_views: int,
                         rng: np.random.Generator, *, pose_noise_mm: float = 0.3,
                         pose_noise_deg: float = 0.03, pixel_noise_px: float = 0.1,
                         distance_mm=(300.0, 600.0), tilt_deg: float = 30.0,
                         min_points: int = 12) -> tuple[PoseViews, np.ndarray]:
    """``n_views`` views of the target ``points`` (P, 3) mm from varied camera poses.

    Returns:
        the :class:`PoseViews` (reported flange poses, noisy corners, ids = point index) and
        the (V, 4, 4) TRUE flange poses.
    """
    camera = truth.camera
    P_true = _shaped(truth, np.asarray(points, float))
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    span = (points.max(axis=0) - points.min(axis=0))[:2]
    w, h = camera.image_size
    intr = np.r_[camera.fx, camera.fy, camera.principal_point, camera.dist_coeffs[:5]]
    T_reported: list[np.ndarray] = []
    T_true: list[np.ndarray] = []
    view: list[np.ndarray] = []
    pts: list[np.ndarray] = []
    px: list[np.ndarray] = []
    ids: list[np.ndarray] = []
    tries = 0
    while len(T_true) < n_views:
        tries += 1
        if tries > 50 * n_views:
            raise ValueError("could not place the synthetic views (target too large for the camera?)")
        aim = centre + np.r_[rng.uniform(-0.2, 0.2, 2) * span, 0.0]
        # the camera looks along target +z, tilted about the target's x and y, rolled about its axis
        distance, tilt, roll = rng.uniform(*distance_mm), rng.uniform(-tilt_deg, tilt_deg, 2), rng.uniform(-180, 180)
        R = Rotation.from_euler("xyz", [tilt[0], tilt[1], roll], degrees=True).as_matrix()
        T_target_cam = camera_facing(R, aim, distance)
        T_cam_target = np.linalg.inv(T_target_cam)
        if truth.setup == "eye-in-hand":      # T_cam_target = T_cam_flange T_flange_base T_base_target
            T_bf = np.linalg.inv(np.linalg.inv(truth.T_L) @ T_cam_target @ np.linalg.inv(truth.T_R))
        else:                                 # T_cam_target = T_cam_base T_base_flange T_flange_target
            T_bf = np.linalg.inv(truth.T_L) @ T_cam_target @ np.linalg.inv(truth.T_R)
        Pc = P_true @ T_cam_target[:3, :3].T + T_cam_target[:3, 3]
        if np.any(Pc[:, 2] <= 10):
            continue
        uv = project(Pc, intr, float(camera.camera_matrix[0, 1]))
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        if inside.sum() < min_points:
            continue
        E = np.r_[rng.normal(0, pose_noise_mm, 3), np.deg2rad(rng.normal(0, pose_noise_deg, 3))]
        E_inv = invert_transform(transform(so3_exp(E[3:]), E[:3]))
        k = len(T_true)
        T_true.append(T_bf)
        T_reported.append(T_bf @ E_inv)
        view.append(np.full(inside.sum(), k))
        pts.append(points[inside])
        px.append(uv[inside] + rng.normal(0, pixel_noise_px, (inside.sum(), 2)))
        ids.append(np.flatnonzero(inside))
    data = PoseViews(np.array(T_reported), np.concatenate(view), np.concatenate(pts),
                     np.concatenate(px), np.concatenate(ids))
    return data, np.array(T_true)
