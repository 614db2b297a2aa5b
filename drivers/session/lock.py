"""One writer per session: an exclusive ``fcntl.flock`` on ``SESSION/session.lock``.

::

    lock = SessionLock.acquire(Path("sessions/run1"))   # SessionLockedError naming the holder's pid
    ...                                                 # record; the lock is held throughout
    lock.release()                                      # or let the process end: the OS drops it

The lock is the kernel's, not the file's existence: it is released when its holder closes the
file or ends in any way (exit, kill -9, a crash), so a stale ``session.lock`` never blocks a
resume. The file holds the pid of the run that last held it, for the refusal message only.
It is never removed (unlinking a lock file races with a process that has just opened it).
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from armcal.cell_config.errors import SessionError, SessionLockedError

from . import format as fmt


class SessionLock:
    """An exclusive lock on one session folder, held by this process until :meth:`release`."""

    def __init__(self, path: Path, fd: int):
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, session_dir: Path) -> SessionLock:
        """Take the lock of ``session_dir`` (which must exist) at once, never waiting.

        SessionLockedError when another process holds it; SessionError when the lock file
        cannot be opened or the file system cannot lock (the session is then not recorded:
        two unlocked writers would interleave their events).
        """
        path = session_dir / fmt.LOCK
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise SessionError(f"{path}: cannot open the session's lock file: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise SessionLockedError(
                f"{session_dir}: another armcal run ({holder}) is recording this session; "
                f"wait for it to end, or stop it, before resuming") from None
        except OSError as exc:
            os.close(fd)
            raise SessionError(f"{path}: cannot lock the session ({exc.strerror or exc}); "
                               f"record on a file system that supports flock") from None
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as exc:  # disk full: the lock holds all the same, only the pid is not shown
            os.close(fd)
            raise SessionError(f"{path}: cannot write the lock file: {exc.strerror or exc}") from None
        return cls(path, fd)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Drop the lock (idempotent)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the only descriptor releases the flock


def _holder(fd: int) -> str:
    """'pid N' as the holder wrote it, or what is known when it has not written it yet."""
    try:
        text = os.pread(fd, 64, 0).decode("ascii", errors="replace").strip()
    except OSError:
        text = ""
    return f"pid {text}" if text.isdigit() else "pid not yet written"
