"""``serial``: a robot controller over a serial line (pyserial) speaking a YAML line protocol.

Cell keys (``controller`` section, docs/drivers-controller.md)::

    controller:
      backend: serial
      device: /dev/serial/by-id/usb-FTDI_...-if00-port0   # or any pyserial URL
      protocol: controllers/default-serial.yaml
      baudrate: 115200          # default: the protocol file's
      timeout_s: 0.5            # per reply
      retries: 2                # extra attempts for READS only (GETJ, STAT, LAST)
      reconnect_attempts: 3     # reopening the device after it vanished
      poll_period_s: 0.02

Framing is this module's own deadline loop: read whatever is available (at least one byte,
waiting at most until the deadline) until the terminator arrives or the deadline passes; it
does not rely on pyserial's ``inter_byte_timeout``. Before each request the input buffer is
emptied, so a late reply to an earlier, timed-out request is never taken for this one.

Errors: no complete reply by the deadline -> DriverTimeoutError; a reply that matches neither
the expected pattern nor the error pattern, a bad checksum, an over-long line or an error
reply -> ProtocolError; the device gone (I/O error, hang-up) -> ConnectionLostError once
``reconnect_attempts`` reopenings failed. A motion command (MOVJ, STOP) is never re-sent:
after a lost or garbled reply the driver asks LAST which sequence number the controller
handled last and reports the move as taken only if it is this one.
"""

from __future__ import annotations

import logging
import termios
import time
from pathlib import Path
from typing import Any

import serial

from armcal.cell_config.errors import ConnectionLostError, DriverError, DriverTimeoutError, ProtocolError
from armcal.cell_config.fields import Fields

from .base import STATUS_FIELDS, RobotController, check_backend_keys, controller_options_common
from .line_protocol import LineProtocol, load_line_protocol

log = logging.getLogger(__name__)

_KEYS = {"device", "protocol", "baudrate", "timeout_s", "retries"}


class SerialController(RobotController):
    """A controller speaking ``protocol`` on ``device``.

    Args:
        device: path of the serial device (or a pyserial URL such as ``socket://host:port``).
        protocol: the :class:`LineProtocol`.
        baudrate: default: the protocol's.
        timeout_s: deadline for one complete reply line, seconds.
        retries: extra attempts for reads.
        **kwargs: :class:`RobotController` arguments (limits, reconnect_attempts, ...).
    """

    backend = "serial"

    def __init__(self, device: str, protocol: LineProtocol, *, baudrate: int | None = None,
                 timeout_s: float = 0.5, retries: int = 2, **kwargs: Any):
        super().__init__(**kwargs)
        self.device = str(device)
        self.protocol = protocol
        self.baudrate = int(baudrate or protocol.baudrate)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self._port: serial.SerialBase | None = None
        self._buffer = b""
        self._seq = 0

    @classmethod
    def options_from_section(cls, f: Fields, cell_dir: Path) -> dict[str, Any]:
        check_backend_keys(f, _KEYS)
        proto = load_line_protocol(f.file("protocol", cell_dir,
                                          "controllers/default-serial.yaml"))
        return dict(device=f.text("device"), protocol=proto,
                    baudrate=f.integer("baudrate", proto.baudrate, min=50, max=4_000_000),
                    timeout_s=f.number("timeout_s", 0.5, min=1e-3, max=60.0),
                    retries=f.integer("retries", 2, min=0, max=10),
                    **controller_options_common(f))

    # --- link -----------------------------------------------------------------------

    @property
    def link_name(self) -> str:
        return f"serial: {self.device}"

    def _open_link(self) -> None:
        try:
            self._port = serial.serial_for_url(self.device, baudrate=self.baudrate, timeout=0.05,
                                               write_timeout=self.timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._port = None
            raise ConnectionLostError(f"serial: cannot open {self.device}: {exc}") from exc
        self._buffer = b""

    def _handshake(self) -> dict[str, Any]:
        last = self._read_op("last", {})
        self._seq = int(last["seq"])
        return {"device": self.device, "baudrate": self.baudrate, "protocol": self.protocol.name}

    def _close_link(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):   # the device is gone: nothing left to release
                pass

    # --- one exchange ---------------------------------------------------------------

    def _live_port(self) -> serial.SerialBase:
        if self._port is None:
            raise ConnectionLostError(f"serial: {self.device} is not open")
        return self._port

    def _read_line(self, deadline: float) -> bytes:
        """Bytes of the next line (terminator removed), by the deadline (monotonic seconds)."""
        term = self.protocol.terminator
        port = self._live_port()
        while True:
            cut = self._buffer.find(term)
            if cut >= 0:
                line, self._buffer = self._buffer[:cut], self._buffer[cut + len(term):]
                return line
            if len(self._buffer) > self.protocol.max_line_bytes:
                junk, self._buffer = self._buffer, b""
                raise ProtocolError(f"serial: no terminator within {self.protocol.max_line_bytes} bytes: "
                                    f"{junk[:40]!r}...")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                partial, self._buffer = self._buffer, b""
                raise DriverTimeoutError(f"serial: no complete reply from {self.device} within "
                                         f"{self.timeout_s:g} s" + (f" (partial {partial!r})" if partial else ""))
            # Read what is there, or wait (at most 50 ms, pyserial's timeout) for one byte.
            chunk = port.read(max(1, port.in_waiting))
            if chunk:
                self._buffer += chunk

    def _exchange(self, command: str, values: dict[str, Any]) -> dict[str, str]:
        """Send one request and parse its reply; link failures -> ConnectionLostError."""
        if self._port is None:
            self._reconnect()
        port = self._live_port()
        wire = self.protocol.frame(self.protocol.format_request(command, **values))
        try:
            port.reset_input_buffer()
            self._buffer = b""
            port.write(wire)
            line = self._read_line(time.monotonic() + self.timeout_s)
        except DriverError:
            raise
        except (serial.SerialException, OSError, termios.error) as exc:
            self._close_link()
            raise ConnectionLostError(f"serial: {command}: {self.device} lost: {exc}") from exc
        return self.protocol.parse_reply(command, self.protocol.unframe(line))

    def _read_op(self, command: str, values: dict[str, Any]) -> dict[str, str]:
        """A request that is safe to repeat: retried on timeouts, garbage and drops."""
        for attempt in range(self.retries + 1):
            try:
                return self._exchange(command, values)
            except (DriverTimeoutError, ProtocolError, ConnectionLostError) as exc:
                if attempt == self.retries:
                    raise
                log.warning("%s; retrying %s (%d/%d)", exc, command, attempt + 1, self.retries)
        raise AssertionError("unreachable")

    # --- raw ops --------------------------------------------------------------------

    def _raw_read_joints(self, request: dict) -> dict:
        g = self._read_op("read_joints", {})
        return {"joints_deg": [float(g[f"j{i}"]) for i in range(1, 7)]}

    def _raw_status(self, request: dict) -> dict:
        g = self._read_op("status", {})
        return {name: (int(g[name]) if name == "fault_code" else g[name] == "1") for name in STATUS_FIELDS}

    def _motion(self, command: str, values: dict[str, Any]) -> dict:
        seq = self._seq % 65535 + 1
        try:
            g = self._exchange(command, dict(values, seq=seq))
            if int(g["seq"]) != seq:
                raise ProtocolError(f"serial: {command} seq {seq} acknowledged as seq {g['seq']}")
        except (DriverTimeoutError, ProtocolError, ConnectionLostError) as exc:
            # Never re-send a motion command: ask what the controller took last.
            log.error("serial: %s seq %d: %s; asking LAST", command, seq, exc)
            try:
                g = self._read_op("last", {})
            except (DriverTimeoutError, ProtocolError, ConnectionLostError) as exc2:
                raise type(exc)(f"{exc}; could not ask whether the command was taken: {exc2}") from exc2
            if int(g["seq"]) != seq:
                self._seq = int(g["seq"])
                raise type(exc)(f"{exc}; the controller did not take {command} seq {seq} (not re-sent)") from exc
        self._seq = seq
        result = int(g["result"])
        return {"accepted": result == 0, "result": result, "seq": seq}

    def _raw_move(self, request: dict) -> dict:
        q = request["joints_deg"]
        values = {f"j{i + 1}": float(q[i]) for i in range(6)}
        values["speed"] = float(request["speed_deg_s"])
        return self._motion("move", values)

    def _raw_stop(self, request: dict) -> dict:
        reply = self._motion("stop", {})
        return {"accepted": reply["accepted"], "result": reply["result"]}
