"""The simulated arm behind a real Modbus/TCP server (pymodbus), in a background thread.

The register map (:mod:`armcal.drivers.controller.modbus_map`) is the same data the client
uses. The datastore is pymodbus' ``SimDevice`` with an ``action`` hook: every read fills the
requested registers from the arm's state just before pymodbus answers, and every write
updates this server's holding-register image and runs the command handshake (a new
``command_seq`` -> execute ``command`` -> echo in ``ack_seq`` with ``ack_result``).

Synopsis::

    with ModbusSimServer(world.arm, rmap, port=0) as srv:   # 127.0.0.1, a free port
        host, port = srv.address
        ...                                                  # any Modbus client
    srv.writes          # [(address, [words])] of every write the server accepted

Where it differs from a real controller: it answers as fast as asyncio allows (no PLC
cycle), and the test hooks below (``sim_`` prefix) make it misbehave on purpose. Like a
strict controller it answers only its own unit id (others get no answer, as on a gateway
with nothing behind that id), answers ILLEGAL_ADDRESS for any address or table (coils,
discrete inputs) the map does not define, ILLEGAL_VALUE for a quantity outside 1..125
registers, ILLEGAL_FUNCTION for function codes it does not implement (mask write, FIFO,
diagnostics, file records, identification), and closes a connection idle for
``idle_timeout_s``.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time

import numpy as np
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import NoSuchIdException
from pymodbus.pdu import ExceptionResponse, ModbusPDU
from pymodbus.pdu.register_message import ReadHoldingRegistersRequest, ReadInputRegistersRequest
from pymodbus.server import ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import DataType, SimData, SimDevice

from armcal.drivers.controller.base import CommandResult
from armcal.drivers.controller.modbus_map import RegisterMap

from .arm import SimulatedArm
from .server_thread import ServerThread

log = logging.getLogger(__name__)

_READ_HOLDING, _READ_INPUT = 3, 4
_WRITE_HOLDING = (6, 16, 23)
_MASK_WRITE = 22
# the register table each datastore function code addresses
_TABLE = {1: "coil", 5: "coil", 15: "coil", 2: "discrete", 3: "holding", 6: "holding",
          16: "holding", 23: "holding", 4: "input"}
# function codes pymodbus implements outside the register tables; this controller does not
_UNIMPLEMENTED = (7, 8, 11, 12, 17, 20, 21, 24, 43)


class _OneUnit:
    """The server's datastore seen through one unit id: any other id raises NoSuchIdException,
    which the server (``ignore_missing_devices``) answers with silence."""

    def __init__(self, core, device_id: int):
        self.core = core
        self.device_id = device_id

    def require(self, device_id: int) -> None:
        if device_id != self.device_id:
            raise NoSuchIdException(f"unit id {device_id} (this controller is {self.device_id})")

    def device_ids(self) -> list[int]:
        return [self.device_id]

    async def async_getValues(self, device_id, func_code, address, count=1):
        self.require(device_id)
        return await self.core.async_getValues(0, func_code, address, count)

    async def async_setValues(self, device_id, func_code, address, values):
        self.require(device_id)
        return await self.core.async_setValues(0, func_code, address, values)


def _quantity_checked(base):
    """A register-read request whose out-of-range quantity is answered ILLEGAL_VALUE (code 3,
    as the Modbus spec orders the checks) instead of pymodbus' decode failure (code 1)."""

    class Checked(base):  # type: ignore[valid-type,misc]  # a class made per base on purpose
        def decode(self, data: bytes) -> None:
            try:
                super().decode(data)   # sets address and count, then refuses the count
            except ValueError:  # the count is refused in datastore_update, with ILLEGAL_VALUE
                pass

        async def datastore_update(self, context, device_id: int) -> ModbusPDU:
            getattr(context, "require", lambda _id: None)(device_id)
            if not 1 <= self.count <= self.MAX_COUNT:
                return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_VALUE)
            return await super().datastore_update(context, device_id)

    Checked.__name__ = f"Checked{base.__name__}"
    return Checked


def _refused(code: int):
    """A request of function code ``code`` answered ILLEGAL_FUNCTION whatever it holds."""

    class Refused(ModbusPDU):
        function_code = code

        def decode(self, data: bytes) -> None:
            pass

        async def datastore_update(self, context, device_id: int) -> ModbusPDU:
            getattr(context, "require", lambda _id: None)(device_id)
            return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_FUNCTION)

    Refused.__name__ = f"Refused{code}"
    return Refused


_CUSTOM_PDUS = [_quantity_checked(ReadHoldingRegistersRequest),
                _quantity_checked(ReadInputRegistersRequest)] + [_refused(c) for c in _UNIMPLEMENTED]


class _Handler(ServerRequestHandler):
    """pymodbus' connection handler, stamping the instant of the last bytes received."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.last_activity = time.monotonic()

    def callback_data(self, data: bytes, addr: tuple | None = None) -> int:
        self.last_activity = time.monotonic()
        return super().callback_data(data, addr)


class _Server(ModbusTcpServer):
    def callback_new_connection(self):
        return _Handler(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class ModbusSimServer(ServerThread):
    """A pymodbus TCP server whose registers are the simulated arm.

    Args:
        arm: the arm it serves.
        register_map: the map (client and server share it).
        host, port: where to listen; port 0 picks a free port (see :attr:`address`).
        device_id: unit id served (default: the map's); requests for any other id get no answer.
        watchdog_s: stop the arm when the heartbeat register has not changed for this long
            (wall seconds) during a move; 0 disables it.
        idle_timeout_s: close a connection that sent nothing for this long (wall seconds);
            0 never closes.
    """

    def __init__(self, arm: SimulatedArm, register_map: RegisterMap, *, host: str = "127.0.0.1",
                 port: int = 0, device_id: int | None = None, watchdog_s: float = 0.0,
                 idle_timeout_s: float = 60.0):
        super().__init__()
        self.arm = arm
        self.map = register_map
        self.host = host
        self.port = int(port)
        self.device_id = register_map.device_id if device_id is None else int(device_id)
        self.watchdog_s = float(watchdog_s)
        self.idle_timeout_s = float(idle_timeout_s)
        self._mapped = {t: {a for f in register_map.fields.values() if f.type == t
                            for a in range(f.address, f.address + f.width)}
                        for t in ("coil", "discrete", "holding", "input")}
        self._holding = [0] * max(register_map.extent("holding"), 1)
        self._ack_seq = 0
        self._ack_result = 0
        self._last_heartbeat: tuple[int | None, float] = (None, time.monotonic())
        self._lock = threading.Lock()
        self.writes: list[tuple[int, list[int]]] = []
        """Every accepted holding-register write: (address, words)."""
        self.request_count = 0
        self._exceptions: list[int] = []
        self._stalls: list[float] = []
        self._drop_on_write: bool | None = None
        self._server: ModbusTcpServer | None = None
        self._init_holding()

    def _init_holding(self) -> None:
        """Targets start at the arm's position, so a client that reads them sees sense."""
        f = self.map.field("joint_target")
        self._put(self._holding, f, f.encode(list(np.rad2deg(self.arm.motor_joints()))))

    @staticmethod
    def _put(image: list[int], field, words) -> None:
        image[field.address:field.address + field.width] = [int(w) for w in words]

    # --- lifecycle ------------------------------------------------------------------

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually listened on."""
        return self.host, self.port

    def _thread_name(self) -> str:
        return f"sim-modbus-{self.port}"

    def _where(self) -> str:
        return f"simulated Modbus server could not listen on {self.host}:{self.port}"

    def start(self) -> ModbusSimServer:
        if self._thread is not None:
            return self
        super().start()
        log.info("simulated Modbus/TCP controller on %s:%d (device id %d)", self.host, self.port, self.device_id)
        return self

    def _device(self) -> SimDevice:
        def blocks(rtype: str) -> list[SimData]:
            out = [SimData(f.address, count=f.width, values=0, datatype=DataType.REGISTERS)
                   for f in sorted(self.map.fields.values(), key=lambda f: f.address) if f.type == rtype]
            return out or [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)]

        def bit_blocks(rtype: str) -> list[SimData]:
            return [SimData(0, count=16, values=False, datatype=DataType.BITS)]

        return SimDevice(id=0, simdata=(bit_blocks("coil"), bit_blocks("discrete"),
                                        blocks("holding"), blocks("input")), action=self._action)

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._server = _Server(self._device(), address=(self.host, self.port),
                               ignore_missing_devices=True, custom_pdu=_CUSTOM_PDUS)
        # every request reaches the datastore through this attribute (pymodbus' ModbusBaseServer)
        self._server.context = _OneUnit(self._server.context, self.device_id)  # type: ignore[assignment]
        await self._server.serve_forever(background=True)
        # the port actually bound (asked 0: a free one); an asyncio Server under the transport
        self.port = self._server.transport.sockets[0].getsockname()[1]  # type: ignore[attr-defined]
        self._started.set()
        tasks = [asyncio.create_task(self._watchdog())] if self.watchdog_s > 0 else []
        if self.idle_timeout_s > 0:
            tasks.append(asyncio.create_task(self._idle_reaper()))
        await self._stop.wait()
        for task in tasks:
            task.cancel()
        await self._server.shutdown()
        await asyncio.sleep(0)

    async def _idle_reaper(self) -> None:
        """Close connections that sent nothing for idle_timeout_s (a client that died without
        closing, or holds the controller's only slot)."""
        while True:
            await asyncio.sleep(min(1.0, self.idle_timeout_s / 4))
            now = time.monotonic()
            server = self._server
            if server is None:
                continue
            for conn in list(server.active_connections.values()):
                if now - getattr(conn, "last_activity", now) > self.idle_timeout_s:
                    log.info("closing a Modbus connection idle for %.1f s", self.idle_timeout_s)
                    conn.close()

    async def _watchdog(self) -> None:
        while True:
            await asyncio.sleep(min(0.05, self.watchdog_s / 4))
            with self._lock:
                stale = time.monotonic() - self._last_heartbeat[1] > self.watchdog_s
            if stale and self.arm.status().moving:
                log.warning("heartbeat lost for %.3f s during a move: stopping the arm", self.watchdog_s)
                self.arm.command_stop()

    # --- the datastore hook -----------------------------------------------------------

    async def _action(self, function_code: int, start_address: int, address: int, count: int,
                      registers: list[int], set_values) -> ExcCodes | None:
        self.request_count += 1
        if self._stalls:
            await asyncio.sleep(self._stalls.pop(0))
        if self._exceptions:
            return ExcCodes(self._exceptions.pop(0))
        if function_code == _MASK_WRITE:
            return ExcCodes.ILLEGAL_FUNCTION   # writes go through the command handshake only
        table = _TABLE.get(function_code)
        n = len(set_values) if set_values else count
        if table is None or not all(a in self._mapped[table] for a in range(address, address + n)):
            return ExcCodes.ILLEGAL_ADDRESS
        if function_code in _WRITE_HOLDING and set_values:
            return self._on_write(address, list(set_values))
        if function_code == _READ_INPUT:
            image = self._input_image(start_address, len(registers))
            registers[address - start_address:address - start_address + count] = \
                image[address - start_address:address - start_address + count]
        elif table == "holding":
            with self._lock:
                for i in range(count):
                    registers[address - start_address + i] = self._holding[address + i]
        return None

    def _on_write(self, address: int, values: list[int]) -> ExcCodes | None:
        drop = self._drop_on_write
        if drop is False:            # drop before applying: the write is lost
            self._drop_on_write = None
            self._drop_all()
            return None
        with self._lock:
            self._holding[address:address + len(values)] = [int(v) for v in values]
            self.writes.append((address, [int(v) for v in values]))
            hb = self.map.field("heartbeat")
            if address <= hb.address < address + len(values):
                self._last_heartbeat = (self._holding[hb.address], time.monotonic())
            seq_f = self.map.field("command_seq")
            if address <= seq_f.address < address + len(values):
                seq = self._holding[seq_f.address]
                if seq != self._ack_seq:
                    self._ack_result = int(self._execute())
                    self._ack_seq = seq
        if drop is True:             # drop after applying: accepted, but the reply is lost
            self._drop_on_write = None
            self._drop_all()
        return None

    def _words(self, name: str) -> list[int]:
        f = self.map.field(name)
        return self._holding[f.address:f.address + f.width]

    def _execute(self) -> CommandResult:
        code = self.map.field("command").decode_int(self._words("command"))
        cmds = self.map.commands
        if code == cmds["move_joints"]:
            q_deg = self.map.field("joint_target").decode(self._words("joint_target"))
            speed = self.map.field("speed").decode(self._words("speed"))[0]
            self._last_heartbeat = (self._last_heartbeat[0], time.monotonic())
            return self.arm.command_move(q_deg, speed)
        if code == cmds["stop"]:
            return self.arm.command_stop()
        if code == cmds["reset_fault"]:
            return self.arm.command_reset_fault()
        return CommandResult.UNKNOWN_COMMAND

    def _input_image(self, start: int, length: int) -> list[int]:
        """The input registers start..start+length-1, computed from the arm now."""
        image = [0] * (start + length)
        st = self.arm.status()
        m = self.map
        with self._lock:
            values = {
                "joint_actual": m.field("joint_actual").encode(list(self.arm.read_joints_deg())),
                "status_bits": m.field("status_bits").encode_bits(st.to_dict()),
                "fault_code": m.field("fault_code").encode([st.fault_code]),
                "ack_seq": m.field("ack_seq").encode([self._ack_seq]),
                "ack_result": m.field("ack_result").encode([self._ack_result]),
                "heartbeat_echo": m.field("heartbeat_echo").encode([self._holding[m.field("heartbeat").address]]),
            }
        for name, words in values.items():
            f = m.field(name)
            if f.type == "input" and f.address < start + length:
                image[f.address:f.address + f.width] = words
        return image[start:]

    # --- test-only hooks ------------------------------------------------------------

    def _drop_all(self) -> None:
        """Close every client connection (must run in the server's loop)."""
        server = self._server
        if server is None:
            return
        for conn in list(server.active_connections.values()):
            conn.close()

    def sim_drop_connection(self) -> None:
        """Close every client connection now, as a cable pull or controller reboot would."""
        if self._loop is None:
            return
        done = threading.Event()

        def drop():
            self._drop_all()
            done.set()

        self._loop.call_soon_threadsafe(drop)
        done.wait(5.0)

    def sim_drop_on_next_write(self, *, after_apply: bool) -> None:
        """Drop the connection on the next write: after applying it (reply lost) or before."""
        self._drop_on_write = bool(after_apply)

    def sim_stall_next(self, seconds: float, n: int = 1) -> None:
        """Delay the answer to the next ``n`` requests by ``seconds`` (client timeouts)."""
        self._stalls.extend([float(seconds)] * n)

    def sim_exception_next(self, code: int = ExcCodes.DEVICE_FAILURE, n: int = 1) -> None:
        """Answer the next ``n`` requests with Modbus exception ``code``."""
        self._exceptions.extend([int(code)] * n)

    @property
    def sim_command_count(self) -> int:
        """How many commands (new command_seq values) the server executed."""
        return sum(1 for kind, _ in self.arm.command_log)
