"""The lifecycle every simulated controller server shares: an asyncio loop on its own thread.

A subclass implements ``async _main()``: it binds, sets ``self._loop`` and ``self._stop``
(an ``asyncio.Event``), calls ``self._started.set()`` once listening, and returns when
``_stop`` is set. :meth:`start` waits for that (a failure to listen is a DriverError naming
what and where), :meth:`close` stops and joins; both are idempotent, and the object is a
context manager.
"""

from __future__ import annotations

import asyncio
import threading
from abc import ABC, abstractmethod
from typing import Self

from armcal.cell_config.errors import DriverError

START_TIMEOUT_S = 10.0
"""How long :meth:`ServerThread.start` waits for the loop to listen."""


class ServerThread(ABC):
    """Start, stop and error reporting of one asyncio server thread (see the module docstring)."""

    def __init__(self) -> None:
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    @abstractmethod
    async def _main(self) -> None:
        """Bind, set ``_loop`` and ``_stop``, set ``_started`` once listening, return on ``_stop``."""

    def _thread_name(self) -> str:
        return type(self).__name__

    def _where(self) -> str:
        """What could not listen, and where (for the start error)."""
        return type(self).__name__

    def start(self) -> Self:
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self._run, name=self._thread_name(), daemon=True)
        self._thread.start()
        if not self._started.wait(START_TIMEOUT_S) or self._error is not None:
            self._thread.join(2.0)
            self._thread = None
            raise DriverError(f"{self._where()}: {self._error}")
        return self

    def close(self) -> None:
        """Stop serving, close every connection and join the thread (idempotent)."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        thread.join(10.0)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported to start(); the thread must not die silently
            self._error = exc
            self._started.set()
