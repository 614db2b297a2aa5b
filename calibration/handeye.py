"""Single-axis-rotation hand-eye (the paper's Sec. 2.3): where the end point sits in the camera.

The arm rotates joint 6 alone through a set of angles, then joint 5 alone; the camera measures
its pose in the board frame at each. The camera centre runs on a circle around each joint
axis; a plane + circle fit gives each axis as a line in the board frame.

Which axis is which frame's z (MDH of :mod:`armcal.calibration.robot_model`, joint i turns
about z_{i-1})::

    joint 5 turns about z4,  joint 6 turns about z5.

On the EDV6007 a5 = d5 = 0, alpha5 = -90 deg: z4 and z5 meet at right angles at the origin of
frame 5 (the wrist centre). In DH terms the origin of frame 5 is the foot, on z5, of the common
normal of z4 and z5; frame 6 (the flange, the end point) lies on z5 at the last link length d6
(taken from the nominal model: one link length is far more accurate than the assembly)::

    p_end = o5 + d6 * z5 + a6 * x6          (a6 = 0 on the EDV6007)

The end point is then expressed in the camera frame with the measured camera poses of the
joint-6 sweep (during that sweep the end point stays put in the board frame, so every such pose
gives an estimate; their mean is returned). No kinematic model beyond d6 (and a6, alpha5,
theta6 for the rotation) is used.

Synopsis::

    res = single_axis_hand_eye(robot, q_j6, T_board_cam_j6, q_j5, T_board_cam_j5)
    res.p_cam_end_mm, res.sigma_p_cam_end_mm, res.T_flange_cam
    tsai = classical_hand_eye(T_base_flange_nominal, T_board_cam, "tsai")

Axis direction: a joint's positive rotation is right-handed about its z axis, so the fitted
normal is oriented so that the camera centre's angle about it grows with the commanded angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from armcal.cell_config.errors import InputDataError

from .poses import rotation_about, rotvec_deg_from_rotation, so3_exp
from .robot_model import RobotModel

MIN_SWEEP_POSES = 4
"""A circle in 3-D has 6 parameters; fewer than 4 poses leave no residual to judge it by."""


@dataclass
class AxisFit:
    """A joint axis fitted from the camera centres measured while that joint alone turned.

    Attributes:
        point_mm: (3,) circle centre (a point on the axis), board frame.
        direction: (3,) unit axis direction, oriented by the right-hand rule and the commanded
            angle sequence (the joint's +z).
        radius_mm: circle radius.
        plane_rms_mm: RMS distance of the used centres from the fitted plane.
        circle_rms_mm: RMS in-plane radial residual.
        angle_rms_deg: RMS of the fitted angular positions minus the commanded angles (after
            removing a common offset): large values mean the joint did not turn as commanded.
        inliers: (N,) bool, poses used in the final fit.
        residuals_mm: (N, 2) plane and radial residual of every pose (outliers included).
    """

    point_mm: np.ndarray
    direction: np.ndarray
    radius_mm: float
    plane_rms_mm: float
    circle_rms_mm: float
    angle_rms_deg: float
    inliers: np.ndarray
    residuals_mm: np.ndarray


@dataclass
class HandEyeResult:
    """Result of :func:`single_axis_hand_eye`. Lengths mm, board frame unless named.

    Attributes:
        p_cam_end_mm: (3,) end point (flange origin) in the camera frame.
        cov_p_cam_end_mm2: (3, 3) its linearised covariance (mm^2), from the fit residuals and
            the scatter of the camera orientations; sampling error only, not model error (a
            wrong nominal d6 shifts the result along z6 and is not in here).
        sigma_p_cam_end_mm: (3,) square root of the covariance diagonal.
        T_flange_cam: (4, 4) camera pose in the flange frame (rotation from the two axes, the
            nominal theta6 and the commanded q6).
        p_board_end_mm: (3,) end point in the board frame during the joint-6 sweep.
        p_board_wrist_mm: (3,) origin of frame 5 (foot of the common normal on the z6 axis).
        axis6, axis5: the fitted joint-6 (z5) and joint-5 (z4) axes.
        axis_distance_mm: length of the common normal of the two axes (nominal a5 = 0).
        axis_angle_deg: angle between the axes (nominal |alpha5| = 90).
        end_spread_mm: RMS scatter of the per-pose camera-frame end point estimates.
        sigma_position_mm, sigma_rotation_deg: the per-pose noise levels estimated from the
            data and used for the covariance.
    """

    p_cam_end_mm: np.ndarray
    cov_p_cam_end_mm2: np.ndarray
    sigma_p_cam_end_mm: np.ndarray
    T_flange_cam: np.ndarray
    p_board_end_mm: np.ndarray
    p_board_wrist_mm: np.ndarray
    axis6: AxisFit
    axis5: AxisFit
    axis_distance_mm: float
    axis_angle_deg: float
    end_spread_mm: float
    sigma_position_mm: float
    sigma_rotation_deg: float
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        """Plain numbers for a report or a session record (mm, deg)."""
        def axis(fit: AxisFit) -> dict:
            return {"radius_mm": fit.radius_mm, "plane_rms_mm": fit.plane_rms_mm,
                    "circle_rms_mm": fit.circle_rms_mm, "angle_rms_deg": fit.angle_rms_deg,
                    "poses_used": int(fit.inliers.sum()), "poses": int(fit.inliers.size),
                    "point_board_mm": fit.point_mm.tolist(),
                    "direction_board": fit.direction.tolist()}
        rotvec = rotvec_deg_from_rotation(self.T_flange_cam[:3, :3])
        return {"p_cam_end_mm": self.p_cam_end_mm.tolist(),
                "sigma_p_cam_end_mm": self.sigma_p_cam_end_mm.tolist(),
                "flange_cam": {"translation_mm": self.T_flange_cam[:3, 3].tolist(),
                               "rotation_deg": rotvec.tolist()},
                "axis_distance_mm": self.axis_distance_mm, "axis_angle_deg": self.axis_angle_deg,
                "end_spread_mm": self.end_spread_mm,
                "sigma_position_mm": self.sigma_position_mm,
                "sigma_rotation_deg": self.sigma_rotation_deg,
                "joint6_axis": axis(self.axis6), "joint5_axis": axis(self.axis5),
                "notes": list(self.notes)}


# --- circle and axis fits ----------------------------------------------------------------


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``normal`` to a right-handed basis (e1, e2, normal)."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    e1 = np.cross(helper, normal)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def _circle_residuals(x: np.ndarray, points: np.ndarray, n0: np.ndarray, e1: np.ndarray,
                      e2: np.ndarray) -> np.ndarray:
    centre, tilt, radius = x[:3], x[3:5], x[5]
    n = n0 + tilt[0] * e1 + tilt[1] * e2
    n = n / np.linalg.norm(n)
    rel = points - centre
    along = rel @ n
    radial = np.linalg.norm(rel - along[:, None] * n, axis=1) - radius
    return np.concatenate([along, radial])


def _algebraic_circle(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed-form circle: plane by SVD, then the algebraic (Kasa) circle in that plane."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid)
    n0 = vt[2]
    e1, e2 = _plane_basis(n0)
    u, v = (points - centroid) @ e1, (points - centroid) @ e2
    A = np.column_stack([2 * u, 2 * v, np.ones_like(u)])
    (cu, cv, c), *_ = np.linalg.lstsq(A, u**2 + v**2, rcond=None)
    return centroid + cu * e1 + cv * e2, n0, float(np.sqrt(max(c + cu**2 + cv**2, 1e-12)))


def _fit_circle_3d(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Geometric 3-D circle fit: (centre (3,), unit normal (3,), radius), normal sign arbitrary.

    Starts from :func:`_algebraic_circle`, then least squares on the plane distance and the
    radial distance of every point.
    """
    c0, n0, r0 = _algebraic_circle(points)
    e1, e2 = _plane_basis(n0)
    sol = least_squares(_circle_residuals, np.concatenate([c0, [0.0, 0.0, r0]]),
                        args=(points, n0, e1, e2), method="lm", xtol=1e-13, ftol=1e-13,
                        gtol=1e-13)
    n = n0 + sol.x[3] * e1 + sol.x[4] * e2
    return sol.x[:3], n / np.linalg.norm(n), float(sol.x[5])


def _distances(p: np.ndarray, centre: np.ndarray, normal: np.ndarray, radius: float
               ) -> np.ndarray:
    """(N, 2) plane and radial residual of each point from a circle."""
    x = np.concatenate([centre, [0.0, 0.0, radius]])
    return _circle_residuals(x, p, normal, *_plane_basis(normal)).reshape(2, -1).T


def _leave_one_out_inliers(p: np.ndarray, factor: float, min_scale: float) -> np.ndarray:
    inliers = np.ones(len(p), dtype=bool)
    while inliers.sum() >= 6:
        idx = np.flatnonzero(inliers)
        ratio = np.empty(len(idx))
        for k, i in enumerate(idx):
            rest = idx[idx != i]
            c, n, r = _algebraic_circle(p[rest])          # closed form: cheap screening
            own = _distances(p[rest], c, n, r)
            sigma = max(np.sqrt(np.sum(own**2) / (2 * len(rest) - 6)), min_scale)
            ratio[k] = np.hypot(*_distances(p[i:i + 1], c, n, r)[0]) / sigma
        worst = int(np.argmax(ratio))
        if ratio[worst] <= factor:
            break
        inliers[idx[worst]] = False
    return inliers


def fit_rotation_axis(p_board_cam_mm: np.ndarray, q_rad: np.ndarray,
                      outlier_factor: float = 25.0, min_scale_mm: float = 0.005,
                      inliers: np.ndarray | None = None) -> AxisFit:
    """Fit the axis of a single-joint rotation from the camera centres it produced.

    Args:
        p_board_cam_mm: (N, 3) camera centres in the board frame, N >= 4.
        q_rad: (N,) commanded angle of the turning joint (rad), distinct values.
        outlier_factor: leave-one-out test: a pose whose distance from the circle fitted
            WITHOUT it exceeds this many noise sigmas of that fit (at least ``min_scale_mm``)
            is dropped; repeated for the worst pose while 6 or more remain. (Leave-one-out
            rather than a median rule: with 7 poses one gross outlier drags an ordinary fit
            so far that every residual looks alike.) The leave-one-out distance of a pose at
            the end of the arc is an extrapolation: without outliers the worst of 7 reaches
            13-17 sigmas once in a thousand sweeps, hence 25: this catches gross errors (a
            window decoded one square off is 20 mm, ~1000 sigmas), not subtle ones.
        inliers: (N,) bool to use as given, skipping the outlier test.

    Returns:
        :class:`AxisFit` with the direction oriented by the right-hand rule.
    """
    p = np.asarray(p_board_cam_mm, dtype=float)
    q = np.asarray(q_rad, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != (p.shape[0],):
        raise InputDataError(f"axis fit: expected (N, 3) centres and (N,) angles, got "
                             f"{p.shape} and {q.shape}")
    if p.shape[0] < MIN_SWEEP_POSES:
        raise InputDataError(f"axis fit: need at least {MIN_SWEEP_POSES} poses, got {p.shape[0]}")
    if np.ptp(q) < np.deg2rad(5.0):
        raise InputDataError("axis fit: the joint turned less than 5 deg; the circle is "
                             "undetermined")
    if inliers is None:
        inliers = _leave_one_out_inliers(p, outlier_factor, min_scale_mm)
    inliers = np.asarray(inliers, dtype=bool)
    centre, normal, radius = _fit_circle_3d(p[inliers])
    res = _distances(p, centre, normal, radius)
    # Orientation: the angle about +direction must grow with the commanded angle.
    e1, e2 = _plane_basis(normal)
    rel = p - centre
    phi = np.unwrap(np.arctan2(rel @ e2, rel @ e1)[np.argsort(q)])[np.argsort(np.argsort(q))]
    slope = np.polyfit(q[inliers], phi[inliers], 1)[0]
    if slope < 0:
        normal, phi = -normal, -phi
    dev = phi - q
    dev = dev - np.mean(dev[inliers])
    return AxisFit(point_mm=centre, direction=normal, radius_mm=radius,
                   plane_rms_mm=float(np.sqrt(np.mean(res[inliers, 0] ** 2))),
                   circle_rms_mm=float(np.sqrt(np.mean(res[inliers, 1] ** 2))),
                   angle_rms_deg=float(np.rad2deg(np.sqrt(np.mean(dev[inliers] ** 2)))),
                   inliers=inliers, residuals_mm=res)


def common_normal(point_a: np.ndarray, dir_a: np.ndarray, point_b: np.ndarray,
                  dir_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feet of the common normal of two lines: (foot on line a (3,), foot on line b (3,)).

    Raises InputDataError for (nearly) parallel lines, whose common normal is not unique.
    """
    w = point_a - point_b
    b = dir_a @ dir_b
    denom = 1.0 - b * b
    if denom < 1e-6:
        raise InputDataError("hand-eye: the two joint axes are parallel; no unique common normal")
    d, e = dir_a @ w, dir_b @ w
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    return point_a + s * dir_a, point_b + t * dir_b


# --- the single-axis hand-eye ------------------------------------------------------------


def _sweep_joint(q: np.ndarray, joint: int, what: str, tol_deg: float) -> np.ndarray:
    """The turning joint's angles of a sweep, checking that no other joint moved."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 6:
        raise InputDataError(f"hand-eye: {what} joint readings must be (N, 6), got {q.shape}")
    others = np.delete(q, joint, axis=1)
    moved = np.rad2deg(np.max(np.ptp(others, axis=0)))
    if moved > tol_deg:
        raise InputDataError(f"hand-eye: in the {what} sweep a joint other than joint "
                             f"{joint + 1} moved by {moved:.3g} deg (tolerance {tol_deg:g})")
    return q[:, joint]


def _solve(robot: RobotModel, q6: np.ndarray, p6: np.ndarray, R6: np.ndarray,
           q5: np.ndarray, p5: np.ndarray, masks=(None, None), axis6=None, axis5=None):
    """Core computation; separate so the covariance can differentiate through it (with the
    inlier masks held fixed, and an axis fit passed in when its input did not change)."""
    axis6 = fit_rotation_axis(p6, q6, inliers=masks[0]) if axis6 is None else axis6
    axis5 = fit_rotation_axis(p5, q5, inliers=masks[1]) if axis5 is None else axis5
    z5, z4 = axis6.direction, axis5.direction
    wrist, _ = common_normal(axis6.point_mm, z5, axis5.point_mm, z4)
    theta6, d6, a6 = robot.params[5, 0], robot.params[5, 1], robot.params[5, 2]
    alpha5 = robot.params[4, 3]
    # sin(alpha5) x5 = z4 x z5 (DH); x6 = x5 turned by q6 + theta6 about z5; z6 = z5 (alpha6 = 0
    # is not assumed: RotX(alpha6) is applied).
    x5 = np.cross(z4, z5) * np.sign(np.sin(alpha5))
    x5 /= np.linalg.norm(x5)
    R_board_5 = np.column_stack([x5, np.cross(z5, x5), z5])
    R_5_6 = rotation_about((0.0, 0.0, 1.0), q6 + theta6) @ rotation_about((1.0, 0.0, 0.0), robot.params[5, 3])
    R_board_flange = R_board_5 @ R_5_6                      # (N6, 3, 3)
    p_end = wrist + d6 * z5 + a6 * R_board_flange[:, :, 0]  # (N6, 3); a6 = 0: all equal
    use = axis6.inliers                                     # an outlier pose is no estimate
    p_cam_end_each = np.einsum("nji,nj->ni", R6[use], p_end[use] - p6[use])
    R_flange_cam = Rotation.from_matrix(
        np.transpose(R_board_flange[use], (0, 2, 1)) @ R6[use]).mean()
    return axis6, axis5, wrist, p_end, p_cam_end_each, R_flange_cam


def single_axis_hand_eye(robot: RobotModel, q_j6: np.ndarray, T_board_cam_j6: np.ndarray,
                         q_j5: np.ndarray, T_board_cam_j5: np.ndarray,
                         uncertainty: bool = True,
                         other_joint_tol_deg: float = 0.01) -> HandEyeResult:
    """End point in the camera frame from a joint-6 sweep and a joint-5 sweep.

    Args:
        robot: the NOMINAL model; only d6, a6, theta6, alpha6 and the sign of alpha5 are used.
        q_j6: (N6, 6) joint readings (rad) of the joint-6 sweep: only joint 6 differs.
        T_board_cam_j6: (N6, 4, 4) measured camera poses at those readings.
        q_j5: (N5, 6) joint readings of the joint-5 sweep: only joint 5 differs.
        T_board_cam_j5: (N5, 4, 4) measured camera poses.
        uncertainty: compute the linearised covariance (3 N6 + 3 N5 extra circle fits).
        other_joint_tol_deg: how much the joints that should stand still may differ within a
            sweep (joint readings jitter on a real controller).

    Returns:
        :class:`HandEyeResult`.

    Raises:
        InputDataError: wrong shapes, too few poses, another joint moved, parallel axes.
    """
    T6 = np.asarray(T_board_cam_j6, dtype=float)
    T5 = np.asarray(T_board_cam_j5, dtype=float)
    q6 = _sweep_joint(q_j6, 5, "joint-6", other_joint_tol_deg)
    q5 = _sweep_joint(q_j5, 4, "joint-5", other_joint_tol_deg)
    if T6.shape != (len(q6), 4, 4) or T5.shape != (len(q5), 4, 4):
        raise InputDataError(f"hand-eye: poses must be (N, 4, 4) matching the joint readings, "
                             f"got {T6.shape} for {len(q6)} and {T5.shape} for {len(q5)}")
    p6, R6, p5 = T6[:, :3, 3], T6[:, :3, :3], T5[:, :3, 3]
    axis6, axis5, wrist, p_end, each, R_fc = _solve(robot, q6, p6, R6, q5, p5)
    p_cam_end = each.mean(axis=0)
    foot5 = common_normal(axis6.point_mm, axis6.direction, axis5.point_mm, axis5.direction)[1]
    use = axis6.inliers
    R_board_flange = R6[use] @ R_fc.as_matrix().T
    T_flange_cam = np.eye(4)
    T_flange_cam[:3, :3] = R_fc.as_matrix()
    T_flange_cam[:3, 3] = np.einsum("nji,nj->ni", R_board_flange,
                                    p6[use] - p_end[use]).mean(axis=0)

    # Noise levels from the data: positions from the circle fits (2 of 3 directions are seen,
    # 6 parameters per fit), orientations from how much the joint-6 axis wanders in the
    # camera frame (it is fixed there: 2 visible components per pose, 2 fitted).
    ss, dof = 0.0, 0
    for fit in (axis6, axis5):
        ss += float(np.sum(fit.residuals_mm[fit.inliers] ** 2))
        dof += 2 * int(fit.inliers.sum()) - 6
    sigma_pos = np.sqrt(ss / max(dof, 1))
    a6_cam = np.einsum("nji,j->ni", R6[axis6.inliers], axis6.direction)
    a5_cam = np.einsum("nji,j->ni", T5[axis5.inliers, :3, :3], axis5.direction)
    dev6, dev5 = a6_cam - a6_cam.mean(axis=0), a5_cam - a5_cam.mean(axis=0)
    rot_dof = 2 * (len(a6_cam) - 1) + 2 * (len(a5_cam) - 1)
    sigma_rot = np.sqrt((np.sum(dev6**2) + np.sum(dev5**2)) / max(rot_dof, 1))
    cov = np.full((3, 3), np.nan)
    if uncertainty:
        cov = _covariance(robot, q6, p6, R6, q5, p5, sigma_pos, sigma_rot,
                          (axis6.inliers, axis5.inliers))
    notes = []
    if not axis6.inliers.all() or not axis5.inliers.all():
        notes.append(f"dropped {int((~axis6.inliers).sum())} joint-6 and "
                     f"{int((~axis5.inliers).sum())} joint-5 poses as outliers")
    return HandEyeResult(
        p_cam_end_mm=p_cam_end, cov_p_cam_end_mm2=cov,
        sigma_p_cam_end_mm=np.sqrt(np.diag(cov)), T_flange_cam=T_flange_cam,
        p_board_end_mm=p_end.mean(axis=0), p_board_wrist_mm=wrist, axis6=axis6, axis5=axis5,
        axis_distance_mm=float(np.linalg.norm(wrist - foot5)),
        axis_angle_deg=float(np.rad2deg(np.arccos(np.clip(
            axis6.direction @ axis5.direction, -1.0, 1.0)))),
        end_spread_mm=float(np.sqrt(np.mean(np.sum((each - p_cam_end) ** 2, axis=1)))),
        sigma_position_mm=float(sigma_pos), sigma_rotation_deg=float(np.rad2deg(sigma_rot)),
        notes=notes)


def _covariance(robot, q6, p6, R6, q5, p5, sigma_pos, sigma_rot, masks) -> np.ndarray:
    """Linearised covariance of p_cam_end: forward-difference Jacobian of the whole pipeline
    with respect to every camera position (sigma_pos each) and every joint-6-sweep camera
    orientation (small rotation vectors, sigma_rot each), independent noise assumed."""

    fit6 = fit_rotation_axis(p6, q6, inliers=masks[0])
    fit5 = fit_rotation_axis(p5, q5, inliers=masks[1])

    def p_cam_end(p6_, R6_, p5_, axis6=None, axis5=None):
        return _solve(robot, q6, p6_, R6_, q5, p5_, masks, axis6, axis5)[4].mean(axis=0)

    base = p_cam_end(p6, R6, p5, fit6, fit5)
    h_pos, h_rot = 1e-4, 1e-6
    cols, sig = [], []
    for i in range(len(p6)):                  # joint-6 centres: only the joint-6 fit changes
        for k in range(3):
            pert = p6.copy()
            pert[i, k] += h_pos
            cols.append((p_cam_end(pert, R6, p5, axis5=fit5) - base) / h_pos)
            sig.append(sigma_pos)
    for i in range(len(p5)):
        for k in range(3):
            pert = p5.copy()
            pert[i, k] += h_pos
            cols.append((p_cam_end(p6, R6, pert, axis6=fit6) - base) / h_pos)
            sig.append(sigma_pos)
    for i in range(R6.shape[0]):              # orientations enter no fit
        for k in range(3):
            pert = R6.copy()
            pert[i] = R6[i] @ so3_exp(h_rot * np.eye(3)[k])
            cols.append((p_cam_end(p6, pert, p5, fit6, fit5) - base) / h_rot)
            sig.append(sigma_rot)
    J = np.column_stack(cols)
    return (J * np.square(sig)) @ J.T


# --- classical hand-eye cross-check --------------------------------------------------------

_METHODS = {"tsai": "CALIB_HAND_EYE_TSAI", "park": "CALIB_HAND_EYE_PARK",
            "horaud": "CALIB_HAND_EYE_HORAUD", "andreff": "CALIB_HAND_EYE_ANDREFF",
            "daniilidis": "CALIB_HAND_EYE_DANIILIDIS"}


def classical_hand_eye(T_base_flange: np.ndarray, T_board_cam: np.ndarray,
                       method: str = "tsai") -> np.ndarray:
    """Classical AX = XB hand-eye with OpenCV: T_flange_cam (4, 4), translation in mm.

    Args:
        T_base_flange: (N, 4, 4) flange poses from the robot's (nominal) forward kinematics of
            the commanded joints: so the result carries the nominal model's errors, which is
            why it is only a cross-check.
        T_board_cam: (N, 4, 4) measured camera poses in the board frame (inverted here: OpenCV
            wants target-to-camera, i.e. T_cam_board).
        method: one of tsai, park, horaud, andreff, daniilidis.
    """
    import cv2

    if method not in _METHODS:
        raise InputDataError(f"hand-eye: unknown method {method!r}, expected one of "
                             f"{', '.join(_METHODS)}")
    Tf = np.asarray(T_base_flange, dtype=float)
    Tc = np.asarray(T_board_cam, dtype=float)
    if Tf.shape != Tc.shape or Tf.ndim != 3 or Tf.shape[1:] != (4, 4) or len(Tf) < 3:
        raise InputDataError(f"hand-eye: expected two matching (N>=3, 4, 4) stacks, got "
                             f"{Tf.shape} and {Tc.shape}")
    T_cam_board = np.linalg.inv(Tc)
    R, t = cv2.calibrateHandEye(list(Tf[:, :3, :3]), list(Tf[:, :3, 3:4]),
                                list(T_cam_board[:, :3, :3]), list(T_cam_board[:, :3, 3:4]),
                                method=getattr(cv2, _METHODS[method]))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.ravel(t)
    return T


def end_point_in_camera(T_flange_cam: np.ndarray) -> np.ndarray:
    """(3,) flange origin (the end point) in the camera frame, mm: inv(T_flange_cam) @ 0."""
    T = np.asarray(T_flange_cam, dtype=float)
    return -T[:3, :3].T @ T[:3, 3]


def cross_check(T_base_flange: np.ndarray, T_board_cam: np.ndarray, p_cam_end_mm: np.ndarray,
                methods: tuple[str, ...] = ("tsai", "park")) -> dict[str, dict]:
    """Classical hand-eye on the same recorded poses, compared with the single-axis result.

    Args:
        T_base_flange: (N, 4, 4) nominal FK of the commanded joints of all recorded poses.
        T_board_cam: (N, 4, 4) the measured camera poses.
        p_cam_end_mm: (3,) the single-axis end point in the camera frame.

    Returns:
        {method: {"p_cam_end_mm": [3], "difference_mm": [3], "distance_mm": float}}.
    """
    out = {}
    for method in methods:
        p = end_point_in_camera(classical_hand_eye(T_base_flange, T_board_cam, method))
        diff = p - np.asarray(p_cam_end_mm, dtype=float)
        out[method] = {"p_cam_end_mm": p.tolist(), "difference_mm": diff.tolist(),
                       "distance_mm": float(np.linalg.norm(diff))}
    return out


def end_points_in_board(T_board_cam: np.ndarray, p_cam_end_mm: np.ndarray) -> np.ndarray:
    """(N, 3) end points in the board frame from (N, 4, 4) camera poses, mm."""
    T = np.asarray(T_board_cam, dtype=float).reshape(-1, 4, 4)
    return np.einsum("nij,j->ni", T[:, :3, :3], np.asarray(p_cam_end_mm, float)) + T[:, :3, 3]
