"""``ur``: a Universal Robots arm through what its controller offers with nothing installed:
RTDE for the state, the script interface for motion, the dashboard server for remote control.

Cell keys (``controller`` section, docs/cell-format.md, docs/ur.md)::

    controller:
      backend: ur
      host: 192.168.0.20            # the robot's address (the simulator: 127.0.0.1)
      rtde_port: 30004              # RTDE
      script_port: 30002            # the secondary client (script) interface
      dashboard_port: 29999         # the dashboard server
      frequency_hz: null            # RTDE output rate; null: 500 on e-Series, 125 on CB3
      timeout_s: 1.0                # per request and per data package
      ack_timeout_s: 2.0            # the controller must start a program within this
      ack_register: 24              # output_int_register_24 (started) and _25 (done)
      acceleration_deg_s2: 80       # movej's a, capped at safety.max_joint_acceleration_deg_s2
      stop_deceleration_deg_s2: 150 # stopj's a
      settle_s: 0.05                # at rest at the target this long (controller time) = in position
      in_position_tolerance_deg: 0.01
      at_rest_speed_deg_s: 0.05

Reading: one RTDE connection with an output recipe (:data:`OUTPUTS`: ``actual_q``,
``target_q``, ``actual_qd``, ``robot_mode``, ``safety_status`` — ``safety_mode`` on a
controller that lacks it —, ``runtime_state``, ``speed_scaling``, ``timestamp`` and the two
acknowledgement registers) negotiated at protocol version 2, else 1. A read drains every
package already queued and returns the next one to arrive, so it is never older than the
request (at most one RTDE cycle of waiting: 2 ms at 500 Hz).

Motion: one program per move on the script interface (:mod:`.ur_script`), speed as the base
class capped it, acceleration capped by the cell; taken when RTDE shows the started register
at its sequence number, never re-sent. In position: the done register at that number, the
arm within ``in_position_tolerance_deg`` of the target, every joint slower than
``at_rest_speed_deg_s``, for ``settle_s`` of the controller's clock. Stop: ``stopj``.
A move is refused, with nothing sent, outside remote control (dashboard ``is in remote
control``; a controller that does not know the query, PolyScope < 5.6 or CB3, has no local
mode), when the robot mode is not RUNNING, or the safety mode not NORMAL or REDUCED.

Status: e-stop = safety mode SYSTEM_ or ROBOT_EMERGENCY_STOP; fault = any other safety mode
but NORMAL and REDUCED (protective stop, safeguard stop, violation, fault, ...), with that
safety mode as the fault code; ``ready`` also needs robot mode RUNNING and remote control.
"""

from __future__ import annotations

import logging
import select
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np

from armcal.cell_config.errors import (
    ConnectionLostError,
    ControllerFault,
    DriverError,
    DriverTimeoutError,
    EmergencyStop,
    LimitViolation,
    ProtocolError,
)
from armcal.cell_config.fields import Fields

from . import rtde_protocol as rp
from . import ur_script as us
from .base import N_JOINTS, RobotController, check_backend_keys, controller_options_common

log = logging.getLogger(__name__)

_KEYS = {"host", "rtde_port", "script_port", "dashboard_port", "frequency_hz", "timeout_s", "ack_timeout_s",
         "ack_register", "acceleration_deg_s2", "stop_deceleration_deg_s2", "settle_s",
         "in_position_tolerance_deg", "at_rest_speed_deg_s"}
OUTPUTS = ("timestamp", "actual_q", "target_q", "actual_qd", "robot_mode", "safety_status", "runtime_state",
           "speed_scaling")
"""The output recipe, before the two acknowledgement registers."""
MAX_FREQUENCY_HZ = 500.0
MAX_SEQ = 2 ** 31 - 1
_RECV = 65536


class _Dropped(Exception):
    """Internal: a link was found closed by the controller (or reset) during a request."""


class URController(RobotController):
    """A Universal Robots controller (CB3 3.4+ or e-Series) over RTDE, script and dashboard.

    Args:
        host: the robot's address.
        rtde_port, script_port, dashboard_port: its TCP ports.
        frequency_hz: RTDE output rate (None: 500 on e-Series, 125 on CB3).
        timeout_s: for connecting, a dashboard answer, an RTDE reply or data package, seconds.
        ack_timeout_s: time the controller has to start a program, seconds.
        ack_register: output integer registers ``ack_register`` (started) and ``+ 1`` (done).
        acceleration_deg_s2: movej's acceleration (capped at the cell's
            ``safety.max_joint_acceleration_deg_s2``), deg/s^2.
        stop_deceleration_deg_s2: stopj's deceleration, deg/s^2.
        settle_s: time at rest at the target before in position, controller seconds.
        in_position_tolerance_deg: largest joint error at the target, deg.
        at_rest_speed_deg_s: every joint slower than this is at rest, deg/s.
        **kwargs: :class:`RobotController` arguments (limits, recorder, poll_period_s, ...).
    """

    backend = "ur"

    def __init__(self, host: str, *, rtde_port: int = 30004, script_port: int = 30002, dashboard_port: int = 29999,
                 frequency_hz: float | None = None, timeout_s: float = 1.0, ack_timeout_s: float = 2.0,
                 ack_register: int = 24, acceleration_deg_s2: float = 80.0, stop_deceleration_deg_s2: float = 150.0,
                 settle_s: float = 0.05, in_position_tolerance_deg: float = 0.01, at_rest_speed_deg_s: float = 0.05,
                 **kwargs: Any):
        super().__init__(**kwargs)
        self.host = host
        self.ports = {"rtde": int(rtde_port), "script": int(script_port), "dashboard": int(dashboard_port)}
        self.frequency_hz = None if frequency_hz is None else float(frequency_hz)
        self.timeout_s = float(timeout_s)
        self.ack_timeout_s = float(ack_timeout_s)
        self.ack_register = int(ack_register)
        cap = self.limits.max_acceleration_deg_s2
        self.acceleration_deg_s2 = float(acceleration_deg_s2) if cap is None else min(float(acceleration_deg_s2), cap)
        self.stop_deceleration_deg_s2 = float(stop_deceleration_deg_s2)
        self.settle_s = float(settle_s)
        self.tolerance_deg = float(in_position_tolerance_deg)
        self.rest_speed_deg_s = float(at_rest_speed_deg_s)
        self._socks: dict[str, socket.socket] = {}
        self._bufs: dict[str, bytes] = {}
        self._recipe: rp.Recipe | None = None
        self.protocol_version = 0
        self.urcontrol: tuple[int, ...] = ()
        self._state: dict[str, Any] | None = None
        self._packages = 0
        self._messages: list[str] = []
        self._remote_query = True
        self._seq = 0
        self._command: tuple[int, np.ndarray] | None = None   # (seq, target rad) of the last move
        self._rest_since: float | None = None

    @classmethod
    def options_from_section(cls, f: Fields, cell_dir: Path) -> dict[str, Any]:
        check_backend_keys(f, _KEYS)
        return dict(host=f.text("host"), rtde_port=f.integer("rtde_port", 30004, min=0, max=65535),
                    script_port=f.integer("script_port", 30002, min=0, max=65535),
                    dashboard_port=f.integer("dashboard_port", 29999, min=0, max=65535),
                    frequency_hz=f.number("frequency_hz", None, min=1.0, max=MAX_FREQUENCY_HZ),
                    timeout_s=f.number("timeout_s", 1.0, min=1e-3, max=60.0),
                    ack_timeout_s=f.number("ack_timeout_s", 2.0, min=1e-3, max=60.0),
                    ack_register=f.integer("ack_register", 24, min=0, max=46),
                    acceleration_deg_s2=f.number("acceleration_deg_s2", 80.0, min=1e-3, max=10000.0),
                    stop_deceleration_deg_s2=f.number("stop_deceleration_deg_s2", 150.0, min=1e-3, max=10000.0),
                    settle_s=f.number("settle_s", 0.05, min=0.0, max=10.0),
                    in_position_tolerance_deg=f.number("in_position_tolerance_deg", 0.01, min=1e-6, max=1.0),
                    at_rest_speed_deg_s=f.number("at_rest_speed_deg_s", 0.05, min=1e-6, max=10.0),
                    **controller_options_common(f))

    # --- the link: three sockets ---------------------------------------------------------

    @property
    def link_name(self) -> str:
        return f"ur: {self.host} (rtde {self.ports['rtde']}, script {self.ports['script']}, " \
               f"dashboard {self.ports['dashboard']})"

    def _endpoint(self, name: str) -> str:
        return f"{self.host}:{self.ports[name]} ({name})"

    def _open_link(self) -> None:
        """Connect all three; set RTDE up (version, recipe, start). A failure closes them all."""
        try:
            for name in ("rtde", "dashboard", "script"):
                try:
                    sock = socket.create_connection((self.host, self.ports[name]), timeout=self.timeout_s)
                except OSError as exc:
                    raise ConnectionLostError(f"ur: cannot connect to {self._endpoint(name)}: "
                                              f"{exc.strerror or exc}") from None
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._socks[name], self._bufs[name] = sock, b""
            self._setup_rtde()
            greeting = self._dashboard_line()
            if not greeting.startswith("Connected"):
                raise ProtocolError(f"ur: {self._endpoint('dashboard')} greeted with {greeting[:80]!r}")
        except _Dropped as exc:
            self._close_link()
            raise ConnectionLostError(f"ur: {exc} while connecting") from None
        except BaseException:
            self._close_link()
            raise

    def _close_link(self) -> None:
        socks, self._socks = self._socks, {}
        for sock in socks.values():
            try:
                sock.close()
            except OSError:             # already closed by the peer: nothing left to release
                pass
        self._bufs = {}
        self._recipe = None

    def _handshake(self) -> dict[str, Any]:
        polyscope = self._dashboard_request("PolyscopeVersion")
        state = self._fresh_state()
        self._seq = int(state[self._register_name(0)])
        return {"endpoint": self.host, "ports": dict(self.ports), "rtde_protocol": self.protocol_version,
                "urcontrol": ".".join(str(v) for v in self.urcontrol), "polyscope": polyscope,
                "frequency_hz": self._frequency(), "recipe": list(self._recipe.names) if self._recipe else []}

    # --- RTDE ---------------------------------------------------------------------------

    def _register_name(self, offset: int) -> str:
        return f"output_int_register_{self.ack_register + offset}"

    def _frequency(self) -> float:
        if self.frequency_hz is not None:
            return self.frequency_hz
        return MAX_FREQUENCY_HZ if self.urcontrol and self.urcontrol[0] >= 5 else 125.0

    def _setup_rtde(self) -> None:
        for version in rp.PROTOCOL_VERSIONS:
            reply = self._rtde_exchange(rp.REQUEST_PROTOCOL_VERSION, rp.protocol_version_payload(version))
            if rp.parse_accepted(reply, "protocol version"):
                self.protocol_version = version
                break
        else:
            raise ProtocolError(f"ur: {self._endpoint('rtde')} accepts neither RTDE protocol version "
                                f"{' nor '.join(str(v) for v in rp.PROTOCOL_VERSIONS)}{self._last_message()}")
        self.urcontrol = rp.parse_urcontrol_version(self._rtde_exchange(rp.GET_URCONTROL_VERSION))
        names = [*OUTPUTS, self._register_name(0), self._register_name(1)]
        payload = self._rtde_exchange(rp.SETUP_OUTPUTS, rp.setup_outputs_payload(names, self._frequency(),
                                                                                 self.protocol_version))
        _, types = rp.parse_setup_reply(payload, self.protocol_version)
        if len(types) == len(names) and types[names.index("safety_status")] == rp.NOT_FOUND:
            names[names.index("safety_status")] = "safety_mode"      # older controllers
            payload = self._rtde_exchange(rp.SETUP_OUTPUTS, rp.setup_outputs_payload(names, self._frequency(),
                                                                                     self.protocol_version))
        try:
            self._recipe = rp.Recipe.from_reply(payload, names, version=self.protocol_version)
        except ProtocolError as exc:
            raise ProtocolError(f"ur: {self._endpoint('rtde')}: {exc}{self._last_message()}") from None
        if not rp.parse_accepted(self._rtde_exchange(rp.START), "start"):
            raise ProtocolError(f"ur: {self._endpoint('rtde')} refused to start the data "
                                f"synchronisation{self._last_message()}")

    def _last_message(self) -> str:
        return f" (controller: {self._messages[-1]})" if self._messages else ""

    def _read(self, name: str, timeout: float) -> bool:
        """Receive what is there within ``timeout`` s into the buffer; False if nothing came."""
        sock = self._socks.get(name)
        if sock is None:
            raise _Dropped(f"{self._endpoint(name)} is not connected")
        try:
            readable, _, _ = select.select([sock], [], [], max(0.0, timeout))
            if not readable:
                return False
            data = sock.recv(_RECV)
        except (OSError, ValueError) as exc:
            raise _Dropped(f"{self._endpoint(name)}: {exc}") from None
        if not data:
            raise _Dropped(f"{self._endpoint(name)} closed the connection")
        self._bufs[name] += data
        return True

    def _rtde_packages(self, timeout: float) -> list[tuple[int, bytes]]:
        """Every complete RTDE package within ``timeout``; data packages update the state."""
        self._read("rtde", timeout)
        while self._read("rtde", 0.0):
            pass
        packages, self._bufs["rtde"] = rp.split_packages(self._bufs["rtde"])
        for ptype, payload in packages:
            if ptype == rp.DATA_PACKAGE and self._recipe is not None:
                self._state = self._recipe.unpack(payload)
                self._packages += 1
            elif ptype == rp.TEXT_MESSAGE:
                level, source, text = rp.parse_text_message(payload, self.protocol_version or 1)
                self._note(f"{level} from {source or 'controller'}: {text}")
        return packages

    def _rtde_exchange(self, ptype: int, payload: bytes = b"") -> bytes:
        """Send one RTDE request and return its reply's payload."""
        self._send("rtde", rp.encode(ptype, payload))
        deadline = time.monotonic() + self.timeout_s
        while True:
            for got, body in self._rtde_packages(deadline - time.monotonic()):
                if got == ptype:
                    return body
            if time.monotonic() >= deadline:
                raise DriverTimeoutError(f"ur: {self._endpoint('rtde')} did not answer {chr(ptype)!r} "
                                         f"within {self.timeout_s:g} s")

    def _fresh_state(self) -> dict[str, Any]:
        """The first data package to arrive after this call (the queued ones are older)."""
        self._rtde_packages(0.0)
        seen = self._packages
        deadline = time.monotonic() + self.timeout_s
        while self._packages == seen:
            if time.monotonic() >= deadline:
                self._close_link()      # a late package must not pass for the next request's
                raise DriverTimeoutError(f"ur: no RTDE data package from {self._endpoint('rtde')} "
                                         f"within {self.timeout_s:g} s")
            self._rtde_packages(deadline - time.monotonic())
        assert self._state is not None
        return self._state

    def _send(self, name: str, data: bytes) -> None:
        sock = self._socks.get(name)
        if sock is None:
            raise _Dropped(f"{self._endpoint(name)} is not connected")
        try:
            sock.sendall(data)
        except OSError as exc:
            raise _Dropped(f"{self._endpoint(name)}: {exc}") from None

    def _alive(self, name: str) -> bool:
        """False when the controller closed this socket (checked before sending a program)."""
        sock = self._socks.get(name)
        if sock is None:
            return False
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            return not readable or sock.recv(1, socket.MSG_PEEK) != b""
        except (OSError, ValueError):
            return False

    def _note(self, text: str) -> None:
        log.warning("ur: %s", text)
        self._messages = [*self._messages[-49:], text]

    # --- dashboard and script interface ----------------------------------------------------

    def _dashboard_line(self) -> str:
        deadline = time.monotonic() + self.timeout_s
        while b"\n" not in self._bufs["dashboard"]:
            if not self._read("dashboard", deadline - time.monotonic()) and time.monotonic() >= deadline:
                self._close_link()
                raise DriverTimeoutError(f"ur: {self._endpoint('dashboard')} did not answer within "
                                         f"{self.timeout_s:g} s")
        line, _, self._bufs["dashboard"] = self._bufs["dashboard"].partition(b"\n")
        return line.decode("utf-8", "replace").strip()

    def _dashboard_request(self, command: str) -> str:
        self._bufs["dashboard"] = b""
        self._send("dashboard", command.encode() + b"\n")
        return self._dashboard_line()

    def _remote(self) -> bool:
        """The dashboard's ``is in remote control`` (True where the controller has no such mode)."""
        if not self._remote_query:
            return True
        answer = self._dashboard_request("is in remote control")
        if answer in ("true", "false"):
            return answer == "true"
        if answer.startswith("could not understand"):
            self._remote_query = False
            log.warning("ur: the dashboard does not know `is in remote control` (PolyScope < 5.6 or CB3): "
                        "no local mode to check")
            return True
        raise ProtocolError(f"ur: `is in remote control` answered {answer[:80]!r}")

    def _script_messages(self) -> list[us.RobotMessage]:
        """Robot messages the script interface sent since the last look (other packages skipped)."""
        while self._read("script", 0.0):
            pass
        packages, self._bufs["script"] = us.split_secondary(self._bufs["script"])
        out = []
        for ptype, payload in packages:
            if ptype == us.ROBOT_MESSAGE:
                message = us.decode_robot_message(payload)
                if message is not None:
                    self._note(f"script interface: {message.text}")
                    out.append(message)
        return out

    # --- requests ---------------------------------------------------------------------------

    def _with_link(self, request):
        """Run a READ; a link found dropped is re-opened (bounded, base class) and the read run once more."""
        try:
            return request()
        except _Dropped as exc:
            log.warning("ur: %s; reconnecting", exc)
            self._reconnect()
        try:
            return request()
        except _Dropped as exc:
            self._close_link()
            raise ConnectionLostError(f"ur: {exc} again after reconnecting") from None

    def _raw_op(self, op: str, request: dict[str, Any]) -> dict[str, Any]:
        """The base class's dispatch; a link found dropped where no reconnection applies is
        a ConnectionLostError (the link is closed, so the next request re-opens it)."""
        try:
            return super()._raw_op(op, request)
        except _Dropped as exc:
            self._close_link()
            raise ConnectionLostError(f"ur: {exc}") from None

    def _raw_read_joints(self, request: dict) -> dict:
        state = self._with_link(self._fresh_state)
        return {"joints_deg": [float(v) for v in np.rad2deg(state["actual_q"])]}

    def _raw_status(self, request: dict) -> dict:
        # the script interface streams state of its own (10 Hz on a real UR): read it away here
        # too, so it never piles up between moves
        state, remote, _ = self._with_link(lambda: (self._fresh_state(), self._remote(), self._script_messages()))
        return self._status_of(state, remote)

    def _status_of(self, state: dict[str, Any], remote: bool) -> dict[str, Any]:
        safety = int(state.get("safety_status", state.get("safety_mode", 0)))
        robot_mode, runtime = int(state["robot_mode"]), int(state["runtime_state"])
        estop = safety in rp.SAFETY_EMERGENCY_STOPS
        fault = not estop and safety not in (rp.SAFETY_NORMAL, rp.SAFETY_REDUCED)
        speed = float(np.max(np.abs(np.rad2deg(state["actual_qd"]))))
        moving = not (estop or fault) and (runtime == rp.RUNTIME_PLAYING or speed > self.rest_speed_deg_s)
        in_position = not (estop or fault or moving)
        if self._command is not None:
            seq, target = self._command
            err = max(float(np.max(np.abs(np.rad2deg(np.subtract(state[k], target)))))
                      for k in ("actual_q", "target_q"))
            at_rest = in_position and int(state[self._register_name(1)]) == seq and err <= self.tolerance_deg
            if not at_rest:
                self._rest_since = None
            elif self._rest_since is None:
                self._rest_since = float(state["timestamp"])
            in_position = at_rest and float(state["timestamp"]) - (self._rest_since or 0.0) >= self.settle_s
        detail = []
        if safety != rp.SAFETY_NORMAL:
            detail.append(f"safety mode {rp.mode_name(rp.SAFETY_MODES, safety)}")
        if robot_mode != rp.ROBOT_MODE_RUNNING:
            detail.append(f"robot mode {rp.mode_name(rp.ROBOT_MODES, robot_mode)}")
        out: dict[str, Any] = {
            "ready": not (estop or fault) and remote and robot_mode == rp.ROBOT_MODE_RUNNING, "moving": moving,
            "in_position": in_position, "fault": fault, "fault_code": safety if fault else 0, "estop": estop,
            "remote_mode": remote,
            "ur": {"robot_mode": robot_mode, "safety_mode": safety, "runtime_state": runtime,
                   "speed_scaling": float(state["speed_scaling"]), "timestamp": float(state["timestamp"])}}
        if detail:
            out["detail"] = ", ".join(detail)
        return out

    def _refuse_unless_ready(self, state: dict[str, Any], remote: bool, what: str) -> None:
        """Nothing is sent unless remote control, robot mode RUNNING and a NORMAL or REDUCED safety mode."""
        safety = int(state.get("safety_status", state.get("safety_mode", 0)))
        name = rp.mode_name(rp.SAFETY_MODES, safety)
        if safety in rp.SAFETY_EMERGENCY_STOPS:
            raise EmergencyStop(f"ur: {name}: {what} refused; nothing was sent")
        if safety not in (rp.SAFETY_NORMAL, rp.SAFETY_REDUCED):
            raise ControllerFault(f"ur: safety mode {name}: {what} refused; nothing was sent", safety)
        if int(state["robot_mode"]) != rp.ROBOT_MODE_RUNNING:
            raise DriverError(f"ur: robot mode {rp.mode_name(rp.ROBOT_MODES, int(state['robot_mode']))}, not "
                              f"RUNNING (power on and release the brakes): {what} refused; nothing was sent")
        if not remote:
            raise DriverError(f"ur: not in remote control (pendant): {what} refused; nothing was sent")

    def _check_request(self, q_deg: np.ndarray, speed_deg_s: float) -> None:
        """The base class checked this move; a move that reaches here any other way is checked again."""
        lo, hi = np.rad2deg(self.limits.joint_limits_rad).T
        if q_deg.shape != (N_JOINTS,) or not np.all(np.isfinite(q_deg)):
            raise LimitViolation("ur: target must be 6 finite joint angles; nothing was sent")
        bad = (q_deg < lo - 1e-9) | (q_deg > hi + 1e-9)
        if bad.any():
            j = int(np.argmax(bad))
            raise LimitViolation(f"ur: joint {j + 1} target {q_deg[j]:.3f} deg is outside its limits "
                                 f"[{lo[j]:.3f}, {hi[j]:.3f}] deg; nothing was sent")
        if not (np.isfinite(speed_deg_s) and 0 < speed_deg_s <= self.limits.max_speed_deg_s + 1e-9):
            raise LimitViolation(f"ur: speed {speed_deg_s!r} deg/s is not in (0, "
                                 f"{self.limits.max_speed_deg_s:g}]; nothing was sent")

    def _raw_move(self, request: dict) -> dict:
        q_deg = np.asarray(request["joints_deg"], dtype=float)
        speed = float(request["speed_deg_s"])
        self._check_request(q_deg, speed)
        state, remote = self._with_link(lambda: (self._fresh_state(), self._remote()))
        self._refuse_unless_ready(state, remote, "the move")
        seq = self._seq % MAX_SEQ + 1
        program = us.move_program(seq, np.deg2rad(q_deg), np.deg2rad(self.acceleration_deg_s2),
                                  np.deg2rad(speed), self.ack_register)
        self._send_program(program, seq, "movej")
        self._command = (seq, np.deg2rad(q_deg))
        self._rest_since = None
        return {"accepted": True, "result": 0, "seq": seq}

    def _send_program(self, program: str, seq: int, what: str, *, must_start: bool = True) -> None:
        """Send one program (never twice) and wait until RTDE shows it started, or the script
        interface answers it. ``must_start`` False (a stop while the safety system holds the
        arm): neither within ``ack_timeout_s`` is no error."""
        if not (self._alive("script") and self._alive("rtde")):
            self._reconnect()              # nothing sent yet: not a retry
        self._script_messages()            # old messages are not this program's
        dropped = ""
        try:
            self._send("script", program.encode())
        except _Dropped as exc:
            dropped = str(exc)
        deadline = time.monotonic() + self.ack_timeout_s
        while time.monotonic() < deadline:
            try:
                state = self._fresh_state()
                messages = self._script_messages()
            except _Dropped as exc:
                dropped = dropped or str(exc)
                self._reconnect()
                continue
            if int(state[self._register_name(0)]) == seq:
                self._seq = seq
                return
            if messages:
                self._seq = seq
                if not must_start:
                    return
                raise DriverError(f"ur: the controller refused {what} seq {seq}: {messages[-1].text}; "
                                  f"nothing moved")
        if not must_start:
            self._seq = seq
            return
        if dropped:
            raise ConnectionLostError(f"ur: link lost while sending ({dropped}); the controller did not take "
                                      f"{what} seq {seq} (not re-sent)")
        self._seq = seq          # it might still start late: the next program must not share its number
        raise DriverTimeoutError(f"ur: the controller did not start {what} seq {seq} within "
                                 f"{self.ack_timeout_s:g} s (not re-sent){self._last_message()}")

    def _raw_stop(self, request: dict) -> dict:
        """stopj now. A stop may be sent again (unlike a move): a dead link is re-opened first."""
        try:
            state, remote = self._with_link(lambda: (self._fresh_state(), self._remote()))
        except DriverError as exc:
            state, remote = None, False
            log.error("ur: no state before stopping (%s); sending stopj anyway", exc)
            if not self._socks:
                self._reconnect()
        seq = self._seq % MAX_SEQ + 1
        program = us.stop_program(seq, np.deg2rad(self.stop_deceleration_deg_s2), self.ack_register)
        self._command, self._rest_since = None, None
        halted = state is None or not remote or int(state["robot_mode"]) != rp.ROBOT_MODE_RUNNING or \
            int(state.get("safety_status", state.get("safety_mode", 0))) not in (rp.SAFETY_NORMAL, rp.SAFETY_REDUCED)
        # halted: the safety system already holds the arm and the controller may run no program
        self._send_program(program, seq, "stopj", must_start=not halted)
        return {"accepted": True, "result": 0}
