"""Replay backends: a recorded session answers for the camera and the controller, in order.

::

    replayer = SessionReplayer(SessionReader("sessions/demo"))        # one cursor for both
    ctrl = ReplayController.from_cell(cell, robot=robot, replayer=replayer)
    cam = ReplayCamera(replayer)
    ... run the same routine code as live ...
    replayer.remaining_bridge_events()     # 0 when the replay consumed the whole recording

The camera and the controller share ONE cursor over the event log, so the replayed code must
not only ask the same questions as the live run but ask them in the same order: the next
controller op (op name and request dict, compared exactly after a JSON round trip) or the
next capture (its ``step`` label) must be what the recording holds next, else
:class:`ReplayDivergence` names the event seq, what the recording expected and what was
asked. The routine's own markers (``record_event``) are skipped by the cursor; read them with
:class:`SessionReader`.

Where replay differs from the live devices:

- nothing is timed: ReplayController sleeps not at all between status polls, and its clock
  reports "deadline not reached" while the recording holds another status poll next and
  "deadline passed" otherwise, so ``wait_in_position`` polls, succeeds or times out exactly as
  it did live; ReplayCamera returns at once.
- replies, errors (re-raised with the recorded type, message and fault code), images (bit for
  bit, hash-checked), timestamps, frame numbers and discarded-frame counts are the recorded
  ones; the capture's ``after_s`` is not compared (it is a wall-clock instant).
- a run cut off (kill -9, Ctrl-C) replays up to its cut; asking for more raises
  ReplayDivergence with ``at_end = True``. ``run=k`` limits the cursor to the k-th
  ``armcal run`` (0: the first, 1: the first --resume, ...) of a resumed session.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from armcal.cell_config.cell import Cell
from armcal.cell_config.errors import ConfigError, DriverError, ReplayDivergence
from armcal.cell_config.fields import Fields
from armcal.drivers.camera.base import Camera, CameraSettings, RawFrame
from armcal.drivers.controller.base import RobotController, SafetyLimits

from . import format as fmt
from .reader import SessionReader


def _divergence(message: str, *, seq: int | None, expected: Any, got: Any, at_end: bool = False) -> ReplayDivergence:
    return ReplayDivergence(message, seq=seq, expected=expected, got=got, at_end=at_end)


class SessionReplayer:
    """A cursor over the bridge events (controller ops and frames) of a recorded session.

    reader: the SessionReader. run: replay only the k-th run (None: all events in order).
    atol: numbers in requests may differ from the recorded ones by this much (absolute, in
        the request's units, degrees for joints). 0 (default): bit-identical, as a replay on
        the recording machine is; a small value lets a session replay where another BLAS or
        CPU rounds the routine's arithmetic differently in the last bits.
    """

    def __init__(self, reader: SessionReader | str, *, run: int | None = None, atol: float = 0.0):
        self.atol = float(atol)
        self.reader = reader if isinstance(reader, SessionReader) else SessionReader(reader)
        events = self.reader.events
        if run is not None:
            starts = [i for i, e in enumerate(events) if e["kind"] == fmt.RUN_START]
            if not 0 <= run < len(starts):
                raise DriverError(f"{self.reader.path}: no run {run} (the session has {len(starts)})")
            end = starts[run + 1] if run + 1 < len(starts) else len(events)
            events = events[starts[run]:end]
        self.bridge = [e for e in events if e["kind"] in fmt.BRIDGE_KINDS]
        self.position = 0

    @property
    def at_end(self) -> bool:
        return self.position >= len(self.bridge)

    def remaining_bridge_events(self) -> int:
        return len(self.bridge) - self.position

    def peek(self) -> dict[str, Any] | None:
        return None if self.at_end else self.bridge[self.position]

    def _take(self, what: str, describe: Any) -> dict[str, Any]:
        event = self.peek()
        if event is None:
            last = self.bridge[-1]["seq"] if self.bridge else None
            raise _divergence(
                f"replay of {self.reader.path}: the recording ends (after seq {last}) but the run asks for "
                f"{what} {describe}", seq=None, expected=None, got=describe, at_end=True)
        return event

    def controller(self, op: str, request: dict[str, Any]) -> dict[str, Any]:
        """The recorded reply to ``op``/``request``, which must be the next bridge event."""
        asked = {"op": op, "request": fmt.jsonable(request)}
        event = self._take("controller op", asked)
        recorded = {"op": event.get("op"), "request": event.get("request")} if event["kind"] == fmt.CONTROLLER \
            else {"frame": event["meta"].get("step")}
        if not _matches(recorded, asked, self.atol):
            raise _divergence(
                f"replay of {self.reader.path}: step seq {event['seq']}: the recording has {_show(event)}, "
                f"the run asks for controller {op} {asked['request']}", seq=event["seq"], expected=recorded, got=asked)
        self.position += 1
        return event["reply"]

    def frame(self, step: str | None) -> dict[str, Any]:
        """The next recorded frame event, which must be the next bridge event, with ``step``."""
        event = self._take("a camera frame", {"step": step})
        if event["kind"] != fmt.FRAME or event["meta"].get("step") != step:
            raise _divergence(
                f"replay of {self.reader.path}: step seq {event['seq']}: the recording has {_show(event)}, "
                f"the run asks for a camera frame (step {step!r})", seq=event["seq"],
                expected=_show(event), got={"frame": step})
        self.position += 1
        return event

    def next_is_interrupt_stop(self) -> bool:
        """The next event is the stop sent because the user interrupted the run."""
        e = self.peek()
        return (e is not None and e["kind"] == fmt.CONTROLLER and e.get("op") == "stop"
                and (e.get("request") or {}).get("reason") == "interrupt")

    def next_is_status_poll(self) -> bool:
        e = self.peek()
        return e is not None and e["kind"] == fmt.CONTROLLER and e.get("op") == "status"


def _matches(recorded: Any, asked: Any, atol: float) -> bool:
    """Equal, numbers within ``atol`` (bools and ints-vs-floats compared as JSON has them)."""
    if atol == 0.0:
        return recorded == asked
    if isinstance(recorded, dict) and isinstance(asked, dict):
        return recorded.keys() == asked.keys() and all(_matches(recorded[k], asked[k], atol) for k in recorded)
    if isinstance(recorded, list) and isinstance(asked, list):
        return len(recorded) == len(asked) and all(_matches(a, b, atol) for a, b in zip(recorded, asked, strict=True))
    numbers = (int, float)
    if (isinstance(recorded, numbers) and isinstance(asked, numbers)
            and not isinstance(recorded, bool) and not isinstance(asked, bool)):
        return abs(recorded - asked) <= atol
    return recorded == asked


def _show(event: dict[str, Any]) -> str:
    if event["kind"] == fmt.CONTROLLER:
        return f"controller {event.get('op')} {event.get('request')}"
    return f"a camera frame (step {event['meta'].get('step')!r})"


class ReplayCamera(Camera):
    """Serves the recorded frames in order; a capture whose ``step`` differs is refused.

    The settings in force are the recorded ones. The raw grab returns the recorded frame with
    all of its metadata (image, timestamp, number, settings, discarded count), marked fresh:
    there is nothing to wait for, drop or reconnect. The base class's ``capture`` delivers it
    and hands it to ``recorder`` if one is given (so a replay can itself be recorded).
    """

    backend: ClassVar[str] = "replay"

    @classmethod
    def from_cell(cls, cell: Cell, *, world: Any = None, replayer: Any = None,
                  **kwargs: Any) -> ReplayCamera:
        """The recording's frames; the section's common keys are taken, its own keys are the
        live backend's and are not."""
        if replayer is None:
            raise ConfigError(f"{cell.source}: camera.backend: replay needs a recorded session "
                              f"(armcal replay SESSION)")
        options = cls.section_options(cell)
        options.update(kwargs)
        return cls(replayer, **options)

    @classmethod
    def options_from_section(cls, f: Fields) -> dict[str, Any]:
        """A cell that names ``replay`` itself: its common keys, any others ignored."""
        return cls.common_options(f, strict=False)

    def __init__(self, replayer: SessionReplayer, settings: CameraSettings | None = None, **kw: Any):
        super().__init__(settings, name=kw.pop("name", "replay camera"), **kw)
        self.replayer = replayer

    def _open(self) -> CameraSettings:
        first = next((e for e in self.replayer.bridge[self.replayer.position:] if e["kind"] == fmt.FRAME), None)
        if first is None:
            return self.settings
        return CameraSettings.from_dict(first["meta"]["settings"])

    def _close(self) -> None:
        pass

    def _grab(self, timeout_s: float, step: str | None) -> RawFrame:
        event = self.replayer.frame(step)
        meta = event["meta"]
        return RawFrame(image=self.replayer.reader.image(event), timestamp_s=meta["timestamp_s"],
                        timestamp_source=meta.get("timestamp_source", "host"),
                        frame_number=meta["frame_number"], settings=CameraSettings.from_dict(meta["settings"]),
                        discarded=meta.get("discarded", 0), fresh=True)


class ReplayController(RobotController):
    """Answers every raw op from the recording, in order; see the module docstring.

    The base class's checks (limits, step size, speed cap, e-stop/fault refusal) run exactly
    as live, on the recorded replies. Construct with ``from_cell(cell, robot=...,
    replayer=...)`` so the safety limits are the cell's, as they were live.
    """

    backend: ClassVar[str] = "replay"

    @classmethod
    def from_cell(cls, cell: Cell, *, robot: Any, recorder: Any = None,
                  replayer: Any = None, **kwargs: Any) -> ReplayController:
        """The cell's safety limits, the recording's answers (the section's own keys are the
        live backend's and are not taken)."""
        if replayer is None:
            raise ConfigError(f"{cell.source}: controller.backend: replay needs a recorded session "
                              f"(armcal replay SESSION)")
        limits = SafetyLimits.from_section(cell.require_safety(), robot)
        return cls(limits=limits, robot_max_speed_rad_s=robot.max_speed, recorder=recorder,
                   replayer=replayer, **kwargs)

    def __init__(self, *, replayer: SessionReplayer, **kw: Any):
        kw.setdefault("sleep", lambda seconds: None)
        kw.setdefault("clock", self._replay_clock)
        super().__init__(**kw)
        self.replayer = replayer

    def _replay_clock(self) -> float:
        # wait_in_position's deadline: not reached while the live run polled again, passed when
        # it gave up (the recording then holds a stop, not another status poll). Where the live
        # run was cut off instead (killed: the recording ends; Ctrl-C: it holds the interrupt's
        # stop), waiting is where the replay of this run ends too.
        if self.replayer.next_is_status_poll():
            return 0.0
        if self.replayer.at_end or self.replayer.next_is_interrupt_stop():
            raise _divergence(f"replay of {self.replayer.reader.path}: the live run was cut off "
                              f"while waiting in position", seq=None, expected=None,
                              got={"op": "status"}, at_end=self.replayer.at_end)
        return math.inf

    def _raw_op(self, op: str, request: dict[str, Any]) -> dict[str, Any]:
        """Every op, connect included, is answered by the recording (there is no link)."""
        return self.replayer.controller(op, request)
