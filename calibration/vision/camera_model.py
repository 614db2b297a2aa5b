"""Pinhole camera with OpenCV's distortion model (cell_config/cameras/*.yaml).

Pixel convention: OpenCV's, pixel centres at integer coordinates (the centre of the top-left
pixel is (0, 0)), u to the right, v down; the camera looks along +z, x right, y down::

    cam = CameraModel.from_dict(load_yaml(path), str(path))
    uv = cam.project(T_board_cam, points_board)        # (N, 3) mm -> (N, 2) px

YAML::

    image_size: [1920, 1080]          # [w, h] px
    camera_matrix: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    dist_coeffs: [k1, k2, p1, p2, k3]  # OpenCV order; length 4, 5, 8, 12 or 14
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from armcal.cell_config.fields import Fields

MAX_IMAGE_PX = 16384
"""Image width and height at most (docs/inputs.md): beyond any machine-vision sensor (the
largest are about 14000 px wide); a camera asked for 100000 px failed only mid-run."""
MAX_DIST_COEFF = 1e4
"""|distortion coefficient| at most: the rational model's k4..k6 reach tens on wide lenses."""

DIST_LENGTHS = (4, 5, 8, 12, 14)
MAX_FOCAL_PX = 1e6
"""The largest focal length a camera model may state, px (a 16384 px sensor behind a lens 60 times
longer than its width: far beyond any calibration camera; a larger value is a unit mistake)."""
_KEYS = {"image_size", "camera_matrix", "dist_coeffs", "name", "description", "provenance"}


@dataclass
class CameraModel:
    """Intrinsics of one camera.

    Attributes:
        image_size: (w, h) in pixels.
        camera_matrix: (3, 3) float64 [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels.
        dist_coeffs: (k,) float64, OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]).
        name: free text.
    """

    image_size: tuple[int, int]
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        self.camera_matrix = np.array(self.camera_matrix, dtype=np.float64).reshape(3, 3)
        self.dist_coeffs = np.array(self.dist_coeffs, dtype=np.float64).ravel()
        if self.dist_coeffs.size not in DIST_LENGTHS:
            raise ValueError(f"dist_coeffs must have one of {DIST_LENGTHS} items, got {self.dist_coeffs.size}")

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def principal_point(self) -> tuple[float, float]:
        return float(self.camera_matrix[0, 2]), float(self.camera_matrix[1, 2])

    def horizontal_fov_deg(self) -> float:
        """Horizontal field of view of the undistorted pinhole (deg), ignoring distortion."""
        cx = self.camera_matrix[0, 2]
        return math.degrees(math.atan((cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - cx) / self.fx))

    def key(self) -> bytes:
        """Bytes identifying the model exactly (for caches)."""
        return (np.array(self.image_size, np.int64).tobytes() + self.camera_matrix.tobytes()
                + self.dist_coeffs.tobytes())

    def project(self, T_board_cam: np.ndarray, points_board: np.ndarray) -> np.ndarray:
        """Project board points (N, 3) mm through the camera at ``T_board_cam`` (4, 4; maps
        camera points to board points) -> (N, 2) pixels with full distortion."""
        import cv2

        T_cam_board = np.linalg.inv(np.asarray(T_board_cam, dtype=np.float64))
        rvec, _ = cv2.Rodrigues(T_cam_board[:3, :3])
        uv, _ = cv2.projectPoints(np.asarray(points_board, np.float64).reshape(-1, 1, 3), rvec,
                                  T_cam_board[:3, 3], self.camera_matrix, self.dist_coeffs)
        return uv.reshape(-1, 2)

    @classmethod
    def from_dict(cls, data: Any, source: str = "camera") -> CameraModel:
        """Validate a parsed camera YAML; errors name ``source`` and the key."""
        f = Fields(data, source)
        f.unknown_keys(_KEYS)
        size = f.items("image_size", length=2)
        if any(isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_IMAGE_PX for v in size):
            raise f.error("image_size", f"expected [w, h] integers in [1, {MAX_IMAGE_PX}], got {size!r}")
        rows = f.items("camera_matrix", length=3)
        matrix = np.zeros((3, 3))
        for i in range(3):
            row = rows[i]
            if (not isinstance(row, list) or len(row) != 3
                    or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                           for v in row)):
                raise f.error("camera_matrix", f"row {i}: expected 3 finite numbers, got {row!r}")
            matrix[i] = row
        fx, fy = matrix[0, 0], matrix[1, 1]
        if not (fx > 0 and fy > 0) or matrix[1, 0] or matrix[2, 0] or matrix[2, 1] or matrix[2, 2] != 1:
            raise f.error("camera_matrix", "expected [[fx, skew, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        w, h = size
        for name, value, lo, hi in (("fx", fx, 1.0, MAX_FOCAL_PX), ("fy", fy, 1.0, MAX_FOCAL_PX),
                                    ("cx", matrix[0, 2], -w, 2.0 * w), ("cy", matrix[1, 2], -h, 2.0 * h),
                                    ("skew", matrix[0, 1], -fx, fx)):
            if not lo <= value <= hi:
                raise f.error("camera_matrix", f"{name} = {value:g} px: expected a value in [{lo:g}, {hi:g}] "
                                               f"px for a {w}x{h} image")
        dist = f.numbers("dist_coeffs", min=-MAX_DIST_COEFF, max=MAX_DIST_COEFF)
        if len(dist) not in DIST_LENGTHS:
            raise f.error("dist_coeffs", f"expected {', '.join(map(str, DIST_LENGTHS))} coefficients "
                                         f"(OpenCV order), got {len(dist)}")
        return cls((size[0], size[1]), matrix, np.array(dist), f.text("name", ""))

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        if self.name:
            out["name"] = self.name
        out["image_size"] = [self.width, self.height]
        out["camera_matrix"] = [[float(v) for v in row] for row in self.camera_matrix]
        out["dist_coeffs"] = [float(v) for v in self.dist_coeffs]
        return out
