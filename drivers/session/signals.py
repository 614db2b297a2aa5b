"""The signals that interrupt a recorded run: SIGINT (Ctrl-C), SIGTERM (``kill``, a service
manager's stop) and SIGHUP (the terminal or SSH session gone), all three handled as Ctrl-C.

::

    with interrupt_on_signals():          # `armcal run`: SIGTERM/SIGHUP raise SignalInterrupt too
        ...                               # except KeyboardInterrupt: stop the arm, mark the session
    with interrupts_deferred():           # one session append: a signal takes effect after it
        ...

:class:`SignalInterrupt` is a KeyboardInterrupt, so every ``except KeyboardInterrupt`` of the
routine (its clean-ups, the run's stop and ``interrupted`` marker) treats the three alike.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class SignalInterrupt(KeyboardInterrupt):
    """The run was interrupted by signal ``signum`` (its name is the message)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def interrupt_name(exc: BaseException) -> str:
    """'SIGTERM' or 'SIGHUP', or 'KeyboardInterrupt' for Ctrl-C (Python's own SIGINT handler)."""
    return str(exc) if isinstance(exc, SignalInterrupt) else "KeyboardInterrupt"


def interrupt_exit_code(exc: BaseException) -> int:
    """128 + the signal's number, as a shell reports a process a signal ended (130 for Ctrl-C)."""
    return 128 + (exc.signum if isinstance(exc, SignalInterrupt) else int(signal.SIGINT))


def _raise_interrupt(signum: int, frame) -> None:
    raise SignalInterrupt(signum)


@contextlib.contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`SignalInterrupt` in the main thread,
    as SIGINT raises KeyboardInterrupt (Python's own handler, left as it is). A signal the
    process was started with ignored stays ignored (``nohup`` keeps SIGHUP away, as a
    background job's SIGINT stays off). Outside the main thread: no change."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for signum in (signal.SIGTERM, signal.SIGHUP):
        current = signal.getsignal(signum)
        if current == signal.SIG_IGN or current is None:
            continue
        previous[signum] = signal.signal(signum, _raise_interrupt)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Run the block with the interrupt signals' handlers deferred until the block ends.

    ``signal.pthread_sigmask`` would not do: it masks one thread, and the kernel then hands
    the signal to another (the simulator's server thread), whose C handler still makes the
    main thread raise KeyboardInterrupt at its next bytecode. Swapping the Python-level
    handlers works for every thread because Python runs signal handlers in the main thread
    only. Outside the main thread (where handlers cannot be set) the block runs as is; it can
    then not be interrupted by a signal anyway.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    pending: list[tuple[int, FrameType | None]] = []
    for signum in INTERRUPT_SIGNALS:
        current = signal.getsignal(signum)
        if current is None or current == signal.SIG_IGN:  # not set from Python, or ignored
            continue
        previous[signum] = signal.signal(signum, lambda s, frame: pending.append((s, frame)))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if pending:
            first, frame = pending[0]
            handler = previous[signal.Signals(first)]
            if callable(handler):
                handler(first, frame)
            else:  # SIG_DFL: let the default action happen now
                signal.raise_signal(first)
