"""Build the camera and controller backends a cell YAML asks for (docs/cell-format.md).

::

    cell, source = load_cell("cells/sim-edv6007.yaml")
    rec = SessionRecorder.create(session_dir, cell, cell_path=source)
    cam = open_camera(cell, source, world=world, recorder=rec)          # opened
    ctrl = open_controller(cell, source, robot=robot, recorder=rec)     # connected

    # offline, from a recording (``armcal replay``):
    replayer = SessionReplayer(SessionReader(session_dir))
    cam = open_camera(cell, source, replayer=replayer)                  # backend "replay"
    ctrl = open_controller(cell, source, robot=robot, replayer=replayer)

The backend is the section's ``backend:`` unless ``backend=`` overrides it; passing
``replayer=`` selects ``replay``. Backends are looked up in :mod:`armcal.drivers.registry`
and build themselves from the cell (``Camera.from_cell``, ``RobotController.from_cell``):
nothing here depends on which backend it is.
Paths inside the cell resolve relative to the cell file first, then among the shipped
configurations. Both functions return the device ready for use (opening is idempotent, so
``with open_camera(...) as cam:`` works as well and closes it at the end).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields

from . import registry

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController


CELL_KEYS = {"name", "robot", "camera", "board", "controller", "safety", "routine", "simulation"}


def load_cell(name: str | Path) -> tuple[dict[str, Any], str]:
    """Read a cell YAML (a path, or a name among the shipped cells): (cell dict, its path).

    The top level is checked here (the sections are checked by their owners): only the keys
    of docs/cell-format.md, and ``name``, if given, a string.
    """
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name)
    cell = load_yaml(path)
    check_cell_top(cell, str(path))
    return cell, str(path)


def check_cell_top(cell: Any, source: str) -> None:
    """A mapping with only the known top-level keys and no NaN or infinity anywhere (a
    session's manifest is strict JSON); ConfigError naming the file and key otherwise."""
    top = Fields(cell, source)  # a mapping, or a ConfigError naming the file
    top.unknown_keys(CELL_KEYS)
    if top.has("name"):
        top.text("name")
    _check_finite(cell, source)


def _check_finite(value: Any, source: str) -> None:
    """Every float in ``value`` (nested mappings and lists) finite; the first that is not is
    a ConfigError naming its key path (``controller.timeout_s``, ``simulation.image.blur_px``)."""
    import math

    stack: list[tuple[Any, str]] = [(value, "")]
    while stack:
        item, where = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            raise ConfigError(f"{source}: {where}: expected a finite number, got {item!r}")
        if isinstance(item, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in item.items())
        elif isinstance(item, list):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(item))


def check_cell(cell: dict[str, Any], source: str, *, robot: RobotModel, layout: Any,
               simulated: bool) -> None:
    """Read every section of a cell as a run will, opening nothing: the controller and
    camera backends are constructed (not connected, not opened) and a simulated cell's world
    is built, so a bad ``safety``, ``controller``, ``camera`` or ``simulation`` value is a
    ConfigError before a session folder exists (the routine's keys are read by
    ``RoutineSettings``, the robot, board and camera model by their loaders)."""
    check_cell_top(cell, source)
    world = None
    if simulated:
        from armcal.drivers.sim.world import SimulatedWorld

        world = SimulatedWorld.from_cell(cell, source, robot=robot, layout=layout)
    ctrl = open_controller(cell, source, robot=robot, connect=False)
    ctrl.close()
    cam = open_camera(cell, source, world=world, open=False)
    cam.close()


def safe_file_name(name: str, default: str = "cell") -> str:
    """``name`` as one safe path component: letters, digits, ``.``, ``_``, ``-`` only (anything
    else becomes ``-``), no leading dot (so never ``..``), at most 64 characters."""
    import re

    safe = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-").lstrip(".")[:64]
    return safe or default


def resolve_in_cell(name: str, source: str) -> Path:
    """A file named inside a cell: relative to the cell file, else shipped."""
    from armcal.cell_config import resolve

    return resolve(name, Path(source).resolve().parent)


def load_camera_model(cell: dict[str, Any], source: str, key: str = "model") -> CameraModel | None:
    """The CameraModel named by ``camera.<key>`` (intrinsics), or None when the key is absent."""
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_yaml

    f = Fields(cell, source).sub("camera")
    name = f.raw(key, None)
    if name is None:
        return None
    path = f.file(key, Path(source).resolve().parent)
    return CameraModel.from_dict(load_yaml(path), str(path))


def camera_backend_name(cell: dict[str, Any], source: str) -> str:
    f = Fields(cell, source).sub("camera")
    return f.text("backend", choices=tuple(registry.CAMERA_BACKENDS))


def open_camera(cell: dict[str, Any], source: str, *, world: Any = None, recorder: Any = None,
                replayer: Any = None, backend: str | None = None, open: bool = True, **kwargs: Any) -> Camera:
    """The cell's camera, opened (``open=False``: constructed only).

    world: the SimulatedWorld (``simulated`` backend: the camera looks where its pose says).
    recorder: the SessionRecorder every frame goes to; frame numbers continue its count.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's constructor (e.g. ``sleep=``, ``clock=``).
    """
    name = backend or ("replay" if replayer is not None else camera_backend_name(cell, source))
    cls = registry.camera_class(name)
    options: dict[str, Any] = {"recorder": recorder}
    if recorder is not None:
        options["first_frame_number"] = getattr(recorder, "next_frame_number", 0)
    options.update(kwargs)
    cam = cls.from_cell(cell, source, world=world, replayer=replayer, **options)
    return cam.open() if open else cam


def open_controller(cell: dict[str, Any], source: str, *, robot: RobotModel | None = None, recorder: Any = None,
                    replayer: Any = None, backend: str | None = None, connect: bool = True,
                    **kwargs: Any) -> RobotController:
    """The cell's controller, connected (``connect=False``: constructed only).

    robot: the nominal RobotModel (joint and speed limits); default the cell's ``robot`` file.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's ``from_cell`` (e.g. ``sleep=``, ``clock=``).
    """
    top = Fields(cell, source)
    if robot is None:
        from armcal.cell_config import load_robot

        robot = load_robot(top.file("robot", Path(source).resolve().parent))
    f = top.sub("controller")
    name = backend or ("replay" if replayer is not None else
                       f.text("backend", choices=tuple(registry.CONTROLLER_BACKENDS)))
    cls = registry.controller_class(name)
    ctrl = cls.from_cell(cell, source, robot=robot, recorder=recorder, replayer=replayer, **kwargs)
    return ctrl.connect() if connect else ctrl
