"""A line protocol described in YAML: command templates, reply patterns, terminator, checksum.

The serial backend formats requests and parses replies from this data; the simulated
controller's pty server parses requests and formats replies from the *same* file, so a
robot-side program can be written from it (docs/drivers-controller.md)::

    proto = load_line_protocol("controllers/default-serial.yaml")
    line = proto.frame(proto.format_request("move", seq=3, j1=10.0, ..., speed=20.0))
    body = proto.unframe(b"ACK 3 0*2B")          # checks and strips the checksum
    fields = proto.parse_reply("move", body)     # {"seq": "3", "result": "0"}

Each command has four strings: ``request`` (a Python format template the client fills),
``request_pattern`` (the regex the controller matches it with), ``reply`` (the template the
controller fills) and ``reply_pattern`` (the regex, with named groups, the client matches).
Any request may instead get the ``error`` reply (``error_pattern``: groups code, message).

Checksum (optional): ``xor`` (also called BCC: XOR of every byte of the line body) or
``sum8`` (sum of the bytes mod 256), appended as ``separator`` + two upper-case hex digits
before the terminator, in both directions. ``none``: no checksum.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from armcal.cell_config.errors import ProtocolError
from armcal.cell_config.fields import Fields

REQUIRED_COMMANDS = ("read_joints", "status", "move", "stop", "last")
"""``last`` asks which command sequence number the controller handled last (see serial_line)."""

CHECKSUMS = ("none", "xor", "bcc", "sum8")
_KEYS = {"name", "description", "encoding", "terminator", "checksum", "checksum_separator",
         "baudrate", "max_line_bytes", "commands", "error", "error_pattern"}
_CMD_KEYS = {"request", "request_pattern", "reply", "reply_pattern", "doc"}


@dataclass(frozen=True)
class LineCommand:
    """One command of the protocol (the four strings of the module docstring)."""

    name: str
    request: str
    request_pattern: re.Pattern
    reply: str
    reply_pattern: re.Pattern
    doc: str = ""


@dataclass(frozen=True)
class LineProtocol:
    """A validated line protocol; see the module docstring for the meaning of each part."""

    name: str
    commands: dict[str, LineCommand]
    error: str
    error_pattern: re.Pattern
    terminator: bytes = b"\r\n"
    encoding: str = "ascii"
    checksum: str = "none"
    checksum_separator: str = "*"
    baudrate: int = 115200
    max_line_bytes: int = 512
    source: str = ""

    # --- framing -------------------------------------------------------------------

    def checksum_of(self, body: bytes) -> int:
        value = 0
        if self.checksum in ("xor", "bcc"):
            for b in body:
                value ^= b
        elif self.checksum == "sum8":
            value = sum(body) & 0xFF
        return value

    def frame(self, body: str) -> bytes:
        """A line body -> the bytes on the wire (checksum and terminator appended)."""
        data = body.encode(self.encoding)
        if self.checksum != "none":
            data += f"{self.checksum_separator}{self.checksum_of(data):02X}".encode(self.encoding)
        return data + self.terminator

    def unframe(self, line: bytes) -> str:
        """Received bytes of one line (terminator removed) -> its body; checks the checksum.

        Raises ProtocolError for undecodable bytes, a missing or wrong checksum.
        """
        if self.checksum != "none":
            sep = self.checksum_separator.encode(self.encoding)
            cut = line.rfind(sep)
            if cut < 0 or len(line) - cut - len(sep) != 2:
                raise ProtocolError(f"line protocol: reply {line!r} has no checksum")
            body, given = line[:cut], line[cut + len(sep):]
            try:
                value = int(given.decode("ascii"), 16)
            except (UnicodeDecodeError, ValueError):
                raise ProtocolError(f"line protocol: reply {line!r}: checksum is not hex") from None
            if value != self.checksum_of(body):
                raise ProtocolError(f"line protocol: reply {line!r}: checksum {value:02X} != "
                                    f"{self.checksum_of(body):02X} ({self.checksum})")
            line = body
        try:
            return line.decode(self.encoding)
        except UnicodeDecodeError:
            raise ProtocolError(f"line protocol: reply {line!r} is not {self.encoding} text") from None

    # --- client side -----------------------------------------------------------------

    def format_request(self, command: str, **values: Any) -> str:
        return self.commands[command].request.format(**values)

    def parse_reply(self, command: str, body: str) -> dict[str, str]:
        """Match a reply body; an error reply raises ProtocolError with its code; garbage too."""
        m = self.commands[command].reply_pattern.fullmatch(body)
        if m:
            return m.groupdict()
        e = self.error_pattern.fullmatch(body)
        if e:
            g = e.groupdict()
            raise ProtocolError(f"line protocol: controller answered {command} with error "
                                f"{g.get('code')}: {g.get('message') or ''}".rstrip(": "))
        raise ProtocolError(f"line protocol: unexpected reply to {command}: {body!r}")

    # --- controller side -------------------------------------------------------------

    def match_request(self, body: str) -> tuple[str, dict[str, str]] | None:
        """Which command a request body is, with its fields; None if none matches."""
        for cmd in self.commands.values():
            m = cmd.request_pattern.fullmatch(body)
            if m:
                return cmd.name, m.groupdict()
        return None

    def format_reply(self, command: str, **values: Any) -> str:
        return self.commands[command].reply.format(**values)

    def format_error(self, code: int, message: str) -> str:
        return self.error.format(code=code, message=message)

    # --- loading ---------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Any, source: str = "line protocol") -> LineProtocol:
        top = Fields(data, source)
        top.unknown_keys(_KEYS)
        encoding = top.text("encoding", "ascii")
        try:
            "x".encode(encoding)
        except LookupError:
            raise top.error("encoding", f"unknown text encoding {encoding!r}") from None
        terminator = top.text("terminator", "\r\n")
        if not terminator:
            raise top.error("terminator", "expected a non-empty string")
        csec = top.sub("commands")
        commands = {}
        for name in REQUIRED_COMMANDS:
            if not csec.has(name):
                raise csec.error(name, "missing (the serial backend needs it)")
        for name in csec.data:
            c = csec.sub(name)
            c.unknown_keys(_CMD_KEYS)
            commands[str(name)] = LineCommand(
                str(name), c.text("request"), _regex(c, "request_pattern"), c.text("reply"),
                _regex(c, "reply_pattern"), c.text("doc", ""))
        return cls(
            name=top.text("name", Path(source).stem), commands=commands, error=top.text("error"),
            error_pattern=_regex(top, "error_pattern"), terminator=terminator.encode(encoding),
            encoding=encoding, checksum=top.text("checksum", "none", choices=CHECKSUMS),
            checksum_separator=top.text("checksum_separator", "*"),
            baudrate=top.integer("baudrate", 115200, min=50, max=4_000_000),
            max_line_bytes=top.integer("max_line_bytes", 512, min=16, max=65536), source=source)


def _regex(f: Fields, key: str) -> re.Pattern:
    text = f.text(key)
    try:
        return re.compile(text)
    except re.error as exc:
        raise f.error(key, f"invalid regular expression: {exc}") from None


def load_line_protocol(name: str | Path, base: Path | None = None) -> LineProtocol:
    """Read and validate a line protocol file (a path, or a name among the shipped configs)."""
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name, base)
    return LineProtocol.from_dict(load_yaml(path), str(path))
