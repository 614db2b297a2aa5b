"""Camera ABC: settings from the cell, the recording chokepoint, lifecycle, factory errors."""

from __future__ import annotations

import copy
import json
import time

import numpy as np
import pytest

from armcal.cell_config.errors import ConfigError, DriverError, DriverTimeoutError
from armcal.cell_config.fields import Fields
from armcal.drivers.camera.base import AUTO, Camera, CameraSettings, RawFrame
from armcal.drivers.cell import load_cell, open_camera, parse_cell, read_cell_data


def test_settings_from_the_shipped_cell():
    s = load_cell("cells/sim-edv6007.yaml").require_camera().options["settings"]
    assert (s.width, s.height, s.pixel_format, s.fps, s.exposure) == (1920, 1080, "MJPG", 30.0, AUTO)
    assert CameraSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s


@pytest.mark.parametrize("settings, message", [
    ({"width": "wide"}, r"c.yaml: camera.settings.width: expected an integer"),
    ({"pixel_format": "MJPEG"}, r"camera.settings.pixel_format: expected a 4-character fourcc"),
    ({"exposure": "manual"}, r"camera.settings.exposure: expected auto, a number or null"),
    ({"fps": 0}, r"camera.settings.fps: expected a number >= 0.1"),
    ({"accept_pixel_formats": ["YUYV", 3]}, r"accept_pixel_formats: item 1: expected a 4-character fourcc"),
    ({"exposre": 100}, r"camera.settings.exposre: unknown key"),
])
def test_bad_settings_name_file_and_key(settings, message):
    f = Fields({"camera": {"settings": settings}}, "c.yaml").sub("camera").sub("settings")
    with pytest.raises(ConfigError, match=message):
        CameraSettings.from_fields(f)


class Scripted(Camera):
    """A backend whose raw frames are scripted: exercises the base class alone."""

    backend = "scripted"

    def __init__(self, frames, **kw):
        super().__init__(CameraSettings(width=4, height=3, pixel_format="GREY", exposure=None), **kw)
        self.frames = list(frames)
        self.opens = self.closes = 0

    def _open(self):
        self.opens += 1
        return self.settings

    def _close(self):
        self.closes += 1

    def _grab(self, timeout_s, step):
        if not self.frames:
            return None
        value, stamp = self.frames.pop(0)
        return RawFrame(np.full((3, 4), value, np.uint8), stamp)


class Recorder:
    def __init__(self):
        self.frames = []

    def record_frame(self, meta, image):
        json.dumps(meta)  # must be JSON-able
        self.frames.append((meta, image))


def test_capture_records_each_delivered_frame_once():
    rec = Recorder()
    t = time.monotonic()
    cam = Scripted([(1, t - 1), (2, t - 0.5), (3, t + 0.01), (4, None)], recorder=rec, first_frame_number=10)
    with cam:
        f = cam.capture(after_s=t, step="a")
        g = cam.capture(step="b")
    assert [m["frame_number"] for m, _ in rec.frames] == [10, 11]
    assert [m["step"] for m, _ in rec.frames] == ["a", "b"]
    assert rec.frames[0][0]["discarded"] == 2 and f.image[0, 0] == 3
    assert g.timestamp_source == "host" and g.image[0, 0] == 4
    assert g.gray() is g.image
    assert rec.frames[0][0]["settings"]["pixel_format"] == "GREY"


def test_the_injected_clock_sets_the_deadline_and_the_host_timestamps():
    ticks = iter(range(100))

    def clock():                       # every reading is one second later than the last
        return float(next(ticks))

    cam = Scripted([(5, None)], clock=clock, capture_timeout_s=3.5)
    with cam:
        f = cam.capture()
        with pytest.raises(DriverTimeoutError, match="no frame within 3.5 s"):
            cam.capture()              # no more frames: grabs until the clock passes 3.5 s
    # capture 1: deadline read 0, remaining 1, host stamp 2. capture 2: deadline 3 + 3.5,
    # remaining at 4, 5, 6 (3 grabs), gives up at 7.
    assert f.timestamp_s == 2.0 and f.timestamp_source == "host"
    assert cam.grab_count == 4
    assert cam.now() == 8.0            # settle instants are taken on the same clock


def test_fps_null_is_left_alone():
    f = Fields({"settings": {"fps": None}}, "c.yaml").sub("settings")
    assert CameraSettings.from_fields(f).fps is None


def test_open_close_idempotent_and_capture_needs_open():
    cam = Scripted([])
    with pytest.raises(DriverError, match="not open"):
        cam.capture()
    with cam:
        cam.open()
        assert cam.opens == 1
    cam.close()
    assert cam.closes == 1 and not cam.is_open


def _sim_cell():
    cell, source = read_cell_data("cells/sim-edv6007.yaml")
    return copy.deepcopy(cell), source


def test_factory_errors_are_one_line_config_errors():
    cell, source = _sim_cell()
    with pytest.raises(ConfigError, match="simulated needs the simulated world"):
        open_camera(parse_cell(cell, source))
    with pytest.raises(ConfigError, match="replay needs a recorded session"):
        open_camera(parse_cell(cell, source), backend="replay")
    cell["camera"]["backend"] = "webcam"
    with pytest.raises(ConfigError, match=r"camera.backend: expected one of v4l2, simulated, replay"):
        parse_cell(cell, source)
    cell["camera"]["backend"] = "v4l2"
    cell["camera"]["devise"] = "/dev/video0"
    with pytest.raises(ConfigError, match=r"camera.devise: unknown key"):
        parse_cell(cell, source)


def test_factory_builds_a_closed_v4l2_camera_from_the_cell():
    from armcal.drivers.camera.v4l2 import V4L2Camera

    cell, source = _sim_cell()
    cell["camera"].pop("simulated_model", None)  # a simulated-only key: v4l2 refuses it
    cell["camera"].update(backend="v4l2", device="/dev/v4l/by-id/usb-cam-video-index0", stale_frames=4,
                          capture_timeout_s=1.5)
    cam = open_camera(parse_cell(cell, source), open=False)
    assert isinstance(cam, V4L2Camera) and not cam.is_open
    assert cam.device == "/dev/v4l/by-id/usb-cam-video-index0"
    assert (cam.stale_frames, cam.capture_timeout_s, cam.settings.width) == (4, 1.5, 1920)


@pytest.mark.parametrize("name", ["cells/sim-edv6007.yaml", "cells/example-real-modbus.yaml",
                                  "cells/example-serial.yaml"])
def test_shipped_cells_camera_sections_parse(name):
    from armcal.drivers.camera.base import Camera as Base

    camera = load_cell(name).require_camera()
    backends = {"v4l2": __import__("armcal.drivers.camera.v4l2", fromlist=["V4L2Camera"]).V4L2Camera,
                "simulated": __import__("armcal.drivers.camera.simulated", fromlist=["x"]).SimulatedCamera}
    cls = backends[camera.backend]
    opts = camera.options
    assert isinstance(opts["settings"], CameraSettings) and issubclass(cls, Base)
    assert (opts["settings"].width, opts["settings"].height) == (1920, 1080)
