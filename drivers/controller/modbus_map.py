"""The Modbus register map as data: which value lives where, in what type and scale.

A map file (``cell_config/controllers/*.yaml``, documented in docs/drivers-controller.md)
names every field the modbus_tcp backend needs; the same map drives the simulated
controller's datastore, so client and server agree by construction and a robot-side
program can implement it from the table::

    rmap = load_register_map("controllers/default-modbus.yaml")
    f = rmap.field("joint_actual")        # RegisterField: input regs 0..11, int32 x6, 0.001 deg
    regs = f.encode([12.345, 0, 0, 0, 0, 0])   # -> 12 register words (uint16)
    f.decode(regs)                         # -> [12.345, 0.0, ...]

Addresses are 0-based protocol addresses (as on the wire, in pymodbus and ``mbpoll -0``).
32-bit values span two registers; ``word_order: big`` puts the high word at the lower
address. Conversion uses pymodbus' ``convert_to_registers``/``convert_from_registers``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any, Literal, cast

from pymodbus.client import ModbusTcpClient

from armcal.cell_config.errors import ConfigError, ProtocolError
from armcal.cell_config.fields import Fields

REGISTER_TYPES = ("holding", "input", "coil", "discrete")
"""holding: FC3 read / FC16 write; input: FC4 read-only; coil: FC1 / FC5,15; discrete: FC2."""

DTYPES = {"int16": ("INT16", 1), "uint16": ("UINT16", 1), "int32": ("INT32", 2),
          "uint32": ("UINT32", 2), "float32": ("FLOAT32", 2), "bool": (None, 1)}
"""dtype name -> (pymodbus DATATYPE name, registers per value)."""

REQUIRED_FIELDS = {
    "joint_actual": ("input", "holding"), "status_bits": ("input", "holding"),
    "fault_code": ("input", "holding"), "ack_seq": ("input", "holding"),
    "ack_result": ("input", "holding"), "heartbeat_echo": ("input", "holding"),
    "joint_target": ("holding",), "speed": ("holding",), "command": ("holding",),
    "command_seq": ("holding",), "heartbeat": ("holding",),
}
"""Fields the modbus_tcp backend uses, with the register types each may have."""

STATUS_BITS = ("ready", "moving", "in_position", "fault", "estop", "remote_mode")
COMMANDS = ("move_joints", "stop", "reset_fault")
MAX_READ_REGISTERS = 125     # Modbus limit for one FC3/FC4 request
MAX_READ_BITS = 2000

_FIELD_KEYS = {"type", "address", "dtype", "count", "scale", "unit", "bits", "doc"}
WordOrder = Literal["big", "little"]

_MAP_KEYS = {"name", "description", "version", "device_id", "word_order", "fields", "commands"}


@dataclass(frozen=True)
class RegisterField:
    """One named value (or array of ``count`` values) in the map.

    type: one of REGISTER_TYPES. address: first 0-based address. dtype: key of DTYPES.
    scale: engineering value = raw * scale (e.g. 0.001 for int32 millidegrees).
    bits: for a bitfield register, flag name -> bit number (0 = least significant).
    word_order: "big" or "little", for 32-bit dtypes.
    """

    name: str
    type: str
    address: int
    dtype: str
    count: int = 1
    scale: float = 1.0
    unit: str = ""
    bits: dict[str, int] = field(default_factory=dict)
    word_order: WordOrder = "big"
    doc: str = ""

    @property
    def width(self) -> int:
        """Registers (or bits, for coil/discrete) occupied by this field."""
        return DTYPES[self.dtype][1] * self.count

    @property
    def is_bit(self) -> bool:
        return self.type in ("coil", "discrete")

    def _datatype(self) -> ModbusTcpClient.DATATYPE:
        name = DTYPES[self.dtype][0]
        if name is None:
            raise ValueError(f"{self.name}: dtype {self.dtype} is bits, not register words")
        datatype: ModbusTcpClient.DATATYPE = getattr(ModbusTcpClient.DATATYPE, name)
        return datatype

    def encode(self, values) -> list[int] | list[bool]:
        """Engineering value(s) -> register words (uint16) or bits; rounds to the scale.

        Raises ProtocolError if a value does not fit the dtype (e.g. 40 deg as int16 mdeg).
        """
        vals = list(values) if isinstance(values, (list, tuple)) else [values]
        if len(vals) != self.count:
            raise ValueError(f"{self.name}: expected {self.count} values, got {len(vals)}")
        if self.is_bit or self.dtype == "bool":
            return [bool(v) for v in vals]
        raw: list[int | float] = []
        for v in vals:
            x = float(v) / self.scale
            if self.dtype == "float32":
                raw.append(x)
                continue
            n = int(round(x))
            bits = 16 if self.dtype.endswith("16") else 32
            lo, hi = (0, 2**bits - 1) if self.dtype.startswith("u") else (-2**(bits - 1), 2**(bits - 1) - 1)
            if not lo <= n <= hi:
                raise ProtocolError(f"{self.name}: value {v!r} does not fit {self.dtype} at scale {self.scale:g}")
            raw.append(n)
        return ModbusTcpClient.convert_to_registers(raw, self._datatype(), word_order=self.word_order)

    def decode(self, regs) -> list[float]:
        """Register words (or bits) -> list of ``count`` engineering values (floats; 0/1 for bits)."""
        regs = list(regs)
        if len(regs) != self.width:
            raise ProtocolError(f"{self.name}: expected {self.width} registers, got {len(regs)}")
        if self.is_bit or self.dtype == "bool":
            return [float(bool(v)) for v in regs]
        decoded = ModbusTcpClient.convert_from_registers(regs, self._datatype(), word_order=self.word_order)
        values = decoded if isinstance(decoded, list) else [decoded]
        return [float(v) * self.scale for v in values]

    def decode_int(self, regs) -> int:
        """A single integer field (codes, sequence numbers) from its registers."""
        return int(round(self.decode(regs)[0]))

    def decode_bits(self, regs) -> dict[str, bool]:
        """A bitfield register -> {flag name: bool}."""
        word = self.decode_int(regs)
        return {name: bool(word >> bit & 1) for name, bit in self.bits.items()}

    def encode_bits(self, flags: dict[str, bool]) -> list[int] | list[bool]:
        word = 0
        for name, bit in self.bits.items():
            if flags.get(name):
                word |= 1 << bit
        return self.encode([word])


@dataclass(frozen=True)
class ReadBlock:
    """One read request covering several fields of the same register type."""

    type: str
    address: int
    count: int
    fields: tuple[RegisterField, ...]

    def split(self, words) -> dict[str, list]:
        """The block's words -> {field name: that field's words}."""
        words = list(words)
        return {f.name: words[f.address - self.address: f.address - self.address + f.width] for f in self.fields}


@dataclass(frozen=True)
class RegisterMap:
    """A validated register map. ``commands``: command name -> code written to ``command``."""

    name: str
    fields: dict[str, RegisterField]
    commands: dict[str, int]
    device_id: int = 1
    word_order: WordOrder = "big"
    source: str = ""

    def field(self, name: str) -> RegisterField:
        return self.fields[name]

    def read_blocks(self, names) -> list[ReadBlock]:
        """Group the named fields into as few read requests as the Modbus limits allow."""
        by_type: dict[str, list[RegisterField]] = {}
        for n in names:
            f = self.fields[n]
            by_type.setdefault(f.type, []).append(f)
        blocks = []
        for rtype, fs in by_type.items():
            fs.sort(key=lambda f: f.address)
            limit = MAX_READ_BITS if rtype in ("coil", "discrete") else MAX_READ_REGISTERS
            group = [fs[0]]
            for f in fs[1:]:
                end = max(g.address + g.width for g in group + [f])
                if end - group[0].address <= limit:
                    group.append(f)
                else:
                    blocks.append(_block(rtype, group))
                    group = [f]
            blocks.append(_block(rtype, group))
        return blocks

    def extent(self, rtype: str) -> int:
        """One past the highest address used by fields of ``rtype`` (0 if none)."""
        return max((f.address + f.width for f in self.fields.values() if f.type == rtype), default=0)

    @classmethod
    def from_dict(cls, data: Any, source: str = "register map") -> RegisterMap:
        top = Fields(data, source)
        top.unknown_keys(_MAP_KEYS)
        word_order = cast(WordOrder, top.text("word_order", "big", choices=("big", "little")))
        device_id = top.integer("device_id", 1, min=0, max=255)
        fsec = top.sub("fields")
        fields: dict[str, RegisterField] = {}
        for name in fsec.data:
            ff = fsec.sub(name)
            ff.unknown_keys(_FIELD_KEYS)
            rtype = ff.text("type", choices=REGISTER_TYPES)
            dtype = ff.text("dtype", "bool" if rtype in ("coil", "discrete") else "uint16", choices=tuple(DTYPES))
            if (rtype in ("coil", "discrete")) != (dtype == "bool"):
                raise ff.error("dtype", "coil and discrete fields are dtype bool; registers are not")
            bits = {}
            if ff.has("bits"):
                bsec = ff.sub("bits")
                for flag in bsec.data:
                    bits[str(flag)] = bsec.integer(flag, min=0, max=15 if dtype.endswith("16") else 31)
            fields[str(name)] = RegisterField(
                name=str(name), type=rtype, address=ff.integer("address", min=0, max=65535),
                dtype=dtype, count=ff.integer("count", 1, min=1, max=125),
                scale=ff.number("scale", 1.0, min=-1e6, max=1e6), unit=ff.text("unit", ""), bits=bits,
                word_order=word_order, doc=ff.text("doc", ""))
            if fields[name].scale == 0:
                raise ff.error("scale", "expected a non-zero number")
        for name, types in REQUIRED_FIELDS.items():
            if name not in fields:
                raise fsec.error(name, "missing (the modbus_tcp backend needs it)")
            if fields[name].type not in types:
                raise fsec.sub(name).error("type", f"expected {' or '.join(types)}, got {fields[name].type}")
        for name in ("joint_actual", "joint_target"):
            if fields[name].count != 6:
                raise fsec.sub(name).error("count", f"expected 6 (one per joint), got {fields[name].count}")
        missing = set(STATUS_BITS) - set(fields["status_bits"].bits)
        if missing:
            raise fsec.sub("status_bits").error("bits", f"missing flags: {', '.join(sorted(missing))}")
        _check_overlaps(fields, fsec)
        block = sorted((fields[n] for n in ("joint_target", "speed", "command", "command_seq")),
                       key=lambda f: f.address)
        if fields["command_seq"] is not block[-1] or not _contiguous(block):
            raise fsec.error("command_seq", "joint_target, speed, command and command_seq must be contiguous "
                                            "holding registers with command_seq last (one atomic write)")
        csec = top.sub("commands")
        commands = {}
        for cname in COMMANDS:
            commands[cname] = csec.integer(cname, min=1, max=65535)
        if len(set(commands.values())) != len(commands):
            raise csec.error("", "command codes must differ")
        return cls(top.text("name", Path(source).stem), fields, commands, device_id, word_order, source)


def _block(rtype: str, group: list[RegisterField]) -> ReadBlock:
    start = group[0].address
    end = max(g.address + g.width for g in group)
    return ReadBlock(rtype, start, end - start, tuple(group))


def _contiguous(fields: list[RegisterField]) -> bool:
    return all(a.address + a.width == b.address for a, b in pairwise(fields))


def _check_overlaps(fields: dict[str, RegisterField], fsec: Fields) -> None:
    spaces: dict[str, list[RegisterField]] = {}
    for f in fields.values():
        spaces.setdefault(f.type, []).append(f)
    for fs in spaces.values():
        fs.sort(key=lambda f: f.address)
        for a, b in pairwise(fs):
            if a.address + a.width > b.address:
                raise fsec.error(b.name, f"overlaps {a.name} ({a.type} {a.address}..{a.address + a.width - 1})")


def load_register_map(name: str | Path, base: Path | None = None) -> RegisterMap:
    """Read and validate a register map file (a path, or a name among the shipped configs)."""
    from armcal.cell_config import load_yaml, resolve

    path = resolve(name, base)
    return RegisterMap.from_dict(load_yaml(path), str(path))


__all__ = ["RegisterField", "RegisterMap", "ReadBlock", "load_register_map", "REGISTER_TYPES",
           "DTYPES", "STATUS_BITS", "COMMANDS", "ConfigError"]
