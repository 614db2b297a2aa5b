"""Backend names (``backend:`` in a cell YAML) mapped to ``(module, class)``, imported lazily.

A backend whose module needs a library that is missing fails only when it is chosen, with a
:class:`~armcal.cell_config.errors.ConfigError` naming the backend. Every registered class
declares how it reads its own keys of the cell (``Camera.options_from_section``,
``RobotController.options_from_section``: :data:`BACKEND_SCHEMAS` hands them to the cell's
parse, so they are read once, at load) and builds itself from the parsed cell with its
classmethod ``from_cell``, so adding a backend is one line here and nothing else.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armcal.cell_config.errors import ConfigError

if TYPE_CHECKING:
    from armcal.cell_config.fields import Fields
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController

CAMERA_BACKENDS: dict[str, tuple[str, str]] = {
    "v4l2": ("armcal.drivers.camera.v4l2", "V4L2Camera"),
    "simulated": ("armcal.drivers.camera.simulated", "SimulatedCamera"),
    "replay": ("armcal.drivers.session.replay", "ReplayCamera"),
}

CONTROLLER_BACKENDS: dict[str, tuple[str, str]] = {
    "modbus_tcp": ("armcal.drivers.controller.modbus_tcp", "ModbusTcpController"),
    "serial": ("armcal.drivers.controller.serial_line", "SerialController"),
    "ur": ("armcal.drivers.controller.ur_rtde", "URController"),
    "replay": ("armcal.drivers.session.replay", "ReplayController"),
}


def _load(table: dict[str, tuple[str, str]], kind: str, name: str) -> Any:
    if name not in table:
        raise ConfigError(f"unknown {kind} backend {name!r} (expected one of {', '.join(table)})")
    module_name, class_name = table[name]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"{kind} backend {name!r} is unavailable: {exc}") from exc
    return getattr(module, class_name)


def camera_class(name: str) -> type[Camera]:
    """The Camera subclass registered under ``name``."""
    return _load(CAMERA_BACKENDS, "camera", name)


def controller_class(name: str) -> type[RobotController]:
    """The RobotController subclass registered under ``name``."""
    return _load(CONTROLLER_BACKENDS, "controller", name)


class _RegistrySchemas:
    """:class:`armcal.cell_config.cell.BackendSchemas` of the registered backends."""

    camera_backends = tuple(CAMERA_BACKENDS)
    controller_backends = tuple(CONTROLLER_BACKENDS)

    def camera_options(self, backend: str, section: Fields) -> Mapping[str, Any]:
        return camera_class(backend).options_from_section(section)

    def controller_options(self, backend: str, section: Fields, cell_dir: Path) -> Mapping[str, Any]:
        return controller_class(backend).options_from_section(section, cell_dir)


BACKEND_SCHEMAS = _RegistrySchemas()
"""What ``armcal.drivers.cell.load_cell`` parses a cell with."""
