"""The simulated arm behind a real pseudo-terminal, speaking a YAML line protocol.

``os.openpty()`` gives a master (this server) and a slave device (``/dev/pts/N``) that any
serial client opens as it would a USB-serial adapter; ``link`` makes a stable symlink to it
(``armcal sim-controller --serial-link /tmp/armcal-tty``). A background thread reads request
lines from the master, matches them against the protocol's request patterns, runs them on
the arm and writes the reply lines. The server keeps the slave open itself, so the pty
survives clients closing and reopening it.

Where it differs from a real serial controller: no baud-rate timing (a pty moves bytes as
fast as the kernel does), no parity/framing errors except those injected by the ``sim_``
hooks (garbage, bad checksum, unanswered requests, hang-up).
"""

from __future__ import annotations

import logging
import os
import select
import threading
import tty
from pathlib import Path

import numpy as np

from armcal.cell_config.errors import DriverError
from armcal.drivers.controller.line_protocol import LineProtocol

from .arm import SimulatedArm

log = logging.getLogger(__name__)

ERR_CHECKSUM, ERR_UNKNOWN, ERR_MALFORMED = 90, 91, 92


class SerialSimServer:
    """A line-protocol controller on a new pty. ``device``: the path clients open."""

    def __init__(self, arm: SimulatedArm, protocol: LineProtocol, *, link: str | Path | None = None):
        self.arm = arm
        self.protocol = protocol
        self.link = Path(link) if link is not None else None
        self._master = self._slave = -1
        self._pty_path = ""
        self._wake_r, self._wake_w = -1, -1
        self._thread: threading.Thread | None = None
        self._running = False
        self._last_seq, self._last_result = 0, 0
        self.requests: list[str] = []
        """Every request body received (tests assert what was sent)."""
        self._garbage = 0
        self._bad_checksum = 0
        self._stalls = 0
        self._drop_on_move: bool | None = None
        self._lock = threading.Lock()

    @property
    def device(self) -> str:
        return str(self.link) if self.link is not None else self._pty_path

    @property
    def pty_path(self) -> str:
        """The current /dev/pts/N (changes after :meth:`sim_drop_connection`)."""
        return self._pty_path

    # --- lifecycle ------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)                 # no echo, no line editing, no CR/LF translation
        self._master, self._slave = master, slave
        self._pty_path = os.ttyname(slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            try:
                tmp.unlink()
            except FileNotFoundError:       # no leftover from an earlier run
                pass
            os.symlink(self._pty_path, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def start(self) -> SerialSimServer:
        if self._thread is not None:
            return self
        if self.link is not None and self.link.exists() and not self.link.is_symlink():
            raise DriverError(f"--serial-link {self.link}: exists and is not a symlink; not replacing it")
        self._open_pty()
        self._wake_r, self._wake_w = os.pipe()
        self._running = True
        self._thread = threading.Thread(target=self._serve, name="sim-serial", daemon=True)
        self._thread.start()
        log.info("simulated serial controller on %s%s", self._pty_path,
                 f" (link {self.link})" if self.link is not None else "")
        return self

    def close(self) -> None:
        """Stop the thread, close the pty and remove the symlink (idempotent)."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._running = False
        os.write(self._wake_w, b"x")
        thread.join(5.0)
        with self._lock:
            self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            os.close(fd)
        self._wake_r = self._wake_w = -1
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()

    def __enter__(self) -> SerialSimServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- serving --------------------------------------------------------------------

    def _serve(self) -> None:
        buffer = b""
        term = self.protocol.terminator
        while self._running:
            with self._lock:
                master = self._master
            try:
                ready, _, _ = select.select([master, self._wake_r], [], [], 1.0)
            except (OSError, ValueError):      # the pty is being re-created
                continue
            if self._wake_r in ready:
                try:
                    os.read(self._wake_r, 64)
                except OSError:          # the wake-up pipe drained by a racing wake: nothing to read
                    pass
                buffer = b""
                continue
            if master not in ready:
                continue
            try:
                chunk = os.read(master, 4096)
            except OSError:
                continue
            buffer += chunk
            while term in buffer:
                line, buffer = buffer.split(term, 1)
                reply = self._handle(line)
                if reply is not None:
                    self._send(reply)
            if len(buffer) > 4 * self.protocol.max_line_bytes:
                buffer = b""

    def _send(self, data: bytes) -> None:
        with self._lock:
            fd = self._master
        if fd < 0:
            return
        try:
            os.write(fd, data)
        except OSError:      # the client side of the pty closed: a real line would lose the bytes too
            pass

    def _handle(self, line: bytes) -> bytes | None:
        p = self.protocol
        try:
            body = p.unframe(line)
        except Exception:
            return p.frame(p.format_error(ERR_CHECKSUM, "bad checksum or encoding"))
        self.requests.append(body)
        if self._stalls:
            self._stalls -= 1
            return None
        matched = p.match_request(body)
        if matched is None:
            return p.frame(p.format_error(ERR_UNKNOWN, "unknown command"))
        command, fields = matched
        try:
            reply_body = self._execute(command, fields)
        except (ValueError, KeyError):
            return p.frame(p.format_error(ERR_MALFORMED, "malformed request"))
        if reply_body is None:
            return None
        if self._garbage:
            self._garbage -= 1
            return b"\x00\xff#garbage~~" + p.terminator
        wire = p.frame(reply_body)
        if self._bad_checksum:
            self._bad_checksum -= 1
            cut = wire.rfind(p.checksum_separator.encode())
            wire = wire[:cut + 1] + (b"00" if wire[cut + 1:cut + 3] != b"00" else b"01") + p.terminator
        return wire

    def _execute(self, command: str, g: dict[str, str]) -> str | None:
        p = self.protocol
        arm = self.arm
        if command == "read_joints":
            q = arm.read_joints_deg()
            return p.format_reply(command, **{f"j{i + 1}": float(q[i]) for i in range(6)})
        if command == "status":
            st = arm.status().to_dict()
            return p.format_reply(command, **{k: int(v) for k, v in st.items()})
        if command == "last":
            return p.format_reply(command, seq=self._last_seq, result=self._last_result)
        if command in ("move", "stop"):
            seq = int(g["seq"])
            if not 1 <= seq <= 65535:
                raise ValueError("seq")
            if seq == self._last_seq:        # a repeat is answered, never executed twice
                return p.format_reply(command, seq=seq, result=self._last_result)
            drop = self._drop_on_move if command == "move" else None
            if drop is False:
                self._drop_on_move = None
                self.sim_drop_connection()
                return None
            if command == "move":
                target = np.array([float(g[f"j{i}"]) for i in range(1, 7)])
                result = arm.command_move(target, float(g["speed"]))
            else:
                result = arm.command_stop()
            self._last_seq, self._last_result = seq, int(result)
            if drop is True:
                self._drop_on_move = None
                self.sim_drop_connection()
                return None
            return p.format_reply(command, seq=seq, result=int(result))
        return p.format_error(ERR_UNKNOWN, f"{command} not supported")

    # --- test-only hooks ------------------------------------------------------------

    def sim_garbage_next(self, n: int = 1) -> None:
        """Answer the next ``n`` requests with bytes that match nothing."""
        self._garbage += n

    def sim_bad_checksum_next(self, n: int = 1) -> None:
        """Answer the next ``n`` requests with a wrong checksum."""
        self._bad_checksum += n

    def sim_stall_next(self, n: int = 1) -> None:
        """Do not answer the next ``n`` requests (the client times out)."""
        self._stalls += n

    def sim_drop_on_next_move(self, *, after_apply: bool) -> None:
        """Hang up on the next new move: after executing it (reply lost) or before."""
        self._drop_on_move = bool(after_apply)

    def sim_drop_connection(self) -> None:
        """Hang up: close the pty (clients get I/O errors) and open a new one at ``link``."""
        with self._lock:
            self._close_pty()
            self._open_pty()
        if self._wake_w >= 0:
            os.write(self._wake_w, b"d")   # the serving thread's select still holds the old pty
        log.info("simulated serial controller hung up; now on %s", self._pty_path)
