"""Hand-eye on REAL images: OpenCV's peers on public datasets, scored by leave-one-view-out.

    .venv/bin/python benchmarks/real_images.py [--data DIR] [--sets a,b,...]
        [--methods m1,m2,...] [--check-conventions] [--scale-sweep F1,F2,...] [--no-cache]

The sets (benchmarks/real_image_sets.py, docs/real-datasets.md) are real cameras on real arms:
images of a chessboard, ChArUco board or dot grid, and the robot's flange pose per image. They
live outside the repository (default $ARMCAL_REAL_DATA, else .cache/real-data); a set that is not extracted is skipped.

Per set: the target is detected in every image with OpenCV (ChArUco: cv2.aruco.CharucoDetector
.detectBoard with the set's legacy flag, two marker parameters changed: _detect_charuco;
chessboard: findChessboardCornersSB; dot grid: findCirclesGrid), each view's corners labelled
in the board's own frame (chessboards and dot grids are re-indexed so that one frame holds in
every view: docs/real-datasets.md). Then
leave-one-view-out: for each held-out view every method is calibrated on the OTHER views and
predicts the held-out view's corners from its flange pose alone, through its estimated hand-eye,
fixed frame and intrinsics (never from a PnP on that view); the figure is the RMS over all
held-out corners of all folds (the squared pixel errors pooled).

Methods (the METHODS dict; each is ``method(train: FoldData) -> Predictor``):

- ``cv-<M>`` for M in TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS: cv2.calibrateCamera on the
  training views (k1 k2 p1 p2 k3), then cv2.calibrateHandEye with its per-view board poses.
  Eye-in-hand it gives flange->camera and the fixed base->target is averaged over the training
  views; eye-to-hand it is fed the inverted robot poses (OpenCV's documentation), gives
  base->camera, and the fixed flange->target is averaged. The average (robust_mean): chordal L2
  mean of the rotations, views more than max(3 x median, 0.2 deg) from it or whose translation
  is more than max(3 x median, 2 mm) from the median dropped, then the chordal mean of the
  rest and the component-wise median of their translations.
- ``cv-rwhe-SHAH``, ``cv-rwhe-LI``: cv2.calibrateRobotWorldHandEye on the same board poses,
  which estimates both transforms at once.
- ``ba``: a plain bundle adjustment (scipy least_squares, squared loss): intrinsics, distortion
  and both transforms over every training corner through the robot poses, started from the
  closed form with the lowest training RMS. (Robust losses were tried: soft-L1 at 2 px, Huber
  at 5 px and Cauchy at 2 px changed the held-out figures by -0.003 to +0.77 px against the
  squared loss, better nowhere by more than 0.01 px.)

Another method is one more entry in METHODS (armcal's solver goes there: "armcal" is left for
it). Also printed per set: views, corners per view, detected corners, calibrateCamera's own
RMS over all views with free board poses (the corner-level floor) and the held-out PnP RMS with
the training intrinsics (what a free pose of the held-out view would reach): the gap between
these and the through-robot figures is the robot's pose error plus the hand-eye error.

``--blocks K`` holds out K folds of consecutive views instead of one view at a time (a check
that a method's gain is not from a held-out view's neighbours in time).

``--check-conventions`` re-runs cv-TSAI and cv-rwhe-SHAH with every pose inverted, and with the
target's size scaled by 0.8 and 1.25, to show the loaders' conventions are the ones the data
support; ``--scale-sweep`` runs cv-TSAI at finer scale factors (how well the stated board size
fits the robot's translations).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import bench_id_conditions  # noqa: F401  (must precede numpy: one BLAS thread)
import cv2
import numpy as np
from real_image_sets import DEFAULT_DATA, RealSet, available, load
from scipy.optimize import least_squares

from armcal.cell_config.errors import ArmcalError

cv2.setNumThreads(1)

Predictor = Callable[[np.ndarray, np.ndarray], np.ndarray]   # (T_base_flange (4,4), object pts (K,3)) -> (K,2) px


@dataclass
class FoldData:
    """The training views of one fold (or all views of a set)."""
    setup: str                        # "eye-in-hand" | "eye-to-hand"
    image_size: tuple[int, int]       # width, height
    T_base_flange: np.ndarray         # (V, 4, 4), mm
    ids: list[np.ndarray]             # per view (K,) corner ids on the board
    pixels: list[np.ndarray]          # per view (K, 2) detected corners, px
    object_points: list[np.ndarray]   # per view (K, 3) the corners in the board frame, mm
    camera: dict | None               # the set's intrinsics, if it gives them
    target: dict
    cache: dict = field(default_factory=dict, repr=False)   # shared work of the OpenCV methods


# ---------------------------------------------------------------------------------------------
# geometry

def inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.ravel(t)
    return T


def from_rt(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    return rigid(cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0], tvec)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def robust_mean(Ts: list[np.ndarray]) -> np.ndarray:
    """Chordal L2 mean rotation and median translation, after dropping views far from either."""
    Rs = np.array([T[:3, :3] for T in Ts])
    ts = np.array([T[:3, 3] for T in Ts])
    R0 = project_to_so3(Rs.sum(axis=0))
    ang = np.array([rotation_angle_deg(R0.T @ R) for R in Rs])
    dist = np.linalg.norm(ts - np.median(ts, axis=0), axis=1)
    keep = (ang <= max(3 * np.median(ang), 0.2)) & (dist <= max(3 * np.median(dist), 2.0))
    if keep.sum() < max(2, len(Ts) // 2):
        keep[:] = True
    return rigid(project_to_so3(Rs[keep].sum(axis=0)), np.median(ts[keep], axis=0))


def project(K: np.ndarray, dist: np.ndarray, T_cam_obj: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """OpenCV's pinhole + (k1, k2, p1, p2, k3) model, vectorised (the same as cv2.projectPoints)."""
    P = pts @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    k1, k2, p1, p2, k3 = (list(np.ravel(dist)) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]])


@dataclass
class Model:
    """A calibrated cell: intrinsics, the hand-eye X and the fixed frame Y.

    eye-in-hand: X = T_flange_cam, Y = T_base_target; eye-to-hand: X = T_base_cam, Y = T_flange_target.
    """
    setup: str
    K: np.ndarray
    dist: np.ndarray
    X: np.ndarray
    Y: np.ndarray

    def cam_from_target(self, T_base_flange: np.ndarray) -> np.ndarray:
        if self.setup == "eye-in-hand":
            return inv(self.X) @ inv(T_base_flange) @ self.Y
        return inv(self.X) @ T_base_flange @ self.Y

    def predictor(self) -> Predictor:
        def predict(T_base_flange: np.ndarray, object_points: np.ndarray) -> np.ndarray:
            return project(self.K, self.dist, self.cam_from_target(T_base_flange), object_points)
        return predict


def rms_through_robot(model: Model, data: FoldData) -> float:
    sq, n = 0.0, 0
    for T, obj, px in zip(data.T_base_flange, data.object_points, data.pixels, strict=True):
        e = project(model.K, model.dist, model.cam_from_target(T), obj) - px
        sq += float((e ** 2).sum())
        n += len(px)
    return float(np.sqrt(sq / n))


# ---------------------------------------------------------------------------------------------
# OpenCV's closed forms

HAND_EYE = {"TSAI": cv2.CALIB_HAND_EYE_TSAI, "PARK": cv2.CALIB_HAND_EYE_PARK, "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
            "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF, "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS}
ROBOT_WORLD = {"SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}


def calibrate_camera(data: FoldData) -> tuple[float, np.ndarray, np.ndarray, list[np.ndarray]]:
    """cv2.calibrateCamera (k1 k2 p1 p2 k3) over the views: RMS, K, dist, T_cam_target per view."""
    if "camera" not in data.cache:
        obj = [o.astype(np.float32) for o in data.object_points]
        img = [p.astype(np.float32).reshape(-1, 1, 2) for p in data.pixels]
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, data.image_size, None, None)
        data.cache["camera"] = (float(rms), K, dist.ravel(), [from_rt(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    return data.cache["camera"]


def hand_eye_model(data: FoldData, method: str) -> Model:
    key = f"he-{method}"
    if key not in data.cache:
        _, K, dist, cam_T_target = calibrate_camera(data)
        robot = data.T_base_flange if data.setup == "eye-in-hand" else np.array([inv(T) for T in data.T_base_flange])
        R, t = cv2.calibrateHandEye([T[:3, :3] for T in robot], [T[:3, 3] for T in robot],
                                    [T[:3, :3] for T in cam_T_target], [T[:3, 3] for T in cam_T_target],
                                    method=HAND_EYE[method])
        X = rigid(R, t)   # eye-in-hand: T_flange_cam; eye-to-hand: T_base_cam
        if data.setup == "eye-in-hand":
            Ys = [Tb @ X @ Tc for Tb, Tc in zip(data.T_base_flange, cam_T_target, strict=True)]
        else:
            Ys = [inv(Tb) @ X @ Tc for Tb, Tc in zip(data.T_base_flange, cam_T_target, strict=True)]
        data.cache[key] = Model(data.setup, K, dist, X, robust_mean(Ys))
    return data.cache[key]


def robot_world_model(data: FoldData, method: str) -> Model:
    key = f"rw-{method}"
    if key not in data.cache:
        _, K, dist, cam_T_target = calibrate_camera(data)
        # OpenCV solves  world2cam_i . base2world = gripper2cam . base2gripper_i.
        # eye-in-hand: world = target, base2gripper_i = inv(T_base_flange_i).
        # eye-to-hand: world = target, the flange plays OpenCV's "base" and the robot base its
        # "gripper": base2gripper_i = T_base_flange_i, base2world = T_target_flange, gripper2cam = T_cam_base.
        B = [inv(T) for T in data.T_base_flange] if data.setup == "eye-in-hand" else list(data.T_base_flange)
        R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
            [T[:3, :3] for T in cam_T_target], [T[:3, 3] for T in cam_T_target],
            [T[:3, :3] for T in B], [T[:3, 3] for T in B], method=ROBOT_WORLD[method])
        X = inv(rigid(R_gc, t_gc))   # T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand)
        Y = inv(rigid(R_bw, t_bw))   # T_base_target (eye-in-hand) or T_flange_target (eye-to-hand)
        data.cache[key] = Model(data.setup, K, dist, X, Y)
    return data.cache[key]


def closed_forms(data: FoldData) -> dict[str, Model]:
    out = {f"cv-{m}": hand_eye_model(data, m) for m in HAND_EYE}
    out.update({f"cv-rwhe-{m}": robot_world_model(data, m) for m in ROBOT_WORLD})
    return out


# ---------------------------------------------------------------------------------------------
# bundle adjustment through the robot poses

def _pack(m: Model) -> np.ndarray:
    K = m.K
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], (list(m.dist) + [0.0] * 5)[:5],
                           cv2.Rodrigues(m.X[:3, :3])[0].ravel(), m.X[:3, 3],
                           cv2.Rodrigues(m.Y[:3, :3])[0].ravel(), m.Y[:3, 3]])


def _unpack(p: np.ndarray, setup: str) -> Model:
    K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
    return Model(setup, K, p[4:9].copy(), from_rt(p[9:12], p[12:15]), from_rt(p[15:18], p[18:21]))


def bundle_adjust(data: FoldData, start: Model, loss: str = "linear", f_scale: float = 1.0) -> Model:
    def residuals(p: np.ndarray) -> np.ndarray:
        m = _unpack(p, data.setup)
        return np.concatenate([(project(m.K, m.dist, m.cam_from_target(T), obj) - px).ravel()
                               for T, obj, px in zip(data.T_base_flange, data.object_points, data.pixels, strict=True)])

    p0 = _pack(start)
    # parameter scales: px for the intrinsics, 1 for distortion, rad for rotations, mm for translations
    x_scale = np.concatenate([[10, 10, 5, 5], [0.05] * 5, [1e-3] * 3, [1.0] * 3, [1e-3] * 3, [1.0] * 3])
    res = least_squares(residuals, p0, loss=loss, f_scale=f_scale, x_scale=x_scale, method="trf", max_nfev=200)
    return _unpack(res.x, data.setup)


def best_closed_form(data: FoldData) -> tuple[str, Model]:
    scored = []
    for name, m in closed_forms(data).items():
        try:
            r = rms_through_robot(m, data)
        except (ValueError, FloatingPointError):
            continue
        if np.isfinite(r):
            scored.append((r, name, m))
    if not scored:
        raise RuntimeError("no closed form gave a finite training RMS")
    _, name, m = min(scored, key=lambda s: s[0])
    return name, m


def method_ba(train: FoldData) -> Predictor:
    _, start = best_closed_form(train)
    return bundle_adjust(train, start).predictor()


def _closed(name: str) -> Callable[[FoldData], Predictor]:
    def method(train: FoldData) -> Predictor:
        return closed_forms(train)[name].predictor()
    method.__name__ = f"method_{name}"
    return method


class ArmcalPredictor:
    """armcal's flange-pose joint estimate (calibration/joint/pose_solve.py) as a Predictor,
    with its own expected RMS of the view it predicts."""

    def __init__(self, train: FoldData, **options):
        from armcal.calibration.joint.pose_model import PoseViews
        from armcal.calibration.joint.pose_solve import solve_poses

        view = np.concatenate([np.full(len(p), k) for k, p in enumerate(train.pixels)])
        data = PoseViews(train.T_base_flange, view, np.concatenate(train.object_points),
                         np.concatenate(train.pixels), np.concatenate(train.ids))
        self.res = solve_poses(data, train.setup, train.image_size, **options)

    def __call__(self, T_base_flange: np.ndarray, points: np.ndarray) -> np.ndarray:
        return self.res.predict(T_base_flange, points)

    def predicted_rms_px(self, T_base_flange: np.ndarray, points: np.ndarray) -> float:
        return self.res.predicted_rms_px(T_base_flange, points)


def method_armcal(train: FoldData) -> Predictor:
    """``armcal solve --poses``'s estimator with its defaults, on the same detections as the
    peers (no camera model given: the intrinsics start from the training views' corners)."""
    return ArmcalPredictor(train)


METHODS: dict[str, Callable[[FoldData], Predictor]] = {
    **{f"cv-{m}": _closed(f"cv-{m}") for m in HAND_EYE},
    **{f"cv-rwhe-{m}": _closed(f"cv-rwhe-{m}") for m in ROBOT_WORLD},
    "ba": method_ba,
    "armcal": method_armcal,
    "armcal-full": lambda train: ArmcalPredictor(train, effects="full"),
    # the same without the pose-error field (calibration/joint/pose_field.py): a held-out
    # view's pose error taken as zero, the estimator before issue 20's second round
    "armcal-nofield": lambda train: ArmcalPredictor(train, pose_field=False),
}


# ---------------------------------------------------------------------------------------------
# detection

DETECTOR_VERSION = "3"   # bump when the detection below changes (the cache key)


def _charuco_board(t: dict):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, t["dictionary"]))
    board = cv2.aruco.CharucoBoard((t["squares_x"], t["squares_y"]), t["square_mm"], t["marker_mm"], d)
    board.setLegacyPattern(bool(t["legacy_pattern"]))
    return board


def _orient_grid(G: np.ndarray, is_origin: Callable[[np.ndarray], bool], square: bool) -> np.ndarray | None:
    """Re-index a (rows, cols, 2) grid of image points into the board's own frame.

    Candidates are the grid's symmetries that keep its shape (the 4 flips; and the transposes
    when it is square). The one kept has (0, 0) at the board's origin (is_origin) and a
    right-handed frame whose z points away from the camera: x along a row, y along a column,
    (x_dir cross y_dir) > 0 in image coordinates (x right, y down), as a board seen from its
    printed side. None when no candidate or more than one fits.
    """
    cands = [G, G[::-1], G[:, ::-1], G[::-1, ::-1]]
    if square:
        cands += [np.transpose(c, (1, 0, 2)) for c in cands]
    fits = []
    for H in cands:
        ex, ey = H[0, 1] - H[0, 0], H[1, 0] - H[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] > 0 and is_origin(H):
            fits.append(H)
    return fits[0] if len(fits) == 1 else None


def _detect_chessboard(gray: np.ndarray, t: dict):
    cols, rows, s = t["cols"], t["rows"], t["square_mm"]
    ok, c = cv2.findChessboardCornersSB(gray, (cols, rows), cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not ok:
        return None
    G = c.reshape(rows, cols, 2).astype(float)

    def dark(quad: np.ndarray) -> float:
        x, y = quad.reshape(-1, 2).mean(axis=0)
        r = max(1, int(0.15 * np.linalg.norm(quad[0, 1] - quad[0, 0])))
        return float(gray[int(y) - r:int(y) + r + 1, int(x) - r:int(x) + r + 1].mean())

    def origin_square_black(H: np.ndarray) -> bool:
        # the square between corners (0,0)-(1,1) is black: darker than its neighbour along the row
        return dark(H[0:2, 0:2]) < dark(H[0:2, 1:3])

    H = _orient_grid(G, origin_square_black, square=cols == rows)
    if H is None:
        return None
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    ids = (ii * cols + jj).ravel()
    obj = np.column_stack([jj.ravel() * s, ii.ravel() * s, np.zeros(ids.size)])
    return ids, H.reshape(-1, 2), obj


def _blob_detector():
    p = cv2.SimpleBlobDetector_Params()
    p.minArea, p.maxArea = 8, 50000
    p.filterByCircularity, p.filterByInertia = False, False
    p.filterByConvexity, p.minConvexity = True, 0.8
    return cv2.SimpleBlobDetector_create(p)


def _detect_circles(gray: np.ndarray, t: dict):
    cols, rows, s = t["cols"], t["rows"], t["spacing_mm"]
    det = _blob_detector()
    for flags in (cv2.CALIB_CB_SYMMETRIC_GRID, cv2.CALIB_CB_SYMMETRIC_GRID | cv2.CALIB_CB_CLUSTERING):
        ok, c = cv2.findCirclesGrid(gray, (cols, rows), flags=flags, blobDetector=det)
        if ok:
            break
    else:
        return None
    G = c.reshape(rows, cols, 2).astype(float)
    kps = det.detect(gray)
    kp_xy = np.array([k.pt for k in kps])
    kp_size = np.array([k.size for k in kps])

    def size_at(pt: np.ndarray) -> float:
        return float(kp_size[np.argmin(np.linalg.norm(kp_xy - pt, axis=1))])

    corner_sizes = [size_at(G[i, j]) for i in (0, -1) for j in (0, -1)]
    big = max(corner_sizes)
    if sorted(corner_sizes)[-2] > 0.8 * big:   # no clearly larger dot at one corner
        return None

    H = _orient_grid(G, lambda H: size_at(H[0, 0]) == big, square=cols == rows)
    if H is None:
        return None
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    ids = (ii * cols + jj).ravel()
    obj = np.column_stack([jj.ravel() * s, ii.ravel() * s, np.zeros(ids.size)])
    return ids, H.reshape(-1, 2), obj


def _detect_charuco(gray: np.ndarray, t: dict):
    board = _charuco_board(t)
    # Two of ArUco's defaults changed: errorCorrectionRate 0.6 -> 1.0 and perspectiveRemovePixelPerCell
    # 4 -> 10. On rct-charuco-abb's small (half-square), soft markers the defaults find 294 corners
    # in 16 views and lose one view; these find 378 in all 16, with calibrateCamera's RMS 0.525 ->
    # 0.506 px (no false corner). The other ChArUco sets detect exactly the same corners either way.
    params = cv2.aruco.DetectorParameters()
    params.errorCorrectionRate = 1.0
    params.perspectiveRemovePixelPerCell = 10
    detector = cv2.aruco.CharucoDetector(board, cv2.aruco.CharucoParameters(), params)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    ids = ids.ravel().astype(int)
    obj = np.asarray(board.getChessboardCorners(), dtype=float)[ids]
    return ids, corners.reshape(-1, 2).astype(float), obj


def corners_per_view(t: dict) -> int:
    if t["type"] == "charuco":
        return (t["squares_x"] - 1) * (t["squares_y"] - 1)
    return t["cols"] * t["rows"]


def detect(s: RealSet, use_cache: bool = True) -> tuple[tuple[int, int], list]:
    """Image size and, per view, (ids, pixels, object points) or None where the target was not found."""
    key = hashlib.sha1(json.dumps([DETECTOR_VERSION, cv2.__version__, s.target,
                                   [str(p) for p in s.images]], sort_keys=True).encode()).hexdigest()[:12]
    cache = s.images[0].parent / f".real_images-detections-{key}.npz"
    if use_cache and cache.exists():
        z = np.load(cache, allow_pickle=False)
        size = (int(z["size"][0]), int(z["size"][1]))
        views = []
        for v in range(len(s.images)):
            views.append((z[f"ids{v}"], z[f"px{v}"], z[f"obj{v}"]) if f"ids{v}" in z else None)
        return size, views
    fn = {"charuco": _detect_charuco, "chessboard": _detect_chessboard, "circles": _detect_circles}[s.target["type"]]
    views, size = [], None
    for p in s.images:
        im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        size = (im.shape[1], im.shape[0])
        views.append(fn(im, s.target))
    arrays = {"size": np.array(size)}
    for v, d in enumerate(views):
        if d is not None:
            arrays.update({f"ids{v}": d[0], f"px{v}": d[1], f"obj{v}": d[2]})
    if use_cache:
        try:
            np.savez(cache, **arrays)
        except OSError:
            pass
    return size, views


# ---------------------------------------------------------------------------------------------
# leave-one-view-out

def subset(data: FoldData, keep: list[int]) -> FoldData:
    return FoldData(data.setup, data.image_size, data.T_base_flange[keep], [data.ids[k] for k in keep],
                    [data.pixels[k] for k in keep], [data.object_points[k] for k in keep], data.camera, data.target)


def leave_one_out(data: FoldData, methods: dict[str, Callable[[FoldData], Predictor]], blocks: int = 0) -> dict:
    """Pooled held-out RMS per method, the failures, and the held-out PnP floor; CPU seconds per method.
    ``blocks`` > 0: that many folds of consecutive views (in the set's order, the order they were
    recorded in) instead of one view per fold, so no held-out view has its neighbours in time
    among the training views."""
    V = len(data.pixels)
    folds = ([list(map(int, f)) for f in np.array_split(np.arange(V), blocks)] if blocks > 0
             else [[v] for v in range(V)])
    sq = {m: 0.0 for m in methods}
    n = {m: 0 for m in methods}
    fails: dict[str, int] = {m: 0 for m in methods}
    cpu = {m: 0.0 for m in methods}
    predicted_sq = {m: 0.0 for m in methods}
    floor_sq, floor_n = 0.0, 0
    for test in folds:
        train = subset(data, [k for k in range(V) if k not in test])
        for name, method in methods.items():
            t0 = time.process_time()
            try:
                predictor = method(train)
                fold_sq, fold_n, fold_pred = 0.0, 0, 0.0      # added only when every view of the fold succeeds
                for v in test:
                    T, obj, px = data.T_base_flange[v], data.object_points[v], data.pixels[v]
                    pred = predictor(T, obj)
                    e2 = ((pred - px) ** 2).sum(axis=1)
                    if not np.all(np.isfinite(e2)):
                        raise FloatingPointError("non-finite prediction")
                    fold_sq += float(e2.sum())
                    fold_n += len(px)
                    if hasattr(predictor, "predicted_rms_px"):
                        fold_pred += predictor.predicted_rms_px(T, obj) ** 2 * len(px)
                sq[name] += fold_sq
                n[name] += fold_n
                predicted_sq[name] += fold_pred
            except (cv2.error, ValueError, RuntimeError, FloatingPointError, np.linalg.LinAlgError, ArmcalError):
                fails[name] += 1
            cpu[name] += time.process_time() - t0
        # the floor: the held-out views' own free poses (PnP) with the fold's intrinsics
        _, K, dist, _ = calibrate_camera(train)
        for v in test:
            obj, px = data.object_points[v], data.pixels[v]
            ok, rvec, tvec = cv2.solvePnP(obj.astype(np.float32), px.astype(np.float32), K, dist)
            if ok:
                floor_sq += float(((project(K, dist, from_rt(rvec, tvec), obj) - px) ** 2).sum())
                floor_n += len(px)
    return {"rms": {m: (np.sqrt(sq[m] / n[m]) if n[m] else float("nan")) for m in methods},
            "predicted": {m: np.sqrt(predicted_sq[m] / n[m]) for m in methods if predicted_sq[m] > 0},
            "fails": fails, "cpu": cpu, "pnp_floor": np.sqrt(floor_sq / floor_n) if floor_n else float("nan")}


def fold_data(s: RealSet, size: tuple[int, int], views: list) -> tuple[FoldData, list[int]]:
    used = [v for v, d in enumerate(views) if d is not None]
    return FoldData(s.setup, size, s.T_base_flange[used], [views[v][0] for v in used], [views[v][1] for v in used],
                    [views[v][2] for v in used], s.camera, s.target), used


def scaled_target(data: FoldData, factor: float) -> FoldData:
    return FoldData(data.setup, data.image_size, data.T_base_flange, data.ids, data.pixels,
                    [o * factor for o in data.object_points], data.camera, data.target)


def inverted_poses(data: FoldData) -> FoldData:
    return FoldData(data.setup, data.image_size, np.array([inv(T) for T in data.T_base_flange]), data.ids,
                    data.pixels, data.object_points, data.camera, data.target)


ARMCAL_TARGET_KEYS = {"type", "cols", "rows", "square_mm", "squares_x", "squares_y", "marker_mm",
                      "dictionary", "legacy_pattern", "spacing_mm", "diameter_mm", "origin_diameter_mm"}


def armcal_detection_line(s: RealSet, views: list) -> str:
    """armcal's own target detector (calibration/vision/targets.py) on the same images: the
    points it finds against OpenCV's, its CPU time per image, and each OpenCV point's distance
    to armcal's nearest point (median, p99 px; how many of those carry the same id: a target
    that armcal orders canonically, an even chessboard, may carry its ids turned by 180 deg)."""
    from armcal.calibration.vision.targets import target_from_dict

    try:
        target = target_from_dict({k: v for k, v in s.target.items() if k in ARMCAL_TARGET_KEYS}, s.name)
    except ArmcalError as exc:
        return f"armcal's detector: not run ({exc})"
    found, opencv, fewer, same_id, t = 0, 0, 0, 0, 0.0
    distances = []
    for path, ref in zip(s.images, views, strict=True):
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        t0 = time.process_time()
        det = target.detect(gray)
        t += time.process_time() - t0
        n = len(det.ids) if det.ok else 0
        m = len(ref[0]) if ref is not None else 0
        found, opencv, fewer = found + n, opencv + m, fewer + (n < m)
        if n and m:
            d = np.linalg.norm(ref[1][:, None, :] - det.pixels[None], axis=2)
            nearest = d.argmin(1)
            distances.append(d[np.arange(m), nearest])
            same_id += int((det.ids[nearest] == np.asarray(ref[0])).sum())
    where = "no point of both"
    if distances:
        d_all = np.concatenate(distances)
        where = (f"OpenCV's points to armcal's nearest: median {np.median(d_all):.3f} px, p99 "
                 f"{np.percentile(d_all, 99):.3f} px, {same_id} of {len(d_all)} with the same id")
    return (f"armcal's detector: {found} points in all against OpenCV's {opencv}; fewer than OpenCV in "
            f"{fewer} of {len(s.images)} images; {1e3 * t / len(s.images):.1f} ms CPU per image; {where}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--sets", default="", help="comma-separated set names (default: every extracted set)")
    ap.add_argument("--methods", default="", help=f"comma-separated, of: {', '.join(METHODS)}")
    ap.add_argument("--check-conventions", action="store_true",
                    help="also run cv-TSAI and cv-rwhe-SHAH with the poses inverted, the target scaled by 0.8 / 1.25")
    ap.add_argument("--scale-sweep", default="", metavar="F1,F2,...",
                    help="also run cv-TSAI with the target's size scaled by each factor")
    ap.add_argument("--no-cache", action="store_true", help="detect afresh (the cache sits beside the images)")
    ap.add_argument("--blocks", type=int, default=0, metavar="K",
                    help="K folds of consecutive views instead of leave-one-view-out (no held-out view's "
                         "neighbours in time in its training views)")
    args = ap.parse_args()

    names = available(args.data)
    if args.sets:
        wanted = [x.strip() for x in args.sets.split(",") if x.strip()]
        unknown = [x for x in wanted if x not in names]
        if unknown:
            print(f"not extracted under {args.data} (or unknown): {', '.join(unknown)}", file=sys.stderr)
        names = [x for x in wanted if x in names]
    methods = METHODS
    if args.methods:
        methods = {m: METHODS[m] for m in args.methods.split(",")}

    bench_id_conditions.print_conditions("hand-eye on real images: OpenCV's peers, leave-one-view-out", {
        "opencv": cv2.__version__, "opencv threads": "1 (cv2.setNumThreads)", "data": args.data,
        "sets": ", ".join(names) or "none extracted (docs/real-datasets.md)"})
    if not names:
        print("no real set extracted: nothing to do (docs/real-datasets.md says how)")
        return 0

    table = []
    t_all = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        s = load(name, args.data)
        size, views = detect(s, use_cache=not args.no_cache)
        data, used = fold_data(s, size, views)
        t_det = time.perf_counter() - t0
        counts = np.array([len(p) for p in data.pixels])
        missed = [s.images[v].name for v in range(len(views)) if views[v] is None]
        print(f"\n## {name}: {s.setup}, {s.target['type']}, images {size[0]}x{size[1]}, "
              f"licence {s.source['licence'].split(' ')[0].rstrip(':')}")
        print(f"views: {len(used)} of {len(s.images)} detected"
              + (f" (not found: {', '.join(missed)})" if missed else ""))
        print(f"corners per view: {corners_per_view(s.target)} on the board; detected {counts.sum()} in all, "
              f"per view mean {counts.mean():.1f}, min {counts.min()}, max {counts.max()}")
        if len(used) < 4:
            print("fewer than 4 views: skipped")
            continue
        print(armcal_detection_line(s, views))
        rms_all, K_all, dist_all, _ = calibrate_camera(data)
        print(f"calibrateCamera, all views, free board poses: RMS {rms_all:.3f} px (fx {K_all[0, 0]:.1f} "
              f"fy {K_all[1, 1]:.1f} cx {K_all[0, 2]:.1f} cy {K_all[1, 2]:.1f}, k1 {dist_all[0]:+.4f})")
        if s.camera:
            c = s.camera
            print(f"the set's intrinsics: fx {c['fx']:.1f} fy {c['fy']:.1f} cx {c['cx']:.1f} cy {c['cy']:.1f}, "
                  f"dist {', '.join(f'{d:+.4f}' for d in c['dist'])}")
        fit = {m: rms_through_robot(mod, data) for m, mod in closed_forms(data).items()}
        best_name, _ = best_closed_form(data)
        print("in-sample RMS through the robot poses, all views: "
              + ", ".join(f"{m} {r:.2f}" for m, r in fit.items()) + f" (best: {best_name})")
        res = leave_one_out(data, methods, args.blocks)
        t_set = time.perf_counter() - t0
        scheme = (f"{args.blocks} folds of consecutive views" if args.blocks > 0
                  else f"leave-one-view-out ({len(used)} folds)")
        print(f"{scheme}, held-out RMS px, predicted from the flange pose alone:")
        for m in methods:
            f = f", {res['fails'][m]} folds failed" if res["fails"][m] else ""
            p = (f", it predicted {res['predicted'][m]:.3f}: ratio {res['predicted'][m] / res['rms'][m]:.2f}"
                 if m in res["predicted"] else "")
            print(f"  {m:16s} {res['rms'][m]:8.3f}   (CPU {res['cpu'][m]:.1f} s{f}{p})")
        print(f"  {'[held-out PnP]':16s} {res['pnp_floor']:8.3f}   "
              "(free pose of the held-out view: the floor, not a method)")
        print(f"time: {t_set:.1f} s wall ({t_det:.1f} s loading and detection)")
        table.append((name, len(used), corners_per_view(s.target), counts.mean(), rms_all, res))

        if args.check_conventions:
            checks = {"cv-TSAI": METHODS["cv-TSAI"], "cv-rwhe-SHAH": METHODS["cv-rwhe-SHAH"]}
            print("convention checks (held-out RMS px):")
            for label, d in [("poses inverted", inverted_poses(data)),
                             ("target x 0.8", scaled_target(data, 0.8)), ("target x 1.25", scaled_target(data, 1.25))]:
                r = leave_one_out(d, checks)
                failed = {m: f" ({r['fails'][m]} of {len(used)} folds failed)" if r["fails"][m] else "" for m in checks}
                print(f"  {label:16s} " + ", ".join(f"{m} {r['rms'][m]:.3f}{failed[m]}" for m in checks))
        if args.scale_sweep:
            print("target scale sweep, cv-TSAI held-out RMS px (the set's stated size = 1):")
            for f in [float(x) for x in args.scale_sweep.split(",")]:
                r = leave_one_out(scaled_target(data, f), {"cv-TSAI": METHODS["cv-TSAI"]})
                print(f"  x {f:.3f}: {r['rms']['cv-TSAI']:.3f}")

    if table:
        print("\n## summary: leave-one-view-out held-out RMS, px")
        cols = list(methods)
        print("| set | views | corners (board / detected per view) | calibrateCamera RMS | held-out PnP | "
              + " | ".join(cols) + " | best |")
        print("|---|" + "---|" * (len(cols) + 5))
        for name, V, board_n, cpv, rms_all, res in table:
            r = res["rms"]
            best = min(cols, key=lambda m: r[m] if np.isfinite(r[m]) else np.inf)
            print(f"| {name} | {V} | {board_n} / {cpv:.1f} | {rms_all:.3f} | {res['pnp_floor']:.3f} | "
                  + " | ".join(f"{r[m]:.2f}" for m in cols) + f" | {best} |")
    print(f"\ntotal wall time {time.perf_counter() - t_all:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
