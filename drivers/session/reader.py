"""Read a recorded session directory (docs/session-format.md), tolerating a cut-off tail.

::

    s = SessionReader("sessions/demo-20260101")
    s.manifest["cell"]                 # the cell config as loaded for the run
    for e in s.events: ...             # every complete event, in order (e["seq"] = 0, 1, ...)
    img = s.image(s.frames()[0])       # (h, w) or (h, w, 3) uint8, checked against its hash

A session cut off at any point (kill -9 mid-line, mid-image) reads up to its last complete
event: a torn last line is ignored (``torn_tail`` says so). Anything else that is wrong (no
manifest, unknown format version, a bad line in the middle, a gap in the sequence numbers, a
missing or altered image) raises :class:`SessionFormatError` naming the file and the line.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from armcal.cell_config.errors import SessionFormatError

from . import format as fmt


def pixels_sha256(image: np.ndarray) -> str:
    """Hash of an image's shape, dtype and pixels (what replay compares, independent of PNG)."""
    h = hashlib.sha256()
    h.update(f"{image.dtype.str}{tuple(image.shape)}".encode())
    h.update(np.ascontiguousarray(image).tobytes())
    return h.hexdigest()


def read_manifest(path: Path) -> dict[str, Any]:
    mpath = path / fmt.MANIFEST
    if not path.is_dir():
        raise SessionFormatError(f"{path}: not a session directory")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SessionFormatError(f"{mpath}: missing (not a session, or cut off before it began)") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise SessionFormatError(f"{mpath}: unreadable: {_short(exc)}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != fmt.FORMAT_NAME:
        raise SessionFormatError(f"{mpath}: format: expected {fmt.FORMAT_NAME!r}")
    version = manifest.get("format_version")
    if isinstance(version, bool) or version not in fmt.SUPPORTED_VERSIONS:
        raise SessionFormatError(
            f"{mpath}: format_version: {_short(version)} is not supported by this armcal "
            f"(supported: {', '.join(map(str, fmt.SUPPORTED_VERSIONS))})")
    check_manifest(manifest, mpath)
    return manifest


def check_manifest(manifest: dict[str, Any], mpath: Path) -> None:
    """The manifest fields replay and resume use have the types docs/session-format.md gives."""
    def bad(field: str, expected: str) -> SessionFormatError:
        return SessionFormatError(f"{mpath}: {field}: expected {expected}")

    if not isinstance(manifest.get("cell", {}), dict):
        raise bad("cell", "a mapping (the cell configuration)")
    if not isinstance(manifest.get("cell_path"), (str, type(None))):
        raise bad("cell_path", "a string or null")
    files = manifest.get("files", {})
    if not isinstance(files, dict):
        raise bad("files", "a mapping of cell keys to embedded files")
    for key, entry in files.items():
        if not isinstance(entry, dict):
            raise bad(f"files.{_short(key)}", "a mapping with name, sha256 and text")
        for name in ("name", "sha256", "text"):
            if not isinstance(entry.get(name), str):
                raise bad(f"files.{_short(key)}.{name}", "a string")


def _short(value: Any, limit: int = 120) -> str:
    text = value if isinstance(value, str) else repr(value)
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "..."


def _check_event(event: dict[str, Any]) -> str | None:
    """What is wrong with a complete event line's structure, or None."""
    kind = event.get("kind")
    if not isinstance(kind, str):
        return "kind: missing"
    if kind == fmt.CONTROLLER:
        if not isinstance(event.get("op"), str):
            return "op: expected a string"
        for name in ("request", "reply"):
            if not isinstance(event.get(name), dict):
                return f"{name}: expected a mapping"
    elif kind == fmt.FRAME:
        image = event.get("image")
        if not isinstance(image, str) or not _inside_name(image):
            return f"image: expected a path inside the session such as images/000017.png, got {_short(image)}"
        if not isinstance(event.get("pixels_sha256"), str):
            return "pixels_sha256: expected a string"
        meta = event.get("meta")
        if not isinstance(meta, dict):
            return "meta: expected a mapping"
        if not isinstance(meta.get("step"), (str, type(None))):
            return "meta.step: expected a string or null"
        number = meta.get("frame_number", 0)
        if isinstance(number, bool) or not isinstance(number, int) or number < 0:
            return "meta.frame_number: expected an integer >= 0"
        if not isinstance(meta.get("settings", {}), dict):
            return "meta.settings: expected a mapping"
    elif kind == fmt.RUN_START:
        pass  # its fields are for people; nothing reads them back
    elif not isinstance(event.get("payload"), dict):
        return "payload: expected a mapping"
    return None


def _inside_name(name: str) -> bool:
    """A relative path with no ``..``, no backslash and no drive: it names a file inside."""
    from pathlib import PurePosixPath

    if not name or "\\" in name or "\x00" in name or ":" in name:
        return False
    p = PurePosixPath(name)
    return not p.is_absolute() and ".." not in p.parts


def scan_events(path: Path) -> tuple[list[dict[str, Any]], int, bool]:
    """Complete events of ``path/events.jsonl``, the byte length they occupy, and whether a torn
    last line followed them."""
    epath = path / fmt.EVENTS
    try:
        data = epath.read_bytes()
    except FileNotFoundError:
        return [], 0, False
    except IsADirectoryError:
        raise SessionFormatError(f"{epath}: is a folder, expected the session's event log (a file)") from None
    except OSError as exc:
        raise SessionFormatError(f"{epath}: unreadable: {exc.strerror or exc}") from None
    events: list[dict[str, Any]] = []
    good_end = 0
    pos = 0
    line_no = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        line_no += 1
        if nl < 0:  # no terminator: the write was cut off
            return events, good_end, True
        line = data[pos:nl]
        try:
            event = json.loads(line)
            if not isinstance(event, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            if data.find(b"\n", nl + 1) < 0 and not data[nl + 1:].strip():
                # the last terminated line is garbage: treat as torn as well
                return events, good_end, True
            raise SessionFormatError(f"{epath}: line {line_no}: not a JSON event ({_short(exc)})") from None
        seq = event.get("seq")
        if isinstance(seq, bool) or seq != len(events):
            raise SessionFormatError(
                f"{epath}: line {line_no}: seq: expected {len(events)}, got {_short(seq)}")
        problem = _check_event(event)
        if problem is not None:
            raise SessionFormatError(f"{epath}: line {line_no}: {problem}")
        events.append(event)
        pos = nl + 1
        good_end = pos
    return events, good_end, False


class SessionReader:
    """A recorded session, read once into memory (events) with images loaded on demand."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.manifest = read_manifest(self.path)
        self.events, self._good_bytes, self.torn_tail = scan_events(self.path)

    @property
    def format_version(self) -> int:
        return int(self.manifest["format_version"])

    @property
    def cell(self) -> dict[str, Any]:
        """The cell configuration as loaded when the session was created."""
        return self.manifest.get("cell", {})

    def materialise_cell(self, directory: str | Path) -> tuple[dict[str, Any], str]:
        """Write the recorded cell and the files it named (embedded in the manifest) into
        ``directory``; return (cell dict with paths pointing at those copies, cell path), ready
        for open_camera/open_controller/load_robot on a machine without the originals.

        Every file the cell names must be embedded, with its sha256: a cell that names a file
        the manifest does not carry (which would be read from wherever it points, outside the
        session) or an embedded text whose hash differs is a SessionFormatError.
        """
        import copy

        import yaml

        from armcal.cell_config import write_atomic

        mpath = self.path / fmt.MANIFEST
        files = self.manifest.get("files", {})
        cell = copy.deepcopy(self.cell)
        planned = []
        for i, (key, entry) in enumerate(sorted(files.items())):
            section, _, sub = key.partition(".")
            holder = cell.get(section) if sub else cell
            name = sub or section
            if not isinstance(holder, dict) or holder.get(name) != entry["name"]:
                raise SessionFormatError(f"{mpath}: files.{_short(key)}: the cell has no {_short(key)} "
                                         f"naming {_short(entry['name'])}")
            data = entry["text"].encode("utf-8")
            if hashlib.sha256(data).hexdigest() != entry["sha256"]:
                raise SessionFormatError(f"{mpath}: files.{_short(key)}: text differs from its sha256 "
                                         f"(the manifest was altered)")
            planned.append((holder, name, f"{i:02d}-{_safe_name(entry['name'])}", data))
        for key, value in _file_values(cell):
            if key not in files:
                raise SessionFormatError(f"{mpath}: cell.{_short(key)}: names {_short(value)}, a file the "
                                         f"session does not embed (replay reads nothing outside the session)")
        directory = Path(directory)
        try:
            directory.mkdir(parents=True, exist_ok=True)
            for holder, name, target_name, data in planned:
                target = directory / target_name
                write_atomic(target, data, fsync=False)
                holder[name] = str(target)
            cell_path = directory / "cell.yaml"
            write_atomic(cell_path, yaml.safe_dump(cell, sort_keys=False).encode("utf-8"), fsync=False)
        except OSError as exc:
            raise SessionFormatError(f"{directory}: cannot write the recorded cell: "
                                     f"{exc.strerror or exc}") from None
        return cell, str(cell_path)

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]

    def frames(self) -> list[dict[str, Any]]:
        return self.of_kind(fmt.FRAME)

    def controller_events(self) -> list[dict[str, Any]]:
        return self.of_kind(fmt.CONTROLLER)

    def runs(self) -> list[dict[str, Any]]:
        """The run_start events: one per `armcal run`, the first new, later ones resumed."""
        return self.of_kind(fmt.RUN_START)

    def image(self, event: dict[str, Any]) -> np.ndarray:
        """The pixels of a frame event, verified against the hash recorded with it. The image
        must be a file inside the session (no ``..``, no absolute path, no symlink out)."""
        return read_frame_image(self.path, event)


def read_frame_image(session_dir: Path, event: dict[str, Any]) -> np.ndarray:
    """The pixels of frame ``event`` of the session in ``session_dir``, (h, w) or (h, w, 3)
    uint8, checked: a file inside the session whose pixels hash to the event's
    ``pixels_sha256``; else SessionFormatError naming the file and the event's seq."""
    import cv2

    name = event.get("image")
    if not isinstance(name, str) or not _inside_name(name):
        raise SessionFormatError(f"{session_dir}: frame event seq {event.get('seq')}: image "
                                 f"{_short(name)} is not a path inside the session")
    ipath = session_dir / name
    try:
        root = session_dir.resolve()
        ipath.resolve().relative_to(root)
        is_file = ipath.is_file()
    except ValueError:
        raise SessionFormatError(f"{ipath}: resolves outside the session (frame event seq "
                                 f"{event.get('seq')})") from None
    except (OSError, RuntimeError) as exc:      # a symbolic link loop (RuntimeError in 3.11's resolve)
        raise SessionFormatError(f"{ipath}: cannot be read ({exc}) (frame event seq "
                                 f"{event.get('seq')})") from None
    image = cv2.imread(str(ipath), cv2.IMREAD_UNCHANGED) if is_file else None
    if image is None:
        raise SessionFormatError(f"{ipath}: missing or unreadable (frame event seq {event['seq']})")
    if pixels_sha256(image) != event.get("pixels_sha256"):
        raise SessionFormatError(f"{ipath}: pixels differ from what was recorded (seq {event['seq']})")
    return image


def _file_values(cell: dict[str, Any]):
    """(key, value) of every value in a cell that names a YAML file (top level and one
    section down), as ``recorder.referenced_files`` embeds them."""
    for key, value in cell.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, str) and v.lower().endswith((".yaml", ".yml")):
                    yield f"{key}.{sub}", v
        elif isinstance(value, str) and value.lower().endswith((".yaml", ".yml")):
            yield key, value


def _safe_name(name: str) -> str:
    """The last part of a recorded file name, reduced to characters safe in a file name."""
    import re

    base = re.split(r"[/\\]", name)[-1]
    base = re.sub(r"[^A-Za-z0-9._-]", "_", base).lstrip(".")
    return base[:80] or "file.yaml"
