"""Typed access to parsed YAML mappings with errors that name the file and the key.

Configuration is parsed by the modules that own it (robot model, board spec, controller map)
from plain dicts; these helpers keep their validation short and their messages uniform::

    r = Fields(data, "edv6007.yaml")
    name = r.text("name")
    joints = r.items("joints")
    j0 = r.sub("joints", 0)        # Fields for data["joints"][0], named "joints[0]"
    a = j0.number("a")             # ConfigError "edv6007.yaml: joints[0].a: expected a number"
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import ConfigError

# The readers are named for what they read (``text``, ``flag``, ``items``), never after a
# builtin type: a method called ``str`` would shadow ``str`` in every annotation of the class.


def _show(value: Any, limit: int = 80) -> str:
    """repr of a value for an error message, cut short: a message stays one short line."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit] + "..."


def _finite(value: int | float) -> bool:
    """A float that is finite, or an int a float can hold (JSON integers have no bound)."""
    if isinstance(value, int):
        return abs(value) < 2 ** 63
    return math.isfinite(value)


_recorded: list[tuple[str, str, str, float | None, float | None]] | None = None


@contextmanager
def recording_ranges() -> Iterator[list[tuple[str, str, str, float | None, float | None]]]:
    """Collect every number read inside the block as (source, key path with list indices as
    ``[]``, "number"/"integer", min, max): how tests/test_input_ranges.py checks that every
    number read has a range and that docs/inputs.md lists it with the same bounds."""
    global _recorded
    previous, _recorded = _recorded, []
    try:
        yield _recorded
    finally:
        _recorded = previous


class Fields:
    """A view of one mapping inside a configuration file, for validated reads."""

    def __init__(self, data: Any, source: str, path: str = ""):
        self.source = source
        self.path = path
        if not isinstance(data, Mapping):
            raise self.error("", f"expected a mapping, got {type(data).__name__}")
        self.data = data

    def where(self, key: str | int = "") -> str:
        if isinstance(key, int):
            joined = f"{self.path}[{key}]"
        elif key:
            joined = f"{self.path}.{key}" if self.path else key
        else:
            joined = self.path
        return joined

    def error(self, key: str | int, message: str) -> ConfigError:
        where = self.where(key)
        return ConfigError(f"{self.source}: {where + ': ' if where else ''}{message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        if key in self.data:
            return self.data[key]
        if default is ...:
            raise self.error(key, "missing")
        return default

    def _record(self, key: str, kind: str, lo: float | None, hi: float | None) -> None:
        if _recorded is not None:
            _recorded.append((self.source, re.sub(r"\[\d+\]", "[]", self.where(key)), kind, lo, hi))

    def number(self, key: str, default: Any = ..., *, min: float | None = None,
               max: float | None = None) -> float:
        self._record(key, "number", min, max)
        value = self.raw(key, default)
        if value is None and default is None:
            return None  # type: ignore[return-value]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
            raise self.error(key, f"expected a finite number, got {_show(value)}")
        if min is not None and value < min:
            raise self.error(key, f"expected a number >= {min}, got {_show(value)}")
        if max is not None and value > max:
            raise self.error(key, f"expected a number <= {max}, got {_show(value)}")
        return float(value)

    def integer(self, key: str, default: Any = ..., *, min: int | None = None,
                max: int | None = None) -> int:
        self._record(key, "integer", min, max)
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_show(value)}")
        if min is not None and value < min:
            raise self.error(key, f"expected an integer >= {min}, got {_show(value)}")
        if max is not None and value > max:
            raise self.error(key, f"expected an integer <= {max}, got {_show(value)}")
        return value

    def text(self, key: str, default: Any = ..., *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {_show(value)}")
        return value

    def file(self, key: str, base: Path | None = None, default: Any = ...) -> Path:
        """The file a string key names (``cell_config.resolve``: as given, else relative to
        ``base``, else shipped) as a Path; a missing or empty name is an error naming this
        file and key, not only the name."""
        from armcal.cell_config import resolve

        name = self.text(key, default)
        try:
            return resolve(name, base)
        except ConfigError as exc:
            raise self.error(key, str(exc)) from None

    def flag(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_show(value)}")
        return value

    def items(self, key: str, default: Any = ..., *, length: int | None = None) -> list[Any]:
        value = self.raw(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"expected a list, got {_show(value)}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected a list of {length} items, got {len(value)}")
        return value

    def numbers(self, key: str, default: Any = ..., *, length: int | None = None,
                min: float | None = None, max: float | None = None) -> list[float]:
        """A list of finite numbers, each in [min, max]."""
        self._record(key + "[]", "number", min, max)
        values = self.items(key, default, length=length)
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
                raise self.error(key, f"item {i}: expected a finite number, got {_show(v)}")
            if (min is not None and v < min) or (max is not None and v > max):
                wanted = (f"in [{min:g}, {max:g}]" if min is not None and max is not None
                          else f">= {min}" if min is not None else f"<= {max}")
                raise self.error(key, f"item {i}: expected a number {wanted}, got {_show(v)}")
        return [float(v) for v in values]

    def sub(self, key: str, index: int | None = None) -> Fields:
        value = self.raw(key)
        path = self.where(key)
        if index is not None:
            if not isinstance(value, list) or index >= len(value):
                raise self.error(key, f"expected a list with an item {index}")
            value = value[index]
            path = f"{path}[{index}]"
        return Fields(value, self.source, path)

    def unknown_keys(self, allowed: set[str]) -> None:
        """Refuse keys that are not in ``allowed`` (a typo should not pass silently)."""
        extra = sorted((k for k in self.data if k not in allowed), key=str)
        if extra:
            raise self.error(_show(extra[0]) if not isinstance(extra[0], str) else extra[0][:80],
                             f"unknown key (expected one of {', '.join(sorted(allowed))})")
