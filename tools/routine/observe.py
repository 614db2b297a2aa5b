"""One measurement pose: move, wait in position, settle, capture, measure, record.

Every completed pose becomes an :class:`Observation`, recorded as a routine event in the
session (``kind: observation``). A resumed run finds the observations already made and does
not move there again; replay re-measures them from the recorded frames.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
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
                "pixels": np.asarray(self.pixels, float).tolist()}

    @classmethod
    def from_event(cls, e: dict) -> Observation:
        T = e.get("T_board_cam")
        return cls(e["step"], e["label"], np.array(e["q_commanded_deg"], float),
                   np.array(e["q_read_deg"], float), bool(e["ok"]),
                   None if T is None else np.array(T, float),
                   float("nan") if e["rms_px"] is None else float(e["rms_px"]),
                   int(e["n_corners"]), e.get("reason", ""), list(e.get("frame_numbers", [])),
                   np.array(e.get("ids", []), int).reshape(-1, 2),
                   np.array(e.get("pixels", []), float).reshape(-1, 2))


class Observer:
    """Drives the arm to poses and measures the camera pose at each.

    controller, camera: opened RobotController and Camera (any backend).
    measure: callable(gray image) -> (ok, T_board_cam or None, rms_px, n_corners, reason[,
        ids, pixels]): the optional last two are every decoded corner (K, 2) and its pixel.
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

    def __init__(self, controller, camera, measure: Callable, *, recorder=None,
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

    def approach(self, q_rad: np.ndarray) -> None:
        """Move to the measurement pose ``q_rad`` (6,) rad, every joint arriving from below
        (through ``q_rad - approach_rad``, clipped to the joint limits; see the class)."""
        q_rad = np.asarray(q_rad, float)
        if self.approach_rad > 0:
            lo = np.asarray(self.controller.limits.joint_limits_rad, float)[:, 0]
            self.move_to(np.maximum(q_rad - self.approach_rad, lo))
        self.move_to(q_rad)

    def move_to(self, q_rad: np.ndarray) -> None:
        """Move in joint space, split into steps no larger than the cell's ``max_step_deg``."""
        q_rad = np.asarray(q_rad, float)
        max_step = self.controller.limits.max_step_deg
        here = self.controller.read_joints()
        span = float(np.max(np.abs(np.rad2deg(q_rad - here))))
        n = 1 if max_step is None else max(1, int(np.ceil(span / (0.95 * max_step))))
        for k in range(1, n + 1):
            waypoint = here + (q_rad - here) * (k / n)
            self.controller.move_joints(waypoint)
            self.controller.wait_in_position()

    def frame_at(self, step: str, label: str, q_rad: np.ndarray):
        """Approach ``q_rad``, settle, and take one frame (labelled ``step/label/0``)."""
        self.approach(q_rad)
        self.sleep(self.settle_s)
        return self.camera.capture(after_s=self.camera.now(), step=f"{step}/{label}/0")

    def observe(self, step: str, label: str, q_rad: np.ndarray, *, move: bool = True) -> Observation:
        """The observation at ``q_rad`` (6,) rad: from an earlier run if there is one, else made now.

        move: False to measure where the arm already is (the start pose: no command is sent).
        """
        prior = self.prior.get((step, label))
        if prior is not None:
            if not np.allclose(prior.q_commanded_deg, np.rad2deg(q_rad), atol=1e-9):
                raise RoutineError(f"resume: pose {step}/{label} was planned at "
                                   f"{prior.q_commanded_deg.round(4).tolist()} deg, now at "
                                   f"{np.rad2deg(q_rad).round(4).tolist()} deg: the plan changed "
                                   f"(start a new session)")
            self.made.append(prior)
            if self.on_observation:
                self.on_observation(prior, True)
            return prior
        if move:
            self.approach(q_rad)
            self.sleep(self.settle_s)
        settled = self.camera.now()
        q_read = self.controller.read_joints()
        frames = []
        result = (False, None, float("nan"), 0, "not measured")
        for attempt in range(self.retries + 1):
            frame = self.camera.capture(after_s=settled, step=f"{step}/{label}/{attempt}")
            frames.append(frame.frame_number)
            result = self.measure(frame.gray())
            if result[0]:
                break
            log.warning("%s/%s: attempt %d: %s", step, label, attempt + 1, result[4])
        ok, T, rms, n, reason = result[:5]
        ids, pixels = (result[5], result[6]) if len(result) > 6 and ok else ((), ())
        obs = Observation(step, label, np.rad2deg(np.asarray(q_rad, float)), np.rad2deg(q_read),
                          bool(ok), None if T is None else np.asarray(T, float),
                          float(rms) if ok else float("nan"), int(n), "" if ok else reason, frames,
                          np.asarray(ids, int).reshape(-1, 2), np.asarray(pixels, float).reshape(-1, 2))
        if self.recorder is not None:
            self.recorder.record_event(OBSERVATION, obs.to_event())
        self.made.append(obs)
        if self.on_observation:
            self.on_observation(obs, False)
        return obs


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
