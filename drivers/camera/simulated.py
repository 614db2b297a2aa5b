"""A camera that renders the coded board at the pose the simulated world says the camera has.

::

    cam = SimulatedCamera(world, layout, camera_model, seed=20260101,
                          blur_px=0.6, noise_sigma=2.0, vignetting=0.15)
    with cam:
        frame = cam.capture(after_s=time.monotonic())   # (1080, 1920) uint8 gray

Each capture asks ``world.T_board_cam()`` (4x4, mm: maps camera-frame points to the board
frame) for the camera's true pose at that instant and renders it with the vision package's
renderer (:func:`armcal.calibration.vision.render.render_view`), with the cell's
``simulation.image`` blur, noise, vignetting and exposure. The noise of frame k is drawn from
``numpy.random.default_rng([seed, k])``: the same pose and frame number give the same image
bit for bit, in every process, so a live simulated run is reproducible and its replay agrees.

Where it differs from a real camera (python-can's virtual bus style):

- No buffering and no latency: a frame is rendered when asked for, so it is never stale; its
  timestamp is the host time.monotonic() at the start of the render (a "device" timestamp
  for the base class), and ``stale_frames`` never costs a render.
- Settings are not negotiated: any pixel format and rate are "accepted" and reported as in
  force; the image is always 8-bit gray. Only the size is checked: it must equal the
  intrinsics' image_size (SettingsMismatch otherwise, as a real camera that cannot do the
  asked resolution). Exposure, focus and gain settings have no effect (``simulation.image``
  ``exposure`` scales brightness instead).
- Ideal optics apart from what the renderer models (pinhole + OpenCV distortion, Gaussian
  blur, vignetting, additive Gaussian noise): no rolling shutter, motion blur, JPEG
  artefacts, auto-exposure hunting or focus breathing.
- The device never disappears (no reconnects) and a capture takes as long as the render.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from armcal.cell_config.errors import ConfigError, DriverError, SettingsMismatch
from armcal.cell_config.fields import Fields

from .base import Camera, CameraSettings, RawFrame, with_settings

IMAGE_KEYS = {"blur_px", "noise_sigma", "vignetting", "exposure", "marks"}


class SimulatedCamera(Camera):
    """Renders the board seen from ``world.T_board_cam()``; see the module docstring.

    world:        anything with ``T_board_cam() -> (4, 4)`` (mm), e.g. the SimulatedWorld.
    layout:       the board (BoardLayout of the vision package).
    camera_model: the TRUE intrinsics the images are rendered with (CameraModel).
    seed:         the cell's simulation seed; frame k uses rng([seed, k]).
    blur_px, noise_sigma, vignetting, exposure, marks: passed to render_view.
    """

    backend: ClassVar[str] = "simulated"
    BACKEND_KEYS: ClassVar[set[str]] = {"simulated_model"}

    def __init__(self, world, layout, camera_model, settings: CameraSettings | None = None, *,
                 seed: int = 0, blur_px: float = 0.0, noise_sigma: float = 0.0,
                 vignetting: float = 0.0, exposure: float = 1.0, marks: bool = True, **kw):
        if settings is None:
            settings = CameraSettings(width=camera_model.width, height=camera_model.height)
        super().__init__(settings, name=kw.pop("name", "simulated camera"), **kw)
        self.world = world
        self.layout = layout
        self.camera_model = camera_model
        self.seed = int(seed)
        self.render_options: dict[str, Any] = {"blur_px": float(blur_px), "noise_sigma": float(noise_sigma),
                                               "vignetting": float(vignetting), "exposure": float(exposure),
                                               "marks": bool(marks)}

    @classmethod
    def from_cell(cls, cell: dict[str, Any], source: str, *, world: Any = None, replayer: Any = None,
                  **kwargs: Any) -> SimulatedCamera:
        """The camera of a simulated cell: the ``camera`` section, the TRUE intrinsics
        (``camera.simulated_model``, else ``camera.model``), the board (the world's, else the
        cell's ``board``) and ``simulation.image`` / ``simulation.seed``."""
        from armcal.drivers.cell import load_camera_model, resolve_in_cell

        if world is None:
            raise ConfigError(f"{source}: camera.backend: simulated needs the simulated world "
                              f"(run the cell with its simulated controller)")
        top = Fields(cell, source)
        true_model = load_camera_model(cell, source, "simulated_model") or load_camera_model(cell, source, "model")
        if true_model is None:
            raise ConfigError(f"{source}: camera: the simulated camera needs intrinsics to render with: "
                              f"give camera.simulated_model (or camera.model)")
        layout = getattr(world, "layout", None)
        if layout is None:
            from armcal.calibration.vision.board import board_from_dict
            from armcal.cell_config import load_yaml

            path = resolve_in_cell(top.str("board"), source)
            layout = board_from_dict(load_yaml(path), str(path))
        sim = top.sub("simulation") if top.has("simulation") else Fields({}, source, "simulation")
        image = cls.image_options(sim.sub("image")) if sim.has("image") else {}
        options = cls.common_options(top.sub("camera"))
        options.update(kwargs)
        return cls(world, layout, true_model, seed=sim.integer("seed", 0, min=0), **image, **options)

    @staticmethod
    def image_options(f: Fields) -> dict[str, Any]:
        """Render keywords from a cell's ``simulation.image`` mapping."""
        f.unknown_keys(IMAGE_KEYS)
        return {"blur_px": f.number("blur_px", 0.0, min=0), "noise_sigma": f.number("noise_sigma", 0.0, min=0),
                "vignetting": f.number("vignetting", 0.0, min=0, max=1), "exposure": f.number("exposure", 1.0, min=0),
                "marks": f.bool("marks", True)}

    def _open(self) -> CameraSettings:
        if self.world is None:
            raise DriverError("simulated camera: no simulated world to look at "
                              "(the simulated camera needs the simulated controller's world)")
        w, h = self.camera_model.image_size
        s = self.settings
        if (s.width, s.height) != (w, h):
            raise SettingsMismatch(f"simulated camera: width x height: asked {s.width}x{s.height}, "
                                   f"the simulated sensor (intrinsics image_size) is {w}x{h}")
        from armcal.calibration.vision import render  # noqa: F401  (fail at open, not at first capture)

        return with_settings(s)

    def _close(self) -> None:
        pass

    def _grab(self, timeout_s: float, step: str | None) -> RawFrame:
        from armcal.calibration.vision.render import render_view

        stamp = self._clock()
        T_board_cam = np.asarray(self.world.T_board_cam(), dtype=float)
        rng = np.random.default_rng([self.seed, self._next_frame_number])
        image = render_view(self.layout, self.camera_model, T_board_cam, rng=rng, **self.render_options)
        return RawFrame(image=image, timestamp_s=stamp)
