"""A V4L2 (Linux UVC and other) camera through OpenCV's ``VideoCapture(path, cv2.CAP_V4L2)``.

Cell section (docs/drivers-camera.md)::

    camera:
      backend: v4l2
      device: /dev/v4l/by-id/usb-046d_HD_Pro_Webcam_C920-video-index0   # or /dev/video0
      settings: {width: 1920, height: 1080, pixel_format: MJPG, fps: 30, exposure: 156, focus: 0}

What it does, in order, when opening:

1. open the device by path (a /dev/v4l/by-id/ symlink is resolved, so the name survives
   re-plugging into another port);
2. set CAP_PROP_FOURCC FIRST (the pixel format decides which sizes and rates exist), then
   FRAME_WIDTH, FRAME_HEIGHT (OpenCV applies the size once both are set), then FPS;
3. manual exposure: CAP_PROP_AUTO_EXPOSURE = 1 (V4L2 menu "manual") and only then
   CAP_PROP_EXPOSURE (exposure_time_absolute, 100 us units on UVC); auto: AUTO_EXPOSURE = 3
   (aperture priority, the auto mode UVC cameras offer). Focus: CAP_PROP_AUTOFOCUS = 0 before
   CAP_PROP_FOCUS (focus_absolute); auto: AUTOFOCUS = 1. Then CAP_PROP_GAIN;
4. read EVERY setting back and refuse to run (SettingsMismatch naming the setting, asked vs
   got) when the device silently runs something else. A device that accepts MJPG but streams
   YUYV (vivid does) is caught here, unless ``accept_pixel_formats`` lists what it fell back to.

OpenCV's V4L2 backend reports raw device values (range normalisation is off by default since
4.x, env OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED) and gives the V4L2 buffer timestamp
(CLOCK_MONOTONIC, i.e. time.monotonic()) as CAP_PROP_POS_MSEC, which the base class uses to
drop frames buffered before the robot settled. CAP_PROP_READ_TIMEOUT_MSEC is not implemented
for V4L2; a stalled grab blocks for OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT seconds (10 by default),
so this module sets that to 1 s unless the user chose otherwise, and the base class's capture
deadline does the rest.
"""

from __future__ import annotations

import logging
import math
import os
import time
from pathlib import Path
from typing import Any, ClassVar

from armcal.cell_config.errors import ConnectionLostError, SettingsMismatch
from armcal.cell_config.fields import Fields

from .base import AUTO, Camera, CameraSettings, RawFrame, with_settings

# Read once by OpenCV on the first blocked grab; must be in the environment before that.
os.environ.setdefault("OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT", "1")

import cv2  # noqa: E402  (after the environment default above)

log = logging.getLogger(__name__)

AUTO_EXPOSURE_MANUAL = 1  # V4L2_EXPOSURE_MANUAL
AUTO_EXPOSURE_AUTO = 3    # V4L2_EXPOSURE_APERTURE_PRIORITY
FPS_RELATIVE_TOLERANCE = 0.01
CONTROL_TOLERANCE = 0.5   # device controls are integers; OpenCV returns them as floats


def fourcc_to_str(code: float) -> str:
    """CAP_PROP_FOURCC (a float holding 4 packed bytes) as text, "MJPG"."""
    c = int(code)
    return "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4))


def fourcc_code(text: str) -> int:
    """"MJPG" as the packed integer CAP_PROP_FOURCC takes."""
    code: int = cv2.VideoWriter.fourcc(*text)
    return code


class V4L2Camera(Camera):
    """V4L2 camera via OpenCV. See the module docstring for the order of settings and checks.

    device: /dev/videoN or a /dev/v4l/by-id/... path.
    buffers: V4L2 buffer count (CAP_PROP_BUFFERSIZE) or None to keep OpenCV's (4).
    reopen_after_failed_grabs: this many failed grabs in a row with the device node still
        present (a streaming error, or a stream stalled for that many select timeouts) are
        treated like a lost device: released and reopened (bounded by the base class).
    """

    backend: ClassVar[str] = "v4l2"
    BACKEND_KEYS: ClassVar[set[str]] = {"device", "buffers", "reopen_after_failed_grabs"}

    def __init__(self, device: str = "/dev/video0", settings: CameraSettings | None = None, *,
                 buffers: int | None = None, reopen_after_failed_grabs: int = 3, **kw):
        super().__init__(settings, name=kw.pop("name", f"v4l2 {device}"), **kw)
        self.device = str(device)
        self.buffers = buffers
        self.reopen_after_failed_grabs = int(reopen_after_failed_grabs)
        self._failed_grabs = 0
        self._cap: cv2.VideoCapture | None = None
        self.set_calls: list[tuple[int, float]] = []  # (property, value) in the order sent

    @classmethod
    def options_from_section(cls, f: Fields) -> dict[str, Any]:
        opts = cls.common_options(f)
        buffers = f.raw("buffers", None)
        opts.update(device=f.text("device", "/dev/video0"),
                    buffers=None if buffers is None else f.integer("buffers", min=1, max=10),
                    reopen_after_failed_grabs=f.integer("reopen_after_failed_grabs", 3, min=1, max=1000))
        return opts

    # ------------------------------------------------------------------ raw I/O
    def _resolved_path(self) -> str:
        p = Path(self.device)
        if not p.exists():
            raise ConnectionLostError(f"{self.device}: no such device")
        return str(p.resolve())

    def _open(self) -> CameraSettings:
        path = self._resolved_path()
        cap = cv2.VideoCapture(path, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise ConnectionLostError(f"{self.device}: cannot open as a V4L2 capture device")
        try:
            in_force = self._apply(cap)
        except BaseException:
            cap.release()
            raise
        self._cap = cap
        self._failed_grabs = 0
        return in_force

    def _apply(self, cap) -> CameraSettings:
        s = self.settings
        if self.buffers is not None:
            self._set(cap, "buffers", cv2.CAP_PROP_BUFFERSIZE, self.buffers)
        # Order matters: the format decides which sizes exist, the size which rates.
        self._set(cap, "pixel_format", cv2.CAP_PROP_FOURCC, fourcc_code(s.pixel_format))
        self._set(cap, "width", cv2.CAP_PROP_FRAME_WIDTH, s.width)
        self._set(cap, "height", cv2.CAP_PROP_FRAME_HEIGHT, s.height)
        if s.fps is not None:
            self._set(cap, "fps", cv2.CAP_PROP_FPS, s.fps)
        if s.exposure == AUTO:
            self._set(cap, "exposure", cv2.CAP_PROP_AUTO_EXPOSURE, AUTO_EXPOSURE_AUTO)
        elif s.exposure is not None:
            self._set(cap, "exposure", cv2.CAP_PROP_AUTO_EXPOSURE, AUTO_EXPOSURE_MANUAL)
            self._set(cap, "exposure", cv2.CAP_PROP_EXPOSURE, float(s.exposure))
        if s.focus == AUTO:
            self._set(cap, "focus", cv2.CAP_PROP_AUTOFOCUS, 1)
        elif s.focus is not None:
            self._set(cap, "focus", cv2.CAP_PROP_AUTOFOCUS, 0)
            self._set(cap, "focus", cv2.CAP_PROP_FOCUS, float(s.focus))
        if s.gain is not None:
            self._set(cap, "gain", cv2.CAP_PROP_GAIN, s.gain)
        return self._verify(cap)

    def _set(self, cap, name: str, prop: int, value: float) -> None:
        # The return value is not trusted either way (vivid returns True for MJPG and streams
        # another format); the read-back in _verify decides.
        ok = cap.set(prop, float(value))
        self.set_calls.append((prop, float(value)))
        if not ok:
            log.warning("%s: setting %s = %r was refused; checking what the device runs", self.device, name, value)

    def _verify(self, cap) -> CameraSettings:
        """Read every setting back; SettingsMismatch on the first one that differs."""
        s = self.settings
        got: dict[str, Any] = {}
        fmt = fourcc_to_str(cap.get(cv2.CAP_PROP_FOURCC))
        if fmt != s.pixel_format and fmt not in s.accept_pixel_formats:
            raise self._mismatch("pixel_format", s.pixel_format, fmt,
                                 "; list it in camera.settings.accept_pixel_formats to accept it")
        got["pixel_format"] = fmt
        for name, prop in (("width", cv2.CAP_PROP_FRAME_WIDTH), ("height", cv2.CAP_PROP_FRAME_HEIGHT)):
            value = cap.get(prop)
            if int(round(value)) != getattr(s, name):
                raise self._mismatch(name, getattr(s, name), value)
            got[name] = int(round(value))
        if s.fps is not None:
            fps = cap.get(cv2.CAP_PROP_FPS)
            if not (fps > 0 and math.isclose(fps, s.fps, rel_tol=FPS_RELATIVE_TOLERANCE)):
                raise self._mismatch("fps", s.fps, fps)
            got["fps"] = float(fps)
        if s.exposure == AUTO:
            self._expect(cap, "exposure (auto mode)", cv2.CAP_PROP_AUTO_EXPOSURE, AUTO_EXPOSURE_AUTO)
        elif s.exposure is not None:
            self._expect(cap, "exposure (auto mode)", cv2.CAP_PROP_AUTO_EXPOSURE, AUTO_EXPOSURE_MANUAL)
            got["exposure"] = self._expect(cap, "exposure", cv2.CAP_PROP_EXPOSURE, float(s.exposure))
        if s.focus == AUTO:
            self._expect(cap, "focus (autofocus)", cv2.CAP_PROP_AUTOFOCUS, 1)
        elif s.focus is not None:
            self._expect(cap, "focus (autofocus)", cv2.CAP_PROP_AUTOFOCUS, 0)
            got["focus"] = self._expect(cap, "focus", cv2.CAP_PROP_FOCUS, float(s.focus))
        if s.gain is not None:
            got["gain"] = self._expect(cap, "gain", cv2.CAP_PROP_GAIN, s.gain)
        return with_settings(s, **got)

    def _expect(self, cap, name: str, prop: int, asked: float) -> float:
        value = cap.get(prop)
        if abs(value - float(asked)) > CONTROL_TOLERANCE:
            hint = " (OpenCV reads -1 for a control the device does not have)" if value == -1 else ""
            raise self._mismatch(name, asked, value, hint)
        return float(value)

    def _mismatch(self, name: str, asked, got, hint: str = "") -> SettingsMismatch:
        return SettingsMismatch(f"{self.device}: {name}: asked {_show(asked)}, the device runs {_show(got)}{hint}")

    def _close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def _grab(self, timeout_s: float, step: str | None) -> RawFrame | None:
        cap = self._cap
        if cap is None:
            raise ConnectionLostError(f"{self.device}: not connected")
        if not cap.grab():
            # False after a select timeout (stalled stream), or at once (streaming error,
            # vanished device). A missing node is a lost device; repeated failures with the
            # node present are handled the same way, since reopening restarts the stream.
            if not Path(self.device).exists():
                raise ConnectionLostError(f"{self.device}: device disappeared")
            if not cap.isOpened():
                raise ConnectionLostError(f"{self.device}: capture closed by the driver")
            self._failed_grabs += 1
            if self._failed_grabs >= self.reopen_after_failed_grabs:
                raise ConnectionLostError(f"{self.device}: {self._failed_grabs} failed grabs in a row")
            return None
        self._failed_grabs = 0
        stamp_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        ok, image = cap.retrieve()
        if not ok or image is None:
            return None
        return RawFrame(image=image, timestamp_s=self._plausible(stamp_ms))

    @staticmethod
    def _plausible(stamp_ms: float) -> float | None:
        """The buffer timestamp in time.monotonic() seconds, or None when it cannot be one
        (0 = none; drivers that stamp with another clock land far from now)."""
        if not stamp_ms or stamp_ms <= 0:
            return None
        t = stamp_ms / 1000.0
        now = time.monotonic()
        if now - 60.0 <= t <= now + 0.5:
            return t
        return None


def _show(value) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f"{value:g}"
    return repr(value)
