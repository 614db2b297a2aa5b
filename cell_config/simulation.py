"""The ``simulation`` section of a cell: the simulated world and its error sources (docs/simulation.md).

Parsed once with the rest of the cell (``Cell.simulation``); ``drivers/sim/world.py``
builds the world from it and ``drivers/camera/simulated.py`` takes its ``image`` options.

A value written as ``[lo, hi]`` is a :class:`Drawn` range: the world draws it uniformly with
the cell's seed (:func:`draw`), one draw per value whichever form is given, so the draws after
it do not depend on the form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armcal.calibration.vision.marks import MarkGeometry

from .fields import Fields

SIMULATION_KEYS = {"seed", "serve", "error_set", "board_centre_base_mm", "board_yaw_deg",
                   "board_tilt_deg", "flange_cam", "joint_noise_deg", "settle_time_s", "image",
                   "time_scale", "start_joints_deg", "max_speed_deg_s", "watchdog_s",
                   "print", "camera_error", "arm", "render_processes", "base_cam", "flange_board",
                   "scale_bar"}
FLANGE_CAMERA_KEYS = ("flange_cam", "board_centre_base_mm", "board_yaw_deg", "board_tilt_deg")
"""Placement keys of a camera on the flange (the board lying in the cell)."""
FIXED_CAMERA_KEYS = ("base_cam", "flange_board")
"""Placement keys of a fixed camera (``camera.mount: fixed``), both required then."""
"""Keys of a cell's ``simulation`` section (``image`` and ``render_processes`` belong to the
simulated camera)."""
PRINT_KEYS = {"scale_x_pct", "scale_y_pct", "bow_x_mm", "bow_y_mm", "twist_mm", "waviness"}
CAMERA_ERROR_KEYS = {"fx_pct", "fy_pct", "cx_px", "cy_px", "k1_pct"}
ARM_KEYS = {"repeatability_deg", "backlash_deg", "encoder_resolution_deg", "gravity_compliance_deg",
            "link_masses_kg", "payload_kg", "thermal"}
SCALE_BAR_KEYS = {"centre_mm", "yaw_deg", "length_mm", "width_mm", "height_mm", "distance_mm",
                  "marker_mm", "cross_mm", "offset_mm", "ids"}
IMAGE_KEYS = {"blur_px", "noise_sigma", "vignetting", "exposure", "marks", "exposure_jitter", "jpeg_quality"}
SERVE = ("modbus", "serial", "both", "ur")

Drawn = float | tuple[float, float] | None
"""A number as given, a range ``(lo, hi)`` to draw from, or None (the key left out: the default)."""


def draw(value: Drawn, default: float, rng: np.random.Generator) -> float:
    """``value`` as a number: drawn uniformly in a range, the default when None. Always one
    draw from ``rng``, whichever form (the draws after it stay the same)."""
    u = float(rng.uniform())
    if value is None:
        return float(default)
    if isinstance(value, tuple):
        lo, hi = value
        return lo + u * (hi - lo)
    return float(value)


def drawn(f: Fields, key: str, *, min: float | None = None, max: float | None = None) -> Drawn:
    """The key as a :class:`Drawn`: a finite number in [min, max], or ``[lo, hi]`` with
    lo <= hi both in it; None when absent."""
    value = f.raw(key, None)
    if value is None:
        return None
    if isinstance(value, list):
        lo, hi = f.numbers(key, length=2, min=min, max=max)
        if lo > hi:
            raise f.error(key, f"a range [lo, hi] needs lo <= hi, got {value!r}")
        return (lo, hi)
    return f.number(key, min=min, max=max)


def _section(f: Fields, key: str, allowed: set[str]) -> Fields:
    """The sub-mapping ``key`` (empty when absent), its keys checked."""
    sub = f.sub(key) if f.has(key) else Fields({}, f.source, f.where(key))
    sub.unknown_keys(allowed)
    return sub


@dataclass(frozen=True)
class PrintSection:
    """``simulation.print``: the print's deviations from the layout (percent, mm)."""

    scale_x_pct: Drawn = None
    scale_y_pct: Drawn = None
    bow_x_mm: Drawn = None
    bow_y_mm: Drawn = None
    twist_mm: Drawn = None
    waviness_amplitude_mm: Drawn = None
    waviness_wavelength_mm: Drawn = None

    @classmethod
    def from_section(cls, p: Fields) -> PrintSection:
        w = _section(p, "waviness", {"amplitude_mm", "wavelength_mm"})
        return cls(drawn(p, "scale_x_pct", min=-5, max=5), drawn(p, "scale_y_pct", min=-5, max=5),
                   drawn(p, "bow_x_mm", min=-20, max=20), drawn(p, "bow_y_mm", min=-20, max=20),
                   drawn(p, "twist_mm", min=-20, max=20), drawn(w, "amplitude_mm", min=0, max=5),
                   drawn(w, "wavelength_mm", min=10, max=10000))


@dataclass(frozen=True)
class ScaleBarSection:
    """``simulation.scale_bar``: a loose scale bar lying on the board (mm, deg; docs/simulation.md).

    centre_mm: (x, y) board point under its middle, None: 70 mm below the board's centre
    (+y). distance_mm: the TRUE distance between its two marks' centres. ids: the marks'
    ArUco ids (DICT_4X4_50). mark: how the marks are printed (``marker_mm``, ``cross_mm``,
    ``offset_mm``; cell_config/scale_references.py reads them for both sections)."""

    centre_mm: tuple[float, float] | None = None
    yaw_deg: float = 2.0
    length_mm: float = 590.0
    width_mm: float = 30.0
    height_mm: float = 12.0
    distance_mm: float = 480.0
    ids: tuple[int, int] = (3, 7)
    mark: MarkGeometry = MarkGeometry()

    @classmethod
    def from_section(cls, b: Fields) -> ScaleBarSection:
        from .scale_references import read_mark_geometry

        d = cls()
        centre: tuple[float, float] | None = None
        if b.has("centre_mm"):
            x, y = b.numbers("centre_mm", length=2, min=-5000.0, max=5000.0)
            centre = (float(x), float(y))
        values = b.numbers("ids", list(d.ids), length=2, min=0, max=49)
        ids = (int(values[0]), int(values[1]))
        if ids[0] == ids[1] or any(v != int(v) for v in values):
            raise b.error("ids", f"expected two different whole marker ids 0..49, got {list(values)}")
        mark = read_mark_geometry(b)
        bar = cls(centre, b.number("yaw_deg", d.yaw_deg, min=-360.0, max=360.0),
                  b.number("length_mm", d.length_mm, min=10.0, max=5000.0),
                  b.number("width_mm", d.width_mm, min=5.0, max=500.0),
                  b.number("height_mm", d.height_mm, min=0.5, max=200.0),
                  b.number("distance_mm", d.distance_mm, min=10.0, max=5000.0), ids, mark)
        need = bar.distance_mm / 2 + abs(mark.offset_mm) + mark.marker_mm / 2
        if bar.length_mm / 2 < need:
            raise b.error("length_mm", f"the marks do not fit on a {bar.length_mm:g} mm bar: expected at "
                                       f"least {2 * need:g} mm (the marks' distance, offsets and markers)")
        if bar.width_mm < max(mark.marker_mm, 2 * mark.cross_mm):
            raise b.error("width_mm", f"the marks do not fit on a {bar.width_mm:g} mm wide bar: expected at "
                                      f"least {max(mark.marker_mm, 2 * mark.cross_mm):g} mm")
        return bar


@dataclass(frozen=True)
class ArmSection:
    """``simulation.arm``: the simulated arm's error sources (deg, kg, ppm, moves).

    backlash_deg: one value for every joint (a range: one draw per joint).
    gravity_joint2_deg, gravity_joint3_deg: ``gravity_compliance_deg.joint2`` and ``.joint3``,
    deflection at full torque, never negative.
    link_masses_kg: (6,) or None for the simulator's default.
    """

    repeatability_deg: Drawn = None
    backlash_deg: Drawn = None
    encoder_resolution_deg: float = 0.0
    gravity_joint2_deg: Drawn = None
    gravity_joint3_deg: Drawn = None
    link_masses_kg: tuple[float, ...] | None = None
    payload_kg: float = 1.0
    thermal_growth_ppm: Drawn = None
    thermal_time_constant_moves: float = 100.0

    @classmethod
    def from_section(cls, a: Fields) -> ArmSection:
        g = _section(a, "gravity_compliance_deg", {"joint2", "joint3"})
        th = _section(a, "thermal", {"growth_ppm", "time_constant_moves"})
        masses = a.numbers("link_masses_kg", length=6, min=0.0, max=10000.0) if a.has("link_masses_kg") else None
        g2, g3 = drawn(g, "joint2", min=-1, max=1), drawn(g, "joint3", min=-1, max=1)
        # compliance signs are kept out of the range check: a negative value deflects against
        # the torque (a mis-signed model), which the simulated arm refuses
        for key, value in (("joint2", g2), ("joint3", g3)):
            if value is not None and min(value if isinstance(value, tuple) else (value,)) < 0:
                raise g.error(key, "expected a non-negative deflection")
        return cls(drawn(a, "repeatability_deg", min=0, max=1), drawn(a, "backlash_deg", min=0, max=1),
                   a.number("encoder_resolution_deg", 0.0, min=0.0, max=1.0), g2, g3,
                   None if masses is None else tuple(masses),
                   a.number("payload_kg", 1.0, min=0.0, max=10000.0),
                   drawn(th, "growth_ppm", min=0, max=1000),
                   th.number("time_constant_moves", 100.0, min=1e-6, max=1e6))


@dataclass(frozen=True)
class CameraErrorSection:
    """``simulation.camera_error``: how far the cell's ``camera.model`` is from the TRUE
    intrinsics the images are rendered with (percent, px); ``fy_pct`` None: as ``fx_pct``."""

    fx_pct: Drawn = None
    fy_pct: Drawn = None
    cx_px: Drawn = None
    cy_px: Drawn = None
    k1_pct: Drawn = None

    @classmethod
    def from_section(cls, c: Fields) -> CameraErrorSection:
        return cls(drawn(c, "fx_pct", min=-20, max=20), drawn(c, "fy_pct", min=-20, max=20),
                   drawn(c, "cx_px", min=-100, max=100), drawn(c, "cy_px", min=-100, max=100),
                   drawn(c, "k1_pct", min=-100, max=100))


@dataclass(frozen=True)
class ImageSection:
    """``simulation.image``: what the simulated camera adds to a rendered frame (px, grey
    levels, fractions); ``jpeg_quality`` None: frames are not JPEG-compressed."""

    blur_px: float = 0.0
    noise_sigma: float = 0.0
    vignetting: float = 0.0
    exposure: float = 1.0
    marks: bool = True
    exposure_jitter: float = 0.0
    jpeg_quality: int | None = None

    @classmethod
    def from_section(cls, f: Fields) -> ImageSection:
        f.unknown_keys(IMAGE_KEYS)
        quality = f.raw("jpeg_quality", None)
        return cls(f.number("blur_px", 0.0, min=0, max=100), f.number("noise_sigma", 0.0, min=0, max=255),
                   f.number("vignetting", 0.0, min=0, max=1), f.number("exposure", 1.0, min=0, max=100),
                   f.flag("marks", True), f.number("exposure_jitter", 0.0, min=0, max=0.5),
                   None if quality is None else f.integer("jpeg_quality", min=1, max=100))

    def render_options(self) -> dict[str, Any]:
        """The simulated camera's constructor keywords."""
        return {"blur_px": self.blur_px, "noise_sigma": self.noise_sigma, "vignetting": self.vignetting,
                "exposure": self.exposure, "marks": self.marks, "exposure_jitter": self.exposure_jitter,
                "jpeg_quality": self.jpeg_quality}


@dataclass(frozen=True)
class SimulationSection:
    """A cell's ``simulation`` section (docs/cell-format.md); lengths mm, angles deg, times s.

    serve: what the simulated controller serves (its default follows ``controller.backend``).
    error_set: (length_sigma_mm, angle_sigma_deg) of the arm's drawn geometry error, or None
        (the true arm is the nominal one).
    flange_cam: (translation_mm, rotation_deg as a rotation vector) of the true mount, or None.
    board_centre_base_mm, start_joints_deg: given placement, or None (derived from the reach).
    image, image_given: the camera's image options, and the mapping as written (the report's).
    render_processes: the simulated camera's worker processes, None: its default.
    """

    seed: int = 0
    serve: str = "modbus"
    error_set: tuple[float, float] | None = None
    board_yaw_deg: float = 0.0
    board_tilt_deg: float = 0.0
    flange_cam: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    board_centre_base_mm: tuple[float, ...] | None = None
    start_joints_deg: tuple[float, ...] | None = None
    time_scale: float = 1.0
    settle_time_s: float = 0.05
    joint_noise_deg: float = 0.0
    max_speed_deg_s: float = 250.0
    watchdog_s: float = 0.0
    print: PrintSection | None = None
    arm: ArmSection = field(default_factory=ArmSection)
    camera_error: CameraErrorSection = field(default_factory=CameraErrorSection)
    image: ImageSection | None = None
    image_given: dict[str, Any] = field(default_factory=dict)
    render_processes: int | None = None
    base_cam: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    """A fixed camera's TRUE pose in the base frame (translation_mm, rotation_deg), or None."""
    flange_board: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    """The TRUE pose of the board on the flange with a fixed camera, or None."""
    scale_bar: ScaleBarSection | None = None
    source: str = ""

    def error(self, key: str, message: str) -> Any:
        """A ConfigError naming the cell and ``simulation.<key>``."""
        return Fields({}, self.source, "simulation").error(key, message)

    @classmethod
    def from_section(cls, f: Fields, controller_backend: str | None,
                     camera_mount: str = "flange") -> SimulationSection:
        """``camera_mount``: the cell's ``camera.mount``; a fixed camera needs ``base_cam`` and
        ``flange_board`` and refuses the flange camera's placement keys, and the other way round."""
        f.unknown_keys(SIMULATION_KEYS)
        _check_placement_keys(f, camera_mount)
        error_set = None
        if f.has("error_set"):
            e = f.sub("error_set")
            e.unknown_keys({"length_sigma_mm", "angle_sigma_deg"})
            error_set = (e.number("length_sigma_mm", 0.0, min=0.0, max=100.0),
                         e.number("angle_sigma_deg", 0.0, min=0.0, max=10.0))
        flange_cam = _pose(f, "flange_cam")
        centre = (tuple(f.numbers("board_centre_base_mm", length=3, min=-10000.0, max=10000.0))
                  if f.has("board_centre_base_mm") else None)
        start = (tuple(f.numbers("start_joints_deg", length=6, min=-3600.0, max=3600.0))
                 if f.has("start_joints_deg") else None)
        print_section = _section(f, "print", PRINT_KEYS)
        image = ImageSection.from_section(f.sub("image")) if f.has("image") else None
        return cls(
            seed=f.integer("seed", 0, min=0, max=2 ** 63 - 1),
            serve=f.text("serve", "ur" if controller_backend == "ur" else "modbus", choices=SERVE),
            error_set=error_set,
            board_yaw_deg=f.number("board_yaw_deg", 0.0, min=-360.0, max=360.0),
            board_tilt_deg=f.number("board_tilt_deg", 0.0, min=-90.0, max=90.0),
            flange_cam=flange_cam, board_centre_base_mm=centre, start_joints_deg=start,
            time_scale=f.number("time_scale", 1.0, min=1e-3, max=1e4),
            settle_time_s=f.number("settle_time_s", 0.05, min=0.0, max=60.0),
            joint_noise_deg=f.number("joint_noise_deg", 0.0, min=0.0, max=10.0),
            max_speed_deg_s=f.number("max_speed_deg_s", 250.0, min=0.1, max=3600.0),
            watchdog_s=f.number("watchdog_s", 0.0, min=0.0, max=3600.0),
            print=PrintSection.from_section(print_section) if f.has("print") else None,
            arm=ArmSection.from_section(_section(f, "arm", ARM_KEYS)),
            camera_error=CameraErrorSection.from_section(_section(f, "camera_error", CAMERA_ERROR_KEYS)),
            image=image, image_given=dict(f.raw("image", {}) or {}),
            render_processes=(f.integer("render_processes", min=0, max=64)
                              if f.has("render_processes") else None),
            base_cam=_pose(f, "base_cam", 10000.0), flange_board=_pose(f, "flange_board"),
            scale_bar=(ScaleBarSection.from_section(_section(f, "scale_bar", SCALE_BAR_KEYS))
                       if f.has("scale_bar") else None),
            source=f.source,
        )


def _pose(f: Fields, key: str, max_mm: float = 2000.0) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """``key`` as (translation_mm (3,), rotation_deg (3,) a rotation vector), None when absent."""
    if not f.has(key):
        return None
    p = f.sub(key)
    p.unknown_keys({"translation_mm", "rotation_deg"})
    return (tuple(p.numbers("translation_mm", length=3, min=-max_mm, max=max_mm)),
            tuple(p.numbers("rotation_deg", length=3, min=-360.0, max=360.0)))


def _check_placement_keys(f: Fields, camera_mount: str) -> None:
    """ConfigError naming the key when the placement keys are another mount's."""
    if camera_mount == "fixed":
        for key in FLANGE_CAMERA_KEYS:
            if f.has(key):
                raise f.error(key, "places a camera on the flange, but camera.mount is fixed: "
                                   "give simulation.base_cam and simulation.flange_board instead")
        for key in FIXED_CAMERA_KEYS:
            if not f.has(key):
                raise f.error(key, "missing: camera.mount is fixed, so the simulated world needs "
                                   "the camera's pose in the base frame (base_cam) and the board's on "
                                   "the flange (flange_board), each {translation_mm, rotation_deg}")
    else:
        for key in FIXED_CAMERA_KEYS:
            if f.has(key):
                raise f.error(key, "is for a fixed camera (camera.mount: fixed), but the camera "
                                   "is on the flange: give simulation.flange_cam instead")
