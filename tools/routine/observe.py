"""One measurement pose: move, wait in position, settle, capture, measure, record.

Every completed pose becomes an :class:`Observation`, recorded as a routine event in the
session (``kind: observation``). A resumed run finds the observations already made and does
not move there again; replay re-measures them from the recorded frames.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from armcal.cell_config.errors import RoutineError

log = logging.getLogger(__name__)

OBSERVATION = "observation"


@dataclass
class Observation:
    """What was measured at one pose.

    Attributes:
        step, label: the routine step ("hand_eye_joint6", "sphere", ...) and the pose's label.
        q_commanded_deg, q_read_deg: (6,) commanded and read-back joints, degrees.
        ok: the board was decoded and the pose measured.
        T_board_cam: (4, 4) measured camera pose in the board frame (mm), None if not ok.
        rms_px, n_corners: reprojection RMS and corners used.
        reason: why not ok ("" when ok).
        frame_numbers: the frames captured for it (retries included).
        ids, pixels: (K, 2) every decoded corner (inner-corner ids i, j) and its pixel, the
            joint estimate's data; empty when not ok (and in sessions recorded before).
        marks: {ArUco id: (2,) px} a loose scale bar's marks seen in the frame (empty: none,
            or none searched for).
    """

    step: str
    label: str
    q_commanded_deg: np.ndarray
    q_read_deg: np.ndarray
    ok: bool
    T_board_cam: np.ndarray | None
    rms_px: float
    n_corners: int
    reason: str
    frame_numbers: list[int]
    ids: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    marks: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, str]:
        return self.step, self.label

    def to_event(self) -> dict:
        return {"step": self.step, "label": self.label,
                "q_commanded_deg": [float(v) for v in self.q_commanded_deg],
                "q_read_deg": [float(v) for v in self.q_read_deg], "ok": bool(self.ok),
                "T_board_cam": None if self.T_board_cam is None else
                [[float(v) for v in row] for row in self.T_board_cam],
                "rms_px": float(self.rms_px) if np.isfinite(self.rms_px) else None, "n_corners": int(self.n_corners),
                "reason": self.reason, "frame_numbers": [int(v) for v in self.frame_numbers],
                "ids": np.asarray(self.ids, int).tolist(),
                "pixels": np.asarray(self.pixels, float).tolist(),
                # only when a scale bar's marks were seen: a session recorded without them
                # replays to the same events
                **({"marks": {str(k): [float(v) for v in p] for k, p in self.marks.items()}}
                   if self.marks else {})}

    @classmethod
    def from_event(cls, e: dict) -> Observation:
        T = e.get("T_board_cam")
        return cls(e["step"], e["label"], np.array(e["q_commanded_deg"], float),
                   np.array(e["q_read_deg"], float), bool(e["ok"]),
                   None if T is None else np.array(T, float),
                   float("nan") if e["rms_px"] is None else float(e["rms_px"]),
                   int(e["n_corners"]), e.get("reason", ""), list(e.get("frame_numbers", [])),
                   np.array(e.get("ids", []), int).reshape(-1, 2),
                   np.array(e.get("pixels", []), float).reshape(-1, 2),
                   _marks(e.get("marks")))


def _marks(recorded) -> dict[int, np.ndarray]:
    """An observation event's ``marks`` ({"id": [u, v]}); TypeError when it is not that."""
    if recorded is None:
        return {}
    if not isinstance(recorded, dict):
        raise TypeError(f"marks must be a mapping of id to [u, v], got {type(recorded).__name__}")
    return {int(k): np.array(p, float).reshape(2) for k, p in recorded.items()}


def measured(obs: list[Observation]) -> list[Observation]:
    """The observations whose pose measured (``ok``), in order."""
    return [o for o in obs if o.ok]


def poses(obs: list[Observation]) -> np.ndarray:
    """(N, 4, 4) the measured T_board_cam of measured observations (mm)."""
    return np.array([o.T_board_cam for o in obs])


class Observer:
    """Drives the arm to poses and measures the camera pose at each.

    controller, camera: opened RobotController and Camera (any backend).
    measure: callable(gray image) -> (ok, T_board_cam or None, rms_px, n_corners, reason[,
        ids, pixels]): the optional last two are every decoded corner (K, 2) and its pixel.
        The default of :meth:`observe` and :meth:`observe_plan`, which take their own when
        the camera model changes during a run (step 0); None: every call gives one.
    recorder: where observations go (``record_event``), or None.
    prior: observations of an earlier run of this session, by (step, label): reused as they are.
    settle_s: wait after in-position before the frame is taken. retries: extra captures when
    the board does not decode. sleep: injectable (replay passes a no-op).
    approach_rad: a measurement pose q is reached through q - approach_rad (clipped to the
    joint limits), so every joint arrives moving positive: a gearbox's play is then taken up
    on the same side at every pose and becomes a constant offset the calibration absorbs,
    instead of a +-half-play scatter that depends on where the arm came from (the
    unidirectional approach of ISO 9283). 0: straight to the pose.
    """

    def __init__(self, controller, camera, measure: Callable | None, *, recorder=None,
                 prior: dict[tuple[str, str], Observation] | None = None, settle_s: float = 0.3,
                 retries: int = 1, sleep: Callable[[float], None] = time.sleep,
                 approach_rad: float = 0.0,
                 on_observation: Callable[[Observation, bool], None] | None = None):
        self.controller = controller
        self.camera = camera
        self.measure = measure
        self.recorder = recorder
        self.prior = dict(prior or {})
        self.settle_s = float(settle_s)
        self.retries = int(retries)
        self.sleep = sleep
        self.approach_rad = float(approach_rad)
        self.on_observation = on_observation
        self.made: list[Observation] = []
        self.settle_waits = 0
        """How many times the arm was left to settle for ``settle_s`` before a frame (robot time)."""

    def _settle(self) -> None:
        self.settle_waits += 1
        self.sleep(self.settle_s)

    def approach(self, q_rad: np.ndarray, *, while_settling: Callable[[], None] | None = None) -> None:
        """Move to the measurement pose ``q_rad`` (6,) rad, every joint arriving from below
        (through ``q_rad - approach_rad``, clipped to the joint limits; see the class). Once
        the last leg is under way ``while_settling()`` runs before waiting for it."""
        q_rad = np.asarray(q_rad, float)
        if self.approach_rad > 0:
            lo = np.asarray(self.controller.limits.joint_limits_rad, float)[:, 0]
            self.move_to(np.maximum(q_rad - self.approach_rad, lo))
        self.move_to(q_rad, while_settling=while_settling)

    def move_to(self, q_rad: np.ndarray, *, while_settling: Callable[[], None] | None = None) -> None:
        """Move in joint space, split into steps no larger than the cell's ``max_step_deg``.
        while_settling: called once the last step is accepted, before waiting for it."""
        q_rad = np.asarray(q_rad, float)
        max_step = self.controller.limits.max_step_deg
        here = self.controller.read_joints()
        span = float(np.max(np.abs(np.rad2deg(q_rad - here))))
        n = 1 if max_step is None else max(1, int(np.ceil(span / (0.95 * max_step))))
        for k in range(1, n + 1):
            waypoint = here + (q_rad - here) * (k / n)
            self.controller.move_joints(waypoint)
            if k == n and while_settling is not None:
                while_settling()
            self.controller.wait_in_position()

    def frame_at(self, step: str, label: str, q_rad: np.ndarray):
        """Approach ``q_rad``, settle, and take one frame (labelled ``step/label/0``)."""
        self.approach(q_rad)
        self._settle()
        return self.camera.capture(after_s=self.camera.now(), step=f"{step}/{label}/0")

    def forget(self, key: tuple[str, str]) -> None:
        """Measure the pose ``key`` (step, label) again rather than take an earlier run's."""
        self.prior.pop(key, None)

    def has_prior(self, key: tuple[str, str]) -> bool:
        """Whether an earlier run of the session observed the pose ``key`` (step, label)."""
        return key in self.prior

    def fresh_observations(self) -> list[Observation]:
        """The observations this run made itself (not taken over from an earlier run), in order."""
        return [o for o in self.made if o.key not in self.prior]

    def _measure_with(self, measure: Callable | None) -> Callable:
        chosen = measure if measure is not None else self.measure
        if chosen is None:
            raise TypeError("Observer: no measure function, neither at construction nor in this call")
        return chosen

    def observe(self, step: str, label: str, q_rad: np.ndarray, *, move: bool = True,
                measure: Callable | None = None) -> Observation:
        """The observation at ``q_rad`` (6,) rad: from an earlier run if there is one, else made now.

        move: False to measure where the arm already is (the start pose: no command is sent).
        measure: this call's measure function (default: the constructor's).
        """
        measure = self._measure_with(measure)
        prior = self._prior(step, label, q_rad)
        if prior is not None:
            return prior
        if move:
            self.approach(q_rad)
            self._settle()
        settled = self.camera.now()
        q_read = self.controller.read_joints()
        frame = self.camera.capture(after_s=settled, step=f"{step}/{label}/0")
        result = measure(frame.gray())
        return self._finish(_Pending(step, label, np.asarray(q_rad, float), q_read, [frame.frame_number],
                                     measure, result=result), settled)

    def observe_plan(self, step: str, labels, q_rad, *, measure: Callable | None = None) -> list[Observation]:
        """The observations at every pose of a plan (labels and (N, 6) rad), in order, as
        :meth:`observe` makes them, but pipelined: the frame of pose k is measured on a
        worker thread while the arm moves on to pose k + 1, and pose k's observation is
        recorded while the arm settles there (and a simulated camera renders its frame). A
        pose whose frame did not decode is visited again for its retries once pose k + 1's
        frame is taken. If the run stops (an error, Ctrl-C) the measurements under way are
        finished and recorded before the error goes on. measure: as in :meth:`observe`."""
        measure = self._measure_with(measure)
        out: list[Observation] = []
        pending: _Pending | None = None      # the last pose whose frame is taken, not yet recorded
        done: _Pending | None
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="armcal-measure") as pool:
            try:
                for label, q in zip(labels, q_rad, strict=True):
                    q = np.asarray(q, float)
                    prior = self._prior(step, label, q, record=False)
                    if prior is not None:
                        if pending is not None:
                            earlier, pending = pending, None
                            out.append(self._finish(earlier))
                        self._prior(step, label, q)          # now counted as made, in order
                        out.append(prior)
                        continue

                    def record_decoded() -> None:
                        # the previous pose, recorded while the arm settles here; one to retry waits
                        nonlocal pending
                        if pending is not None and pending.future is not None and pending.future.result()[0]:
                            done, pending = pending, None
                            out.append(self._finish(done))

                    self.approach(q, while_settling=record_decoded)
                    self._settle()
                    settled = self.camera.now()
                    q_read = self.controller.read_joints()
                    frame = self.camera.capture(after_s=settled, step=f"{step}/{label}/0")
                    taken = _Pending(step, label, q, q_read, [frame.frame_number], measure,
                                     future=pool.submit(measure, frame.gray()))
                    done, pending = pending, taken
                    if done is not None:             # did not decode: its retries, back at its pose
                        out.append(self._finish(done))
                if pending is not None:
                    done, pending = pending, None
                    out.append(self._finish(done))
            except BaseException:
                if pending is not None:
                    try:
                        self._finish(pending, retry=False)
                    except Exception:  # noqa: BLE001  (the error that stopped the run is the one to report)
                        log.exception("%s/%s: measuring the last frame failed", pending.step, pending.label)
                raise
        return out

    def _prior(self, step: str, label: str, q_rad: np.ndarray, *, record: bool = True) -> Observation | None:
        """The observation of an earlier run at this pose, or None; refuses a changed plan.
        record: count it as made (``made``, ``on_observation``); False only looks."""
        prior = self.prior.get((step, label))
        if prior is None:
            return None
        if not np.allclose(prior.q_commanded_deg, np.rad2deg(q_rad), atol=1e-9):
            raise RoutineError(f"resume: pose {step}/{label} was planned at "
                               f"{prior.q_commanded_deg.round(4).tolist()} deg, now at "
                               f"{np.rad2deg(q_rad).round(4).tolist()} deg: the plan changed "
                               f"(start a new session)")
        if record:
            self.made.append(prior)
            if self.on_observation:
                self.on_observation(prior, True)
        return prior

    def _finish(self, p: _Pending, settled: float | None = None, *, retry: bool = True) -> Observation:
        """The observation of a pose whose first frame is measured (or being measured): the
        retries when it did not decode, then recorded and reported. ``settled``: the arm is
        still at the pose, settled at this instant (no move back for the retries)."""
        result = p.future.result() if p.future is not None else p.result
        attempt = 1
        while retry and not result[0] and attempt <= self.retries:
            log.warning("%s/%s: attempt %d: %s", p.step, p.label, attempt, result[4])
            if settled is None:          # the arm has moved on: back to the pose
                self.approach(p.q_rad)
                self._settle()
                settled = self.camera.now()
                p = dataclasses.replace(p, q_read=self.controller.read_joints())
            frame = self.camera.capture(after_s=settled, step=f"{p.step}/{p.label}/{attempt}")
            p.frames.append(frame.frame_number)
            result = p.measure(frame.gray())
            attempt += 1
        if not result[0] and retry:
            log.warning("%s/%s: attempt %d: %s", p.step, p.label, attempt, result[4])
        ok, T, rms, n, reason = result[:5]
        ids, pixels = (result[5], result[6]) if len(result) > 6 and ok else ((), ())
        marks = dict(result[7] or {}) if len(result) > 7 and ok else {}
        obs = Observation(p.step, p.label, np.rad2deg(p.q_rad), np.rad2deg(p.q_read),
                          bool(ok), None if T is None else np.asarray(T, float),
                          float(rms) if ok else float("nan"), int(n), "" if ok else reason, p.frames,
                          np.asarray(ids, int).reshape(-1, 2), np.asarray(pixels, float).reshape(-1, 2),
                          marks)
        if not ok and not retry:
            return obs              # stopped before its retries: not recorded, a resume visits it again
        if self.recorder is not None:
            self.recorder.record_event(OBSERVATION, obs.to_event())
        self.made.append(obs)
        if self.on_observation:
            self.on_observation(obs, False)
        return obs


@dataclass
class _Pending:
    """A pose whose first frame is taken: its measurement (``result``, or a ``future`` of it
    while a worker measures it), where the arm was (``q_read``, rad), and the measure
    function its retries use."""

    step: str
    label: str
    q_rad: np.ndarray
    q_read: np.ndarray
    frames: list[int]
    measure: Callable
    result: tuple = ()
    future: Future | None = None


def prior_observations(events: list[dict]) -> dict[tuple[str, str], Observation]:
    """Observations recorded in a session's events (the routine's ``observation`` markers)."""
    from armcal.cell_config.errors import SessionFormatError

    out = {}
    for e in events:
        if e.get("kind") == OBSERVATION:
            try:
                obs = Observation.from_event(e["payload"] if "payload" in e else e)
                if not (isinstance(obs.step, str) and isinstance(obs.label, str)):
                    raise TypeError("step and label must be strings")
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise SessionFormatError(f"observation event seq {e.get('seq')}: malformed payload "
                                         f"({type(exc).__name__}: {str(exc)[:80]})") from None
            out[obs.key] = obs
    return out
