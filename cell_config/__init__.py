"""Shipped cell descriptions (YAML) and the one place that reads configuration files.

Everything under this package is data: ``robots/``, ``cameras/``, ``boards/``,
``controllers/`` and ``cells/``. :func:`resolve` finds a file given by the user either as a
path or as a name relative to this folder, so an installed armcal finds its defaults::

    path = resolve("robots/edv6007.yaml")
    data = load_yaml(path)

It also holds the one atomic file writer (:func:`write_atomic`, :func:`save_yaml`) that every
layer uses for the files it produces.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .errors import ConfigError

ROOT = Path(__file__).resolve().parent


def resolve(name: str | Path, base: Path | None = None) -> Path:
    """Return the file ``name``: a path as given, else relative to ``base``, else shipped."""
    if str(name).endswith(("/", os.sep)):  # Path() would drop the slash that says "a folder"
        raise ConfigError(f"{name}: ends with a slash, so it names a folder; expected a file")
    candidate = Path(name).expanduser()
    # os.path.isfile, not Path.is_file: it answers False for a name too long for the file
    # system instead of raising OSError (ENAMETOOLONG)
    if os.path.isfile(candidate):
        return candidate
    if base is not None and os.path.isfile(base / candidate):
        return base / candidate
    if not candidate.is_absolute() and os.path.isfile(ROOT / candidate):
        return ROOT / candidate
    raise ConfigError(f"{name}: no such file (looked as given{', in ' + str(base) if base else ''} "
                      f"and among the shipped configurations in {ROOT})")


# Bounds of the YAML reader: far beyond any configuration armcal ships or reads, far below
# what would exhaust memory or the stack (docs/inputs.md).
MAX_YAML_BYTES = 16 * 1024 * 1024
MAX_YAML_DEPTH = 64              # nesting of mappings and lists, aliases followed
MAX_YAML_NODES = 1_000_000       # values after expanding every alias
MAX_YAML_INT = 2 ** 63           # |integer| must be below this
MAX_ERROR_CHARS = 300            # of a YAML problem quoted in an error message

_SCALAR_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null")}
_STR_TAG = "tag:yaml.org,2002:str"
_INT_TAG = "tag:yaml.org,2002:int"
_MAP_TAG = "tag:yaml.org,2002:map"
_SEQ_TAG = "tag:yaml.org,2002:seq"


def _refuse(problem: str, node_or_mark: Any) -> Any:
    """A yaml.MarkedYAMLError at the node's start (or at the mark given)."""
    import yaml

    mark = getattr(node_or_mark, "start_mark", node_or_mark)
    return yaml.MarkedYAMLError(problem=problem, problem_mark=mark)


def _children(node: Any) -> list[Any]:
    """The nodes directly inside a YAML node (a mapping's keys and values, a list's items)."""
    from yaml import MappingNode, SequenceNode

    if isinstance(node, SequenceNode):
        return node.value
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_mapping_keys(node: Any) -> None:
    """A mapping's keys: strings or integers (not both), each once (PyYAML lets the last of
    two equal keys win without a word: ``{a: 180, a: 190}`` read as 190)."""
    from yaml import ScalarNode

    kinds = set()
    first_line: dict[str, int] = {}
    for key, _ in node.value:
        if not isinstance(key, ScalarNode) or key.tag not in (_STR_TAG, _INT_TAG):
            raise _refuse("a mapping key must be a string or an integer", key)
        kinds.add(key.tag)
        # integers compare by value (`1` and `0x1`)
        same = str(int(key.value.replace("_", ""), 0)) if key.tag == _INT_TAG and \
            _is_plain_int(key.value) else key.value
        line = key.start_mark.line + 1
        if same in first_line:
            raise _refuse(f"duplicate key {key.value[:40]!r} (first on line {first_line[same]}, "
                          f"again on line {line})", key)
        first_line[same] = line
    if len(kinds) > 1:
        raise _refuse("mapping keys mix strings and integers", node)


def _check_node(node: Any) -> None:
    """One node of the plain JSON types only (no dates, binary, sets, ordered maps)."""
    from yaml import MappingNode, ScalarNode, SequenceNode

    if isinstance(node, ScalarNode):
        if node.tag not in _SCALAR_TAGS:
            what = {"tag:yaml.org,2002:timestamp": "a date or time",
                    "tag:yaml.org,2002:binary": "binary data"}.get(node.tag, f"a {node.tag} value")
            raise _refuse(f"{what} is not accepted (quote {node.value[:40]!r} to make it a string)", node)
    elif isinstance(node, SequenceNode):
        if node.tag != _SEQ_TAG:
            raise _refuse(f"a {node.tag} list is not accepted", node)
    elif isinstance(node, MappingNode):
        if node.tag != _MAP_TAG:
            raise _refuse(f"a {node.tag} mapping is not accepted (a set or ordered map?)", node)
        _check_mapping_keys(node)


def _check_graph(root: Any) -> None:
    """Iterative post-order walk over the node graph (aliases are shared nodes): expanded
    size and depth bounded, no cycles, only plain types."""
    size: dict[int, int] = {}
    height: dict[int, int] = {}
    on_path: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            kids = _children(node)
            size[key] = 1 + sum(size[id(k)] for k in kids)
            height[key] = 1 + max((height[id(k)] for k in kids), default=0)
            if size[key] > MAX_YAML_NODES:
                raise _refuse(f"expands to more than {MAX_YAML_NODES} values (alias bomb?)", node)
            if height[key] > MAX_YAML_DEPTH:
                raise _refuse(f"nested deeper than {MAX_YAML_DEPTH} levels (aliases followed)", node)
            continue
        if key in size:
            continue
        if key in on_path:
            raise _refuse("an alias refers to a value that contains it", node)
        _check_node(node)
        on_path.add(key)
        stack.append((node, True))
        stack.extend((k, False) for k in _children(node) if id(k) not in size)


def _bounded_loader():
    """A yaml.SafeLoader subclass with the bounds above (built on first use: yaml is heavy)."""
    global _BoundedLoader
    if _BoundedLoader is not None:
        return _BoundedLoader
    import yaml

    class Loader(yaml.SafeLoader):
        """safe_load with bounded nesting, alias expansion and integers; only the plain JSON
        types (mapping with string keys, list, string, integer, float, bool, null)."""

        def __init__(self, stream):
            super().__init__(stream)
            self._depth = 0

        def compose_node(self, parent, index):
            self._depth += 1
            try:
                if self._depth > MAX_YAML_DEPTH:
                    raise _refuse(f"nested deeper than {MAX_YAML_DEPTH} levels", self.peek_event().start_mark)
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def get_single_node(self):
            node = super().get_single_node()
            if node is not None:
                _check_graph(node)
            return node

        def construct_yaml_int(self, node):
            if len(node.value) > 64:
                raise _refuse(f"integer {node.value[:20]}... has too many digits", node)
            value = super().construct_yaml_int(node)
            if abs(value) >= MAX_YAML_INT:
                raise _refuse(f"integer {node.value[:30]} is out of range (|n| < 2^63)", node)
            return value

    Loader.add_constructor(_INT_TAG, Loader.construct_yaml_int)
    _BoundedLoader = Loader
    return Loader


_BoundedLoader: Any = None


def _is_plain_int(text: str) -> bool:
    """A YAML 1.1 integer key Python's ``int(text, 0)`` reads (decimal, 0x, 0o, 0b)."""
    try:
        int(text.replace("_", ""), 0)
    except ValueError:
        return False
    return True


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML text with the bounded safe loader; any failure is a one-line ConfigError
    naming ``source`` (and the line where known)."""
    import yaml

    loader = None
    try:
        loader = _bounded_loader()(text)   # the reader checks the characters here already
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        problem = " ".join(str(problem).split())
        if len(problem) > MAX_ERROR_CHARS:
            problem = problem[:MAX_ERROR_CHARS] + "..."
        raise ConfigError(f"{source}: {where}invalid YAML: {problem}") from None
    except RecursionError:  # not reachable with the depth bound; kept as a last guard
        raise ConfigError(f"{source}: invalid YAML: nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path) -> Any:
    """Read one YAML file (bounded, safe: docs/inputs.md); any failure becomes a one-line
    :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(f"{path}: {size} bytes: larger than a configuration file can be "
                              f"({MAX_YAML_BYTES} bytes)")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    return parse_yaml(text, str(path))


def write_file_atomic(path: str | Path, data: bytes) -> None:
    """:func:`write_atomic` for a command's output: an OSError (the folder vanished, the disk
    is full, a folder of that name) becomes one InputDataError naming the file, and neither a
    temporary file nor a partial output is left."""
    from .errors import InputDataError

    try:
        write_atomic(path, data, fsync=False)
    except OSError as exc:
        raise InputDataError(f"{path}: cannot write: {exc.strerror or exc}") from None


def write_atomic(path: str | Path, data: bytes, *, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` so a reader never sees part of it: a hidden temporary file
    beside it (``.<name>.tmp``), flushed (and fsync'ed unless ``fsync=False``), then
    ``os.replace``. Every layer writes its result files through this one function."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a failed or interrupted write leaves no temporary file behind
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def plain(obj: Any, *, nonfinite: str = "string") -> Any:
    """``obj`` in the plain types YAML and JSON write: dict keys as strings, tuples and numpy
    arrays as lists, numpy scalars as Python ones. A NaN or infinite float becomes its text
    ("nan", "inf") with ``nonfinite="string"`` (YAML files people read), or None with
    ``nonfinite="null"`` (strict JSON)."""
    import math

    import numpy as np

    if nonfinite not in ("string", "null"):
        raise ValueError(f"nonfinite: expected 'string' or 'null', got {nonfinite!r}")
    if isinstance(obj, dict):
        return {str(k): plain(v, nonfinite=nonfinite) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [plain(v, nonfinite=nonfinite) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else (str(v) if nonfinite == "string" else None)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def save_yaml(data: Any, path: str | Path) -> None:
    """Write ``data`` as YAML atomically (:func:`write_atomic`)."""
    import yaml

    write_file_atomic(path, yaml.safe_dump(data, sort_keys=False).encode("utf-8"))


def load_robot(name: str | Path):
    """Read a robot YAML (docs/robot-format.md) into a validated RobotModel."""
    from armcal.calibration.robot_model import RobotModel

    path = resolve(name)
    return RobotModel.from_dict(load_yaml(path), str(path))


def save_robot(robot, path: str | Path) -> None:
    """Write a RobotModel as robot YAML, loadable by every ``--robot`` option."""
    save_yaml(robot.to_dict(), path)
