"""Append every operation that crosses the hardware bridge to a session directory.

::

    rec = SessionRecorder.create("sessions/run1", cell=cell_dict, cell_path="cells/sim.yaml")
    rec.record_controller("move", {"joints_deg": [...], "speed_deg_s": 10.0}, {"accepted": True, "result": 0, "seq": 3})
    rec.record_frame(frame.metadata(), frame.image)      # image file first, then the event
    rec.record_event("pose_done", {"pose": 17})           # the routine's own markers
    rec.close()

    rec = SessionRecorder.resume("sessions/run1")         # `armcal run --resume`: same log

Layout and guarantees: docs/session-format.md. In short: ``manifest.json`` is written once,
atomically; ``events.jsonl`` gets one JSON line per event, each with ``seq`` = 0, 1, 2, ...,
written with one ``write`` and flushed at once, and fsync'ed after motion commands, frames and
routine markers; an image (PNG, or the JPEG bytes an MJPG camera delivered) is written to a
temporary file, fsync'ed and renamed into ``images/`` BEFORE the event that names it, so a
session killed at any instant reads back up to its last complete event.

Only the camera's and controller's public chokepoints call ``record_frame`` and
``record_controller``; everything passed must be JSON-able (joints in degrees).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import os
import platform
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from armcal.cell_config import write_atomic
from armcal.cell_config.errors import DriverError, SessionFormatError, SessionWriteError

from . import format as fmt
from .lock import SessionLock
from .reader import pixels_sha256, read_frame_image, read_manifest, scan_events
from .signals import interrupts_deferred

log = logging.getLogger(__name__)

FSYNC_POLICIES = ("always", "motion", "never")


class SessionRecorder:
    """Writer of one session directory. Use :meth:`create` or :meth:`resume`, not the constructor.

    fsync: "motion" (default) fsyncs the log after motion commands, frames and routine events;
    "always" after every event; "never" only flushes (tests, RAM disks). Images are always
    fsync'ed before their event unless the policy is "never".
    """

    def __init__(self, path: Path, manifest: dict[str, Any], *, next_seq: int, next_frame_number: int,
                 run: int, fsync: str = "motion", lock: SessionLock | None = None):
        if fsync not in FSYNC_POLICIES:
            raise ValueError(f"fsync: expected one of {', '.join(FSYNC_POLICIES)}, got {fsync!r}")
        self.path = path
        self.manifest = manifest
        self.fsync = fsync
        self.next_seq = next_seq
        self.next_frame_number = next_frame_number
        self.run = run
        self.session_lock = lock
        self._lock = threading.Lock()
        self._jpeg_checked = False      # the camera's JPEG bytes decoded to its image once
        self._broken: str | None = None  # why appending is refused (a failed append left bytes behind)
        _check_layout(path)
        try:
            (path / fmt.IMAGES).mkdir(exist_ok=True)
            self._log = open(path / fmt.EVENTS, "ab", buffering=0)
        except OSError as exc:
            raise SessionWriteError(f"{path}: cannot open the session for writing: "
                                    f"{exc.strerror or exc}") from None

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path: str | Path, cell: dict[str, Any], *, cell_path: str | None = None,
               extra: dict[str, Any] | None = None, fsync: str = "motion",
               lock: SessionLock | None = None) -> SessionRecorder:
        """Start a new session in ``path`` (created; must not already hold a session).

        cell: the full cell configuration as loaded (JSON-able). extra: more manifest fields
        (e.g. the command line). lock: the session's lock if the caller took it already
        (else it is taken here); the recorder holds it until :meth:`close`.
        """
        path = Path(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SessionFormatError(f"{path}: cannot create the session folder: {exc.strerror or exc}") from None
        # Checked and written under the session's lock: a concurrent create (or a resume) of
        # the same folder is refused by the lock, never interleaved with this one.
        lock = lock if lock is not None else SessionLock.acquire(path)
        try:
            if (path / fmt.MANIFEST).exists() or (path / fmt.EVENTS).exists():
                raise SessionFormatError(f"{path}: already holds a session (use --resume to continue it)")
            manifest = {
                "format": fmt.FORMAT_NAME,
                "format_version": fmt.FORMAT_VERSION,
                "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "armcal_version": fmt.library_versions().get("armcal", "unknown"),
                "libraries": fmt.library_versions(),
                "platform": platform.platform(),
                "cell_path": None if cell_path is None else str(cell_path),
                "cell": fmt.jsonable(cell),
                "files": {} if cell_path is None else referenced_files(cell, str(cell_path)),
            }
            if extra:
                manifest.update(fmt.jsonable(extra))
            try:
                write_atomic(path / fmt.MANIFEST, (fmt.dumps(manifest) + "\n").encode(), fsync=fsync != "never")
            except OSError as exc:
                raise SessionWriteError(f"{path / fmt.MANIFEST}: cannot write: {exc.strerror or exc}") from None
            rec = cls(path, manifest, next_seq=0, next_frame_number=0, run=0, fsync=fsync, lock=lock)
        except BaseException:
            lock.release()
            raise
        if fsync != "never":
            fmt.fsync_dir(path)
        with _closed_on_error(rec):
            rec._run_start(resumed=False, cell=None)
        return rec

    @classmethod
    def resume(cls, path: str | Path, *, cell: dict[str, Any] | None = None,
               fsync: str = "motion", lock: SessionLock | None = None) -> SessionRecorder:
        """Continue the session in ``path``: a torn last line is cut off, numbering continues.

        cell: the cell config of this run, stored in its run_start event (None: unchanged).
        lock: as for :meth:`create`. Every recorded image must be there with the pixels its
        frame event hashed (SessionFormatError naming the file): a run resumed without one
        would write results that no replay can reproduce.
        """
        path = Path(path)
        read_manifest(path)  # a session at all, before a lock file is created in it
        lock = lock if lock is not None else SessionLock.acquire(path)
        try:
            manifest = read_manifest(path)
            _check_layout(path)
            events, good_bytes, torn = scan_events(path)
            for event in events:
                if event["kind"] == fmt.FRAME:
                    read_frame_image(path, event)
            if torn:
                log.warning("%s: cutting off a torn last event line before resuming", path)
                os.truncate(path / fmt.EVENTS, good_bytes)
            for stale in (path / fmt.IMAGES).glob(".*.tmp"):
                stale.unlink()  # an image whose event never got written
            frames = [e for e in events if e["kind"] == fmt.FRAME]
            runs = [e for e in events if e["kind"] == fmt.RUN_START]
            rec = cls(path, manifest, next_seq=len(events),
                      next_frame_number=(frames[-1]["meta"]["frame_number"] + 1) if frames else 0,
                      run=len(runs), fsync=fsync, lock=lock)
        except OSError as exc:
            lock.release()
            raise SessionWriteError(f"{path}: cannot prepare the session for resuming: "
                                    f"{exc.strerror or exc}") from None
        except BaseException:
            lock.release()
            raise
        with _closed_on_error(rec):
            rec._run_start(resumed=True, cell=cell)
        return rec

    def _run_start(self, *, resumed: bool, cell: dict[str, Any] | None) -> None:
        payload: dict[str, Any] = {"run": self.run, "resumed": resumed,
                                   "armcal_version": self.manifest.get("armcal_version"),
                                   "pid": os.getpid()}
        if cell is not None:
            payload["cell"] = fmt.jsonable(cell)
        self._append(fmt.RUN_START, payload, durable=True)

    # ------------------------------------------------------------------ recording
    def record_controller(self, op: str, request: dict[str, Any], reply: dict[str, Any] | None = None,
                          *, error: BaseException | None = None) -> int:
        """One controller operation (the RobotController chokepoint): request and reply dicts.

        A failed op has a reply ``{"error": {"type", "message", "code"}}``; passing ``error``
        (the exception) builds that reply. Returns the event's seq. Motion ops (move, stop)
        are fsync'ed.
        """
        if error is not None:
            reply = {"error": error_to_dict(error)}
        # written by fmt.dumps as jsonable() would turn them (numpy values included), in one pass
        body: dict[str, Any] = {"op": op, "request": request, "reply": reply if reply is not None else {}}
        return self._append(fmt.CONTROLLER, body, durable=op in fmt.MOTION_OPS)

    def record_frame(self, meta: dict[str, Any], image: np.ndarray, *, jpeg: bytes | None = None) -> int:
        """One camera frame: the image file is written (atomically) before the event that names it.

        The image is stored as a PNG, or, when ``jpeg`` holds the JPEG bytes the camera
        delivered (an MJPG camera: the simulated one, or a real one), as those bytes
        (``images/<seq>.jpg``), without re-encoding. The camera promises that ``image`` is
        exactly their decoding through OpenCV (RawFrame.jpeg), which is what the replay reads
        back (``pixels_sha256``); the recorder checks that promise on the first JPEG frame
        (a decoder that differs would differ on every frame) and stores PNGs if it fails.
        """
        import cv2

        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise DriverError(f"record_frame: expected a (h, w) or (h, w, 3) uint8 image, "
                              f"got {image.dtype} {image.shape}")
        data, suffix = None, "jpg"
        if jpeg is not None:
            data = bytes(jpeg) if self._jpeg_checked else _jpeg_of(image, jpeg)
            self._jpeg_checked = data is not None
        if data is None:
            ok, png = cv2.imencode(".png", image)
            if not ok:
                raise DriverError("record_frame: PNG encoding failed")
            data, suffix = png.tobytes(), "png"
        with self._lock:
            seq = self.next_seq
            rel = f"{fmt.IMAGES}/{seq:06d}.{suffix}"
            try:
                write_atomic(self.path / rel, data, fsync=self.fsync != "never")
            except OSError as exc:  # write_atomic left no temporary file
                raise SessionWriteError(f"{self.path / rel}: cannot write the frame's image: "
                                        f"{exc.strerror or exc}") from None
            body = {"image": rel, "pixels_sha256": pixels_sha256(image), "meta": meta}
            try:
                self._append_locked(fmt.FRAME, body, durable=True)
            except SessionWriteError:
                _remove_quietly(self.path / rel)  # an image no event names; the next event reuses its seq
                raise
            if isinstance(meta.get("frame_number"), int):
                self.next_frame_number = max(self.next_frame_number, meta["frame_number"] + 1)
            return seq

    def record_event(self, kind: str, payload: dict[str, Any]) -> int:
        """A marker or result of the routine itself (step started, pose done, why a pose was
        skipped...). ``kind`` must not be one of the bridge's own kinds."""
        if kind in fmt.RESERVED_KINDS:
            raise ValueError(f"record_event: kind {kind!r} is reserved for the bridge")
        # one JSON pass (fmt.dumps): an observation's corners make this line ~70 kB, and the
        # encoder holds the interpreter lock throughout, stalling the render and link threads
        return self._append(kind, {"payload": payload}, durable=True)

    # ------------------------------------------------------------------ plumbing
    def _append(self, kind: str, body: dict[str, Any], *, durable: bool) -> int:
        with self._lock:
            return self._append_locked(kind, body, durable=durable)

    def _append_locked(self, kind: str, body: dict[str, Any], *, durable: bool) -> int:
        if self._log.closed:
            raise DriverError(f"{self.path}: session recorder is closed")
        if self._broken is not None:
            raise SessionWriteError(self._broken)
        seq = self.next_seq
        event = {"seq": seq, "kind": kind, "time_s": time.time(), **body}
        line = (fmt.dumps(event) + "\n").encode()
        epath = self.path / fmt.EVENTS
        # The line and the seq advance are one step as far as Ctrl-C, SIGTERM and SIGHUP are
        # concerned: a signal arriving in between (or during the fsync) takes effect after both.
        with interrupts_deferred():
            start = self._log.tell()
            try:
                written = self._log.write(line)  # unbuffered: one write per line
                if written != len(line):  # disk full: never leave half a line before the next one
                    raise OSError(f"short write ({written} of {len(line)} bytes)")
                if self.fsync == "always" or (durable and self.fsync == "motion"):
                    os.fsync(self._log.fileno())  # ENOSPC and EIO may surface only here
            except OSError as exc:
                # Not recorded means not happened, for resume and replay: the line is cut back
                # whole, and seq stays, so the log ends at the last complete event.
                self._cut_back(start)
                raise SessionWriteError(f"{epath}: cannot append event seq {seq} ({kind}): "
                                        f"{exc.strerror or exc}") from None
            self.next_seq = seq + 1
        return seq

    def _cut_back(self, size: int) -> None:
        try:
            os.ftruncate(self._log.fileno(), size)
        except OSError as exc:
            # What is left after `size` may be a whole line of the seq the next append would
            # reuse: refuse every further append, so the log ends where it now ends.
            self._broken = (f"{self.path / fmt.EVENTS}: a failed append could not be cut back "
                            f"({exc.strerror or exc}); nothing more is recorded in this run")
            log.error("%s", self._broken)

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        with self._lock:
            if not self._log.closed:
                try:
                    if self.fsync != "never":
                        os.fsync(self._log.fileno())
                except OSError as exc:  # every event was written (and the durable ones fsync'ed) already
                    log.error("%s: final fsync failed: %s", self.path / fmt.EVENTS, exc.strerror or exc)
                finally:
                    self._log.close()
            if self.session_lock is not None:
                self.session_lock.release()

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:  # an orphan image is harmless: no event names it
        log.warning("%s: could not remove the image of a frame that was not recorded: %s", path, exc)


def _check_layout(path: Path) -> None:
    """The session's log and image folder, where present, are a file and a folder."""
    events, images = path / fmt.EVENTS, path / fmt.IMAGES
    if events.exists() and not events.is_file():
        raise SessionFormatError(f"{events}: is not a file (the session's event log is damaged)")
    if images.exists() and not images.is_dir():
        raise SessionFormatError(f"{images}: is not a folder (the session's images are damaged)")


@contextlib.contextmanager
def _closed_on_error(rec: SessionRecorder):
    """Close ``rec`` (releasing its lock) when the block raises."""
    try:
        yield
    except BaseException:
        rec.close()
        raise


def _jpeg_of(image: np.ndarray, jpeg: bytes) -> bytes | None:
    """``jpeg`` as bytes if it decodes (as the reader will: cv2.imread, unchanged) to exactly
    ``image``, else None (the frame is then stored as a PNG)."""
    import cv2

    data = bytes(jpeg)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None or decoded.shape != image.shape or not np.array_equal(decoded, image):
        log.warning("record_frame: the camera's JPEG bytes do not decode to its image; storing a PNG")
        return None
    return data


def referenced_files(cell: dict[str, Any], cell_path: str) -> dict[str, Any]:
    """The YAML files a cell names (robot, board, camera model, register map, ...), embedded so
    a session replays on a machine that has none of them.

    Returns {"camera.model": {"name": as written in the cell, "path": resolved path,
    "sha256": ..., "text": file content}, ...} for every string value (top level and one
    section down) ending in .yaml/.yml that resolves to a file.
    """
    import hashlib

    from armcal.cell_config import resolve
    from armcal.cell_config.errors import ConfigError

    base = Path(cell_path).resolve().parent
    out: dict[str, Any] = {}

    def visit(key: str, value: Any) -> None:
        if not (isinstance(value, str) and value.lower().endswith((".yaml", ".yml"))):
            return
        try:
            path = resolve(value, base)
            data = path.read_bytes()
        except (ConfigError, OSError):
            return
        out[key] = {"name": value, "path": str(path), "sha256": hashlib.sha256(data).hexdigest(),
                    "text": data.decode("utf-8", errors="replace")}

    for key, value in cell.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                visit(f"{key}.{sub}", v)
        else:
            visit(key, value)
    return out


def error_to_dict(error: BaseException) -> dict[str, Any]:
    """How an exception is stored in a controller event, so replay can raise the same one."""
    return {"type": type(error).__name__, "message": str(error), "code": getattr(error, "code", None)}
