"""The abstract :class:`RobotController`: the shared behaviour, and the raw hooks a backend implements.

As in python-can's ``BusABC``, the public methods own everything that must be the same on every
controller: joint-limit and per-move step checks *before anything is sent*, the speed cap,
refusing to move on fault or e-stop, the in-position wait, timeouts, logging and session
recording. The base also owns the link: it opens it, runs the backend's handshake, drops it
when the handshake fails, and re-opens a dropped link (bounded, with back-off through the
injected ``sleep``). A backend implements only raw I/O::

    class MyController(RobotController):
        backend = "mine"
        # the link (defaults: nothing to open, an empty handshake)
        def _open_link(self) -> None: ...          # open the transport; ConnectionLostError if absent
        def _handshake(self) -> dict: ...          # first exchange on a new link; backend info ({} ok)
        def _close_link(self) -> None: ...         # release the transport (idempotent, never raises)
        # one request each
        def _raw_read_joints(self, request) -> dict: ...  # {"joints_deg": [6 floats]}
        def _raw_status(self, request) -> dict: ...       # ControllerStatus.to_dict() fields
        def _raw_move(self, request) -> dict: ...         # {"accepted": bool, "result": int, "seq": int}
        def _raw_stop(self, request) -> dict: ...         # {"accepted": bool, "result": int}

A backend whose request finds the link dead calls :meth:`RobotController._reconnect`.
Leaving out one of the four request hooks is a TypeError when the class is defined, unless
the class answers every op itself by overriding ``_raw_op`` (the replay backend does).

The one chokepoint (pymodbus' ``execute``): every public operation calls
:meth:`RobotController._transact` ``(op, request) -> reply``, which calls ``_raw_<op>`` and
hands ``(op, request, reply)`` to the optional recorder (``recorder.record_controller``).
Requests and replies are plain JSON-able dicts; joint values in them are in **degrees**.
A raw op that fails with a :class:`DriverError` is recorded as a reply
``{"error": {"type": "DriverTimeoutError", "message": "...", "code": None}}`` and re-raised;
a reply carrying ``"error"`` is raised by ``_transact`` itself, so a replay backend may simply
return the recorded reply. Raw ops and their dicts:

==============  ==============================================  ===================================
op              request                                          reply
==============  ==============================================  ===================================
``connect``     ``{}``                                           backend info (free-form, ``{}`` ok)
``read_joints`` ``{}``                                           ``{"joints_deg": [6 floats]}``
``status``      ``{}``                                           ``{"ready", "moving", "in_position",
                                                                 "fault", "estop", "remote_mode":
                                                                 bool, "fault_code": int}``
``move``        ``{"joints_deg": [6], "speed_deg_s": float}``    ``{"accepted", "result", "seq"}``
``stop``        ``{}``                                           ``{"accepted", "result"}``
==============  ==============================================  ===================================

``result`` is a :class:`CommandResult` code (0 = accepted). ``connect`` is the link's
opening and handshake. ``close()`` is not recorded.

Synopsis::

    with open_controller(load_cell("cells/x.yaml"), recorder=rec) as ctrl:   # armcal.drivers.cell
        q = ctrl.read_joints()                      # (6,) rad
        ctrl.move_joints(q + np.deg2rad([5, 0, 0, 0, 0, 0]), speed_fraction=0.5)
        ctrl.wait_in_position()                     # polls status() until in position
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from armcal.cell_config import errors
from armcal.cell_config.cell import Cell, SafetySection
from armcal.cell_config.errors import (
    ConfigError,
    ConnectionLostError,
    ControllerFault,
    DriverError,
    DriverTimeoutError,
    EmergencyStop,
    LimitViolation,
)
from armcal.cell_config.fields import Fields

log = logging.getLogger(__name__)

N_JOINTS = 6
RAW_OPS = ("connect", "read_joints", "status", "move", "stop")
"""Every operation that crosses the chokepoint, in the order a session usually meets them."""

STATUS_FIELDS = ("ready", "moving", "in_position", "fault", "fault_code", "estop", "remote_mode")
"""Keys of a ``status`` reply (the fields of :class:`ControllerStatus`)."""

REQUEST_HOOKS = ("_raw_read_joints", "_raw_status", "_raw_move", "_raw_stop")
"""The raw I/O every backend implements (unless it overrides ``_raw_op`` as a whole)."""

READING_SLACK_DEG = 360.0
"""A joint reading farther than this outside the joint limits is refused as a protocol error:
no arm stands a full turn past its limits, but a wrong map or word order reads like that
(2147483.647 deg is an int32's largest value in thousandths). Nearer readings are the arm's,
and the pre-flight refuses to move from outside the limits."""

class CommandResult(enum.IntEnum):
    """Why a controller accepted or refused a command (the ack result register, the NAK code)."""

    OK = 0
    UNKNOWN_COMMAND = 1
    OUT_OF_RANGE = 2      # the controller's own limits refuse the target
    FAULT = 3             # a fault is active: reset it first
    ESTOP = 4             # the emergency stop is pressed
    NOT_REMOTE = 5        # the pendant is not in remote (external control) mode
    BAD_VALUE = 6         # malformed speed or command parameters


@dataclass(frozen=True)
class ControllerStatus:
    """A snapshot of the controller's state flags.

    in_position refers to the last accepted motion command (true once the arm reached it and
    settled). fault_code is 0 when there is no fault. detail: what the controller says beyond
    the flags (e.g. "safety mode PROTECTIVE_STOP"), '' when nothing; the errors raised on a
    fault or e-stop quote it. A status reply may carry further backend keys, which are kept in
    the recording and ignored here.
    """

    ready: bool
    moving: bool
    in_position: bool
    fault: bool
    fault_code: int
    estop: bool
    remote_mode: bool
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if not self.detail:
            del out["detail"]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ControllerStatus:
        return cls(ready=bool(data["ready"]), moving=bool(data["moving"]),
                   in_position=bool(data["in_position"]), fault=bool(data["fault"]),
                   fault_code=int(data["fault_code"]), estop=bool(data["estop"]),
                   remote_mode=bool(data["remote_mode"]), detail=str(data.get("detail", "") or ""))


@dataclass(frozen=True)
class SafetyLimits:
    """The cell's motion limits; every move is checked against them before anything is sent.

    joint_limits_rad: (6, 2) [min, max] per joint, radians (the cell's, else the robot's).
    max_speed_deg_s:  cap on the commanded joint speed, deg/s (also capped per joint by the
                      robot's max_speed where that is lower).
    max_step_deg:     largest allowed change of any joint in one move, deg (None: no check).
    move_timeout_s:   default timeout of :meth:`RobotController.wait_in_position`, seconds.
    max_acceleration_deg_s2: cap on the joint acceleration of a backend that commands one
                      (``ur``: movej's ``a``), deg/s^2 (None: the backend's own setting).
    """

    joint_limits_rad: np.ndarray
    max_speed_deg_s: float
    max_step_deg: float | None = None
    move_timeout_s: float = 30.0
    max_acceleration_deg_s2: float | None = None

    @classmethod
    def from_section(cls, section: SafetySection, robot) -> SafetyLimits:
        """The cell's parsed ``safety`` section for ``robot`` (RobotModel: the default joint
        limits; the cell's may not be wider)."""
        return cls(section.joint_limits_rad(robot), section.max_joint_speed_deg_s, section.max_step_deg,
                   section.move_timeout_s, section.max_joint_acceleration_deg_s2)


def error_reply(exc: DriverError) -> dict[str, Any]:
    """The reply dict recorded for a raw op that raised ``exc``."""
    return {"error": {"type": type(exc).__name__, "message": str(exc),
                      "code": getattr(exc, "code", None)}}


def error_from_reply(reply: dict[str, Any]) -> DriverError:
    """Rebuild the exception of an ``error`` reply (unknown types become DriverError)."""
    err = reply["error"]
    cls = getattr(errors, str(err.get("type")), None)
    if not (isinstance(cls, type) and issubclass(cls, DriverError)):
        cls = DriverError
    if cls is ControllerFault:
        return ControllerFault(err.get("message", ""), err.get("code"))
    return cls(err.get("message", ""))


def raise_for_result(result: int, what: str, status_hint: str = "") -> None:
    """Turn a refused command (:class:`CommandResult` code) into the matching error."""
    if result == CommandResult.OK:
        return
    try:
        name = CommandResult(result).name
    except ValueError:
        name = f"code {result}"
    message = f"controller refused {what}: {name}{status_hint}"
    if result == CommandResult.ESTOP:
        raise EmergencyStop(message)
    if result == CommandResult.FAULT:
        raise ControllerFault(message)
    if result == CommandResult.OUT_OF_RANGE:
        raise LimitViolation(message)
    raise DriverError(message)


class RobotController:
    """A 6-axis arm controller; backends implement the link and request hooks only.

    Args:
        limits: the cell's :class:`SafetyLimits`.
        robot_max_speed_rad_s: (6,) per-joint speed limits of the robot (inf where unknown).
        recorder: object with ``record_controller(op, request, reply)``, or None.
        poll_period_s: period of the status polls in :meth:`wait_in_position`, seconds.
        reconnect_attempts: re-openings of a dropped link before ConnectionLostError.
        sleep: injectable ``sleep(seconds)`` for every wait: status polls, reconnection
            back-off, acknowledgement polls (replay passes a no-op).
        clock: injectable monotonic clock in seconds for the deadlines of those waits.
    """

    backend: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls._raw_op is RobotController._raw_op:
            missing = [h for h in REQUEST_HOOKS if getattr(cls, h) is getattr(RobotController, h)]
            if missing:
                raise TypeError(f"{cls.__name__} must implement {', '.join(missing)} (or override _raw_op)")

    def __init__(self, *, limits: SafetyLimits, robot_max_speed_rad_s: Any = None, recorder: Any = None,
                 poll_period_s: float = 0.02, reconnect_attempts: int = 3,
                 sleep: Callable[[float], None] = time.sleep, clock: Callable[[], float] = time.monotonic):
        if type(self) is RobotController:
            raise TypeError("RobotController is abstract: use a backend (armcal.drivers.registry)")
        self.limits = limits
        speeds = (np.full(N_JOINTS, np.inf) if robot_max_speed_rad_s is None
                  else np.asarray(robot_max_speed_rad_s, float))
        self.robot_max_speed_deg_s = np.rad2deg(speeds)
        self.recorder = recorder
        self.poll_period_s = float(poll_period_s)
        self.reconnect_attempts = int(reconnect_attempts)
        self.reconnects = 0
        """How many times a dropped link was re-opened (diagnostics)."""
        self._sleep = sleep
        self._clock = clock
        self._lock = threading.RLock()
        self._connected = False
        self._last_q_deg: np.ndarray | None = None
        self._target_deg: np.ndarray | None = None
        self.moves_sent: list[tuple[tuple[float, ...], float]] = []
        """Every move the controller accepted: (joints_deg, speed_deg_s) as sent (robot time)."""
        self.move_wall_s: list[tuple[float, float]] = []
        """(motion_s, settle_s) of every move waited for, wall seconds (time.monotonic, never the
        injectable clock, which a replay answers from the recording): from the move's reply to
        the first status no longer moving, and from there to in-position."""
        self._move_sent_at: float | None = None
        self._arrived_at: float | None = None

    # --- construction from a cell -----------------------------------------------------

    @classmethod
    def from_cell(cls, cell: Cell, *, robot: Any, recorder: Any = None,
                  replayer: Any = None, **kwargs: Any) -> RobotController:
        """Build this backend from a parsed cell (its ``controller`` and ``safety`` sections).

        ``robot`` is the cell's nominal RobotModel (default joint limits, speed limits).
        ``replayer`` is for the replay backend; a live backend ignores it. The section's own
        keys, read at load by :meth:`options_from_section`, are this class's when the section
        names it (a class built for another section's cell takes none of them).
        """
        limits = SafetyLimits.from_section(cell.require_safety(), robot)
        section = cell.require_controller()
        options = dict(section.options) if section.backend == cls.backend else {}
        return cls(limits=limits, robot_max_speed_rad_s=robot.max_speed, recorder=recorder,
                   **options, **kwargs)

    @classmethod
    def options_from_section(cls, f: Fields, cell_dir: Path) -> dict[str, Any]:
        """Constructor keyword arguments from the ``controller`` section (backend specific),
        read once when the cell is loaded; files it names resolve in ``cell_dir`` first."""
        return {}

    # --- the chokepoint ---------------------------------------------------------------

    def _transact(self, op: str, request: dict[str, Any]) -> dict[str, Any]:
        """Run one raw op, record ``(op, request, reply)``, raise a recorded error reply."""
        if op not in RAW_OPS:
            raise ValueError(f"unknown controller op {op!r}")
        with self._lock:
            cause: BaseException | None = None
            try:
                reply = self._raw_op(op, request)
            except DriverError as exc:
                reply, cause = error_reply(exc), exc
            if self.recorder is not None:
                self.recorder.record_controller(op, request, reply)
            if "error" in reply:
                if cause is not None:
                    raise cause
                raise error_from_reply(reply)
            return reply

    def _raw_op(self, op: str, request: dict[str, Any]) -> dict[str, Any]:
        """Dispatch to ``_raw_<op>``; a replay backend overrides this one method instead."""
        reply: dict[str, Any] = getattr(self, f"_raw_{op}")(request)
        return reply

    # --- the link (owned here; backends give the transport) -----------------------------

    @property
    def link_name(self) -> str:
        """The link in messages, e.g. "modbus_tcp: 127.0.0.1:502" (backends say more)."""
        return self.backend

    def _open_link(self) -> None:
        """Open the transport; raise ConnectionLostError when the device is not there."""

    def _handshake(self) -> dict[str, Any]:
        """The first exchange on a newly opened link; returns backend info for the log."""
        return {}

    def _close_link(self) -> None:
        """Release the transport (idempotent, never raises)."""

    def _raw_connect(self, request: dict[str, Any]) -> dict[str, Any]:
        """Open the link and run the handshake; a failed handshake leaves nothing open."""
        self._open_link()
        try:
            return self._handshake()
        except BaseException:
            self._close_link()
            raise

    def _reconnect(self) -> None:
        """Re-open a dropped link, at most ``reconnect_attempts`` times with a doubling
        back-off (50 ms up to 1 s, through the injected sleep); ConnectionLostError when all
        fail. The handshake is not repeated: the controller's state outlives the link."""
        self._close_link()
        last: Exception | None = None
        for attempt in range(self.reconnect_attempts):
            if attempt:
                self._sleep(min(0.05 * 2 ** (attempt - 1), 1.0))
            try:
                self._open_link()
            except ConnectionLostError as exc:
                last = exc
                continue
            self.reconnects += 1
            log.warning("%s: reconnected (attempt %d)", self.link_name, attempt + 1)
            return
        raise ConnectionLostError(f"{self.link_name}: link lost; {self.reconnect_attempts} reconnection "
                                  f"attempts failed ({last})")

    # --- request hooks (raw I/O) --------------------------------------------------------

    def _raw_read_joints(self, request: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def _raw_status(self, request: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def _raw_move(self, request: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def _raw_stop(self, request: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    # --- public API -------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected

    def connect(self) -> RobotController:
        """Open the link (idempotent). Returns self."""
        with self._lock:
            if not self._connected:
                info = self._transact("connect", {})
                self._connected = True
                log.info("%s controller connected %s", self.backend, info or "")
        return self

    def close(self) -> None:
        """Release the link (idempotent, never raises). Does not stop the arm."""
        with self._lock:
            if self._connected:
                self._connected = False
                try:
                    self._close_link()
                finally:
                    log.info("%s controller closed", self.backend)

    def __enter__(self) -> RobotController:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def _require_connected(self) -> None:
        if not self._connected:
            raise DriverError("controller is not connected (call connect())")

    def read_joints(self) -> np.ndarray:
        """The joint readings, (6,) radians."""
        self._require_connected()
        reply = self._transact("read_joints", {})
        q_deg = np.asarray(reply["joints_deg"], dtype=float)
        if q_deg.shape != (N_JOINTS,) or not np.all(np.isfinite(q_deg)):
            raise errors.ProtocolError(f"controller: joint reading is not 6 finite numbers: {reply['joints_deg']!r}")
        lim = np.rad2deg(self.limits.joint_limits_rad)
        wild = np.flatnonzero((q_deg < lim[:, 0] - READING_SLACK_DEG) | (q_deg > lim[:, 1] + READING_SLACK_DEG))
        if wild.size:
            j = int(wild[0])
            raise errors.ProtocolError(
                f"controller: joint {j + 1} reads {q_deg[j]:g} deg, more than {READING_SLACK_DEG:g} deg outside "
                f"its limits [{lim[j, 0]:g}, {lim[j, 1]:g}]: no arm is there (a wrong register map or "
                f"encoding?)")
        self._last_q_deg = q_deg
        return np.deg2rad(q_deg)

    def status(self) -> ControllerStatus:
        """The controller's state flags (one status poll)."""
        self._require_connected()
        return ControllerStatus.from_dict(self._transact("status", {}))

    def check_move(self, q_rad, speed_deg_s: float | None = None,
                   speed_fraction: float | None = None) -> tuple[np.ndarray, float]:
        """Validate a target without sending it: (target deg (6,), capped speed deg/s).

        Raises LimitViolation for a target outside the joint limits, a step larger than
        ``max_step_deg`` from the last read or commanded position, or a bad speed.
        """
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise LimitViolation(f"target must be 6 finite joint angles, got {np.asarray(q_rad).tolist()!r}")
        lo, hi = self.limits.joint_limits_rad[:, 0], self.limits.joint_limits_rad[:, 1]
        bad = (q < lo) | (q > hi)
        if bad.any():
            j = int(np.argmax(bad))
            raise LimitViolation(
                f"joint {j + 1} target {np.rad2deg(q[j]):.3f} deg is outside its limits "
                f"[{np.rad2deg(lo[j]):.3f}, {np.rad2deg(hi[j]):.3f}] deg; nothing was sent")
        q_deg = np.rad2deg(q)
        if self.limits.max_step_deg is not None:
            ref = self._target_deg if self._target_deg is not None else self._last_q_deg
            if ref is not None:
                step = np.abs(q_deg - ref)
                if step.max() > self.limits.max_step_deg:
                    j = int(np.argmax(step))
                    raise LimitViolation(
                        f"joint {j + 1} would move {step[j]:.3f} deg in one move, more than "
                        f"safety.max_step_deg = {self.limits.max_step_deg:g}; nothing was sent")
        cap = self.limits.max_speed_deg_s
        if speed_deg_s is not None and speed_fraction is not None:
            raise LimitViolation("give speed_deg_s or speed_fraction, not both")
        if speed_fraction is not None:
            if not 0.0 < speed_fraction <= 1.0:
                raise LimitViolation(f"speed_fraction must be in (0, 1], got {speed_fraction!r}")
            speed = speed_fraction * cap
        elif speed_deg_s is not None:
            if not (np.isfinite(speed_deg_s) and speed_deg_s > 0):
                raise LimitViolation(f"speed must be a positive number of deg/s, got {speed_deg_s!r}")
            speed = float(speed_deg_s)
        else:
            speed = cap
        # The joints that actually move must respect their own limits too.
        moving = np.ones(N_JOINTS, bool) if self._last_q_deg is None else np.abs(q_deg - self._last_q_deg) > 0
        per_joint = float(np.min(self.robot_max_speed_deg_s[moving])) if moving.any() else np.inf
        capped = min(speed, cap, per_joint)
        if capped < speed:
            log.warning("speed %.3f deg/s capped at %.3f deg/s", speed, capped)
        return q_deg, capped

    def move_joints(self, q_rad, *, speed_deg_s: float | None = None,
                    speed_fraction: float | None = None) -> int:
        """Command a joint move to ``q_rad`` (6,) rad; returns the controller's sequence number.

        Before anything is sent: the limit, step and speed checks of :meth:`check_move`, and
        a status poll that refuses to move on e-stop, fault, or outside remote mode. Speed:
        ``speed_deg_s`` (deg/s) or ``speed_fraction`` of the cell's cap (default: the cap).
        Does not wait; call :meth:`wait_in_position`.
        """
        self._require_connected()
        with self._lock:
            if self._last_q_deg is None and self.limits.max_step_deg is not None:
                self.read_joints()
            q_deg, speed = self.check_move(q_rad, speed_deg_s, speed_fraction)
            st = self.status()
            self._refuse_unsafe(st, "move")
            if not st.remote_mode:
                raise DriverError("controller: not in remote mode; nothing was sent")
            request = {"joints_deg": [float(v) for v in q_deg], "speed_deg_s": float(speed)}
            log.info("move to %s deg at %.3f deg/s", np.round(q_deg, 3).tolist(), speed)
            reply = self._transact("move", request)
            raise_for_result(int(reply.get("result", 0)), "the move")
            self._target_deg = q_deg
            self.moves_sent.append((tuple(float(v) for v in q_deg), float(speed)))
            self._move_sent_at, self._arrived_at = time.monotonic(), None
            return int(reply.get("seq", 0))

    def wait_in_position(self, timeout_s: float | None = None) -> ControllerStatus:
        """Poll :meth:`status` every ``poll_period_s`` until in position; returns that status.

        An e-stop stops the arm and raises EmergencyStop, a fault stops the arm and raises
        ControllerFault (both quote the status's ``detail``), and
        no in-position within ``timeout_s`` (default ``safety.move_timeout_s``) stops the
        arm and raises DriverTimeoutError.
        """
        self._require_connected()
        timeout = self.limits.move_timeout_s if timeout_s is None else float(timeout_s)
        deadline = self._clock() + timeout
        while True:
            st = self.status()
            self._refuse_unsafe(st, "wait", stop_on_fault=True)
            if not st.moving and self._arrived_at is None:
                self._arrived_at = time.monotonic()
            if st.in_position and not st.moving:
                if self._target_deg is not None:
                    self._last_q_deg = self._target_deg
                if self._move_sent_at is not None and self._arrived_at is not None:
                    self.move_wall_s.append((self._arrived_at - self._move_sent_at,
                                             time.monotonic() - self._arrived_at))
                    self._move_sent_at = None
                return st
            if self._clock() >= deadline:
                self._stop_quietly()
                raise DriverTimeoutError(f"controller: not in position after {timeout:g} s; arm stopped")
            self._sleep(self.poll_period_s)

    def stop(self, reason: str = "") -> None:
        """Stop the arm now (decelerate and hold). Safe to call at any time while connected.

        reason: recorded with the request when given; "interrupt" marks the stop that ends a
        run interrupted by the user, which is where replay of that run ends.
        """
        self._require_connected()
        reply = self._transact("stop", {"reason": reason} if reason else {})
        self._target_deg = None
        self._last_q_deg = None      # stopped somewhere on the way: read before the next step check
        raise_for_result(int(reply.get("result", 0)), "stop")
        log.info("arm stopped")

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except DriverError as exc:
            log.error("stop after failure also failed: %s", exc)

    def _refuse_unsafe(self, st: ControllerStatus, what: str, stop_on_fault: bool = False) -> None:
        """E-stop or fault: raise. While waiting on a move (``stop_on_fault``) the arm is sent a
        stop first, so no pending target survives the e-stop's release or the fault's reset."""
        if st.estop or st.fault:
            # halted somewhere unknown: the next step check starts from a fresh reading
            self._target_deg = self._last_q_deg = None
            if stop_on_fault:
                self._stop_quietly()
        detail = f": {st.detail}" if st.detail else ""
        if st.estop:
            raise EmergencyStop(f"controller: emergency stop is active ({what}){detail}")
        if st.fault:
            raise ControllerFault(f"controller: fault {st.fault_code} ({what}){detail}", st.fault_code)


COMMON_KEYS = {"backend", "poll_period_s", "reconnect_attempts"}
"""Keys every backend's ``controller`` section may carry."""


def controller_options_common(f: Fields) -> dict[str, Any]:
    """Constructor keywords from the keys every ``controller`` section may carry."""
    return {"poll_period_s": f.number("poll_period_s", 0.02, min=0.0, max=1.0),
            "reconnect_attempts": f.integer("reconnect_attempts", 3, min=0, max=100)}


def check_backend_keys(f: Fields, allowed: set[str]) -> None:
    """Refuse unknown keys in a ``controller`` section (``backend`` and common keys allowed)."""
    f.unknown_keys(allowed | COMMON_KEYS)


__all__ = ["CommandResult", "ConfigError", "ControllerStatus", "RobotController", "SafetyLimits",
           "N_JOINTS", "RAW_OPS", "STATUS_FIELDS", "error_from_reply", "error_reply", "raise_for_result"]
