"""Level-aligned board frame (the paper's Sec. 3.2): how the board's axes sit in the base frame.

The arm makes straight Cartesian moves along base X and along base Y with a fixed orientation;
the camera measures its centre in the board frame along each. A 3-D line fit (SVD) of each
trajectory gives the board-frame direction of the commanded base direction. Identification
compares displacements, so only the rotation matters (the translation never does).

Level model (the paper: the board is levelled with a digital level)::

    R_base_board = RotZ(psi) @ F,   F = diag(1, -1, -1) if the board's z points down,
                                    F = I               if it points up.

In the simulated cell (and any cell where the camera looks down at a board lying below it,
with the board z pointing into the board, i.e. along the camera's line of sight) the board z
points DOWN. ``board_z="auto"`` decides from the data: the handedness of the two fitted
directions shows whether base +z maps to board +z or -z.

The full 3-D rotation (no level assumption) is also returned, from both directions
(Wahba/Kabsch via scipy), for ``frame_rotation: full``; the angle between it and the level one,
and each line's tilt out of the board plane, say how far the data departs from level.

Synopsis::

    res = board_frame_from_moves(p_x, s_x, p_y, s_y)
    res.yaw_deg, res.R_base_board, res.R_base_board_full, res.tilt_deg, res.xy_angle_deg
    p_meas = to_base_axes(p_board_end, res.R_base_board)   # axes parallel to the base
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from armcal.cell_config.errors import InputDataError

from .poses import rotation_about

FLIP_DOWN = np.diag([1.0, -1.0, -1.0])
"""F for a board whose z axis points down (into the board, away from a camera above it)."""


@dataclass
class LineFit:
    """A straight trajectory fitted in the board frame.

    Attributes:
        point_mm: (3,) centroid of the used points.
        direction: (3,) unit direction, oriented along the commanded motion.
        rms_mm: RMS perpendicular distance of the points from the line.
        max_mm: largest perpendicular distance.
        scale: measured travel per commanded mm along the line (1 for a perfect arm/camera).
        tilt_deg: signed angle of the line out of the board's xy plane (asin of its z).
        direction_sigma_deg: standard error of the direction (each perpendicular component),
            from the residuals: sigma_perp / sqrt(sum of squared travel about the mean).
    """

    point_mm: np.ndarray
    direction: np.ndarray
    rms_mm: float
    max_mm: float
    scale: float
    tilt_deg: float
    direction_sigma_deg: float


@dataclass
class BoardFrameResult:
    """Result of :func:`board_frame_from_moves`.

    Attributes:
        R_base_board: (3, 3) level model RotZ(psi) @ F (axes of the board in the base frame).
        yaw_deg: psi, the rotation about base Z.
        yaw_sigma_deg: its standard error from the line residuals (sampling only; a
            commanded move that is not straight on the real arm biases it and is not in here).
        board_z: "down" or "up", the F that was used (given or detected).
        R_base_board_full: (3, 3) unconstrained 3-D rotation from both lines.
        level_departure_deg: rotation angle between the full and the level estimate.
        tilt_deg: (2,) tilt of the X line and of the Y line out of the board plane.
        xy_angle_deg: angle between the fitted X and Y directions (90 for a good arm).
        line_x, line_y: the two line fits.
    """

    R_base_board: np.ndarray
    yaw_deg: float
    yaw_sigma_deg: float
    board_z: str
    R_base_board_full: np.ndarray
    level_departure_deg: float
    tilt_deg: np.ndarray
    xy_angle_deg: float
    line_x: LineFit
    line_y: LineFit

    def summary(self) -> dict:
        """Plain numbers for a report or a session record (deg, mm)."""
        def line(fit: LineFit) -> dict:
            return {"rms_mm": fit.rms_mm, "max_mm": fit.max_mm, "scale": fit.scale,
                    "tilt_deg": fit.tilt_deg, "direction_board": fit.direction.tolist()}
        return {"yaw_deg": self.yaw_deg, "yaw_sigma_deg": self.yaw_sigma_deg,
                "board_z": self.board_z, "level_departure_deg": self.level_departure_deg,
                "tilt_deg": self.tilt_deg.tolist(), "xy_angle_deg": self.xy_angle_deg,
                "R_base_board": self.R_base_board.tolist(),
                "R_base_board_full": self.R_base_board_full.tolist(),
                "line_x": line(self.line_x), "line_y": line(self.line_y)}


def fit_line(points_mm: np.ndarray, progress_mm: np.ndarray) -> LineFit:
    """Fit a 3-D line by SVD to points measured along a commanded straight move.

    Args:
        points_mm: (N, 3) camera centres in the board frame, N >= 3.
        progress_mm: (N,) commanded displacement along the move (mm); orients the line and
            gives the scale.
    """
    p = np.asarray(points_mm, dtype=float)
    s = np.asarray(progress_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or s.shape != (p.shape[0],):
        raise InputDataError(f"board frame: expected (N, 3) points and (N,) progress, got "
                             f"{p.shape} and {s.shape}")
    if p.shape[0] < 3 or np.ptp(s) <= 0:
        raise InputDataError("board frame: a line needs at least 3 points over a non-zero "
                             "commanded travel")
    centroid = p.mean(axis=0)
    rel = p - centroid
    _, _, vt = np.linalg.svd(rel)
    direction = vt[0]
    along = rel @ direction
    slope = np.polyfit(s, along, 1)[0]
    if slope < 0:
        direction, along, slope = -direction, -along, -slope
    perp = np.linalg.norm(rel - along[:, None] * direction, axis=1)
    # 2 perpendicular components per point, 4 line parameters.
    sigma_perp = np.sqrt(np.sum(perp**2) / max(2 * len(p) - 4, 1))
    return LineFit(point_mm=centroid, direction=direction,
                   rms_mm=float(np.sqrt(np.mean(perp**2))), max_mm=float(perp.max()),
                   scale=float(slope),
                   tilt_deg=float(np.rad2deg(np.arcsin(np.clip(direction[2], -1, 1)))),
                   direction_sigma_deg=float(np.rad2deg(sigma_perp / np.sqrt(np.sum(along**2)))))


def level_rotation(yaw_rad: float, board_z: str = "down") -> np.ndarray:
    """(3, 3) R_base_board = RotZ(yaw) @ F of the level model."""
    F = _flip(board_z)
    return rotation_about((0.0, 0.0, 1.0), yaw_rad) @ F


def _flip(board_z: str) -> np.ndarray:
    if board_z == "down":
        return FLIP_DOWN
    if board_z == "up":
        return np.eye(3)
    raise InputDataError(f"board frame: board_z must be 'down', 'up' or 'auto', got {board_z!r}")


def board_frame_from_moves(p_board_cam_x: np.ndarray, s_x_mm: np.ndarray,
                           p_board_cam_y: np.ndarray, s_y_mm: np.ndarray,
                           dir_x_base: ArrayLike = (1.0, 0.0, 0.0),
                           dir_y_base: ArrayLike = (0.0, 1.0, 0.0),
                           board_z: str = "auto") -> BoardFrameResult:
    """Board-to-base rotation from two straight moves.

    Args:
        p_board_cam_x: (Nx, 3) camera centres in the board frame during the move along
            ``dir_x_base``; ``s_x_mm`` (Nx,) the commanded displacement along it.
        p_board_cam_y, s_y_mm: the same for the move along ``dir_y_base``.
        dir_x_base, dir_y_base: (3,) commanded directions in the base frame (normalised here;
            horizontal and not parallel for the level model).
        board_z: "down", "up" or "auto" (from the handedness of the fitted directions).

    Returns:
        :class:`BoardFrameResult`.
    """
    dx = np.asarray(dir_x_base, dtype=float)
    dy = np.asarray(dir_y_base, dtype=float)
    dx, dy = dx / np.linalg.norm(dx), dy / np.linalg.norm(dy)
    if np.linalg.norm(np.cross(dx, dy)) < 0.5:
        raise InputDataError("board frame: the two commanded directions are (nearly) parallel")
    lx, ly = fit_line(p_board_cam_x, s_x_mm), fit_line(p_board_cam_y, s_y_mm)
    ux, uy = lx.direction, ly.direction
    if board_z == "auto":
        # R_board_base maps dx x dy to ux x uy; base +z to board -z means "down".
        handed = np.cross(ux, uy)[2] * np.cross(dx, dy)[2]
        board_z = "down" if handed < 0 else "up"
    F = _flip(board_z)
    # Level: F RotZ(-psi) d = u, i.e. RotZ(-psi) d_xy = (F u)_xy; 2-D Procrustes for -psi.
    cross = dot = 0.0
    for d, u in ((dx, ux), (dy, uy)):
        v = F @ u
        cross += d[0] * v[1] - d[1] * v[0]
        dot += d[0] * v[0] + d[1] * v[1]
    yaw = -np.arctan2(cross, dot)
    R_level = level_rotation(yaw, board_z)
    rot_board_base, _ = Rotation.align_vectors(np.array([ux, uy]), np.array([dx, dy]))
    R_full = rot_board_base.as_matrix().T
    departure = Rotation.from_matrix(R_level.T @ R_full).magnitude()
    return BoardFrameResult(
        R_base_board=R_level, yaw_deg=float(np.rad2deg(yaw)),
        yaw_sigma_deg=float(np.hypot(lx.direction_sigma_deg, ly.direction_sigma_deg) / 2),
        board_z=board_z,
        R_base_board_full=R_full, level_departure_deg=float(np.rad2deg(departure)),
        tilt_deg=np.array([lx.tilt_deg, ly.tilt_deg]),
        xy_angle_deg=float(np.rad2deg(np.arccos(np.clip(ux @ uy, -1, 1)))),
        line_x=lx, line_y=ly)


def to_base_axes(points_board_mm: np.ndarray, R_base_board: np.ndarray) -> np.ndarray:
    """(N, 3) board-frame points re-expressed with axes parallel to the base (no translation:
    identification uses displacements, so the board origin never matters)."""
    return np.asarray(points_board_mm, dtype=float) @ np.asarray(R_base_board, dtype=float).T
