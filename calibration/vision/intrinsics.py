"""Camera intrinsics from views of the coded board (cv2.calibrateCameraExtended).

Every detected corner carries its board id, so partial views are as good as full ones and no
view needs the whole board::

    views = [detect_board(gray, layout) for gray in frames]
    res = calibrate_intrinsics(views, layout, image_size=(1920, 1080))
    res.camera            # CameraModel
    res.rms_px            # overall reprojection RMS
    res.std               # {"fx": ..., "k1": ...} one-sigma from OpenCV's covariance

The standard deviations are OpenCV's (residual variance times the inverse normal matrix):
sampling error under the model's assumptions, not model error (a wrong distortion model
gives small sigmas and a biased camera).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from armcal.cell_config.errors import VisionError

from .camera_model import CameraModel
from .detect import Detection, detect_board

# name -> (calibrateCamera flags, number of dist_coeffs written)
MODELS: dict[str, tuple[int, int]] = {
    "k1k2": (cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, 5),
    "k1k2p1p2": (cv2.CALIB_FIX_K3, 5),
    "k1k2p1p2k3": (0, 5),
    "rational": (cv2.CALIB_RATIONAL_MODEL, 8),
}
DEFAULT_MODEL = "k1k2p1p2k3"
# order of calibrateCameraExtended's stdDeviationsIntrinsics
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
              "s1", "s2", "s3", "s4", "tx", "ty")


@dataclass
class IntrinsicsResult:
    """Result of :func:`calibrate_intrinsics`.

    Attributes:
        camera: the estimated CameraModel.
        rms_px: reprojection RMS over all corners of the views used (px).
        std: one-sigma of each estimated intrinsic (px for fx..cy, unitless for distortion);
            parameters the model fixes are absent.
        per_view_rms_px: (V,) RMS per view used.
        views_used: indices (into the input) of the views used.
        n_corners: corners used in total.
        T_board_cam: (V, 4, 4) pose of each view used (mm).
    """

    camera: CameraModel
    rms_px: float
    std: dict[str, float]
    per_view_rms_px: np.ndarray
    views_used: list[int]
    n_corners: int
    model: str
    T_board_cam: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 4, 4)))

    def provenance(self) -> dict:
        """A YAML-able record of how the camera was estimated."""
        return {"method": "cv2.calibrateCameraExtended on coded-board corners",
                "model": self.model, "rms_px": float(self.rms_px),
                "views": len(self.views_used), "corners": int(self.n_corners),
                "std": {k: float(v) for k, v in self.std.items()},
                "per_view_rms_px": [float(v) for v in self.per_view_rms_px]}


def calibrate_intrinsics(views: list[Detection], layout, image_size: tuple[int, int], *,
                         model: str = DEFAULT_MODEL, min_corners: int = 20,
                         initial: CameraModel | None = None) -> IntrinsicsResult:
    """Estimate intrinsics from detections of the coded board.

    Args:
        views: one Detection per image (failed ones are skipped).
        layout: the board (square_mm).
        image_size: (w, h) px of every view.
        model: a key of :data:`MODELS`.
        min_corners: views with fewer decoded corners are skipped.
        initial: start from this camera (CALIB_USE_INTRINSIC_GUESS) instead of OpenCV's
            homography-based initialisation.
    Raises:
        VisionError: fewer than 3 usable views, or an unknown model.
    """
    if model not in MODELS:
        raise VisionError(f"unknown camera model {model!r} (expected one of {', '.join(MODELS)})")
    flags, n_dist = MODELS[model]
    s = float(layout.square_mm)
    obj, img, used = [], [], []
    for k, det in enumerate(views):
        if det is None or not det.ok or len(det.ids) < min_corners:
            continue
        ids = det.ids
        obj.append(np.c_[ids[:, 1] * s, ids[:, 0] * s, np.zeros(len(ids))].astype(np.float32))
        img.append(det.pixels.astype(np.float32).reshape(-1, 1, 2))
        used.append(k)
    if len(used) < 3:
        raise VisionError(f"camera calibration needs at least 3 views with {min_corners}+ decoded "
                          f"corners, got {len(used)} of {len(views)}")
    w, h = int(image_size[0]), int(image_size[1])
    if initial is not None:
        K0 = initial.camera_matrix.copy()
        D0 = np.zeros(max(n_dist, len(initial.dist_coeffs)))
        D0[:len(initial.dist_coeffs)] = initial.dist_coeffs
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    else:
        K0, D0 = None, None
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    # One OpenCV thread: with several, its sums come out in a varying order and the result
    # differs in the last bits from run to run, so a recorded session would not replay exactly.
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rms, K, D, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
            obj, img, (w, h), K0, D0, flags=flags, criteria=crit)
    finally:
        cv2.setNumThreads(threads)
    D = np.asarray(D, np.float64).ravel()[:n_dist]
    std_in = np.asarray(std_in, np.float64).ravel()
    fixed = _fixed_names(flags)
    std = {name: float(std_in[i]) for i, name in enumerate(_STD_NAMES[:len(std_in)])
           if name not in fixed and (i < 4 or i - 4 < n_dist)}
    poses = []
    for r, t in zip(rvecs, tvecs, strict=True):
        T_cam_board = np.eye(4)
        T_cam_board[:3, :3] = cv2.Rodrigues(r)[0]
        T_cam_board[:3, 3] = np.asarray(t).ravel()
        poses.append(np.linalg.inv(T_cam_board))
    return IntrinsicsResult(CameraModel((w, h), K, D, "calibrated"), float(rms), std,
                            np.asarray(per_view, np.float64).ravel(), used,
                            int(sum(len(o) for o in obj)), model, np.array(poses))


def _fixed_names(flags: int) -> set[str]:
    fixed = set()
    if flags & cv2.CALIB_ZERO_TANGENT_DIST:
        fixed |= {"p1", "p2"}
    if flags & cv2.CALIB_FIX_K3:
        fixed.add("k3")
    if not flags & cv2.CALIB_RATIONAL_MODEL:
        fixed |= {"k4", "k5", "k6"}
    return fixed | {"s1", "s2", "s3", "s4", "tx", "ty"}


def calibrate_from_images(images: list[np.ndarray], layout, *, model: str = DEFAULT_MODEL,
                          min_corners: int = 20) -> tuple[IntrinsicsResult, list[Detection]]:
    """Detect the board in gray uint8 images (all one size) and calibrate; returns the result
    and the detections (one per image, in order)."""
    if not images:
        raise VisionError("camera calibration needs images")
    shapes = {im.shape for im in images}
    if len(shapes) != 1:
        raise VisionError(f"images differ in size: {sorted(shapes)}")
    h, w = images[0].shape[:2]
    dets = [detect_board(im, layout) for im in images]
    return calibrate_intrinsics(dets, layout, (w, h), model=model, min_corners=min_corners), dets
