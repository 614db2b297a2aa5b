"""The Observer's pipelined plan: pose k is measured while the arm moves on to pose k + 1,
with the same observations, retries and records as one pose at a time.

The controller and camera here are minimal stand-ins for the two interfaces (what the
Observer calls of them), so that the order of moves, frames and measurements is exact."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from armcal.drivers.controller.base import SafetyLimits
from armcal.tools.routine.observe import OBSERVATION, Observer

LIMITS = SafetyLimits(np.deg2rad(np.tile([-170.0, 170.0], (6, 1))), max_speed_deg_s=30.0)
POSES = np.deg2rad(np.array([[10.0 * k, -5.0, 3.0, 0.0, 20.0 - k, 1.0] for k in range(4)]))


class _Log:
    """What happened, in order: ("move", q_deg), ("wait",), ("frame", step),
    ("measured", frame number)."""

    def __init__(self):
        self.events: list[tuple] = []
        self.lock = threading.Lock()

    def add(self, *event):
        with self.lock:
            self.events.append(event)


class _Controller:
    def __init__(self, log: _Log, fail_on_move: int | None = None):
        self.log, self.limits, self.q = log, LIMITS, np.zeros(6)
        self.moves, self.fail_on_move = 0, fail_on_move

    def read_joints(self):
        return self.q.copy()

    def move_joints(self, q):
        self.moves += 1
        if self.moves == self.fail_on_move:
            raise KeyboardInterrupt
        self.q = np.asarray(q, float)
        self.log.add("move", tuple(np.round(np.rad2deg(self.q), 6)))

    def wait_in_position(self):
        self.log.add("wait")


class _Frame:
    def __init__(self, number: int, pose_deg: tuple):
        self.frame_number, self.pose_deg = number, pose_deg

    def gray(self):
        return self


class _Camera:
    def __init__(self, log: _Log, controller: _Controller):
        self.log, self.controller, self.n = log, controller, 0

    def now(self):
        return 0.0

    def capture(self, *, after_s=None, step=None):
        self.log.add("frame", step)
        self.n += 1
        return _Frame(self.n - 1, tuple(np.round(np.rad2deg(self.controller.q), 6)))


class _Recorder:
    def __init__(self):
        self.events = []

    def record_event(self, kind, payload):
        self.events.append((kind, payload))


def _measure_factory(log: _Log, fail_frames=(), gate=None):
    """A measurement: ok unless the frame's number is in ``fail_frames``; its pose in T.
    ``gate(frame)``: waited on before measuring (to prove what runs meanwhile)."""

    def measure(frame):
        if gate is not None:
            gate(frame)
        log.add("measured", frame.frame_number)
        ok = frame.frame_number not in fail_frames
        T = np.eye(4)
        T[:3, 3] = frame.pose_deg[:3]
        return (ok, T if ok else None, 0.1, 50, "" if ok else "board not decoded")

    return measure


def _observer(log, measure, controller=None, **kw):
    controller = controller or _Controller(log)
    return Observer(controller, _Camera(log, controller), measure, recorder=_Recorder(),
                    sleep=lambda s: None, approach_rad=np.deg2rad(0.5), **kw)


def _observations(obs):
    return [(o.label, o.ok, o.frame_numbers, tuple(o.T_board_cam[:3, 3]) if o.ok else None,
             tuple(np.round(o.q_read_deg, 6))) for o in obs]


def test_a_pipelined_plan_makes_the_observations_of_one_pose_at_a_time():
    labels = [f"p{k}" for k in range(len(POSES))]
    one_log, plan_log = _Log(), _Log()
    one = _observer(one_log, _measure_factory(one_log))
    single = [one.observe("sphere", label, q) for label, q in zip(labels, POSES, strict=True)]
    plan = _observer(plan_log, _measure_factory(plan_log))
    piped = plan.observe_plan("sphere", labels, POSES)
    assert _observations(piped) == _observations(single)
    assert [e for e in plan_log.events if e[0] != "measured"] == [e for e in one_log.events if e[0] != "measured"]
    assert [p["label"] for kind, p in plan.recorder.events if kind == OBSERVATION] == labels
    assert [o.label for o in plan.made] == labels
    assert sorted(e[1] for e in plan_log.events if e[0] == "measured") == [0, 1, 2, 3]


def test_pose_k_is_measured_while_the_arm_moves_to_pose_k_plus_1():
    """The measurement of frame k waits until the move to pose k + 1 has been sent: a plan
    measured one pose at a time would never get there (and the gate would time out)."""
    log = _Log()
    controller = _Controller(log)
    moved_on = {k: threading.Event() for k in range(len(POSES))}
    real_move = controller.move_joints

    def move(q):
        real_move(q)
        for k, pose in enumerate(POSES):
            if np.allclose(q, pose):
                moved_on[k].set()

    controller.move_joints = move

    def gate(frame):
        k = frame.frame_number
        if k + 1 < len(POSES):
            assert moved_on[k + 1].wait(10.0), f"frame {k} was measured before the arm left its pose"

    obs = _observer(log, _measure_factory(log, gate=gate), controller).observe_plan(
        "sphere", [f"p{k}" for k in range(len(POSES))], POSES)
    assert all(o.ok for o in obs)


def test_a_frame_that_does_not_decode_is_taken_again_at_its_pose():
    """Frame 1 (pose p1) fails: once p2's frame is taken the arm goes back to p1 for the
    retry, then on to p3; p1's observation is the retry's frame."""
    log = _Log()
    observer = _observer(log, _measure_factory(log, fail_frames={1}), retries=1)
    obs = observer.observe_plan("sphere", ["p0", "p1", "p2", "p3"], POSES)
    assert [o.ok for o in obs] == [True, True, True, True]
    assert [o.frame_numbers for o in obs] == [[0], [1, 3], [2], [4]]
    steps = [e[1] for e in log.events if e[0] == "frame"]
    assert steps == ["sphere/p0/0", "sphere/p1/0", "sphere/p2/0", "sphere/p1/1", "sphere/p3/0"]
    # p1's retry frame was taken at p1, p2's frame at p2 (the camera saw where the arm was)
    np.testing.assert_allclose(obs[1].T_board_cam[:3, 3], np.rad2deg(POSES[1, :3]), atol=1e-6)
    np.testing.assert_allclose(obs[2].T_board_cam[:3, 3], np.rad2deg(POSES[2, :3]), atol=1e-6)
    np.testing.assert_allclose(obs[1].q_read_deg, np.rad2deg(POSES[1]), atol=1e-6)


def test_a_pose_out_of_retries_is_recorded_as_failed():
    log = _Log()
    observer = _observer(log, _measure_factory(log, fail_frames={1, 3}), retries=1)
    obs = observer.observe_plan("sphere", ["p0", "p1", "p2"], POSES[:3])
    assert [o.ok for o in obs] == [True, False, True]
    assert obs[1].reason == "board not decoded" and obs[1].frame_numbers == [1, 3]
    recorded = [p for kind, p in observer.recorder.events if kind == OBSERVATION]
    assert [(p["label"], p["ok"]) for p in recorded] == [("p0", True), ("p1", False), ("p2", True)]


def test_an_interrupted_plan_records_the_pose_it_was_measuring():
    """Ctrl-C while the arm moves to p2: p1's frame was taken, so its observation is
    finished and recorded before the interrupt goes on; p2 is left for a resume."""
    log = _Log()
    controller = _Controller(log, fail_on_move=5)       # p0: 2 moves, p1: 2, then p2's first
    observer = _observer(log, _measure_factory(log), controller)
    with pytest.raises(KeyboardInterrupt):
        observer.observe_plan("sphere", ["p0", "p1", "p2"], POSES[:3])
    recorded = [p["label"] for kind, p in observer.recorder.events if kind == OBSERVATION]
    assert recorded == ["p0", "p1"]


def test_a_resumed_plan_reuses_earlier_observations_in_order():
    log = _Log()
    first = _observer(log, _measure_factory(log))
    earlier = first.observe_plan("sphere", ["p0", "p1", "p2"], POSES[:3])
    prior = {o.key: o for o in earlier if o.label != "p1"}
    log2 = _Log()
    again = _observer(log2, _measure_factory(log2), prior=prior)
    obs = again.observe_plan("sphere", ["p0", "p1", "p2"], POSES[:3])
    assert [o.label for o in obs] == ["p0", "p1", "p2"] and obs[0] is earlier[0] and obs[2] is earlier[2]
    assert [e[1] for e in log2.events if e[0] == "frame"] == ["sphere/p1/0"]
    assert [p["label"] for kind, p in again.recorder.events if kind == OBSERVATION] == ["p1"]


def test_each_plan_measures_with_the_function_it_is_given_retries_included():
    """The routine changes camera model after step 0: an observer built without a measure
    function measures every pose, and every retry of it, with the one the call gives."""
    log = _Log()
    observer = _observer(log, None, retries=1)
    with pytest.raises(TypeError, match="no measure function"):
        observer.observe_plan("sphere", ["p0"], POSES[:1])
    first, second = _Log(), _Log()
    a = observer.observe_plan("board_x", ["p0", "p1"], POSES[:2], measure=_measure_factory(first, fail_frames={0}))
    b = observer.observe_plan("sphere", ["p2"], POSES[2:3], measure=_measure_factory(second))
    assert [o.ok for o in a + b] == [True, True, True]
    assert a[0].frame_numbers == [0, 2]          # frame 0 failed, its retry (frame 2) measured
    # (frame 1 is measured on the worker while frame 2, the retry, is taken: either order)
    assert sorted(e[1] for e in first.events) == [0, 1, 2] and [e[1] for e in second.events] == [3]
