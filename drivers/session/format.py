"""Constants and small helpers of the session directory format (docs/session-format.md)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

FORMAT_NAME = "armcal-session"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = (1,)

MANIFEST = "manifest.json"
EVENTS = "events.jsonl"
IMAGES = "images"
LOCK = "session.lock"

# Event kinds written by the bridge itself; the routine's own kinds must differ.
CONTROLLER = "controller"
FRAME = "frame"
RUN_START = "run_start"
RESERVED_KINDS = frozenset({CONTROLLER, FRAME, RUN_START})
BRIDGE_KINDS = frozenset({CONTROLLER, FRAME})

# Controller ops (RobotController RAW_OPS) after which the log is fsync'ed under the "motion" policy.
MOTION_OPS = frozenset({"move", "stop"})


def dumps(obj: Any) -> str:
    """One compact JSON line. Floats keep their exact value (Python writes the shortest repr that
    reads back bit-identical), so replies replay bit for bit. numpy arrays and scalars are
    written as the lists and numbers :func:`jsonable` turns them into (the same text as
    ``dumps(jsonable(obj))``, in one pass)."""
    return json.dumps(obj, separators=(",", ":"), sort_keys=False, allow_nan=False, default=_default)


def jsonable(obj: Any) -> Any:
    """``obj`` as it will read back from the log (tuples become lists, numpy scalars floats)."""
    return json.loads(json.dumps(obj, default=_default, allow_nan=False))


def _default(obj: Any):
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable in a session event")


def library_versions() -> dict[str, str]:
    """Versions of the libraries whose behaviour a session depends on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for dist in ("armcal", "numpy", "scipy", "opencv-python-headless", "pymodbus", "pyserial", "PyYAML"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "absent"
    return out


def fsync_dir(path: Path) -> None:
    """Make a rename or a new file in ``path`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:      # a folder fsync some file systems refuse (EINVAL): the data is still written
        pass
    finally:
        os.close(fd)
