"""Session recording and replay: every operation across the hardware bridge, on disk.

- :class:`SessionRecorder` (``recorder``): appends controller ops, camera frames and the
  routine's own markers to a session directory; ``SessionRecorder.resume`` continues one.
- :class:`SessionReader` (``reader``): reads it back, tolerating a cut-off tail.
- ``replay``: ReplayCamera and ReplayController answer from a recording, in order, and raise
  ReplayDivergence when the live code asks for something else.

Format: docs/session-format.md.
"""

from .reader import SessionReader
from .recorder import SessionRecorder

__all__ = ["SessionReader", "SessionRecorder"]
