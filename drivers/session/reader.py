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
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SessionFormatError(f"{mpath}: unreadable: {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != fmt.FORMAT_NAME:
        raise SessionFormatError(f"{mpath}: format: expected {fmt.FORMAT_NAME!r}")
    version = manifest.get("format_version")
    if version not in fmt.SUPPORTED_VERSIONS:
        raise SessionFormatError(
            f"{mpath}: format_version: {version!r} is not supported by this armcal "
            f"(supported: {', '.join(map(str, fmt.SUPPORTED_VERSIONS))})")
    return manifest


def scan_events(path: Path) -> tuple[list[dict[str, Any]], int, bool]:
    """Complete events of ``path/events.jsonl``, the byte length they occupy, and whether a torn
    last line followed them."""
    epath = path / fmt.EVENTS
    try:
        data = epath.read_bytes()
    except FileNotFoundError:
        return [], 0, False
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
        except (ValueError, UnicodeDecodeError) as exc:
            if data.find(b"\n", nl + 1) < 0 and not data[nl + 1:].strip():
                # the last terminated line is garbage: treat as torn as well
                return events, good_end, True
            raise SessionFormatError(f"{epath}: line {line_no}: not a JSON event ({exc})") from None
        if event.get("seq") != len(events):
            raise SessionFormatError(
                f"{epath}: line {line_no}: seq: expected {len(events)}, got {event.get('seq')!r}")
        if not isinstance(event.get("kind"), str):
            raise SessionFormatError(f"{epath}: line {line_no}: kind: missing")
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
        for open_camera/open_controller/load_robot on a machine without the originals."""
        import copy

        import yaml

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        cell = copy.deepcopy(self.cell)
        for i, (key, entry) in enumerate(sorted(self.manifest.get("files", {}).items())):
            target = directory / f"{i:02d}-{Path(entry['name']).name}"
            target.write_text(entry["text"], encoding="utf-8")
            section, _, sub = key.partition(".")
            if sub:
                cell[section][sub] = str(target)
            else:
                cell[section] = str(target)
        cell_path = directory / "cell.yaml"
        cell_path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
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
        """The pixels of a frame event, verified against the hash recorded with it."""
        import cv2

        ipath = self.path / event["image"]
        image = cv2.imread(str(ipath), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise SessionFormatError(f"{ipath}: missing or unreadable (frame event seq {event['seq']})")
        if pixels_sha256(image) != event.get("pixels_sha256"):
            raise SessionFormatError(f"{ipath}: pixels differ from what was recorded (seq {event['seq']})")
        return image
