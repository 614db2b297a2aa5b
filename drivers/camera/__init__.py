"""Cameras: the abstract :class:`Camera` and its backends (v4l2, simulated, replay).

Choose a backend by name through :func:`armcal.drivers.cell.open_camera` or
:func:`armcal.drivers.registry.camera_class`; docs/drivers-camera.md describes them.
"""

from .base import AUTO, Camera, CameraSettings, Frame, RawFrame

__all__ = ["AUTO", "Camera", "CameraSettings", "Frame", "RawFrame"]
