"""A simulated Universal Robots controller: RTDE, the script interface and the dashboard server
over real sockets on loopback, in front of a :class:`~.arm.SimulatedArm`.

::

    with URSimServer(world.arm, rtde_port=0, script_port=0, dashboard_port=0) as ur:
        ur.addresses           # {"rtde": ("127.0.0.1", p1), "script": (...), "dashboard": (...)}
        ...                    # armcal's ``ur`` backend, or any RTDE client (ur-rtde, UR's own)
    ur.scripts                 # every program the script interface received, as text
    ur.dashboard_commands      # every dashboard line received

What it serves (UR's RTDE guide, URScript and dashboard server manuals):

- **RTDE** (standard port 30004): protocol versions 1 and 2 (``protocol_versions`` narrows
  them), ``v`` (URControl ``controller_version``), output recipes of the fields in
  :data:`OUTPUT_TYPES` (a field it does not know, or one listed in ``missing_fields`` as an
  older controller would, comes back ``NOT_FOUND`` and recipe id 0), input recipes of the
  input registers (``IN_USE`` when another connection holds one), start, pause, and data
  packages at the requested frequency (at most ``max_frequency_hz``; when it falls behind it
  skips packages, as the controller does, instead of queueing them), text messages.
- **The script interface** (30002): exactly the two programs armcal's ``ur`` backend sends
  (:mod:`armcal.drivers.controller.ur_script`): ``armcal_move`` (``movej``) and
  ``armcal_stop`` (``stopj``), with their acknowledgement registers. Anything else is a
  compile error: nothing runs, and a runtime-exception robot message
  (``syntax_error_on_line:N:...``) goes back on the stream. A program is refused (a text robot
  message, nothing runs) outside remote control, when the robot mode is not RUNNING or the
  safety mode is not NORMAL or REDUCED. A new program replaces a running one.
- **The dashboard server** (29999): ``is in remote control``, ``robotmode``, ``safetystatus``,
  ``safetymode``, ``programState``, ``PolyscopeVersion``, ``power on``, ``power off``,
  ``brake release``, ``unlock protective stop``, ``close safety popup``, ``stop``, ``quit``;
  anything else answers ``could not understand: '...'``.

The arm's state maps onto UR's: e-stop -> safety mode ROBOT_EMERGENCY_STOP (7); a fault
code that is a UR safety mode (3 protective stop, 5 safeguard stop, 8 violation, 9 fault, ...)
-> that mode, any other code -> FAULT (9); remote mode -> ``is in remote control``.

Where it differs from a real controller: the arm moves at constant speed with no
acceleration ramps (``a`` is checked, not simulated), ``actual_q`` is the arm's encoder
reading, ``target_q`` the motor's commanded position; the script interface sends no robot
state packages (only robot messages), and the dashboard's answers are the documented
strings for the commands above only. Test hooks carry the ``sim_`` prefix.
"""

from __future__ import annotations

import asyncio
import logging
import re
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from armcal.cell_config.errors import ProtocolError
from armcal.drivers.controller import rtde_protocol as rp
from armcal.drivers.controller import ur_script as us
from armcal.drivers.controller.base import CommandResult

from .arm import SimulatedArm
from .server_thread import ServerThread

log = logging.getLogger(__name__)

N_REGISTERS = 48
OUTPUT_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE", "actual_q": "VECTOR6D", "target_q": "VECTOR6D", "actual_qd": "VECTOR6D",
    "target_qd": "VECTOR6D", "robot_mode": "INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "safety_status_bits": "UINT32", "robot_status_bits": "UINT32", "runtime_state": "UINT32",
    "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    **{f"output_int_register_{i}": "INT32" for i in range(N_REGISTERS)},
    **{f"output_double_register_{i}": "DOUBLE" for i in range(N_REGISTERS)},
}
"""The output fields the simulated controller knows, with their RTDE types."""
INPUT_TYPES: dict[str, str] = {**{f"input_int_register_{i}": "INT32" for i in range(N_REGISTERS)},
                               **{f"input_double_register_{i}": "DOUBLE" for i in range(N_REGISTERS)}}
STANDARD_PORTS = {"rtde": 30004, "script": 30002, "dashboard": 29999}
UR_SAFETY_FAULTS = {3, 4, 5, 8, 9, 10, 11, 12, 13}
V1_FREQUENCY_HZ = 125.0

_NUM = r"(-?\d+\.\d+)"
_REG = r"  write_output_integer_register\((\d+), (-?\d+)\)"
_MOVE_RE = [re.compile(r"def armcal_move\(\):"), re.compile(_REG),
            re.compile(r"  movej\(\[" + ", ".join([_NUM] * 6) + r"\], a=" + _NUM + r", v=" + _NUM + r"\)"),
            re.compile(_REG), re.compile(r"end")]
_STOP_RE = [re.compile(r"def armcal_stop\(\):"), re.compile(_REG), re.compile(r"  stopj\(" + _NUM + r"\)"),
            re.compile(_REG), re.compile(r"end")]
MAX_PROGRAM_BYTES = 64 * 1024


class _Program:
    """A program running on the controller: its done register and the value to write there."""

    def __init__(self, kind: str, seq: int, done_register: int):
        self.kind, self.seq, self.done_register = kind, seq, done_register


class URSimServer(ServerThread):
    """The three UR interfaces of one simulated arm, on loopback, in a background thread.

    Args:
        arm: the arm served.
        host: the address listened on (loopback).
        rtde_port, script_port, dashboard_port: 0 picks a free port (see :attr:`addresses`).
        controller_version: URControl (major, minor, bugfix, build) answered to ``v``; a major
            of 3 is a CB3 (125 Hz, no remote control query).
        protocol_versions: RTDE protocol versions accepted.
        missing_fields: output fields answered NOT_FOUND (an older controller).
        max_frequency_hz: the fastest output rate (500 on e-Series, 125 on CB3).
        polyscope: the dashboard's ``PolyscopeVersion`` answer.
    """

    def __init__(self, arm: SimulatedArm, *, host: str = "127.0.0.1", rtde_port: int = 0, script_port: int = 0,
                 dashboard_port: int = 0, controller_version: Sequence[int] = (5, 11, 1, 108318),
                 protocol_versions: Sequence[int] = (1, 2), missing_fields: Sequence[str] = (),
                 max_frequency_hz: float = 500.0, polyscope: str = "URSoftware 5.11.1.108318 (Mar 22 2022)"):
        super().__init__()
        self.arm = arm
        self.host = host
        self._ports = {"rtde": int(rtde_port), "script": int(script_port), "dashboard": int(dashboard_port)}
        self.controller_version = tuple(int(v) for v in controller_version)
        self.protocol_versions = tuple(int(v) for v in protocol_versions)
        self.missing_fields = set(missing_fields)
        self.max_frequency_hz = float(max_frequency_hz)
        self.polyscope = polyscope
        self.robot_mode = rp.ROBOT_MODE_RUNNING
        self.speed_fraction = 1.0
        self.reduced = False
        self._int_out = [0] * N_REGISTERS
        self._double_out = [0.0] * N_REGISTERS
        self._int_in = [0] * N_REGISTERS
        self._double_in = [0.0] * N_REGISTERS
        self._inputs_held: dict[str, object] = {}
        self._program: _Program | None = None
        self._lock = threading.RLock()
        self.scripts: list[str] = []
        """Every program the script interface received (text), refused ones included."""
        self.dashboard_commands: list[str] = []
        self.messages: list[us.RobotMessage] = []
        """Every robot message sent back on the script interface."""
        self._drop_on_move: bool | None = None
        self._stall_dashboard = 0
        self._writers: set[asyncio.StreamWriter] = set()
        self._servers: list[asyncio.Server] = []

    # --- lifecycle ------------------------------------------------------------------

    @property
    def addresses(self) -> dict[str, tuple[str, int]]:
        """{"rtde", "script", "dashboard"} -> (host, port) actually listened on."""
        return {name: (self.host, port) for name, port in self._ports.items()}

    def _thread_name(self) -> str:
        return "sim-ur"

    def _where(self) -> str:
        return f"simulated UR controller could not listen on {self.host} {self._ports}"

    def start(self) -> URSimServer:
        if self._thread is not None:
            return self
        super().start()
        log.info("simulated UR controller on %s: rtde %d, script %d, dashboard %d", self.host,
                 self._ports["rtde"], self._ports["script"], self._ports["dashboard"])
        return self

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        handlers = {"rtde": self._serve_rtde, "script": self._serve_script, "dashboard": self._serve_dashboard}
        try:
            for name, handler in handlers.items():
                server = await asyncio.start_server(self._tracked(handler), self.host, self._ports[name])
                self._servers.append(server)
                self._ports[name] = server.sockets[0].getsockname()[1]
        except BaseException:
            for server in self._servers:
                server.close()
            raise
        self._started.set()
        await self._stop.wait()
        for server in self._servers:
            server.close()
        self._drop_all()
        for server in self._servers:
            await server.wait_closed()
        await asyncio.sleep(0)

    def _tracked(self, handler):
        async def run(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            self._writers.add(writer)
            try:
                await handler(reader, writer)
            except (ConnectionError, asyncio.IncompleteReadError, ProtocolError) as exc:
                log.info("simulated UR: connection ended: %s", exc)
            finally:
                self._writers.discard(writer)
                writer.close()
        return run

    # --- the controller's state ------------------------------------------------------

    def safety_mode(self) -> int:
        st = self.arm.status()
        if st.estop:
            return 7                          # ROBOT_EMERGENCY_STOP
        if st.fault:
            return st.fault_code if st.fault_code in UR_SAFETY_FAULTS else 9
        return rp.SAFETY_REDUCED if self.reduced else rp.SAFETY_NORMAL

    def _tick(self) -> None:
        """End the running program when its motion has: done register written, or aborted
        (no done) when a safety stop halted the arm."""
        with self._lock:
            prog = self._program
            if prog is None:
                return
            st = self.arm.status()
            if st.estop or st.fault:
                self._program = None
            elif not st.moving:
                self._int_out[prog.done_register] = prog.seq
                self._program = None

    def outputs(self, names: Sequence[str] | None = None) -> dict[str, Any]:
        """The output fields ``names`` (default: every one) now."""
        self._tick()
        with self._lock:
            q_deg = self.arm.read_joints_deg()
            qd = tuple(np.deg2rad(self.arm.motor_speeds_deg_s()))
            safety = self.safety_mode()
            runtime = rp.RUNTIME_PLAYING if self._program is not None else 1
            powered = self.robot_mode >= 4
            values: dict[str, Any] = {
                "timestamp": float(self.arm.clock()), "actual_q": tuple(np.deg2rad(q_deg)),
                "target_q": tuple(self.arm.motor_joints()), "actual_qd": qd, "target_qd": qd,
                "robot_mode": int(self.robot_mode), "safety_mode": safety, "safety_status": safety,
                "safety_status_bits": _safety_bits(safety),
                "robot_status_bits": int(powered) | (int(runtime == rp.RUNTIME_PLAYING) << 1),
                "runtime_state": runtime, "speed_scaling": self.speed_fraction,
                "target_speed_fraction": self.speed_fraction}
            for name in (OUTPUT_TYPES if names is None else names):
                if name.startswith("output_"):
                    index = int(name.rsplit("_", 1)[1])
                    values[name] = (self._int_out if "_int_" in name else self._double_out)[index]
        return values

    # --- RTDE -------------------------------------------------------------------------

    async def _serve_rtde(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        conn = _RtdeConnection(writer)
        try:
            while True:
                header = await reader.readexactly(rp.HEADER.size)
                size, ptype = rp.HEADER.unpack(header)
                if size < rp.HEADER.size:
                    raise ProtocolError(f"rtde: package size {size}")
                payload = await reader.readexactly(size - rp.HEADER.size)
                log.debug("simulated UR: RTDE %r, %d bytes", chr(ptype), len(payload))
                reply = self._rtde_request(conn, ptype, payload)
                if reply is not None:
                    writer.write(reply)
                    await writer.drain()
                if ptype == rp.START and conn.started and conn.sender is None and conn.outputs is not None:
                    conn.sender = _DataStream(self, conn, asyncio.get_running_loop())
                    conn.sender.start()
                if ptype == rp.PAUSE and conn.sender is not None:
                    conn.sender.stop()
                    conn.sender = None
        finally:
            if conn.sender is not None:
                conn.sender.stop()
            with self._lock:
                for name in [n for n, owner in self._inputs_held.items() if owner is conn]:
                    del self._inputs_held[name]

    def _rtde_request(self, conn: _RtdeConnection, ptype: int, payload: bytes) -> bytes | None:
        """The controller's answer to one RTDE package (None: no answer)."""
        if ptype == rp.REQUEST_PROTOCOL_VERSION:
            version = rp.parse_protocol_version_request(payload)
            ok = version in self.protocol_versions
            if ok:
                conn.version = version
            return rp.encode(ptype, rp.accepted_payload(ok))
        if ptype == rp.GET_URCONTROL_VERSION:
            return rp.encode(ptype, rp.urcontrol_version_payload(self.controller_version))
        if ptype == rp.SETUP_OUTPUTS:
            return self._setup_outputs(conn, payload)
        if ptype == rp.SETUP_INPUTS:
            return self._setup_inputs(conn, payload)
        if ptype == rp.START:
            conn.started = conn.outputs is not None or bool(conn.inputs)
            return rp.encode(ptype, rp.accepted_payload(conn.started))
        if ptype == rp.PAUSE:
            conn.started = False
            return rp.encode(ptype, rp.accepted_payload(True))
        if ptype == rp.DATA_PACKAGE:
            self._apply_inputs(conn, payload)
            return None
        if ptype == rp.TEXT_MESSAGE:
            log.info("simulated UR: RTDE client message %s", rp.parse_text_message(payload, conn.version))
            return None
        raise ProtocolError(f"rtde: unknown package type {ptype}")

    def _setup_outputs(self, conn: _RtdeConnection, payload: bytes) -> bytes:
        freq, names = rp.parse_setup_outputs_request(payload, conn.version)
        types = [rp.NOT_FOUND if n in self.missing_fields else OUTPUT_TYPES.get(n, rp.NOT_FOUND) for n in names]
        ok = rp.NOT_FOUND not in types
        if freq is not None and not 0.0 < freq <= self.max_frequency_hz:
            conn.warn(f"output frequency {freq:g} Hz is outside (0, {self.max_frequency_hz:g}] Hz")
            ok = False
        if ok:
            conn.outputs = rp.Recipe(1, tuple(names), tuple(types), conn.version)
            conn.period_s = 1.0 / (freq if freq is not None else V1_FREQUENCY_HZ)
        return rp.encode(rp.SETUP_OUTPUTS, rp.setup_reply_payload(1 if ok else 0, types, conn.version))

    def _setup_inputs(self, conn: _RtdeConnection, payload: bytes) -> bytes:
        names = rp.parse_setup_inputs_request(payload)
        with self._lock:
            types = []
            for n in names:
                owner = self._inputs_held.get(n)
                types.append(INPUT_TYPES.get(n, rp.NOT_FOUND) if owner in (None, conn) else rp.IN_USE)
            ok = rp.NOT_FOUND not in types and rp.IN_USE not in types
            rid = 0
            if ok:
                rid = len(conn.inputs) + 2          # 1 is the output recipe
                conn.inputs[rid] = rp.Recipe(rid, tuple(names), tuple(types), 2)
                for n in names:
                    self._inputs_held[n] = conn
        return rp.encode(rp.SETUP_INPUTS, rp.setup_reply_payload(rid, types, 2))

    def _apply_inputs(self, conn: _RtdeConnection, payload: bytes) -> None:
        recipe = conn.inputs.get(payload[0]) if payload else None
        if recipe is None or not conn.started:
            return
        with self._lock:
            for name, value in recipe.unpack(payload).items():
                index = int(name.rsplit("_", 1)[1])
                (self._int_in if "_int_" in name else self._double_in)[index] = value

    # --- the script interface ------------------------------------------------------------

    async def _serve_script(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        buffer = b""
        while True:
            chunk = await reader.read(4096)
            if not chunk:
                return
            buffer += chunk
            while True:
                program, buffer = _take_program(buffer)
                if program is None:
                    break
                for message in self._run_program(program):
                    writer.write(us.encode_robot_message(message, int(self.arm.clock() * 1e6)))
                await writer.drain()
            if len(buffer) > MAX_PROGRAM_BYTES:
                writer.write(us.encode_robot_message(us.RobotMessage(us.RM_RUNTIME_EXCEPTION,
                                                                     "program too long", 1, 0)))
                buffer = b""

    def _run_program(self, text: str) -> list[us.RobotMessage]:
        """Compile and run one program; the robot messages to send back."""
        with self._lock:
            self.scripts.append(text)
        lines = text.rstrip("\n").split("\n")
        kind = "move" if lines[0].startswith("def armcal_move") else "stop"
        patterns = _MOVE_RE if kind == "move" else _STOP_RE
        matches = []
        for i, pattern in enumerate(patterns):
            m = pattern.fullmatch(lines[i]) if i < len(lines) else None
            if m is None:
                line = lines[i] if i < len(lines) else ""
                return [us.RobotMessage(us.RM_RUNTIME_EXCEPTION, f"syntax_error_on_line:{i + 1}:{line.strip()[:60]}",
                                        i + 1, 0)]
            matches.append(m)
        if len(lines) != len(patterns):
            return [us.RobotMessage(us.RM_RUNTIME_EXCEPTION, f"syntax_error_on_line:{len(patterns) + 1}:", 0, 0)]
        (reg, seq), (reg2, seq2) = (int(v) for v in matches[1].groups()), (int(v) for v in matches[3].groups())
        if not (0 <= reg < N_REGISTERS and reg2 < N_REGISTERS and seq2 == seq):
            return [us.RobotMessage(us.RM_RUNTIME_EXCEPTION, "compile_error: register out of range", 2, 0)]
        refusal = self._refusal()
        if refusal:
            return [us.RobotMessage(us.RM_TEXT, refusal)]
        drop = self._drop_on_move if kind == "move" else None
        if drop is False:
            self._drop_on_move = None
            self._loop_call(self._drop_all)
            return []
        with self._lock:
            self._int_out[reg] = seq
            if kind == "stop":
                self.arm.command_stop()
                self._program = None
                self._int_out[reg2] = seq
                messages: list[us.RobotMessage] = []
            else:
                messages = self._start_move(matches[2], reg2, seq)
        if drop is True:
            self._drop_on_move = None
            self._loop_call(self._drop_all)
        return messages

    def _refusal(self) -> str:
        """Why the controller would not start a program now ('' when it would)."""
        if not self.arm.status().remote_mode:
            return "script ignored: the robot is in local control, not remote control"
        if self.robot_mode != rp.ROBOT_MODE_RUNNING:
            return f"cannot start the program: robot mode {rp.mode_name(rp.ROBOT_MODES, self.robot_mode)}"
        safety = self.safety_mode()
        if safety not in (rp.SAFETY_NORMAL, rp.SAFETY_REDUCED):
            return f"cannot start the program: safety mode {rp.mode_name(rp.SAFETY_MODES, safety)}"
        return ""

    def _start_move(self, m: re.Match, done_register: int, seq: int) -> list[us.RobotMessage]:
        values = [float(v) for v in m.groups()]
        q_rad, a, v = values[:6], values[6], values[7]
        if not (a > 0 and v > 0):
            self._program = None
            return [us.RobotMessage(us.RM_RUNTIME_EXCEPTION, "movej: a and v must be positive", 3, 0)]
        speed_deg_s = round(float(np.rad2deg(v)) * self.speed_fraction, 9)
        result = self.arm.command_move(np.rad2deg(q_rad), speed_deg_s)
        if result != CommandResult.OK:
            self._program = None
            return [us.RobotMessage(us.RM_RUNTIME_EXCEPTION, f"movej: {CommandResult(result).name}", 3, 0)]
        self._program = _Program("move", seq, done_register)
        return []

    # --- the dashboard ---------------------------------------------------------------

    async def _serve_dashboard(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writer.write(b"Connected: Universal Robots Dashboard Server\n")
        await writer.drain()
        while True:
            line = await reader.readline()
            if not line:
                return
            command = line.decode("utf-8", "replace").strip()
            with self._lock:
                self.dashboard_commands.append(command)
                stall = self._stall_dashboard > 0
                self._stall_dashboard -= int(stall)
            if stall:
                continue
            answer = self._dashboard(command)
            writer.write(answer.encode() + b"\n")
            await writer.drain()
            if command == "quit":
                return

    def _dashboard(self, command: str) -> str:
        self._tick()
        remote = self.arm.status().remote_mode
        queries = {
            "is in remote control": lambda: "true" if remote else "false",
            "robotmode": lambda: f"Robotmode: {rp.mode_name(rp.ROBOT_MODES, self.robot_mode)}",
            "safetystatus": lambda: f"Safetystatus: {rp.mode_name(rp.SAFETY_MODES, self.safety_mode())}",
            "safetymode": lambda: f"Safetymode: {rp.mode_name(rp.SAFETY_MODES, self.safety_mode())}",
            "programState": lambda: ("PLAYING " if self._program is not None else "STOPPED ") + "<unnamed>",
            "PolyscopeVersion": lambda: self.polyscope,
            "quit": lambda: "Disconnected",
        }
        if command in queries:
            return queries[command]()
        actions = {"power on": self._power_on, "power off": self._power_off, "brake release": self._brake_release,
                   "unlock protective stop": self._unlock_protective_stop,
                   "close safety popup": lambda: "closing safety popup", "stop": self._dashboard_stop}
        if command in actions:
            if not remote:
                return "Command is not allowed due to safety reasons: the robot is in local control"
            return actions[command]()
        return f"could not understand: '{command}'"

    def _power_on(self) -> str:
        with self._lock:
            if self.robot_mode in (3, 4):
                self.robot_mode = 5           # IDLE: powered, brakes on
        return "Powering on"

    def _power_off(self) -> str:
        with self._lock:
            self.arm.command_stop()
            self._program = None
            self.robot_mode = 3
        return "Powering off"

    def _brake_release(self) -> str:
        with self._lock:
            if self.robot_mode == 5:
                self.robot_mode = rp.ROBOT_MODE_RUNNING
        return "Brake releasing"

    def _unlock_protective_stop(self) -> str:
        st = self.arm.status()
        if st.fault and st.fault_code == rp.SAFETY_PROTECTIVE_STOP:
            self.arm.sim_clear_fault()
            return "Protective stop releasing"
        return "Cannot unlock protective stop: the robot is not protective stopped"

    def _dashboard_stop(self) -> str:
        with self._lock:
            self.arm.command_stop()
            self._program = None
        return "Stopped"

    # --- test-only hooks ------------------------------------------------------------

    def _loop_call(self, fn) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(fn)

    def _drop_all(self) -> None:
        for writer in list(self._writers):
            writer.close()

    def sim_drop_connection(self) -> None:
        """Close every client connection now (cable pull, controller reboot of its servers)."""
        if self._loop is None:
            return
        done = threading.Event()

        def drop() -> None:
            self._drop_all()
            done.set()

        self._loop.call_soon_threadsafe(drop)
        done.wait(5.0)

    def sim_drop_on_next_move(self, *, after_apply: bool) -> None:
        """Close every connection on the next move program: after running it, or instead of it."""
        self._drop_on_move = bool(after_apply)

    def sim_stall_dashboard(self, n: int = 1) -> None:
        """Leave the next ``n`` dashboard commands unanswered."""
        with self._lock:
            self._stall_dashboard += int(n)

    def sim_protective_stop(self) -> None:
        """A protective stop (safety mode 3): the arm halts, programs are refused until unlocked."""
        self.arm.sim_inject_fault(rp.SAFETY_PROTECTIVE_STOP)

    def sim_set_robot_mode(self, mode: int) -> None:
        """Robot mode (3 POWER_OFF, 5 IDLE, 7 RUNNING, ...); leaving RUNNING halts the arm."""
        with self._lock:
            if mode != rp.ROBOT_MODE_RUNNING:
                self.arm.command_stop()
                self._program = None
            self.robot_mode = int(mode)

    def sim_set_reduced(self, reduced: bool) -> None:
        """Safety mode REDUCED (a reduced-mode trigger) instead of NORMAL."""
        self.reduced = bool(reduced)

    def sim_set_speed_slider(self, fraction: float) -> None:
        """The pendant's speed slider, 0..1: scales every move (speed_scaling reports it)."""
        self.speed_fraction = float(fraction)

    def register(self, index: int) -> int:
        """output_int_register_<index> now."""
        with self._lock:
            return self._int_out[index]


class _DataStream(threading.Thread):
    """The data packages of one started RTDE connection, every period on absolute deadlines;
    a package that would queue behind unread ones is skipped, and when the stream falls behind
    it skips ahead instead of bursting, as the controller does.

    A thread, not a task of the server's asyncio loop: the loop's timers wake at the poller's
    millisecond resolution (epoll), which at 500 Hz spread the intervals from 0.2 to 3.4 ms
    (5th to 95th percentile) around a median of 2.19 ms, where a real controller's stream is
    periodic. An event's timed wait here wakes within microseconds; the package is built
    (under the server's lock) at its deadline and handed to the loop to write."""

    def __init__(self, server: URSimServer, conn: _RtdeConnection, loop: asyncio.AbstractEventLoop):
        super().__init__(name="simulated UR RTDE data", daemon=True)
        self._server, self._conn, self._loop = server, conn, loop
        self._stopped = threading.Event()

    def stop(self) -> None:
        """End the stream; returns once the thread has (at most one period)."""
        self._stopped.set()
        if self is not threading.current_thread():
            self.join(timeout=1.0)

    def run(self) -> None:
        recipe, period = self._conn.outputs, self._conn.period_s
        assert recipe is not None
        next_t = time.monotonic()
        while not self._stopped.is_set():
            data = rp.encode(rp.DATA_PACKAGE, recipe.pack(self._server.outputs(recipe.names)))
            try:
                self._loop.call_soon_threadsafe(self._write, data)
            except RuntimeError:         # the loop is closed: the server has stopped
                return
            next_t += period
            now = time.monotonic()
            if next_t < now - period:
                next_t = now             # fell behind: skip, do not burst
            self._stopped.wait(max(0.0, next_t - now))

    def _write(self, data: bytes) -> None:
        writer = self._conn.writer
        if (not self._stopped.is_set() and self._conn.started and not writer.is_closing()
                and writer.transport.get_write_buffer_size() < 64 * 1024):
            writer.write(data)


class _RtdeConnection:
    """One RTDE client: its protocol version, recipes, and whether it is started."""

    def __init__(self, writer: asyncio.StreamWriter):
        self.writer = writer
        self.version = 1
        self.outputs: rp.Recipe | None = None
        self.inputs: dict[int, rp.Recipe] = {}
        self.period_s = 1.0 / V1_FREQUENCY_HZ
        self.started = False
        self.sender: _DataStream | None = None

    def warn(self, text: str) -> None:
        """A text message (error level) to this client."""
        self.writer.write(rp.encode(rp.TEXT_MESSAGE, rp.text_message_payload(text, "Controller", 1, self.version)))


def _safety_bits(mode: int) -> int:
    """safety_status_bits of a safety mode (normal 0, reduced 1, protective 2, recovery 3,
    safeguard 4, system e-stop 5, robot e-stop 6, e-stopped 7, violation 8, fault 9)."""
    bit = {1: 0, 2: 1, 3: 2, 4: 3, 5: 4, 6: 5, 7: 6, 8: 8, 9: 9}.get(mode)
    bits = 0 if bit is None else 1 << bit
    if mode in rp.SAFETY_EMERGENCY_STOPS:
        bits |= 1 << 7
    if mode in UR_SAFETY_FAULTS or mode in rp.SAFETY_EMERGENCY_STOPS:
        bits |= 1 << 10
    return bits


def _take_program(buffer: bytes) -> tuple[str | None, bytes]:
    """The first complete program in ``buffer`` (a ``def ...`` up to its ``end`` line, or one
    line) and the rest; (None, buffer) while incomplete."""
    if b"\n" not in buffer:
        return None, buffer
    text = buffer.decode("utf-8", "replace")
    if not text.startswith("def "):
        line, _, rest = text.partition("\n")
        return line + "\n", rest.encode()
    lines = text.split("\n")
    for i, line in enumerate(lines[:-1]):
        if line == "end":
            return "\n".join(lines[:i + 1]) + "\n", "\n".join(lines[i + 1:]).encode()
    return None, buffer
