"""Load a cell YAML, and build the camera and controller backends it asks for (docs/cell-format.md).

::

    cell = load_cell("cells/sim-edv6007.yaml")          # a Cell (armcal.cell_config.cell), validated
    rec = SessionRecorder.create(session_dir, dict(cell.data), cell_path=cell.source)
    cam = open_camera(cell, world=world, recorder=rec)          # opened
    ctrl = open_controller(cell, robot=robot, recorder=rec)     # connected

    # offline, from a recording (``armcal replay``):
    replayer = SessionReplayer(SessionReader(session_dir))
    cam = open_camera(cell, replayer=replayer)                  # backend "replay"
    ctrl = open_controller(cell, robot=robot, replayer=replayer)

The cell is parsed once, here, with the registered backends' schemas
(:data:`armcal.drivers.registry.BACKEND_SCHEMAS`): every section and the backend's own keys
are read and checked before anything opens. The backend is the section's ``backend:``
unless ``backend=`` overrides it; passing ``replayer=`` selects ``replay``. Backends are
looked up in :mod:`armcal.drivers.registry` and build themselves from the parsed cell
(``Camera.from_cell``, ``RobotController.from_cell``): nothing here depends on which backend
it is. Paths inside the cell resolve relative to the cell file first, then among the shipped
configurations. Both functions return the device ready for use (opening is idempotent, so
``with open_camera(...) as cam:`` works as well and closes it at the end).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from armcal.cell_config import cell as cell_format
from armcal.cell_config.cell import Cell

from . import registry

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController


def load_cell(name: str | Path) -> Cell:
    """Read a cell YAML (a path, or a name among the shipped cells) into a validated Cell:
    every section, the files it names and the backends' own keys (ConfigError naming the
    file and key otherwise)."""
    return cell_format.load_cell(name, registry.BACKEND_SCHEMAS)


def read_cell_data(name: str | Path) -> tuple[dict[str, Any], str]:
    """(the cell file's mapping as read, its path), unparsed: for a caller that edits a cell
    before :func:`parse_cell` (a benchmark's variants, a test's broken copy)."""
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name)
    return load_yaml(path), str(path)


def parse_cell(data: Any, source: str) -> Cell:
    """A cell already read as a mapping (``source``: the file it came from, for errors and
    relative names) parsed as :func:`load_cell` does."""
    return cell_format.parse_cell(data, source, registry.BACKEND_SCHEMAS)


def check_cell(cell: Cell, *, robot: RobotModel, layout: Any) -> None:
    """Build what a run builds from the cell, opening nothing: the controller and camera
    backends are constructed (not connected, not opened) and a simulated cell's world is
    built, so a value that only the combination refuses (the camera's size against the
    simulated sensor, a start pose outside the limits) is a ConfigError before a session
    folder exists."""
    world = None
    if cell.simulated:
        from armcal.drivers.sim.world import SimulatedWorld

        world = SimulatedWorld.from_cell(cell, robot=robot, layout=layout)
    ctrl = open_controller(cell, robot=robot, connect=False)
    ctrl.close()
    cam = open_camera(cell, world=world, open=False)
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


def open_camera(cell: Cell, *, world: Any = None, recorder: Any = None, replayer: Any = None,
                backend: str | None = None, open: bool = True, **kwargs: Any) -> Camera:
    """The cell's camera, opened (``open=False``: constructed only).

    world: the SimulatedWorld (``simulated`` backend: the camera looks where its pose says).
    recorder: the SessionRecorder every frame goes to; frame numbers continue its count.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's constructor (e.g. ``sleep=``, ``clock=``).
    """
    name = backend or ("replay" if replayer is not None else cell.require_camera().backend)
    cls = registry.camera_class(name)
    options: dict[str, Any] = {"recorder": recorder}
    if recorder is not None:
        options["first_frame_number"] = getattr(recorder, "next_frame_number", 0)
    options.update(kwargs)
    cam = cls.from_cell(cell, world=world, replayer=replayer, **options)
    return cam.open() if open else cam


def open_controller(cell: Cell, *, robot: RobotModel | None = None, recorder: Any = None,
                    replayer: Any = None, backend: str | None = None, connect: bool = True,
                    **kwargs: Any) -> RobotController:
    """The cell's controller, connected (``connect=False``: constructed only).

    robot: the nominal RobotModel (joint and speed limits); default the cell's robot.
    replayer: a SessionReplayer; selects the ``replay`` backend.
    kwargs: passed to the backend's ``from_cell`` (e.g. ``sleep=``, ``clock=``).
    """
    robot = robot if robot is not None else cell.require_robot()
    name = backend or ("replay" if replayer is not None else cell.require_controller().backend)
    cls = registry.controller_class(name)
    ctrl = cls.from_cell(cell, robot=robot, recorder=recorder, replayer=replayer, **kwargs)
    return ctrl.connect() if connect else ctrl
