"""Measurement plans: where the arm goes in each step of the routine, checked before it moves.

Every plan is built the same way: wanted camera poses in the board frame -> flange targets in
the base frame (through the current estimates of T_base_board and T_flange_cam) -> IK with the
NOMINAL model -> joint-limit check -> predicted view (the nominal FK of the solution, projected
through the camera model) -> the board window must be in the image with a margin. Poses that
fail are dropped with the reason; nothing here moves anything.

Plans (all return a :class:`Plan`):

- :func:`sphere_plan` (step 4): the centre pose at ``distance_mm`` facing the board (optical
  axis along board +z) and ``points`` camera centres spread evenly (Fibonacci) on a sphere of
  ``radius_mm`` around it, orientation ``fixed`` (the paper) or ``varied``; ordered for short
  travel.
- :func:`verification_plan` (step 6): fresh points inside the same sphere, not on the lattice.
- :func:`hand_eye_plan` (step 2): joint-6 and joint-5 sweeps around a start configuration.
- :func:`board_moves_plan` (step 3): straight Cartesian moves along base X and base Y.
- :func:`intrinsics_plan` (step 0): 20 tilted, rolled, near and far views for camera calibration.

Frames: ``T_board_cam`` maps camera points to the board frame; the camera looks along its +z;
the board's z points away from the camera (into the board), as OpenCV's board convention.
Lengths mm, angles rad inside (``*_deg`` arguments are degrees). The camera is any object with
``image_size`` (w, h) px, ``camera_matrix`` (3, 3) and ``dist_coeffs`` (OpenCV order), e.g.
:class:`armcal.calibration.vision.camera_model.CameraModel`.

Synopsis::

    aim = board_point_under(T_board_cam_start)          # board point under the start view
    centre, plan = sphere_plan(robot, T_base_board, T_flange_cam, camera, aim, q_start,
                               window_size_mm=(200, 100), board_extent_mm=(0, 1140, 0, 740))
    plan.q          # (M, 6) rad, in travel order; plan.T_board_cam (M, 4, 4) predicted
    plan.dropped    # [(index into the wanted poses, reason), ...]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from armcal.cell_config.errors import InputDataError, KinematicsError

from .ik import solve_ik
from .kinematics import fk_matrix
from .poses import camera_facing, look_at, rotation_about, so3_log, transform
from .robot_model import RobotModel
from .synthetic import sphere_points

DEFAULT_MARGIN_PX = 40.0
DEFAULT_LIMIT_MARGIN_DEG = 2.0


@dataclass
class Plan:
    """A checked set of joint configurations.

    Attributes:
        q: (M, 6) joint readings in radians, in the order to visit them.
        T_board_cam: (M, 4, 4) predicted camera poses (nominal FK of ``q``), mm.
        index: (M,) index of each kept pose into the wanted poses the plan started from.
        dropped: list of (index, reason) for wanted poses left out.
        labels: (M,) short description of each pose (for progress lines and recordings).
    """

    q: np.ndarray
    T_board_cam: np.ndarray
    index: np.ndarray
    dropped: list[tuple[int, str]] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.q)

    def require(self, minimum: int, what: str) -> Plan:
        """Raise KinematicsError naming the reasons if fewer than ``minimum`` poses are left."""
        if len(self) < minimum:
            reasons = "; ".join(f"#{i}: {r}" for i, r in self.dropped[:5])
            raise KinematicsError(f"{what}: only {len(self)} of {len(self) + len(self.dropped)} "
                                  f"planned poses are usable (need {minimum}); {reasons}")
        return self


# --- geometry helpers ---------------------------------------------------------------------


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere: the Fibonacci lattice of
    :func:`armcal.calibration.synthetic.sphere_points` (the same points identification's
    synthetic studies use)."""
    if n < 1:
        raise InputDataError(f"sphere: expected at least 1 point, got {n}")
    return sphere_points(np.zeros(3), 1.0, n)


def window_corners(centre_board_mm: np.ndarray, size_mm: tuple[float, float]) -> np.ndarray:
    """(4, 3) corners of an axis-aligned board window of ``size_mm`` (w, h) centred at a point."""
    c = np.asarray(centre_board_mm, dtype=float)
    hw, hh = 0.5 * size_mm[0], 0.5 * size_mm[1]
    return np.array([[c[0] - hw, c[1] - hh, 0.0], [c[0] + hw, c[1] - hh, 0.0],
                     [c[0] + hw, c[1] + hh, 0.0], [c[0] - hw, c[1] + hh, 0.0]])


def board_point_under(T_board_cam: np.ndarray) -> np.ndarray:
    """(3,) where the camera's optical axis meets the board plane z = 0 (mm, board frame)."""
    T = np.asarray(T_board_cam, dtype=float)
    z = T[:3, 2]
    if abs(z[2]) < 1e-9:
        raise InputDataError("the optical axis is parallel to the board")
    s = -T[2, 3] / z[2]
    return T[:3, 3] + s * z


def project_points(camera, T_board_cam: np.ndarray, points_board_mm: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (K, 2) of board points seen from one camera pose and their depths (K,) mm."""
    import cv2

    T_cam_board = np.linalg.inv(np.asarray(T_board_cam, dtype=float))
    pts = np.asarray(points_board_mm, dtype=float).reshape(-1, 3)
    depth = pts @ T_cam_board[:3, :3].T[:, 2] + T_cam_board[2, 3]
    rvec = so3_log(T_cam_board[:3, :3])
    px, _ = cv2.projectPoints(pts, rvec, T_cam_board[:3, 3], np.asarray(camera.camera_matrix),
                              np.asarray(camera.dist_coeffs))
    return px.reshape(-1, 2), depth


def window_in_view(camera, T_board_cam: np.ndarray, window_board_mm: np.ndarray,
                   margin_px: float = DEFAULT_MARGIN_PX, what: str = "board window") -> tuple[bool, str]:
    """Whether every window corner projects inside the image with ``margin_px`` to spare.

    Returns (ok, reason); the reason says which check failed, naming the points ``what``.
    """
    px, depth = project_points(camera, T_board_cam, window_board_mm)
    if np.any(depth <= 1.0):
        return False, f"{what} behind the camera"
    w, h = camera.image_size
    lo, hi = px.min(axis=0), px.max(axis=0)
    if lo[0] < margin_px or lo[1] < margin_px or hi[0] > w - margin_px or hi[1] > h - margin_px:
        return False, (f"{what} leaves the image (corners span x {lo[0]:.0f}..{hi[0]:.0f}, "
                       f"y {lo[1]:.0f}..{hi[1]:.0f} px of {w}x{h}, margin {margin_px:.0f})")
    return True, ""


def estimate_T_base_board(robot: RobotModel, q: np.ndarray, T_board_cam: np.ndarray,
                          T_flange_cam: np.ndarray, R_base_board: np.ndarray | None = None
                          ) -> np.ndarray:
    """(4, 4) T_base_board for PLANNING from measured views at known joint readings.

    ``T_base_flange(q) @ T_flange_cam @ inv(T_board_cam)`` with the nominal model, averaged
    over the (N, 6) readings and (N, 4, 4) measured poses (rotation mean, translation mean).
    Pass ``R_base_board`` (e.g. the board-frame step's) to keep that rotation and re-derive the
    translation with it. Good to the nominal model's error (millimetres): enough to plan.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    Tc = np.asarray(T_board_cam, dtype=float).reshape(-1, 4, 4)
    T_base_cam = fk_matrix(robot.params, q) @ np.asarray(T_flange_cam, dtype=float)
    R = (Rotation.from_matrix((T_base_cam @ np.linalg.inv(Tc))[:, :3, :3]).mean().as_matrix()
         if R_base_board is None else np.asarray(R_base_board, dtype=float))
    # Camera centre in base = T_base_board @ camera centre in board: solve the translation.
    t = np.mean(T_base_cam[:, :3, 3] - Tc[:, :3, 3] @ R.T, axis=0)
    return transform(R, t)


# --- the common planner -------------------------------------------------------------------


def plan_camera_poses(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray,
                      camera, T_board_cam_wanted: np.ndarray, q_seed: np.ndarray, *,
                      window_size_mm: tuple[float, float] | None = (200.0, 100.0),
                      window_board_mm: np.ndarray | None = None,
                      window_board_what: str = "central board window",
                      board_extent_mm: tuple[float, float, float, float] | None = None,
                      margin_px: float = DEFAULT_MARGIN_PX,
                      limit_margin_deg: float = DEFAULT_LIMIT_MARGIN_DEG,
                      max_joint_jump_deg: float = 120.0, chain_seeds: bool = False,
                      labels: list[str] | None = None) -> Plan:
    """Solve and check wanted camera poses (the core of every plan; order kept).

    Args:
        robot: NOMINAL model (IK and predicted views use it).
        T_base_board, T_flange_cam: (4, 4) current estimates (mm).
        camera: camera model (see module doc).
        T_board_cam_wanted: (N, 4, 4) wanted camera poses.
        q_seed: (6,) rad, IK seed (the start or centre configuration).
        window_size_mm: size of the window (centred where each pose's optical axis meets the
            board) that must be in view; None to skip.
        window_board_mm: (K, 3) fixed board points that must all be in view in every pose
            (e.g. the central window, or a whole-view-only board's outline), or None.
        window_board_what: what those points are, for the reason a pose is dropped.
        board_extent_mm: (xmin, xmax, ymin, ymax) of the board's corner area: the window under
            the optical axis must lie on the board. None skips this check.
        margin_px: image margin for the visibility checks.
        limit_margin_deg: joint solutions closer than this to a limit are dropped.
        max_joint_jump_deg: solutions farther than this from their seed on any joint are
            dropped (IK landed on another branch: a wrist flip is not a short move).
        chain_seeds: seed each pose from the previous solution (for continuous paths).
    """
    Tw = np.asarray(T_board_cam_wanted, dtype=float).reshape(-1, 4, 4)
    T_base_board = np.asarray(T_base_board, dtype=float)
    T_cam_flange = np.linalg.inv(np.asarray(T_flange_cam, dtype=float))
    q, seeds, reasons = _solve_wanted(robot, T_base_board @ Tw @ T_cam_flange,
                                      np.asarray(q_seed, dtype=float), chain_seeds)

    def predicted_views(q_ok: np.ndarray) -> np.ndarray:
        return np.linalg.inv(T_base_board) @ fk_matrix(robot.params, q_ok) @ \
            np.asarray(T_flange_cam, dtype=float)

    return checked_plan(robot, camera, q, seeds, reasons, predicted_views,
                        window_size_mm=window_size_mm, window_board_mm=window_board_mm,
                        window_board_what=window_board_what, board_extent_mm=board_extent_mm,
                        margin_px=margin_px, limit_margin_deg=limit_margin_deg,
                        max_joint_jump_deg=max_joint_jump_deg, labels=labels)


def checked_plan(robot: RobotModel, camera, q: np.ndarray, seeds: np.ndarray, reasons: dict[int, str],
                 predicted_views: Callable[[np.ndarray], np.ndarray], *,
                 window_size_mm: tuple[float, float] | None, window_board_mm: np.ndarray | None,
                 window_board_what: str, board_extent_mm: tuple[float, float, float, float] | None,
                 margin_px: float, limit_margin_deg: float, max_joint_jump_deg: float,
                 labels: list[str] | None) -> Plan:
    """The Plan of solved wanted views, order kept: every plan's checks, whichever body carries
    the camera (:func:`plan_camera_poses`, and a fixed camera's
    :func:`armcal.calibration.fixed_camera_design.plan_board_views`).

    q, seeds, reasons: :func:`_solve_wanted`'s (N, 6) rad solutions, their seeds and {pose:
    why IK failed}; ``reasons`` gains why each further pose is dropped (a joint near a limit,
    an IK branch jump, the view's checks: the arguments of :func:`plan_camera_poses`).
    predicted_views: (M, 6) rad solutions -> (M, 4, 4) T_board_cam on the nominal arm, the
    views that are checked and planned."""
    N = len(q)
    T_pred = np.full((N, 4, 4), np.nan)
    ok = np.array([i not in reasons for i in range(N)], dtype=bool)
    if ok.any():
        T_pred[ok] = predicted_views(q[ok])
    for i in map(int, np.flatnonzero(ok)):
        reason = (_joint_reason(robot, q[i], seeds[i], limit_margin_deg, max_joint_jump_deg)
                  or _view_reason(camera, T_pred[i], window_size_mm, window_board_mm,
                                  window_board_what, board_extent_mm, margin_px))
        if reason:
            reasons[i] = reason
    keep = np.array([i not in reasons for i in range(N)], dtype=bool)
    names = labels if labels is not None else [f"pose {i}" for i in range(N)]
    return Plan(q=q[keep], T_board_cam=T_pred[keep], index=np.flatnonzero(keep),
                dropped=sorted(reasons.items()), labels=[names[i] for i in np.flatnonzero(keep)])


def _solve_wanted(robot: RobotModel, T_base_flange_wanted: np.ndarray, seed: np.ndarray,
                  chain_seeds: bool) -> tuple[np.ndarray, np.ndarray, dict[int, str]]:
    """IK of the wanted flange poses (N, 4, 4) mm without the joint limits (so it converges fast
    and says which joint would have to go where; the limits are checked afterwards with a
    margin), seeded near the wanted branch: all from ``seed`` (6,) rad, or each from the
    previous solution with ``chain_seeds``.

    Returns (q (N, 6) rad, nan where IK failed; each pose's seed (N, 6); {pose: why it failed})."""
    N = len(T_base_flange_wanted)
    q = np.full((N, robot.n_joints), np.nan)
    reasons: dict[int, str] = {}
    unlimited = robot.with_params(robot.params)
    unlimited.limits = np.tile([-4 * np.pi, 4 * np.pi], (robot.n_joints, 1))
    if not chain_seeds:
        _solve_batch(unlimited, T_base_flange_wanted, seed, np.arange(N), q, reasons)
    else:
        prev = seed
        for i in range(N):
            q[i], reason = _solve_one(unlimited, T_base_flange_wanted[i], prev)
            if reason:
                reasons[i] = reason
            else:
                prev = q[i]
    seeds = np.broadcast_to(seed, q.shape).copy()
    if chain_seeds:
        ok_rows = [i for i in range(N) if i not in reasons]
        for a, b in zip(ok_rows[1:], ok_rows[:-1], strict=True):
            seeds[a] = q[b]
    return q, seeds, reasons


def _joint_reason(robot: RobotModel, q: np.ndarray, seed: np.ndarray, limit_margin_deg: float,
                  max_joint_jump_deg: float) -> str | None:
    """Why the solution ``q`` (6,) rad cannot be used (a joint within the margin of a limit, or
    an IK branch jump from its seed), or None."""
    margin = np.deg2rad(limit_margin_deg)
    bad = np.flatnonzero((q < robot.limits[:, 0] + margin) | (q > robot.limits[:, 1] - margin))
    if bad.size:
        j = bad[0]
        lim = np.rad2deg(robot.limits[j])
        return (f"joint {j + 1} would be at {np.rad2deg(q[j]):.1f} deg: outside "
                f"[{lim[0]:.0f}, {lim[1]:.0f}] deg less a {limit_margin_deg:g} deg margin")
    jump = np.max(np.abs(q - seed))
    if jump > np.deg2rad(max_joint_jump_deg):
        return f"IK branch jump of {np.rad2deg(jump):.0f} deg from the seed"
    return None


def _view_reason(camera, T_board_cam: np.ndarray, window_size_mm, window_board_mm, window_board_what: str,
                 board_extent_mm, margin_px: float) -> str | None:
    """Why the predicted view (4, 4) does not show what it must (the fixed board points, the
    window under the optical axis, on the board), or None."""
    if window_board_mm is not None:
        vis, why = window_in_view(camera, T_board_cam, window_board_mm, margin_px, window_board_what)
        if not vis:
            return why
    if window_size_mm is None:
        return None
    try:
        under = board_point_under(T_board_cam)
    except InputDataError:
        return "optical axis parallel to the board"
    if board_extent_mm is not None:
        x0, x1, y0, y1 = board_extent_mm
        hw, hh = 0.5 * window_size_mm[0], 0.5 * window_size_mm[1]
        if not (x0 + hw <= under[0] <= x1 - hw and y0 + hh <= under[1] <= y1 - hh):
            return (f"image centre falls at board ({under[0]:.0f}, {under[1]:.0f}) "
                    f"mm, too near the board edge for a full window")
    vis, why = window_in_view(camera, T_board_cam, window_corners(under, window_size_mm), margin_px)
    return None if vis else why


def _solve_batch(robot: RobotModel, T_base_flange: np.ndarray, seed: np.ndarray, idx: np.ndarray,
                 q_out: np.ndarray, reasons: dict[int, str]) -> None:
    """IK of the flange poses ``T_base_flange[idx]`` ((N, 4, 4), mm) at once; if some fail,
    bisect to find which (a failing batch costs the full iteration budget, so few failures
    among many cost ~k log N solves)."""
    try:
        q_out[idx] = solve_ik(robot, T_base_flange[idx], q0=seed, restarts=0)
        return
    except KinematicsError as exc:
        if len(idx) == 1:
            reasons[int(idx[0])] = _unreachable(exc)
            return
    half = len(idx) // 2
    _solve_batch(robot, T_base_flange, seed, idx[:half], q_out, reasons)
    _solve_batch(robot, T_base_flange, seed, idx[half:], q_out, reasons)


def _solve_one(robot: RobotModel, T_base_flange: np.ndarray, seed: np.ndarray
               ) -> tuple[np.ndarray, str]:
    try:
        return solve_ik(robot, T_base_flange, q0=seed, restarts=0), ""
    except KinematicsError as exc:
        return np.full(robot.n_joints, np.nan), _unreachable(exc)


def _unreachable(exc: Exception) -> str:
    text = str(exc)
    tail = text[text.index("remaining error"):] if "remaining error" in text else text
    return f"out of reach of the nominal arm from the seed ({tail})"


def _take(plan: Plan, order: np.ndarray) -> Plan:
    return Plan(q=plan.q[order], T_board_cam=plan.T_board_cam[order], index=plan.index[order],
                dropped=plan.dropped, labels=[plan.labels[i] for i in order])


# --- travel order --------------------------------------------------------------------------


def travel_cost(q_a: np.ndarray, q_b: np.ndarray, max_speed: np.ndarray | None = None
                ) -> np.ndarray:
    """Move time proxy between configurations: max over joints of |dq| / speed (rad, or s).

    Broadcasts over leading axes; without finite speeds, the largest joint change in rad.
    """
    d = np.abs(np.asarray(q_a) - np.asarray(q_b))
    if max_speed is not None and np.all(np.isfinite(max_speed)):
        d = d / np.asarray(max_speed)
    return d.max(axis=-1)


def path_length(q: np.ndarray, q_start: np.ndarray | None = None,
                max_speed: np.ndarray | None = None) -> float:
    """Sum of :func:`travel_cost` along a path (from ``q_start`` if given)."""
    q = np.asarray(q, dtype=float)
    if q_start is not None:
        q = np.vstack([q_start, q])
    return float(np.sum(travel_cost(q[1:], q[:-1], max_speed)))


def order_for_travel(q: np.ndarray, q_start: np.ndarray, max_speed: np.ndarray | None = None,
                     max_passes: int = 50) -> np.ndarray:
    """A visiting order (M,) that starts near ``q_start`` and keeps travel short.

    Greedy nearest neighbour in the :func:`travel_cost` metric, then 2-opt on the open path
    (first node's link to ``q_start`` included) until no reversal helps or ``max_passes``.
    """
    q = np.asarray(q, dtype=float)
    M = len(q)
    if M <= 2:
        return np.argsort(travel_cost(q, q_start, max_speed), kind="stable")
    nodes = np.vstack([q_start, q])                   # node 0 is the fixed start
    D = travel_cost(nodes[:, None, :], nodes[None, :, :], max_speed)
    greedy = [0]
    free = np.ones(M + 1, dtype=bool)
    free[0] = False
    for _ in range(M):
        cand = np.where(free, D[greedy[-1]], np.inf)
        nxt = int(np.argmin(cand))
        greedy.append(nxt)
        free[nxt] = False
    path = np.array(greedy)
    for _ in range(max_passes):
        improved = False
        for i in range(0, M - 1):
            a, b = path[i], path[i + 1]
            c = path[i + 2:]                          # candidate ends of the reversed segment
            d = np.append(path[i + 3:], -1)           # node after each candidate (-1: none)
            old = D[a, b] + np.where(d >= 0, D[c, np.maximum(d, 0)], 0.0)
            new = D[a, c] + np.where(d >= 0, D[b, np.maximum(d, 0)], 0.0)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-12:
                j = i + 2 + k
                path[i + 1:j + 1] = path[i + 1:j + 1][::-1].copy()
                improved = True
        if not improved:
            break
    return path[1:] - 1


# --- the plans ----------------------------------------------------------------------------


def centre_pose(aim_board_mm: np.ndarray, distance_mm: float = 300.0,
                x_hint_board: ArrayLike = (1.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) T_board_cam of the centre pose: ``distance_mm`` in front of the aim point, optical
    axis along board +z (looking at the board), camera x near ``x_hint_board``."""
    aim = np.asarray(aim_board_mm, dtype=float)
    p = aim - np.array([0.0, 0.0, distance_mm])
    return look_at(p, aim, up=np.cross(np.asarray(x_hint_board, dtype=float), aim - p))


def sphere_camera_poses(T_board_cam_centre: np.ndarray, points: int = 94,
                        radius_mm: float = 75.0, orientation: str = "fixed",
                        aim_board_mm: np.ndarray | None = None, max_tilt_deg: float = 20.0,
                        max_roll_deg: float = 30.0, aim_jitter_mm: float = 20.0,
                        seed: int = 0, directions: np.ndarray | None = None) -> np.ndarray:
    """(points, 4, 4) wanted T_board_cam on a sphere around the centre camera position.

    Camera centres = centre + radius * Fibonacci directions (or ``directions`` (n, 3)).
    ``fixed``: every pose keeps the centre's orientation (the paper). ``varied``: the optical
    axis aims at the aim point plus a seeded jitter (within ``aim_jitter_mm``), its tilt from
    the board normal capped at ``max_tilt_deg``, and a seeded roll about it up to
    ``max_roll_deg``: more orientation diversity for identification, same window in view.
    """
    Tc = np.asarray(T_board_cam_centre, dtype=float)
    u = fibonacci_sphere(points) if directions is None else np.asarray(directions, float)
    p = Tc[:3, 3] + radius_mm * u
    if orientation == "fixed":
        R = np.broadcast_to(Tc[:3, :3], (len(p), 3, 3))
    elif orientation == "varied":
        aim = board_point_under(Tc) if aim_board_mm is None else np.asarray(aim_board_mm, float)
        rng = np.random.default_rng(seed)
        jitter = rng.uniform(-aim_jitter_mm, aim_jitter_mm, (len(p), 2))
        targets = aim + np.column_stack([jitter, np.zeros(len(p))])
        R = look_at(p, targets, up=np.cross(Tc[:3, 0], targets - p))[:, :3, :3]
        R = _cap_tilt(R, Tc[:3, 2], np.deg2rad(max_tilt_deg))
        roll = rng.uniform(-1, 1, len(p)) * np.deg2rad(max_roll_deg)
        R = R @ rotation_about((0.0, 0.0, 1.0), roll)
    else:
        raise InputDataError(f"sphere: orientation must be 'fixed' or 'varied', got "
                             f"{orientation!r}")
    return transform(R, p)


def _cap_tilt(R: np.ndarray, z_ref: np.ndarray, max_tilt: float) -> np.ndarray:
    """Rotate each optical axis back toward ``z_ref`` so its tilt is at most ``max_tilt``."""
    out = R.copy()
    for i in range(len(R)):
        z = R[i, :, 2]
        tilt = np.arccos(np.clip(z @ z_ref, -1, 1))
        if tilt > max_tilt:
            axis = np.cross(z, z_ref)
            axis /= np.linalg.norm(axis)
            out[i] = rotation_about(axis, tilt - max_tilt) @ R[i]
    return out


def sphere_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray, camera,
                aim_board_mm: np.ndarray, q_start: np.ndarray, *, distance_mm: float = 300.0,
                radius_mm: float = 75.0, points: int = 94, orientation: str = "fixed",
                x_hint_board: ArrayLike = (1.0, 0.0, 0.0), seed: int = 0,
                max_tilt_deg: float = 20.0, max_roll_deg: float = 30.0, order: bool = True,
                **check) -> tuple[Plan, Plan]:
    """Step 4: the centre pose and the sphere of measurement poses.

    Args:
        aim_board_mm: (3,) board point the centre pose faces (e.g. :func:`board_point_under`
            of the start pose).
        q_start: (6,) rad, IK seed and where the arm is when the sweep starts.
        distance_mm, radius_mm, points, orientation: the routine.sphere settings.
        order: reorder the sphere poses for short travel (from the centre configuration).
        check: passed to :func:`plan_camera_poses` (window_size_mm, board_extent_mm, ...).

    Returns:
        (centre plan with 1 pose, sphere plan). Raises KinematicsError if the centre pose
        itself is not usable.
    """
    Tc = centre_pose(aim_board_mm, distance_mm, x_hint_board)
    centre = plan_camera_poses(robot, T_base_board, T_flange_cam, camera, Tc[None], q_start,
                               labels=["centre"], **check).require(1, "sphere centre pose")
    wanted = sphere_camera_poses(Tc, points, radius_mm, orientation, aim_board_mm,
                                 max_tilt_deg, max_roll_deg, seed=seed)
    labels = [f"sphere {i + 1}/{points}" for i in range(points)]
    plan = plan_camera_poses(robot, T_base_board, T_flange_cam, camera, wanted, centre.q[0],
                             labels=labels, **check)
    if order and len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, centre.q[0], robot.max_speed))
    return centre, plan


def verification_camera_poses(T_board_cam_centre: np.ndarray, points: int, radius_mm: float,
                              orientation: str, seed: int) -> np.ndarray:
    """(points, 4, 4) wanted T_board_cam of step 6's fresh views about the centre (4, 4) mm:
    camera centres seeded uniform in volume in the ball of ``radius_mm`` (between cbrt(0.2)
    and 1 of it; never on the sphere lattice the fit used), oriented as
    :func:`sphere_camera_poses` orients the sphere's (``orientation``, seeded by ``seed``)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(points, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(0.2, 1.0, (points, 1)) ** (1 / 3)
    return sphere_camera_poses(T_board_cam_centre, points, radius_mm, orientation,
                               seed=seed + 1000, directions=u)


def verification_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray,
                      camera, T_board_cam_centre: np.ndarray, q_centre: np.ndarray, *,
                      points: int = 20, radius_mm: float = 75.0, orientation: str = "fixed",
                      seed: int = 1, order: bool = True, **check) -> Plan:
    """Step 6: fresh poses (seeded uniform in the ball of ``radius_mm``), never on the sphere
    lattice the fit used."""
    wanted = verification_camera_poses(T_board_cam_centre, points, radius_mm, orientation, seed)
    plan = plan_camera_poses(robot, T_base_board, T_flange_cam, camera, wanted, q_centre,
                             labels=[f"verify {i + 1}/{points}" for i in range(points)], **check)
    if order and len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, q_centre, robot.max_speed))
    return plan


def hand_eye_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray, camera,
                  q_start: np.ndarray, joint6_deg=(-60, -40, -20, 0, 20, 40, 60),
                  joint5_deg=(-45, -30, -15, 0, 15, 30, 45), *,
                  window_size_mm: tuple[float, float] | None = (200.0, 100.0),
                  window_board_mm: np.ndarray | None = None,
                  window_board_what: str = "central board window",
                  margin_px: float = DEFAULT_MARGIN_PX,
                  limit_margin_deg: float = DEFAULT_LIMIT_MARGIN_DEG,
                  min_poses: int = 4) -> tuple[Plan, Plan]:
    """Step 2: the joint-6 sweep and the joint-5 sweep around ``q_start``.

    Angles are offsets (deg) added to the start configuration's joint 6 (resp. 5), visited in
    the given order. No IK is involved; each pose is checked for limits, for the fixed board
    points ``window_board_mm`` (K, 3) mm in view (as :func:`plan_camera_poses`) and for a
    window in view under the optical axis. Raises KinematicsError if a sweep keeps fewer than
    ``min_poses``.
    """
    q_start = np.asarray(q_start, dtype=float)
    T_base_board = np.asarray(T_base_board, dtype=float)
    out = []
    for joint, offsets in ((5, joint6_deg), (4, joint5_deg)):
        q = np.tile(q_start, (len(offsets), 1))
        q[:, joint] += np.deg2rad(np.asarray(offsets, dtype=float))
        T_pred = np.linalg.inv(T_base_board) @ fk_matrix(robot.params, q) @ T_flange_cam
        margin = np.deg2rad(limit_margin_deg)
        reasons = {}
        for i in range(len(q)):
            if not (robot.limits[joint, 0] + margin <= q[i, joint]
                    <= robot.limits[joint, 1] - margin):
                reasons[i] = f"joint {joint + 1} at {np.rad2deg(q[i, joint]):.1f} deg near limits"
                continue
            if window_board_mm is not None:
                vis, why = window_in_view(camera, T_pred[i], window_board_mm, margin_px, window_board_what)
                if not vis:
                    reasons[i] = why
                    continue
            if window_size_mm is not None:
                try:
                    under = board_point_under(T_pred[i])
                    vis, why = window_in_view(camera, T_pred[i],
                                              window_corners(under, window_size_mm), margin_px)
                except InputDataError:
                    vis, why = False, "optical axis parallel to the board"
                if not vis:
                    reasons[i] = why
        keep = np.array([i not in reasons for i in range(len(q))], dtype=bool)
        labels = [f"joint {joint + 1} {o:+g} deg" for o in offsets]
        plan = Plan(q=q[keep], T_board_cam=T_pred[keep], index=np.flatnonzero(keep),
                    dropped=sorted(reasons.items()),
                    labels=[labels[i] for i in np.flatnonzero(keep)])
        out.append(plan.require(min_poses, f"hand-eye joint-{joint + 1} sweep"))
    return out[0], out[1]


def board_moves_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray,
                     camera, q_start: np.ndarray, travel_mm: float = 120.0, steps: int = 7,
                     **check) -> tuple[Plan, np.ndarray, Plan, np.ndarray]:
    """Step 3: straight Cartesian moves of the flange along base X and base Y through the start
    flange position, orientation fixed, ``steps`` waypoints over ``travel_mm`` centred on it.

    Returns (plan_x, s_x_mm, plan_y, s_y_mm): the commanded displacement of every kept
    waypoint along its direction (the line fit needs it).
    """
    q_start = np.asarray(q_start, dtype=float)
    T_base_board = np.asarray(T_base_board, dtype=float)
    T_start = fk_matrix(robot.params, q_start)[0]
    s = np.linspace(-travel_mm / 2, travel_mm / 2, steps)
    plans: list[Plan] = []
    displacements: list[np.ndarray] = []
    for axis in (0, 1):
        T_flange = np.repeat(T_start[None], steps, axis=0)
        T_flange[:, axis, 3] += s
        wanted = np.linalg.inv(T_base_board) @ T_flange @ T_flange_cam
        name = "XY"[axis]
        plan = plan_camera_poses(robot, T_base_board, T_flange_cam, camera, wanted, q_start,
                                 chain_seeds=True,
                                 labels=[f"base {name} #{k + 1} {v:+.2f} mm" for k, v in enumerate(s)],
                                 **check)
        plans.append(plan.require(3, f"board-frame move along base {name}"))
        displacements.append(s[plan.index])
    return plans[0], displacements[0], plans[1], displacements[1]


INTRINSICS_VIEWS = (
    # (distance mm, tilt about board x deg, tilt about board y deg, roll about optical axis deg)
    (300, 0, 0, 0), (300, 0, 0, 90), (220, 0, 0, 45), (400, 0, 0, -30),
    (300, 25, 0, 0), (300, -25, 0, 0), (300, 0, 25, 0), (300, 0, -25, 0),
    (300, 35, 0, 30), (300, -35, 0, -30), (300, 0, 35, 60), (300, 0, -35, -60),
    (180, 15, 15, 0), (180, -15, -15, 90), (180, 15, -15, 45), (180, -15, 15, -45),
    (400, 20, 20, 20), (400, -20, 20, -20), (400, 20, -20, 0), (400, -20, -20, 0),
)
"""The default step-0 views: head-on, tilted (25 and 35 deg), close-ups and far views, rolled."""


def intrinsics_camera_poses(aim_board_mm: np.ndarray, views=INTRINSICS_VIEWS,
                            x_hint_board: ArrayLike = (1.0, 0.0, 0.0)) -> np.ndarray:
    """(V, 4, 4) wanted T_board_cam for camera calibration: each view looks at the aim point
    from ``distance`` along a direction tilted from the board normal, then rolls."""
    aim = np.asarray(aim_board_mm, dtype=float)
    base = centre_pose(aim, 1.0, x_hint_board)[:3, :3]
    out = []
    for dist, tx, ty, roll in views:
        tilt = Rotation.from_euler("xy", [tx, ty], degrees=True).as_matrix()
        R = tilt @ base @ Rotation.from_euler("z", roll, degrees=True).as_matrix()
        out.append(camera_facing(R, aim, dist))
    return np.array(out)


def intrinsics_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray,
                    camera_guess, aim_board_mm: np.ndarray, q_start: np.ndarray,
                    views=INTRINSICS_VIEWS, order: bool = True, min_views: int = 10,
                    **check) -> Plan:
    """Step 0: the views for camera calibration, checked with a GUESSED camera model (see
    :func:`guess_camera`), ordered for short travel. Raises if fewer than ``min_views``."""
    wanted = intrinsics_camera_poses(aim_board_mm, views)
    labels = [f"intrinsics d={d} tilt=({tx},{ty}) roll={r}" for d, tx, ty, r in views]
    plan = plan_camera_poses(robot, T_base_board, T_flange_cam, camera_guess, wanted, q_start,
                             labels=labels, **check)
    if order and len(plan) > 1:
        plan = _take(plan, order_for_travel(plan.q, np.asarray(q_start, float), robot.max_speed))
    return plan.require(min_views, "camera-intrinsics views")


@dataclass
class GuessedCamera:
    """A pinhole without distortion, for planning before the camera is calibrated."""

    image_size: tuple[int, int]
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray


def guess_camera(image_size: tuple[int, int], horizontal_fov_deg: float) -> GuessedCamera:
    """Pinhole guess from the image size (w, h) px and the horizontal field of view (deg)."""
    w, h = int(image_size[0]), int(image_size[1])
    f = 0.5 * w / np.tan(0.5 * np.deg2rad(horizontal_fov_deg))
    K = np.array([[f, 0, 0.5 * w], [0, f, 0.5 * h], [0, 0, 1.0]])
    return GuessedCamera((w, h), K, np.zeros(5))
