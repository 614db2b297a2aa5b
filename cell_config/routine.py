"""The ``routine`` section of a cell: what the automated calibration does (docs/routine.md).

Parsed once, with the rest of the cell, by :func:`armcal.cell_config.cell.parse_cell`
(``Cell.routine``); the routine takes the :class:`RoutineSettings` from there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .fields import Fields
from .scale_references import ReferenceSpec, parse_references

ROUTINE_KEYS = {"settle_s", "approach_deg", "hand_eye", "board_frame", "sphere", "holdout_fraction",
                "verification_points", "verification_orientation", "measurement", "frame_rotation", "method", "retries",
                "mount_guess", "intrinsics", "seed", "window_size_mm", "margin_px", "joint", "pose_design", "plan",
                "camera_guess", "board_mount_guess"}
FIXED_CAMERA_GUESSES = ("camera_guess", "board_mount_guess")
"""The rough poses a run with ``camera.mount: fixed`` plans its first views with."""
POSE_DESIGNS = ("sphere", "d-optimal", "a-optimal")
PLANS = ("standard", "designed")
"""``routine.plan``: ``standard`` (today's counts: 20 intrinsics views, 7 + 7 hand-eye, 7 + 7
board frame, 94 sphere points, 20 verification poses) or ``designed`` (:data:`DESIGNED_PLAN`)."""

DESIGNED_INTRINSICS_VIEWS = (
    # (distance mm, tilt about board x deg, tilt about board y deg, roll deg): head-on, four
    # tilts of 20 deg and four of 12-14 deg in both axes at two distances, small rolls; a few
    # joint degrees apart, so step 0 costs a few seconds of travel instead of 22
    (300, 0, 0, 0), (300, 20, 0, 10), (300, -20, 0, -10), (300, 0, 20, -10), (300, 0, -20, 10),
    (260, 12, 12, 0), (340, -12, 12, 0), (260, -12, -12, 0), (340, 12, -12, 0),
)
DESIGNED_PLAN: dict[str, Any] = {
    "intrinsics_views": DESIGNED_INTRINSICS_VIEWS,
    "joint6_deg": (-12.0, -4.0, 4.0, 12.0),
    "joint5_deg": (-10.0, -3.0, 3.0, 10.0),
    "board_travel_mm": 40.0,
    "board_steps": 3,
    "pose_design": "a-optimal",
    "design_views": 12,
    "design_max_roll_deg": 10.0,
    "design_region": "box",
    "verification_points": 3,
}
"""``routine.plan: designed``: the defaults it changes (every key the cell gives still wins).
Step 0 and the staged hand-eye and board-frame steps shrink to what the joint estimate needs
to start (it solves intrinsics, mount and board pose from every view's pixels); the sphere's
views are chosen a-optimally on top of the views made so far; a short verification is the
user-facing measured check (docs/routine.md, "The designed plan"; docs/benchmarks.md)."""


# More poses than any calibration needs (the paper uses 94), few enough that planning stays
# seconds: a larger count is a typo (docs/inputs.md).
MAX_POSES = 5000


@dataclass(frozen=True)
class RoutineSettings:
    """Parsed ``routine`` section; lengths mm, angles deg (as in the file).

    approach_deg: every measurement pose is approached from below in every joint, from this
        far (0: straight to the pose), so the gears' play is taken up the same way at every
        pose (docs/routine.md, "Approach").
    mount_guess_T_flange_cam: (4, 4) rough camera mount (mm) for planning before the hand-eye
        step has measured it: where the user bolted the camera, within a few cm and degrees.
        Required to run the routine (:meth:`armcal.cell_config.cell.Cell.require_routine`);
        None when the cell leaves it out (``armcal camera check`` and the simulator do not
        need it).
    """

    settle_s: float = 0.3
    approach_deg: float = 0.5
    joint6_deg: tuple[float, ...] = (-60, -40, -20, 0, 20, 40, 60)
    joint5_deg: tuple[float, ...] = (-45, -30, -15, 0, 15, 30, 45)
    board_travel_mm: float = 120.0
    board_steps: int = 7
    sphere_distance_mm: float = 300.0
    sphere_radius_mm: float = 75.0
    sphere_points: int = 94
    orientation: str = "varied"
    holdout_fraction: float = 0.2
    verification_points: int = 20
    verification_orientation: str = "varied"
    measurement: str = "all"
    frame_rotation: str = "full"
    method: str = "lm"
    retries: int = 1
    seed: int = 0
    window_size_mm: tuple[float, float] = (200.0, 100.0)
    margin_px: float = 40.0
    mount_guess_T_flange_cam: np.ndarray | None = None
    intrinsics_fov_deg: float = 120.0
    intrinsics_distance_mm: float = 300.0
    board_measured_mm: tuple[float, float] | None = None
    board_measured_sigma_mm: float = 0.5
    compliance: bool | tuple[int, ...] = False
    corner_noise_px: float = 0.1
    camera_guess_T_base_cam: np.ndarray | None = None
    """(4, 4) ``routine.camera_guess``: a fixed camera's rough pose in the base frame, mm."""
    board_mount_guess_T_flange_board: np.ndarray | None = None
    """(4, 4) ``routine.board_mount_guess``: the board's rough pose on the flange, mm."""
    scale_references: tuple[ReferenceSpec, ...] = ()
    """Parsed ``routine.joint.scale_references`` (:mod:`.scale_references`), placed on the
    board by ``resolve_references``."""
    pose_design: str = "sphere"
    """``routine.pose_design.method``: ``sphere`` (routine.sphere.points on the Fibonacci
    sphere) or ``d-optimal`` / ``a-optimal`` (calibration/optimal_design.py): ``design_views``
    chosen from ``design_candidates`` poses inside the same sphere."""
    design_views: int = 16
    design_candidates: int = 400
    design_max_roll_deg: float = 30.0
    """``routine.pose_design.max_roll_deg``: the candidates' roll about the optical axis (as the
    sphere's, at most 30 deg); a smaller one keeps joint 6's travel, most of a view's, short."""
    design_region: str = "sphere"
    """``routine.pose_design.region``: where a-optimal weighs the flange error, ``sphere`` (the
    candidates' configurations) or ``box`` (the joint box of every fitted view, as the TRUE
    score's calibrated region)."""
    plan: str = "standard"
    """``routine.plan`` (:data:`PLANS`): which defaults the other keys fall back to."""
    intrinsics_views: tuple[tuple[float, float, float, float], ...] | None = None
    """``routine.intrinsics.views``: step 0's views as (distance mm, tilt about board x deg,
    tilt about board y deg, roll deg); None: calibration/pose_design.py ``INTRINSICS_VIEWS``."""

    @classmethod
    def from_section(cls, f: Fields) -> RoutineSettings:
        """Parse a cell's ``routine`` mapping (``Fields({}, source, "routine")`` when the cell
        has none); every error names the file and the key."""
        source = f.source
        f.unknown_keys(ROUTINE_KEYS)
        plan = f.text("plan", "standard", choices=PLANS)
        d = cls(plan=plan, **(DESIGNED_PLAN if plan == "designed" else {}))
        he = f.sub("hand_eye") if f.has("hand_eye") else Fields({}, source, "routine.hand_eye")
        he.unknown_keys({"joint6_deg", "joint5_deg"})
        bf = f.sub("board_frame") if f.has("board_frame") else Fields({}, source, "routine.board_frame")
        bf.unknown_keys({"travel_mm", "steps"})
        sp = f.sub("sphere") if f.has("sphere") else Fields({}, source, "routine.sphere")
        sp.unknown_keys({"distance_mm", "radius_mm", "points", "orientation"})
        intr = f.sub("intrinsics") if f.has("intrinsics") else Fields({}, source, "routine.intrinsics")
        intr.unknown_keys({"horizontal_fov_deg", "distance_mm", "views"})
        jt = f.sub("joint") if f.has("joint") else Fields({}, source, "routine.joint")
        jt.unknown_keys({"board_measured_mm", "board_measured_sigma_mm", "compliance",
                         "corner_noise_px", "scale_references"})
        measured, measured_sigma = _board_measurement(jt, d.board_measured_sigma_mm)
        compliance = _compliance(jt)
        mount = _mount_guess(f.sub("mount_guess")) if f.has("mount_guess") else None
        j6 = tuple(he.numbers("joint6_deg", list(d.joint6_deg), min=-360.0, max=360.0))
        j5 = tuple(he.numbers("joint5_deg", list(d.joint5_deg), min=-360.0, max=360.0))
        for key, values in (("joint6_deg", j6), ("joint5_deg", j5)):
            if not 4 <= len(values) <= MAX_POSES:
                raise he.error(key, f"expected 4 to {MAX_POSES} angles, got {len(values)}")
        window = f.numbers("window_size_mm", list(d.window_size_mm), length=2, min=1.0, max=10000.0)
        return cls(
            settle_s=f.number("settle_s", d.settle_s, min=0.0, max=60.0),
            approach_deg=f.number("approach_deg", d.approach_deg, min=0.0, max=10.0),
            joint6_deg=j6, joint5_deg=j5,
            board_travel_mm=bf.number("travel_mm", d.board_travel_mm, min=1.0, max=2000.0),
            board_steps=bf.integer("steps", d.board_steps, min=3, max=MAX_POSES),
            sphere_distance_mm=sp.number("distance_mm", d.sphere_distance_mm, min=50.0, max=5000.0),
            sphere_radius_mm=sp.number("radius_mm", d.sphere_radius_mm, min=1.0, max=2000.0),
            sphere_points=sp.integer("points", d.sphere_points, min=10, max=MAX_POSES),
            orientation=sp.text("orientation", d.orientation, choices=("fixed", "varied")),
            holdout_fraction=f.number("holdout_fraction", d.holdout_fraction, min=0.0, max=0.5),
            verification_points=f.integer("verification_points", d.verification_points, min=0, max=MAX_POSES),
            verification_orientation=f.text("verification_orientation", d.verification_orientation,
                                           choices=("fixed", "varied")),
            measurement=f.text("measurement", d.measurement, choices=("window", "all")),
            frame_rotation=f.text("frame_rotation", d.frame_rotation, choices=("none", "z", "full")),
            method=f.text("method", d.method, choices=("lm", "gn")),
            retries=f.integer("retries", d.retries, min=0, max=5),
            seed=f.integer("seed", d.seed, min=0, max=2 ** 63 - 1),
            window_size_mm=(window[0], window[1]),
            margin_px=f.number("margin_px", d.margin_px, min=0.0, max=1000.0),
            mount_guess_T_flange_cam=mount,
            camera_guess_T_base_cam=(_mount_guess(f.sub("camera_guess"), 10000.0)
                                     if f.has("camera_guess") else None),
            board_mount_guess_T_flange_board=(_mount_guess(f.sub("board_mount_guess"))
                                              if f.has("board_mount_guess") else None),
            intrinsics_fov_deg=intr.number("horizontal_fov_deg", d.intrinsics_fov_deg, min=10.0, max=179.0),
            intrinsics_distance_mm=intr.number("distance_mm", d.intrinsics_distance_mm, min=50.0, max=5000.0),
            board_measured_mm=measured,
            board_measured_sigma_mm=measured_sigma,
            compliance=compliance,
            corner_noise_px=jt.number("corner_noise_px", d.corner_noise_px, min=1e-6, max=100.0),
            scale_references=parse_references(jt),
            plan=plan,
            intrinsics_views=_intrinsics_views(intr, d.intrinsics_views),
            **_pose_design(f, d),
        )

    def check_mount(self, mount: str, source: str) -> None:
        """ConfigError naming the cell and key when the rough poses given are another mount's:
        ``mount_guess`` is a camera on the flange's, ``camera_guess`` and ``board_mount_guess``
        a fixed camera's (``mount``: the cell's ``camera.mount``)."""
        f = Fields({}, source, "routine")
        if mount == "fixed" and self.pose_design != "sphere":
            raise Fields({}, source, "routine.pose_design").error(
                "method", f"{self.pose_design} is not available with a fixed camera (camera.mount: "
                          f"fixed) yet: its views are the sphere's (method: sphere)")
        if mount == "fixed" and self.mount_guess_T_flange_cam is not None:
            raise f.error("mount_guess", "is the rough pose of a camera on the flange, but "
                                         "camera.mount is fixed: give camera_guess and "
                                         "board_mount_guess instead")
        if mount != "fixed":
            for key, value in (("camera_guess", self.camera_guess_T_base_cam),
                               ("board_mount_guess", self.board_mount_guess_T_flange_board)):
                if value is not None:
                    raise f.error(key, "is for a fixed camera (camera.mount: fixed), but the "
                                       "camera is on the flange: give mount_guess instead")


MIN_INTRINSICS_VIEWS = 8
"""Step 0 calibrates from at least this many decoded views (tools/routine/intrinsics_step.py)."""


def _intrinsics_views(intr: Fields, default):
    """``routine.intrinsics.views`` as a tuple of (distance mm, tilt x deg, tilt y deg, roll
    deg), or ``default``."""
    if not intr.has("views"):
        return default
    rows = intr.items("views")
    if not MIN_INTRINSICS_VIEWS <= len(rows) <= MAX_POSES:
        raise intr.error("views", f"expected {MIN_INTRINSICS_VIEWS} to {MAX_POSES} views, got {len(rows)}")
    views = []
    for k, row in enumerate(rows):
        numeric = (isinstance(row, list) and len(row) == 4
                   and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in row))
        if not numeric:
            raise intr.error("views", f"item {k}: expected [distance_mm, tilt_x_deg, tilt_y_deg, roll_deg] "
                                      f"(4 numbers), got {row!r}"[:200])
        dist, tx, ty, roll = (float(v) for v in row)
        if not 50.0 <= dist <= 5000.0 or max(abs(tx), abs(ty)) > 80.0 or abs(roll) > 180.0:
            raise intr.error("views", f"item {k}: expected a distance in [50, 5000] mm, tilts within "
                                      f"80 deg and a roll within 180 deg, got {row!r}")
        views.append((dist, tx, ty, roll))
    return tuple(views)


def _pose_design(f: Fields, d: RoutineSettings) -> dict:
    """``routine.pose_design`` ({method, views, candidates}) as RoutineSettings keywords."""
    pdz = f.sub("pose_design") if f.has("pose_design") else Fields({}, f.source, "routine.pose_design")
    pdz.unknown_keys({"method", "views", "candidates", "max_roll_deg", "region"})
    views = pdz.integer("views", d.design_views, min=10, max=MAX_POSES)
    candidates = pdz.integer("candidates", d.design_candidates, min=10, max=MAX_POSES)
    if candidates < views:
        raise pdz.error("candidates", f"expected at least routine.pose_design.views ({views}) "
                                      f"candidate poses, got {candidates}")
    return {"pose_design": pdz.text("method", d.pose_design, choices=POSE_DESIGNS),
            "design_views": views, "design_candidates": candidates,
            "design_max_roll_deg": pdz.number("max_roll_deg", d.design_max_roll_deg, min=0.0, max=30.0),
            "design_region": pdz.text("region", d.design_region, choices=("sphere", "box"))}


def _board_measurement(jt: Fields, default_sigma_mm: float) -> tuple[tuple[float, float] | None, float]:
    """(board_measured_mm (w, h) or None, its sigma mm) from a ``routine.joint`` section."""
    measured = None
    if jt.has("board_measured_mm"):
        w_mm, h_mm = jt.numbers("board_measured_mm", length=2, min=1.0, max=10000.0)
        measured = (float(w_mm), float(h_mm))
    return measured, jt.number("board_measured_sigma_mm", default_sigma_mm, min=1e-6, max=100.0)


def require_fixed_camera_guesses(f: Fields, settings: RoutineSettings) -> None:
    """The error of a run with a fixed camera (``camera.mount: fixed``) without its rough
    poses (``f``: the routine fields)."""
    if settings.camera_guess_T_base_cam is None:
        raise f.error("camera_guess", "missing: the fixed camera's rough pose in the base frame "
                                      "(translation_mm, rotation_deg), needed to plan the first views")
    if settings.board_mount_guess_T_flange_board is None:
        raise f.error("board_mount_guess", "missing: the board's rough pose on the flange "
                                           "(translation_mm, rotation_deg), needed to plan the first views")


def require_mount_guess(f: Fields) -> None:
    """The error of a routine run without ``routine.mount_guess`` (``f``: the routine fields)."""
    raise f.error("mount_guess", "missing: the camera's rough mount on the flange "
                                 "(translation_mm, rotation_deg), needed to plan the first moves")


def _mount_guess(m: Fields, max_mm: float = 2000.0) -> np.ndarray:
    """(4, 4) T_flange_cam, mm, from ``routine.mount_guess`` (translation_mm, rotation_deg as a
    rotation vector in degrees); the same form for ``camera_guess`` (T_base_cam, within
    ``max_mm`` of the base) and ``board_mount_guess`` (T_flange_board)."""
    from scipy.spatial.transform import Rotation

    m.unknown_keys({"translation_mm", "rotation_deg"})
    mount = np.eye(4)
    mount[:3, :3] = Rotation.from_rotvec(m.numbers("rotation_deg", length=3, min=-360.0, max=360.0),
                                         degrees=True).as_matrix()
    mount[:3, 3] = m.numbers("translation_mm", length=3, min=-max_mm, max=max_mm)
    return mount


def _compliance(jt: Fields) -> bool | tuple[int, ...]:
    """``routine.joint.compliance``: true, false, or the joints among 2 and 3 (``[2]``)."""
    value = jt.raw("compliance", False)
    if isinstance(value, bool):
        return value
    if (isinstance(value, list) and value
            and all(isinstance(j, int) and not isinstance(j, bool) and j in (2, 3) for j in value)
            and len(set(value)) == len(value)):
        return tuple(sorted(value))
    raise jt.error("compliance", f"expected true, false or a list of joints among 2 and 3 (such as [2]), "
                                 f"got {value!r}")
