"""Element-wise work on a few threads: numpy and OpenCV release the interpreter lock in their
passes, so independent slices of one computation run side by side on a multi-core machine."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any


def cores() -> int:
    """The machine's cores (1 when unknown)."""
    return os.cpu_count() or 1


def thread_map(fn: Callable[[Any], Any], items: Sequence[Any], *, workers: int | None = None,
               name: str = "armcal-work") -> list[Any]:
    """``[fn(item) for item in items]``, in order, on up to ``workers`` threads (default: the
    machine's cores). One item or one worker runs in the calling thread. A pool per call
    (its threads cost well under a millisecond) leaves no thread behind; the first error
    raised by ``fn`` is raised here."""
    workers = min(len(items), cores() if workers is None else int(workers))
    if workers <= 1:
        return [fn(item) for item in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name) as pool:
        return list(pool.map(fn, items))
