"""Progress lines for the routine: one per step, one per pose with count and ETA."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_s(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


class Progress:
    """Prints ``== step`` headers and ``[step] k/n ETA`` pose lines to ``stream``.

    quiet: print nothing (tests). The ETA counts only poses measured in this run (poses
    taken over from an earlier run of a resumed session cost nothing).
    """

    def __init__(self, stream: TextIO | None = None, quiet: bool = False):
        self.stream = stream or sys.stdout
        self.quiet = quiet
        self._step = ""
        self._total = 0
        self._done = 0
        self._live = 0
        self._t0 = time.monotonic()

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, file=self.stream, flush=True)

    def step(self, name: str, total: int = 0) -> None:
        self._step, self._total, self._done, self._live = name, total, 0, 0
        self._t0 = time.monotonic()
        self.say(f"== {name}" + (f" ({total} poses)" if total else ""))

    def pose(self, label: str, ok: bool, detail: str, reused: bool) -> None:
        self._done += 1
        if not reused:
            self._live += 1
        elapsed = time.monotonic() - self._t0
        left = self._total - self._done
        eta = f" ETA {_fmt_s(elapsed / self._live * left)}" if self._live and left > 0 else ""
        state = "from the earlier run" if reused else ("ok" if ok else "SKIPPED")
        self.say(f"  [{self._step}] {self._done}/{self._total}{eta}  {label}: {state} {detail}".rstrip())
