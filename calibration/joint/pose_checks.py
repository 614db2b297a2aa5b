"""The mistakes users of hand-eye tools keep making, found from the data before any fit::

    poses = flange_poses(xyz_mm, r_deg)              # (V, 4, 4) as the rows say
    finding = diagnose_poses(data, xyz_mm, r_deg, camera, setup)
    if finding: raise InputDataError(finding.message)

Each hypothesis re-reads the same numbers another way and is scored by the best closed-form
hand-eye solution's median reprojection through the poses (:func:`.pose_solve.closed_form_start`):

- ``metres``: x, y, z in metres (times 1000);
- ``inverted``: the rows are T_flange_base, not T_base_flange;
- ``euler-<seq>``: rx, ry, rz are Euler angles in degrees (scipy's ``seq``: lower case
  extrinsic, upper case intrinsic) rather than a rotation vector; and their combinations;
- ``shifted``: from one row on, each image sits beside the pose of the row after (or before)
  it, as when one failed image was dropped from the image list and not from the poses.

A reading that fits far better than the rows as given (:data:`BETTER`), where the rows as
given fit far worse than the views' own corners (:data:`BAD_PX`), is a finding: the rows are
refused, with the reading that explains them and how to fix it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from armcal.cell_config.errors import IdentificationError

from ..poses import rotation_from_rotvec_deg, transform
from .pose_model import PoseViews
from .pose_solve import closed_form_start, per_view_median_px, view_poses

EULER_SEQUENCES = ("xyz", "zyx", "XYZ", "ZYX")
"""Euler conventions tried: roll-pitch-yaw about fixed axes (Fanuc W P R, ABB's RPY), and
the intrinsic Z-Y-X of KUKA's A B C, each in both orders."""
BETTER = 0.3
"""A reading is a finding when its median reprojection is below this share of the given one's."""
BAD_PX = 5.0
"""...and the given one's is above this many times the views' own (free-pose) corner RMS."""


@dataclass
class PoseFinding:
    """What the rows most likely are, with the evidence."""

    mistake: str
    message: str
    given_median_px: float
    reading_median_px: float


def flange_poses(xyz_mm: np.ndarray, r_deg: np.ndarray, reading: str = "rotvec",
                 scale: float = 1.0, inverted: bool = False) -> np.ndarray:
    """(V, 4, 4) T_base_flange from rows of translations (V, 3) and rotations (V, 3, deg),
    read as a rotation vector or as Euler angles (``reading`` = "euler-<seq>")."""
    r = np.asarray(r_deg, float).reshape(-1, 3)
    if reading == "rotvec":
        R = rotation_from_rotvec_deg(r)
    else:
        R = Rotation.from_euler(reading.split("-", 1)[1], r, degrees=True).as_matrix()
    T = transform(R, scale * np.asarray(xyz_mm, float))
    return np.linalg.inv(T) if inverted else T


def _describe(reading: str, scale: float, inverted: bool) -> tuple[str, str]:
    names, fixes = [], []
    if scale != 1.0:
        names.append("metres")
        fixes.append("give x, y, z in millimetres (multiply them by 1000)")
    if inverted:
        names.append("inverted")
        fixes.append("the rows are T_flange_base: invert each pose to get T_base_flange")
    if reading != "rotvec":
        seq = reading.split("-", 1)[1]
        kind = "intrinsic" if seq.isupper() else "extrinsic"
        names.append(reading)
        fixes.append(f"rx, ry, rz are Euler angles ({kind} {seq.lower()}, degrees), not a rotation "
                     f"vector: convert them to a rotation vector in degrees")
    return "+".join(names), "; ".join(fixes)


def _score(data: PoseViews, T: np.ndarray, camera, setup: str, pnp=None) -> float:
    try:
        return closed_form_start(PoseViews(T, data.view, data.points, data.pixels, data.ids),
                                 camera, setup, pnp).median_px
    except IdentificationError:
        return np.inf


def diagnose_poses(data: PoseViews, xyz_mm: np.ndarray, r_deg: np.ndarray, camera,
                   setup: str) -> PoseFinding | None:
    """The likeliest misreading of the rows (see the module docstring), or None when the rows
    as given explain the images as well as any other reading.

    ``data`` holds the views' corners (its poses are not used); ``xyz_mm`` (V, 3) and
    ``r_deg`` (V, 3) are the rows' numbers of those views.
    """
    xyz_mm, r_deg = np.asarray(xyz_mm, float), np.asarray(r_deg, float)
    pnp = view_poses(data, camera)
    start = closed_form_start(PoseViews(flange_poses(xyz_mm, r_deg), data.view, data.points,
                                        data.pixels, data.ids), camera, setup, pnp)
    given = start.median_px
    if not given > BAD_PX * max(start.pnp_rms_px, 0.05):
        return None
    best: tuple[float, str, float, bool] | None = None
    for reading, scale, inverted in itertools.product(("rotvec",) + tuple(f"euler-{s}" for s in EULER_SEQUENCES),
                                                      (1.0, 1000.0), (False, True)):
        if (reading, scale, inverted) == ("rotvec", 1.0, False):
            continue
        s = _score(data, flange_poses(xyz_mm, r_deg, reading, scale, inverted), camera, setup, pnp)
        if best is None or s < best[0]:
            best = (s, reading, scale, inverted)
    if best is not None and best[0] < BETTER * given:
        name, fix = _describe(*best[1:])
        return PoseFinding(name, f"the poses look {name.replace('+', ' and ')}: read that way they fit "
                                 f"the images {given / best[0]:.0f}x better (median {best[0]:.2f} px "
                                 f"against {given:.2f} px as given); {fix}", given, best[0])
    return _shifted(data, flange_poses(xyz_mm, r_deg), camera, setup, start, given)


def _shifted(data: PoseViews, T: np.ndarray, camera, setup: str, start, given: float) -> PoseFinding | None:
    """A pairing off by one row from some row on: the change point of the per-view errors,
    and the two shifts at it and its neighbours."""
    V = data.n_views
    if V < 6:
        return None
    e = np.log(np.maximum(per_view_median_px(PoseViews(T, data.view, data.points, data.pixels, data.ids),
                                             camera, setup, start.T_L, start.T_R), 1e-6))
    gaps = [np.mean(e[f:]) - np.mean(e[:f]) for f in range(2, V - 2)]
    f0 = 2 + int(np.argmax(gaps))
    best: tuple[float, int, int] | None = None
    for f in (f0 - 1, f0, f0 + 1):
        if not 1 <= f <= V - 3:
            continue
        for shift in (1, -1):
            images, poses = _pairing(V, f, shift)
            sub = data.select(images)
            s = _score(sub, T[poses], camera, setup)
            if best is None or s < best[0]:
                best = (s, f, shift)
    if best is None or not best[0] < BETTER * given:
        return None
    s, f, shift = best
    how = ("the pose of the row after it" if shift == 1 else "the pose of the row before it")
    return PoseFinding("shifted", f"from view {f} on, the images fit {how} {given / s:.0f}x better "
                                  f"(median {s:.2f} px against {given:.2f} px as given): a failed "
                                  f"image was probably dropped from the images and not from the "
                                  f"poses (or the other way round); pair each image with its own pose",
                       given, s)


def _pairing(V: int, f: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """(image views, pose rows) of the pairing shifted by ``shift`` from view ``f`` on."""
    if shift == 1:        # image r sits beside pose r + 1 from f on; the last image has none
        images = np.arange(V - 1)
        poses = np.where(images >= f, images + 1, images)
    else:                 # image f has no pose; image r > f sits beside pose r - 1
        images = np.r_[np.arange(f), np.arange(f + 1, V)]
        poses = np.where(images > f, images - 1, images)
    return images, poses
