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
    candidate = Path(name).expanduser()
    if candidate.is_file():
        return candidate
    if base is not None and (base / candidate).is_file():
        return base / candidate
    if not candidate.is_absolute() and (ROOT / candidate).is_file():
        return ROOT / candidate
    raise ConfigError(f"{name}: no such file (looked as given{', in ' + str(base) if base else ''} "
                      f"and among the shipped configurations in {ROOT})")


def load_yaml(path: str | Path) -> Any:
    """Read one YAML file; any failure becomes a one-line :class:`ConfigError`."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: {where}invalid YAML: {problem}") from None


def write_atomic(path: str | Path, data: bytes, *, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` so a reader never sees part of it: a hidden temporary file
    beside it (``.<name>.tmp``), flushed (and fsync'ed unless ``fsync=False``), then
    ``os.replace``. Every layer writes its result files through this one function."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)


def save_yaml(data: Any, path: str | Path) -> None:
    """Write ``data`` as YAML atomically (:func:`write_atomic`)."""
    import yaml

    write_atomic(path, yaml.safe_dump(data, sort_keys=False).encode("utf-8"))


def load_robot(name: str | Path):
    """Read a robot YAML (docs/robot-format.md) into a validated RobotModel."""
    from armcal.calibration.robot_model import RobotModel

    path = resolve(name)
    return RobotModel.from_dict(load_yaml(path), str(path))


def save_robot(robot, path: str | Path) -> None:
    """Write a RobotModel as robot YAML, loadable by every ``--robot`` option."""
    save_yaml(robot.to_dict(), path)
