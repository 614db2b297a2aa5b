"""The cell: one YAML file read and validated once into typed, frozen sections (docs/cell-format.md).

::

    cell = load_cell("cells/sim-edv6007.yaml", backends)   # armcal.drivers.cell.load_cell passes them
    cell.robot, cell.board                  # RobotModel and board, loaded from the files named
    cell.safety.max_joint_speed_deg_s       # SafetySection
    cell.camera.model, cell.camera.options  # CameraSection: intrinsics, the backend's constructor keywords
    cell.controller.options                 # ControllerSection: the backend's constructor keywords
    cell.routine.sphere_points              # RoutineSettings (cell_config/routine.py)
    cell.simulation.seed                    # SimulationSection (cell_config/simulation.py), or None

Every error is one ConfigError naming the file and the key (``cell.yaml: safety.max_step_deg:
expected a number >= 0.001, got 0``), raised here, before anything is opened or created.

Why here, in ``cell_config``: every layer reads the cell (the drivers their sections, the
simulated world its ``simulation``, the routine its ``routine``), and ``cell_config`` is the one
package every layer may import. A backend's own keys (the controller's register map, line
protocol or UR ports; a camera backend's device) are read by that backend's schema, which
the drivers pass in as ``backends`` (:class:`BackendSchemas`): this package never imports the
drivers, and the keys are still read once, at load.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .errors import ConfigError
from .fields import Fields
from .routine import RoutineSettings, require_fixed_camera_guesses, require_mount_guess
from .simulation import SimulationSection

if TYPE_CHECKING:
    from armcal.calibration.robot_model import RobotModel
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.calibration.vision.grid_board import Board

CELL_KEYS = {"name", "robot", "camera", "board", "controller", "safety", "routine", "simulation"}
SAFETY_KEYS = {"joint_limits_deg", "max_joint_speed_deg_s", "max_step_deg", "move_timeout_s",
               "max_joint_acceleration_deg_s2"}
N_JOINTS = 6
MAX_SPEED_DEG_S = 3600.0
"""safety.max_joint_speed_deg_s at most: ten turns a second (docs/inputs.md)."""


class BackendSchemas(Protocol):
    """How the backends named in a cell read their own keys (``armcal.drivers.registry`` gives
    one). ``options`` returns the backend's constructor keywords; it reads files the section
    names relative to ``cell_dir`` (register map, line protocol)."""

    camera_backends: tuple[str, ...]
    controller_backends: tuple[str, ...]

    def camera_options(self, backend: str, section: Fields) -> Mapping[str, Any]: ...

    def controller_options(self, backend: str, section: Fields, cell_dir: Path) -> Mapping[str, Any]: ...


@dataclass(frozen=True)
class SafetySection:
    """The cell's ``safety`` section; every move is checked against it before it is sent.

    joint_limits_deg: (6, 2) [min, max] per joint, deg, or None for the robot's own limits.
    max_joint_speed_deg_s: cap on the commanded joint speed, deg/s.
    max_step_deg: largest change of any joint in one move, deg (None: no check).
    move_timeout_s: default timeout of a wait in position, s.
    max_joint_acceleration_deg_s2: cap on the joint acceleration of a backend that commands
        one, deg/s^2 (None: the backend's own).
    """

    source: str
    joint_limits_deg: tuple[tuple[float, float], ...] | None
    max_joint_speed_deg_s: float
    max_step_deg: float | None = None
    move_timeout_s: float = 30.0
    max_joint_acceleration_deg_s2: float | None = None

    def joint_limits_rad(self, robot: RobotModel) -> np.ndarray:
        """(6, 2) rad: the cell's limits, else the robot's; ConfigError when the cell's are
        wider than the robot's own."""
        if self.joint_limits_deg is None:
            return np.array(robot.limits, dtype=float)
        limits = np.deg2rad(np.array(self.joint_limits_deg, dtype=float))
        outside = (limits[:, 0] < robot.limits[:, 0] - 1e-12) | (limits[:, 1] > robot.limits[:, 1] + 1e-12)
        if outside.any():
            j = int(np.argmax(outside))
            raise Fields({}, self.source, "safety").error(
                "joint_limits_deg", f"row {j}: wider than the robot's own limits "
                                    f"{np.rad2deg(robot.limits[j]).tolist()} deg")
        return limits

    @classmethod
    def from_section(cls, f: Fields) -> SafetySection:
        f.unknown_keys(SAFETY_KEYS)
        limits = None
        if f.raw("joint_limits_deg", None) is not None:
            rows = f.items("joint_limits_deg", length=N_JOINTS)
            out = []
            for i, row in enumerate(rows):
                if (not isinstance(row, list) or len(row) != 2
                        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
                        or not row[0] < row[1]):
                    raise f.error("joint_limits_deg",
                                  f"row {i}: expected [min, max] in deg with min < max, got {row!r}")
                out.append((float(row[0]), float(row[1])))
            limits = tuple(out)
        # ranges: docs/inputs.md (a speed under 0.1 deg/s takes hours per move; the Modbus
        # speed register's resolution is 0.01 deg/s)
        return cls(f.source, limits,
                   max_joint_speed_deg_s=f.number("max_joint_speed_deg_s", min=0.1, max=MAX_SPEED_DEG_S),
                   max_step_deg=f.number("max_step_deg", None, min=0.001, max=3600.0),
                   move_timeout_s=f.number("move_timeout_s", 30.0, min=1e-3, max=3600.0),
                   max_joint_acceleration_deg_s2=f.number("max_joint_acceleration_deg_s2", None,
                                                          min=1e-3, max=10000.0))


CAMERA_MOUNTS = ("flange", "fixed")
"""``camera.mount``: where the camera is (docs/cell-format.md, "camera")."""
SETUP_OF_MOUNT = {"flange": "eye-in-hand", "fixed": "eye-to-hand"}

@dataclass(frozen=True)
class CameraSection:
    """The cell's ``camera`` section.

    backend: the backend's name (``armcal.drivers.registry``).
    model, model_file: the intrinsics the routine is given (``camera.model``), or None when
        the routine must calibrate them (step 0).
    simulated_model, simulated_model_file: a simulated cell's TRUE intrinsics
        (``camera.simulated_model``), or None.
    options: the backend's constructor keywords, read by its schema (the keys every backend
        shares, ``settings`` as a CameraSettings, and its own), read-only; a replay of this
        cell's recording takes the shared ones (``Camera.COMMON_OPTIONS``).
    """

    backend: str
    options: Mapping[str, Any]
    model: CameraModel | None = None
    model_file: Path | None = None
    simulated_model: CameraModel | None = None
    simulated_model_file: Path | None = None
    mount: str = "flange"
    """``camera.mount``: ``flange`` (on the arm, the board fixed: eye-in-hand, the default) or
    ``fixed`` (in the base frame, the board on the flange: eye-to-hand)."""

    @property
    def setup(self) -> str:
        """The joint estimate's name of the mount: eye-in-hand or eye-to-hand."""
        return SETUP_OF_MOUNT[self.mount]


@dataclass(frozen=True)
class ControllerSection:
    """The cell's ``controller`` section: the backend's name and its constructor keywords, read
    by its schema (register map, line protocol, ports, timeouts), read-only. given_keys: the
    keys the file gives (the simulator serves a given port, a free one otherwise)."""

    backend: str
    options: Mapping[str, Any]
    given_keys: frozenset[str] = frozenset()

    def with_options(self, **changes: Any) -> ControllerSection:
        """A copy with some options replaced (the simulator's real ports, say)."""
        return replace(self, options=MappingProxyType({**self.options, **changes}))


@dataclass(frozen=True)
class Cell:
    """One cell file, parsed and validated (:func:`parse_cell`).

    source: the file's path (every error names it). data: the mapping as read, what a
    session's manifest records (read-only; nothing else reads it). A section the file leaves
    out is None; :meth:`require` is the error of a consumer that needs it.
    robot: the NOMINAL robot model as its file gives it (fixed ends included); board: the
    routine's board (``calibration.vision.grid_board.routine_board``).
    """

    source: str
    data: Mapping[str, Any]
    name: str | None = None
    robot: RobotModel | None = None
    robot_file: Path | None = None
    board: Board | None = None
    board_file: Path | None = None
    safety: SafetySection | None = None
    camera: CameraSection | None = None
    controller: ControllerSection | None = None
    routine: RoutineSettings | None = None
    simulation: SimulationSection | None = None

    @property
    def cell_dir(self) -> Path:
        """The folder the cell's relative file names resolve in first."""
        return Path(self.source).resolve().parent

    @property
    def simulated(self) -> bool:
        return self.simulation is not None

    def missing(self, key: str) -> ConfigError:
        """The error of a consumer that needs the top-level ``key`` the file leaves out."""
        return Fields(self.data, self.source).error(key, "missing")

    def _require(self, key: str) -> Any:
        value = getattr(self, key)
        if value is None:
            raise self.missing(key)
        return value

    def require_robot(self) -> RobotModel:
        return self._require("robot")

    def require_board(self) -> Board:
        return self._require("board")

    def require_safety(self) -> SafetySection:
        return self._require("safety")

    def require_camera(self) -> CameraSection:
        return self._require("camera")

    def require_controller(self) -> ControllerSection:
        return self._require("controller")

    @property
    def fixed_camera(self) -> bool:
        """The camera is fixed in the base frame and the board rides on the flange."""
        return self.camera is not None and self.camera.mount == "fixed"

    def require_routine(self) -> RoutineSettings:
        """The routine settings a run needs: ``routine.mount_guess`` given (a camera on the
        flange), or ``routine.camera_guess`` and ``routine.board_mount_guess`` (a fixed one)."""
        settings = self.routine or RoutineSettings()
        where = Fields({}, self.source, "routine")
        if self.fixed_camera:
            require_fixed_camera_guesses(where, settings)
        elif settings.mount_guess_T_flange_cam is None:
            require_mount_guess(where)
        return settings

    def with_controller(self, controller: ControllerSection) -> Cell:
        return replace(self, controller=controller)


def check_finite(value: Any, source: str) -> None:
    """Every float in ``value`` (nested mappings and lists) finite; the first that is not is
    a ConfigError naming its key path (``controller.timeout_s``, ``simulation.image.blur_px``):
    a session's manifest is strict JSON."""
    stack: list[tuple[Any, str]] = [(value, "")]
    while stack:
        item, where = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            raise ConfigError(f"{source}: {where}: expected a finite number, got {item!r}")
        if isinstance(item, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in item.items())
        elif isinstance(item, list):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(item))


def check_top(data: Any, source: str) -> Fields:
    """A mapping with only the known top-level keys, ``name`` a string, no NaN or infinity."""
    top = Fields(data, source)  # a mapping, or a ConfigError naming the file
    top.unknown_keys(CELL_KEYS)
    if top.has("name"):
        top.text("name")
    check_finite(data, source)
    return top


def parse_cell(data: Any, source: str, backends: BackendSchemas) -> Cell:
    """The cell ``data`` (as read from ``source``) parsed into a :class:`Cell`; the files it
    names (robot, board, camera models, a backend's map) are read too. ConfigError naming the
    file and key on the first problem."""
    from . import load_robot, load_yaml

    top = check_top(data, source)
    cell_dir = Path(source).resolve().parent
    robot_file = top.file("robot", cell_dir) if top.has("robot") else None
    robot = load_robot(robot_file) if robot_file is not None else None
    board_file = top.file("board", cell_dir) if top.has("board") else None
    board = None
    if board_file is not None:
        from armcal.calibration.vision.grid_board import routine_board

        board = routine_board(load_yaml(board_file), str(board_file))
    safety = SafetySection.from_section(top.sub("safety")) if top.has("safety") else None
    if safety is not None and robot is not None:
        safety.joint_limits_rad(robot)
    routine = RoutineSettings.from_section(top.sub("routine")) if top.has("routine") else None
    camera = _camera_section(top.sub("camera"), cell_dir, backends) if top.has("camera") else None
    controller = None
    if top.has("controller"):
        f = top.sub("controller")
        backend = f.text("backend", choices=backends.controller_backends)
        controller = ControllerSection(backend, MappingProxyType(dict(
            backends.controller_options(backend, f, cell_dir))), frozenset(map(str, f.data)))
    simulation = None
    if top.has("simulation"):
        simulation = SimulationSection.from_section(top.sub("simulation"),
                                                    controller.backend if controller else None,
                                                    camera.mount if camera else "flange")
    if routine is not None:
        routine.check_mount(camera.mount if camera else "flange", source)
    return Cell(source, MappingProxyType(data), top.text("name") if top.has("name") else None,
                robot, robot_file, board, board_file, safety, camera, controller, routine, simulation)


def _camera_section(f: Fields, cell_dir: Path, backends: BackendSchemas) -> CameraSection:
    backend = f.text("backend", choices=backends.camera_backends)
    options = MappingProxyType(dict(backends.camera_options(backend, f)))
    model_file, model = _camera_model(f, "model", cell_dir)
    sim_file, sim_model = _camera_model(f, "simulated_model", cell_dir)
    mount = f.text("mount", "flange", choices=CAMERA_MOUNTS)
    return CameraSection(backend, options, model, model_file, sim_model, sim_file, mount)


def _camera_model(f: Fields, key: str, cell_dir: Path) -> tuple[Path | None, CameraModel | None]:
    """(file, CameraModel) named by ``camera.<key>``, or (None, None) when the key is absent."""
    if f.raw(key, None) is None:
        return None, None
    from armcal.calibration.vision.camera_model import CameraModel

    from . import load_yaml

    path = f.file(key, cell_dir)
    return path, CameraModel.from_dict(load_yaml(path), str(path))


def load_cell(name: str | Path, backends: BackendSchemas) -> Cell:
    """Read a cell YAML (a path, or a name among the shipped cells) into a :class:`Cell`."""
    from . import load_yaml, resolve

    path = resolve(name)
    return parse_cell(load_yaml(path), str(path), backends)
