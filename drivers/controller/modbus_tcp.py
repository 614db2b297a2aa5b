"""``modbus_tcp``: a robot controller over Modbus/TCP (pymodbus sync client), map as data.

Cell keys (``controller`` section, docs/drivers-controller.md)::

    controller:
      backend: modbus_tcp
      host: 192.168.0.10            # the controller (tests and the simulator: 127.0.0.1)
      port: 502
      device_id: 1                  # unit id (default: the map's)
      map: controllers/default-modbus.yaml
      timeout_s: 1.0                # per request
      retries: 2                    # extra attempts for READS only
      reconnect_attempts: 3         # bounded reconnection after a drop
      ack_timeout_s: 2.0            # how long the controller may take to echo command_seq
      poll_period_s: 0.02           # status polls while waiting in position

Error mapping: a Modbus exception response is a :class:`ProtocolError` (never retried: it
is the controller's answer); no answer in ``timeout_s`` is a :class:`DriverTimeoutError`;
a dropped or refused connection is a :class:`ConnectionLostError` once
``reconnect_attempts`` reconnections failed. Reads (joints, status, acks) are retried
``retries`` times. A motion write is never re-sent: after a failed write the driver
reconnects and reads ``ack_seq`` to learn whether the controller took the command.

pymodbus' own request retries are turned off (``retries=0``): it would resend writes.
"""

from __future__ import annotations

import logging
import select
import socket
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

from armcal.cell_config.errors import (
    ConnectionLostError,
    DriverError,
    DriverTimeoutError,
    LimitViolation,
    ProtocolError,
)
from armcal.cell_config.fields import Fields

from .base import STATUS_FIELDS, RobotController, check_backend_keys, controller_options_common
from .modbus_map import ReadBlock, RegisterMap, load_register_map

log = logging.getLogger(__name__)

_KEYS = {"host", "port", "device_id", "map", "timeout_s", "retries", "ack_timeout_s"}

_EXCEPTION_NAMES = {1: "ILLEGAL_FUNCTION", 2: "ILLEGAL_ADDRESS", 3: "ILLEGAL_VALUE",
                    4: "DEVICE_FAILURE", 5: "ACKNOWLEDGE", 6: "DEVICE_BUSY",
                    8: "MEMORY_PARITY_ERROR", 10: "GATEWAY_PATH_UNAVAILABLE",
                    11: "GATEWAY_NO_RESPONSE"}


_FUNCTION_CODES = {"coil": 1, "discrete": 2, "holding": 3, "input": 4}


class _WriteUnconfirmed(Exception):
    """Internal: a write failed in transit (``cause``); whether the controller took it is unknown."""

    def __init__(self, cause: DriverTimeoutError | ConnectionLostError):
        super().__init__(str(cause))
        self.cause = cause


class ModbusTcpController(RobotController):
    """A controller implementing a register map (default: controllers/default-modbus.yaml).

    Args:
        host, port: the controller's Modbus/TCP endpoint.
        register_map: a :class:`RegisterMap`.
        device_id: unit id (default: the map's).
        timeout_s: per-request timeout (connect and answer), seconds.
        retries: extra attempts for reads.
        ack_timeout_s: time the controller has to echo a command's sequence number.
        **kwargs: :class:`RobotController` arguments (limits, recorder, poll_period_s,
            reconnect_attempts, ...).
    """

    backend = "modbus_tcp"

    def __init__(self, host: str, port: int, register_map: RegisterMap, *, device_id: int | None = None,
                 timeout_s: float = 1.0, retries: int = 2, ack_timeout_s: float = 2.0, **kwargs: Any):
        super().__init__(**kwargs)
        self.host, self.port = host, int(port)
        self.map = register_map
        self.device_id = register_map.device_id if device_id is None else int(device_id)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.ack_timeout_s = float(ack_timeout_s)
        self._client: ModbusTcpClient | None = None
        self._seq = 0
        self._heartbeat = 0
        self._status_block = self.map.read_blocks(["status_bits", "fault_code", "heartbeat_echo"])
        self._joint_block = self.map.read_blocks(["joint_actual"])
        self._ack_block = self.map.read_blocks(["ack_seq", "ack_result"])
        cmd = sorted((self.map.field(n) for n in ("joint_target", "speed", "command", "command_seq")),
                     key=lambda f: f.address)
        self._command_address = cmd[0].address

    @classmethod
    def options_from_section(cls, f: Fields, cell_dir: Path) -> dict[str, Any]:
        check_backend_keys(f, _KEYS)
        rmap = load_register_map(f.file("map", cell_dir, "controllers/default-modbus.yaml"))
        return dict(host=f.text("host"), port=f.integer("port", 502, min=0, max=65535), register_map=rmap,
                    device_id=f.integer("device_id", rmap.device_id, min=0, max=255),
                    timeout_s=f.number("timeout_s", 1.0, min=1e-3, max=60.0),
                    retries=f.integer("retries", 2, min=0, max=10),
                    ack_timeout_s=f.number("ack_timeout_s", 2.0, min=1e-3, max=60.0),
                    **controller_options_common(f))

    @property
    def endpoint(self) -> str:
        return f"{self.host}:{self.port}"

    # --- link -----------------------------------------------------------------------

    @property
    def link_name(self) -> str:
        return f"modbus_tcp: {self.endpoint}"

    def _open_link(self) -> None:
        client = ModbusTcpClient(self.host, port=self.port, timeout=self.timeout_s, retries=0,
                                 reconnect_delay=0)
        if not client.connect():
            client.close()
            raise ConnectionLostError(f"modbus_tcp: cannot connect to {self.endpoint}")
        self._client = client

    def _handshake(self) -> dict[str, Any]:
        ack = self._read_fields(self._ack_block)
        self._seq = self.map.field("ack_seq").decode_int(ack["ack_seq"])
        return {"endpoint": self.endpoint, "device_id": self.device_id, "map": self.map.name}

    def _close_link(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    # --- requests -------------------------------------------------------------------

    def _link_alive(self) -> bool:
        """False if the peer closed the socket or stale bytes wait on it (checked before sending)."""
        sock = self._client.socket if self._client is not None else None
        if sock is None:
            return False
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            if readable:
                sock.recv(1, socket.MSG_PEEK)
                return False   # closed (b"") or an unexpected late answer: start afresh
        except (OSError, ValueError):
            return False
        return True

    def _request(self, call: Callable[[ModbusTcpClient], Any], what: str, function_code: int | None = None):
        """One request on the current link; pymodbus errors -> typed errors.

        A link found dead *before* sending is re-opened (bounded) first: nothing was sent yet,
        so this is not a retry.
        """
        if not self._link_alive():
            self._reconnect()
        client = self._client
        if client is None:
            raise ConnectionLostError(f"modbus_tcp: {what}: {self.endpoint} is not connected")
        try:
            rr = call(client)
        except (ConnectionException, OSError) as exc:     # OSError: e.g. reset by peer in recv
            self._close_link()
            raise ConnectionLostError(f"modbus_tcp: {what}: connection to {self.endpoint} lost: {exc}") from exc
        except ModbusIOException as exc:
            # No (valid) answer in time. Drop the socket so a late answer cannot be taken
            # for the answer to the next request.
            self._close_link()
            raise DriverTimeoutError(f"modbus_tcp: {what}: no answer from {self.endpoint} "
                                     f"within {self.timeout_s:g} s") from exc
        except ModbusException as exc:
            self._close_link()
            raise ProtocolError(f"modbus_tcp: {what}: {exc}") from exc
        if rr.isError():
            code = getattr(rr, "exception_code", None)
            name = _EXCEPTION_NAMES.get(code, "unknown") if isinstance(code, int) else "unknown"
            raise ProtocolError(f"modbus_tcp: {what}: controller answered Modbus exception {code} ({name})")
        got = getattr(rr, "function_code", None)
        if function_code is not None and got != function_code:
            self._close_link()  # the stream is out of step: never take this for the answer
            raise ProtocolError(f"modbus_tcp: {what}: reply has function code {got}, expected "
                                f"{function_code}")
        return rr

    def _read_block(self, block: ReadBlock) -> list[Any]:
        what = f"read {block.type} {block.address}..{block.address + block.count - 1}"
        fn = {"holding": ModbusTcpClient.read_holding_registers,
              "input": ModbusTcpClient.read_input_registers,
              "coil": ModbusTcpClient.read_coils,
              "discrete": ModbusTcpClient.read_discrete_inputs}[block.type]
        rr = self._request(lambda c: fn(c, block.address, count=block.count, device_id=self.device_id), what,
                           _FUNCTION_CODES[block.type])
        words = rr.bits[:block.count] if block.type in ("coil", "discrete") else rr.registers
        if len(words) != block.count:
            raise ProtocolError(f"modbus_tcp: {what}: got {len(words)} values")
        return list(words)

    def _read_fields(self, blocks: list[ReadBlock]) -> dict[str, list]:
        """Read blocks with up to ``retries`` extra attempts (reads are safe to repeat)."""
        for attempt in range(self.retries + 1):
            try:
                out: dict[str, list] = {}
                for b in blocks:
                    out.update(b.split(self._read_block(b)))
                return out
            except (DriverTimeoutError, ConnectionLostError) as exc:
                if attempt == self.retries:
                    raise
                log.warning("%s; retrying read (%d/%d)", exc, attempt + 1, self.retries)
        raise AssertionError("unreachable")

    def _write(self, address: int, words: Sequence[int], what: str) -> None:
        """One write, never retried; a failure in transit raises _WriteUnconfirmed."""
        values = [int(w) for w in words]
        try:
            self._request(lambda c: c.write_registers(address, values, device_id=self.device_id), what, 16)
        except (DriverTimeoutError, ConnectionLostError) as exc:
            raise _WriteUnconfirmed(exc) from exc

    # --- raw ops --------------------------------------------------------------------

    def _raw_read_joints(self, request: dict) -> dict:
        words = self._read_fields(self._joint_block)
        return {"joints_deg": self.map.field("joint_actual").decode(words["joint_actual"])}

    def _raw_status(self, request: dict) -> dict:
        # Heartbeat: write a new value (idempotent, so safe to retry), read the status block
        # including its echo; a stale echo means the controller's program is not running.
        self._heartbeat = (self._heartbeat + 1) % 65536
        hb = self.map.field("heartbeat")
        for attempt in range(self.retries + 1):
            try:
                self._write(hb.address, hb.encode([self._heartbeat]), "write heartbeat")
                break
            except _WriteUnconfirmed as exc:
                if attempt == self.retries:
                    raise exc.cause from None
        words = self._read_fields(self._status_block)
        echo = self.map.field("heartbeat_echo").decode_int(words["heartbeat_echo"])
        if echo != self._heartbeat:
            raise ProtocolError(f"modbus_tcp: controller echoed heartbeat {echo}, expected "
                                f"{self._heartbeat}: its program is not cycling")
        flags = self.map.field("status_bits").decode_bits(words["status_bits"])
        status: dict[str, Any] = {name: flags[name] for name in STATUS_FIELDS if name != "fault_code"}
        status["fault_code"] = self.map.field("fault_code").decode_int(words["fault_code"])
        return status

    def _command(self, command: str, q_deg=None, speed_deg_s: float = 0.0) -> dict:
        """Write one command block (targets, speed, code, seq) and wait for its echo."""
        m = self.map
        seq = self._seq % 65535 + 1          # 1..65535; 0 is the power-up value of ack_seq
        if q_deg is None:
            q_deg = m.field("joint_target").decode(self._read_holding("joint_target"))
        speed_words = m.field("speed").encode([speed_deg_s])
        if command == "move_joints" and not m.field("speed").decode(speed_words)[0] > 0:
            raise LimitViolation(f"modbus_tcp: speed {speed_deg_s:g} deg/s is 0 in the speed register "
                                 f"(its resolution): nothing sent; ask for a higher speed")
        words = [*m.field("joint_target").encode(list(q_deg)), *speed_words,
                 *m.field("command").encode([m.commands[command]]), *m.field("command_seq").encode([seq])]
        try:
            self._write(self._command_address, words, f"write {command} command (seq {seq})")
        except _WriteUnconfirmed as exc:
            # Never re-send a motion command: find out whether the controller took it.
            cause = exc.cause
            log.error("modbus_tcp: %s command seq %d may not have arrived (%s); checking ack", command, seq, exc)
            try:
                ack = self._read_fields(self._ack_block)
            except DriverError as exc2:
                raise type(cause)(f"{cause}; could not check whether the command was taken: {exc2}") from exc2
            if m.field("ack_seq").decode_int(ack["ack_seq"]) != seq:
                self._seq = m.field("ack_seq").decode_int(ack["ack_seq"])
                raise type(cause)(f"{cause}; the controller did not take {command} seq {seq} (not re-sent)") from cause
            self._seq = seq
            return {"accepted": m.field("ack_result").decode_int(ack["ack_result"]) == 0,
                    "result": m.field("ack_result").decode_int(ack["ack_result"]), "seq": seq}
        self._seq = seq
        deadline = self._clock() + self.ack_timeout_s
        while True:
            ack = self._read_fields(self._ack_block)
            if m.field("ack_seq").decode_int(ack["ack_seq"]) == seq:
                result = m.field("ack_result").decode_int(ack["ack_result"])
                return {"accepted": result == 0, "result": result, "seq": seq}
            if self._clock() >= deadline:
                raise DriverTimeoutError(f"modbus_tcp: controller did not acknowledge {command} seq {seq} "
                                         f"within {self.ack_timeout_s:g} s")
            self._sleep(0.002)

    def _read_holding(self, name: str) -> list:
        return self._read_fields(self.map.read_blocks([name]))[name]

    def _raw_move(self, request: dict) -> dict:
        return self._command("move_joints", request["joints_deg"], request["speed_deg_s"])

    def _raw_stop(self, request: dict) -> dict:
        reply = self._command("stop")
        return {"accepted": reply["accepted"], "result": reply["result"]}
