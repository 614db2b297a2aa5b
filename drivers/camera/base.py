"""The abstract :class:`Camera`: what every camera backend shares, and the raw hooks it implements.

The public methods own the shared behaviour (as python-can's ``BusABC.recv`` does): open/close
bookkeeping, the capture deadline, discarding stale buffered frames after the robot settles,
bounded reconnection, logging and session recording. A backend implements only raw I/O::

    class MyCamera(Camera):
        backend = "mine"
        def _open(self) -> CameraSettings: ...        # connect, apply + verify settings
        def _close(self) -> None: ...                 # release (called once per _open)
        def _grab(self, timeout_s, step) -> RawFrame | None: ...   # one frame, or None if none yet

Each backend declares how it reads the cell's ``camera`` section in
:meth:`Camera.options_from_section` (the base reads the keys every backend shares; a backend
adds its own), which runs once, when the cell is loaded (``Cell.camera.options``); it builds
itself from the parsed cell with :meth:`Camera.from_cell`, which a backend overrides when it
needs more of the cell, as the simulated camera does.

Synopsis::

    cam = open_camera(load_cell("cells/sim-edv6007.yaml"), world=world, recorder=rec)  # armcal.drivers.cell
    with cam:
        settle = cam.now()                           # the robot is in position from here on
        frame = cam.capture(after_s=settle, step="sphere/17")
        frame.image            # (h, w) or (h, w, 3) uint8
        frame.timestamp_s      # capture instant, the camera's clock (time.monotonic()), seconds

Clock: every timestamp here is on the camera's clock, by default ``time.monotonic()`` (the
clock of V4L2 buffer timestamps on Linux, CLOCK_MONOTONIC), in seconds; ``clock=`` injects
another one (the capture deadline and host timestamps follow it).
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from armcal.calibration.vision.camera_model import MAX_IMAGE_PX
from armcal.calibration.vision.image import to_gray
from armcal.cell_config.cell import Cell
from armcal.cell_config.errors import ConnectionLostError, DriverError, DriverTimeoutError
from armcal.cell_config.fields import Fields

MAX_CONTROL_VALUE = 1e6
"""exposure, focus and gain: V4L2 control values (exposure_time_absolute counts 100 us) at most."""

log = logging.getLogger(__name__)

AUTO = "auto"

SETTINGS_KEYS = {"width", "height", "pixel_format", "accept_pixel_formats", "fps",
                 "exposure", "focus", "gain"}


@dataclass(frozen=True)
class CameraSettings:
    """Capture settings, as asked for (from the cell) or as in force (read back from the device).

    width, height:  image size in pixels.
    pixel_format:   the V4L2 fourcc on the wire, 4 characters ("MJPG", "YUYV", "BGR3").
    accept_pixel_formats: formats that may stand in for ``pixel_format`` if the device silently
                    runs one of them instead (empty: refuse anything but ``pixel_format``).
    fps:            frames per second, or None to leave the device's rate (not verified; for
                    drivers that cannot report it).
    exposure:       "auto", or manual exposure in the device's exposure_time_absolute units
                    (100 us on UVC), or None to leave the device as it is (not verified).
    focus:          "auto", or manual focus_absolute in device units, or None (leave as is).
    gain:           gain in device units, or None (leave as is).
    """

    width: int = 1920
    height: int = 1080
    pixel_format: str = "MJPG"
    accept_pixel_formats: tuple[str, ...] = ()
    fps: float | None = 30.0
    exposure: str | float | None = AUTO
    focus: str | float | None = None
    gain: float | None = None

    def __post_init__(self) -> None:
        # normalise types so settings compare equal whichever way they were built
        set_ = object.__setattr__
        set_(self, "width", int(self.width))
        set_(self, "height", int(self.height))
        if self.fps is not None:
            set_(self, "fps", float(self.fps))
        set_(self, "accept_pixel_formats", tuple(self.accept_pixel_formats))
        for name in ("exposure", "focus", "gain"):
            value = getattr(self, name)
            if value is not None and value != AUTO:
                set_(self, name, float(value))

    @classmethod
    def from_fields(cls, f: Fields) -> CameraSettings:
        """Parse a cell's ``camera.settings`` mapping; errors name the file and the key."""
        f.unknown_keys(SETTINGS_KEYS)
        fmt = f.text("pixel_format", "MJPG")
        if len(fmt) != 4:
            raise f.error("pixel_format", f"expected a 4-character fourcc such as MJPG, got {fmt!r}")
        accept = f.items("accept_pixel_formats", [])
        for i, a in enumerate(accept):
            if not isinstance(a, str) or len(a) != 4:
                raise f.error("accept_pixel_formats", f"item {i}: expected a 4-character fourcc, got {a!r}")
        return cls(
            width=f.integer("width", 1920, min=1, max=MAX_IMAGE_PX),
            height=f.integer("height", 1080, min=1, max=MAX_IMAGE_PX),
            pixel_format=fmt,
            accept_pixel_formats=tuple(accept),
            fps=None if f.raw("fps", 30.0) is None else f.number("fps", 30.0, min=0.1, max=1000.0),
            exposure=_auto_or_number(f, "exposure", AUTO),
            focus=_auto_or_number(f, "focus", None),
            gain=None if f.raw("gain", None) is None else f.number("gain", min=0.0, max=MAX_CONTROL_VALUE),
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["accept_pixel_formats"] = list(self.accept_pixel_formats)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraSettings:
        d = dict(d)
        d["accept_pixel_formats"] = tuple(d.get("accept_pixel_formats", ()))
        return cls(**d)


def _auto_or_number(f: Fields, key: str, default):
    value = f.raw(key, default)
    if value is None or value == AUTO:
        return value
    if isinstance(value, str):
        raise f.error(key, f"expected auto, a number or null, got {value!r}")
    return f.number(key, min=0.0, max=MAX_CONTROL_VALUE)


@dataclass(frozen=True)
class RawFrame:
    """What a backend's ``_grab`` returns.

    image:        (h, w) or (h, w, 3) uint8.
    timestamp_s:  the device's own capture timestamp on the camera's clock (V4L2 buffer
                  timestamp), or None when the device gives none; then the base class stamps
                  the frame with the host time and discards stale frames by count.

    A backend that already knows the frame's metadata (replay: the recorded frame) sets the
    rest; the base class then takes them as they are:

    timestamp_source: "device" or "host" (None: "device" when ``timestamp_s`` is given).
    frame_number: the frame's number (None: the camera's own count).
    settings:     the settings in force for this frame (None: those read back at open).
    discarded:    stale frames already dropped before this one.
    fresh:        the frame is known to be from after the settle instant: no stale check.
    jpeg:         the JPEG bytes the device delivered (MJPG) when ``image`` is exactly their
                  decoding through OpenCV, else None; the session recorder then stores them
                  as they are instead of encoding a PNG.
    """

    image: np.ndarray
    timestamp_s: float | None = None
    timestamp_source: str | None = None
    frame_number: int | None = None
    settings: CameraSettings | None = None
    discarded: int = 0
    fresh: bool = False
    jpeg: bytes | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class Frame:
    """One captured image with its metadata.

    image:         (h, w) uint8 gray or (h, w, 3) uint8 BGR, as the device delivered it.
    timestamp_s:   capture instant, the camera's clock (time.monotonic() by default), seconds.
    frame_number:  0, 1, 2, ... per camera (continues across reconnects and session resumes).
    settings:      the settings in force when the frame was taken (read back from the device).
    timestamp_source: "device" (buffer timestamp) or "host" (time after the grab returned).
    discarded:     how many stale frames were dropped before this one.
    step:          the caller's label for this capture (e.g. "sphere/17"), or None.
    jpeg:          the device's JPEG bytes whose decoding is ``image`` (RawFrame.jpeg), or None.
    """

    image: np.ndarray
    timestamp_s: float
    frame_number: int
    settings: CameraSettings
    timestamp_source: str = "host"
    discarded: int = 0
    step: str | None = None
    jpeg: bytes | None = field(default=None, repr=False, compare=False)

    def gray(self) -> np.ndarray:
        """The image as (h, w) uint8 gray (:func:`armcal.calibration.vision.image.to_gray`)."""
        return to_gray(self.image)

    def metadata(self) -> dict[str, Any]:
        """JSON-able metadata (everything but the pixels), as the session recorder stores it."""
        return {
            "frame_number": self.frame_number,
            "timestamp_s": self.timestamp_s,
            "timestamp_source": self.timestamp_source,
            "discarded": self.discarded,
            "step": self.step,
            "shape": list(self.image.shape),
            "settings": self.settings.to_dict(),
        }


class Camera(ABC):
    """Abstract camera. Subclasses implement ``_open``, ``_close`` and ``_grab``.

    settings:           the settings asked for (CameraSettings).
    capture_timeout_s:  capture() raises DriverTimeoutError when no acceptable frame arrives
                        within this time (s).
    stale_frames:       after a settle instant, frames to drop when the device gives no usable
                        buffer timestamp (count fallback).
    reconnect_attempts, reconnect_delay_s: when the device disappears, reopen at most this many
                        times, this far apart, before raising ConnectionLostError.
    recorder:           a SessionRecorder (or anything with ``record_frame(meta, image)``);
                        every delivered frame goes to it, from :meth:`capture` only.
    first_frame_number: number of the first frame (a resumed session continues its count).
    sleep:              injectable sleep(seconds) used between reconnect attempts.
    clock:              injectable monotonic clock, seconds: the capture deadline, host
                        timestamps, and the clock ``after_s`` is on.
    """

    backend: ClassVar[str] = "abstract"

    def __init__(self, settings: CameraSettings | None = None, *, capture_timeout_s: float = 2.0,
                 stale_frames: int = 2, reconnect_attempts: int = 3, reconnect_delay_s: float = 0.5,
                 recorder: Any = None, first_frame_number: int = 0, name: str = "camera",
                 sleep: Callable[[float], None] = time.sleep, clock: Callable[[], float] = time.monotonic):
        self.settings = settings or CameraSettings()
        self.capture_timeout_s = float(capture_timeout_s)
        self.stale_frames = int(stale_frames)
        self.reconnect_attempts = int(reconnect_attempts)
        self.reconnect_delay_s = float(reconnect_delay_s)
        self.recorder = recorder
        self.name = name
        self._sleep = sleep
        self._clock = clock
        self._next_frame_number = int(first_frame_number)
        self._grabs = 0
        self._reconnects = 0
        self._in_force: CameraSettings | None = None
        self._is_open = False

    COMMON_KEYS: ClassVar[set[str]] = {"backend", "model", "settings", "capture_timeout_s", "stale_frames",
                                       "reconnect_attempts", "reconnect_delay_s", "mount"}
    """``mount`` (flange or fixed) is the cell's, not a constructor keyword (cell_config/cell.py)."""
    BACKEND_KEYS: ClassVar[set[str]] = set()

    COMMON_OPTIONS: ClassVar[tuple[str, ...]] = ("settings", "capture_timeout_s", "stale_frames",
                                                 "reconnect_attempts", "reconnect_delay_s")
    """The constructor keywords :meth:`common_options` reads (every backend's)."""

    @classmethod
    def from_cell(cls, cell: Cell, *, world: Any = None, replayer: Any = None, **kwargs: Any) -> Camera:
        """This backend built from the cell's parsed ``camera`` section (not opened).

        world, replayer: the simulated world and the session replayer, for the backends that
            need them (simulated, replay); the others ignore them.
        kwargs: constructor keywords (recorder, first_frame_number, sleep, clock, ...).
        """
        options = cls.section_options(cell)
        options.update(kwargs)
        return cls(**options)

    @classmethod
    def section_options(cls, cell: Cell) -> dict[str, Any]:
        """The parsed section's constructor keywords for this class: all of them when the
        section names this backend, else only the keys every backend shares (the section's
        own keys are the other backend's: a replay of a V4L2 recording, say)."""
        section = cell.require_camera()
        if section.backend == cls.backend:
            return dict(section.options)
        return {k: v for k, v in section.options.items() if k in cls.COMMON_OPTIONS}

    @classmethod
    def options_from_section(cls, f: Fields) -> dict[str, Any]:
        """Constructor keywords from the cell's ``camera`` section, read once when the cell
        is loaded; backends add their own keys to these."""
        return cls.common_options(f)

    @classmethod
    def common_options(cls, f: Fields, *, strict: bool = True) -> dict[str, Any]:
        """Constructor keywords from a cell's ``camera`` section (keys shared by all backends).

        strict: refuse keys that neither all backends nor this one know (a typo).
        """
        if strict:
            f.unknown_keys(cls.COMMON_KEYS | cls.BACKEND_KEYS)
        settings = CameraSettings.from_fields(f.sub("settings")) if f.has("settings") else CameraSettings()
        return {
            "settings": settings,
            "capture_timeout_s": f.number("capture_timeout_s", 2.0, min=0.01, max=60.0),
            "stale_frames": f.integer("stale_frames", 2, min=0, max=100),
            "reconnect_attempts": f.integer("reconnect_attempts", 3, min=0, max=100),
            "reconnect_delay_s": f.number("reconnect_delay_s", 0.5, min=0.0, max=60.0),
        }

    # ----------------------------------------------------------------- lifecycle
    @property
    def is_open(self) -> bool:
        return self._is_open

    @property
    def settings_in_force(self) -> CameraSettings:
        """Settings the device runs (read back and verified when opening)."""
        if self._in_force is None:
            raise DriverError(f"{self.name}: not open")
        return self._in_force

    def open(self) -> Camera:
        """Connect and apply the settings; a second call does nothing. Returns self."""
        if self._is_open:
            return self
        self._in_force = self._open()
        self._is_open = True
        log.info("%s (%s) open: %s", self.name, self.backend, self._in_force)
        return self

    def close(self) -> None:
        """Release the device; safe to call any number of times."""
        if not self._is_open:
            return
        self._is_open = False
        try:
            self._close()
        finally:
            log.info("%s (%s) closed", self.name, self.backend)

    def __enter__(self) -> Camera:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- capture
    def now(self) -> float:
        """The camera's clock now, seconds: take the settle instant ``after_s`` with it."""
        return self._clock()

    def capture(self, *, after_s: float | None = None, step: str | None = None,
                timeout_s: float | None = None) -> Frame:
        """Return the next frame taken after ``after_s`` (the camera's clock, seconds).

        after_s: the instant the scene became valid (robot settled). Frames captured before it
            are stale and dropped: by the device's buffer timestamp where the backend gives
            one, else the first ``stale_frames`` frames. None: take the next frame.
        step: a label stored with the frame (the routine's step and pose); replay checks it.
        timeout_s: overrides ``capture_timeout_s`` for this call.

        Raises DriverTimeoutError when no acceptable frame arrives in time, ConnectionLostError
        when the device disappears and does not come back.
        """
        if not self._is_open:
            raise DriverError(f"{self.name}: capture() on a camera that is not open")
        timeout = self.capture_timeout_s if timeout_s is None else float(timeout_s)
        deadline = self._clock() + timeout
        discarded = 0
        while True:
            remaining = deadline - self._clock()
            if remaining <= 0:
                raise DriverTimeoutError(
                    f"{self.name}: no {'fresh ' if after_s is not None else ''}frame within "
                    f"{timeout:g} s ({discarded} stale frames dropped)")
            raw = self._grab_reconnecting(remaining, step)
            if raw is None:
                continue
            host_time = self._clock()
            if after_s is not None and not raw.fresh and self._is_stale(raw, after_s, discarded):
                discarded += 1
                continue
            break
        if raw.settings is not None:
            self._in_force = raw.settings
        if raw.timestamp_source is not None:
            source = raw.timestamp_source
        else:
            source = "device" if raw.timestamp_s is not None else "host"
        number = self._next_frame_number if raw.frame_number is None else raw.frame_number
        frame = Frame(image=raw.image, timestamp_s=raw.timestamp_s if raw.timestamp_s is not None else host_time,
                      frame_number=number, settings=self.settings_in_force,
                      timestamp_source=source, discarded=discarded + raw.discarded, step=step,
                      jpeg=raw.jpeg)
        self._next_frame_number = number + 1
        log.debug("%s frame %d step=%s discarded=%d", self.name, frame.frame_number, step, frame.discarded)
        if self.recorder is not None:
            if frame.jpeg is not None:      # stored as delivered: no PNG to encode
                self.recorder.record_frame(frame.metadata(), frame.image, jpeg=frame.jpeg)
            else:
                self.recorder.record_frame(frame.metadata(), frame.image)
        return frame

    def _is_stale(self, raw: RawFrame, after_s: float, discarded: int) -> bool:
        if raw.timestamp_s is not None:
            return raw.timestamp_s <= after_s
        return discarded < self.stale_frames

    def _grab_reconnecting(self, timeout_s: float, step: str | None) -> RawFrame | None:
        self._grabs += 1
        try:
            return self._grab(timeout_s, step)
        except ConnectionLostError as exc:
            log.warning("%s: %s; reconnecting", self.name, exc)
            self._reconnect(exc)
            return None

    def _reconnect(self, cause: Exception) -> None:
        try:
            self._close()
        except Exception:  # the device is gone; releasing it may fail too
            log.debug("%s: release after loss failed", self.name, exc_info=True)
        last: Exception = cause
        for attempt in range(1, self.reconnect_attempts + 1):
            self._sleep(self.reconnect_delay_s)
            try:
                self._in_force = self._open()
                self._reconnects += 1
                log.info("%s: reconnected (attempt %d)", self.name, attempt)
                return
            except ConnectionLostError as exc:
                last = exc
                log.warning("%s: reconnect attempt %d/%d failed: %s", self.name, attempt,
                            self.reconnect_attempts, exc)
            except BaseException:
                # back, but wrong (e.g. SettingsMismatch after re-plugging another camera)
                self._is_open = False
                raise
        self._is_open = False
        raise ConnectionLostError(
            f"{self.name}: device lost and not back after {self.reconnect_attempts} attempts: {last}") from cause

    @property
    def grab_count(self) -> int:
        """Raw grabs since construction, stale ones included."""
        return self._grabs

    @property
    def reconnect_count(self) -> int:
        """Successful reopenings after a lost device since construction."""
        return self._reconnects

    # ----------------------------------------------------------------- backend hooks
    @abstractmethod
    def _open(self) -> CameraSettings:
        """Connect, apply ``self.settings``, verify them; return the settings in force.

        Raise ConnectionLostError if the device is absent (the base retries on reconnect),
        SettingsMismatch if it runs other settings than asked.
        """

    @abstractmethod
    def _close(self) -> None:
        """Release the device."""

    @abstractmethod
    def _grab(self, timeout_s: float, step: str | None) -> RawFrame | None:
        """One frame, or None if none arrived (the base loops until its deadline).

        step: the caller's label of this capture (a live device ignores it; replay checks it
        against the recording). Raise ConnectionLostError when the device has gone away. May
        block at most about ``timeout_s``.
        """


def with_settings(settings: CameraSettings, **changes) -> CameraSettings:
    """A copy of ``settings`` with some fields changed (what a backend read back)."""
    return replace(settings, **changes)


__all__ = ["AUTO", "Camera", "CameraSettings", "Frame", "RawFrame", "with_settings"]
