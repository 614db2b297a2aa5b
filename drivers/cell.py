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
``replayer=`` selects ``replay``. Backends are looked up in :mod:`armcal.drivers.registry`.
Paths inside the cell resolve relative to the cell file first, then among the shipped
configurations. Both functions return the device ready for use (opening is idempotent, so
``with open_camera(...) as cam:`` works as well and closes it at the end).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armcal.cell_config.errors import ConfigError
from armcal.cell_config.fields import Fields

from . import registry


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
    """A mapping with only the known top-level keys; ConfigError naming the file otherwise."""
    top = Fields(cell, source)  # a mapping, or a ConfigError naming the file
    top.unknown_keys(CELL_KEYS)
    if top.has("name"):
        top.str("name")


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


def load_camera_model(cell: dict[str, Any], source: str, key: str = "model"):
    """The CameraModel named by ``camera.<key>`` (intrinsics), or None when the key is absent."""
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_yaml

    f = Fields(cell, source).sub("camera")
    name = f.raw(key, None)
    if name is None:
        return None
    path = resolve_in_cell(f.str(key), source)
    return CameraModel.from_dict(load_yaml(path), str(path))


def camera_backend_name(cell: dict[str, Any], source: str) -> str:
    f = Fields(cell, source).sub("camera")
    return f.str("backend", choices=tuple(registry.CAMERA_BACKENDS))


def open_camera(cell: dict[str, Any], source: str, *, world=None, recorder=None, replayer=None,
                backend: str | None = None, open: bool = True, **kwargs):
    """The cell's camera, opened (``open=False``: constructed only).

    world: the SimulatedWorld (``simulated`` backend: the camera looks where its pose says).
    recorder: the SessionRecorder every frame goes to; frame numbers continue its count.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's constructor (e.g. ``sleep=``).
    """
    f = Fields(cell, source).sub("camera")
    name = backend or ("replay" if replayer is not None else camera_backend_name(cell, source))
    cls = registry.camera_class(name)
    common: dict[str, Any] = {"recorder": recorder}
    if recorder is not None:
        common["first_frame_number"] = getattr(recorder, "next_frame_number", 0)
    common.update(kwargs)
    if name == "v4l2":
        cam = cls.from_section(f, **common)
    elif name == "simulated":
        cam = _simulated_camera(cls, cell, source, f, world, common)
    elif name == "replay":
        if replayer is None:
            raise ConfigError(f"{source}: camera.backend: replay needs a recorded session (armcal replay SESSION)")
        opts = cls.common_options(f, strict=False)  # the section may be the live backend's
        opts.update(common)
        cam = cls(replayer, **opts)
    else:  # a backend registered later: it must offer from_section
        cam = cls.from_section(f, **common)
    return cam.open() if open else cam


def _simulated_camera(cls, cell, source, f: Fields, world, common):
    from armcal.drivers.camera.simulated import SimulatedCamera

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
    image = SimulatedCamera.image_options(sim.sub("image")) if sim.has("image") else {}
    opts = cls.common_options(f)
    opts.update(common)
    return cls(world, layout, true_model, seed=sim.integer("seed", 0, min=0), **image, **opts)


def open_controller(cell: dict[str, Any], source: str, *, robot=None, recorder=None, replayer=None,
                    backend: str | None = None, connect: bool = True, **kwargs):
    """The cell's controller, connected (``connect=False``: constructed only).

    robot: the nominal RobotModel (joint and speed limits); default the cell's ``robot`` file.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's ``from_cell`` (e.g. ``sleep=``, ``clock=``).
    """
    top = Fields(cell, source)
    if robot is None:
        from armcal.cell_config import load_robot

        robot = load_robot(resolve_in_cell(top.str("robot"), source))
    f = top.sub("controller")
    name = backend or ("replay" if replayer is not None else
                       f.str("backend", choices=tuple(registry.CONTROLLER_BACKENDS)))
    cls = registry.controller_class(name)
    if name == "replay":
        if replayer is None:
            raise ConfigError(f"{source}: controller.backend: replay needs a recorded session (armcal replay SESSION)")
        ctrl = cls.from_cell(cell, source, robot=robot, recorder=recorder, replayer=replayer, **kwargs)
    else:
        ctrl = cls.from_cell(cell, source, robot=robot, recorder=recorder, **kwargs)
    return ctrl.connect() if connect else ctrl
