"""Robot time (issue 24 item 5): the arm's motion and settle time, per step, in results.json,
the report and the summary; checked against the simulated arm's own clock."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armcal.drivers.session.reader import SessionReader
from armcal.drivers.sim.world import SimulatedWorld
from armcal.tools.routine.report import RESULTS
from armcal.tools.routine.robot_time import SIMULATED_CLOCK, StepLedger, robot_time, summary_text


class ManualClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


MOVES = [((2.0, -3.0, 1.0, 4.0, -2.0, 5.0), 30.0), ((-1.0, 2.0, 3.0, -4.0, 1.0, -2.0), 30.0),
         ((-1.0, 2.0, 3.0, -4.0, 1.0, -2.0), 30.0), ((3.0, 1.0, -20.0, 2.0, 4.0, 1.0), 400.0)]
"""Moves of every kind: ordinary, none at all (already there), and one above the arm's own cap."""


def test_the_move_times_are_what_the_simulated_arms_clock_shows():
    """world.move_times_s (the account results.json's robot time is made of) against the live
    simulated arm on a hand-driven clock, stepped until the status says it arrived and then
    in position, as wait_in_position polls it."""
    world = SimulatedWorld.from_cell_file("cells/sim-edv6007.yaml")
    account = world.move_times_s(MOVES)
    clock = ManualClock()
    arm = world.arm
    arm.clock = clock
    arm.sim_set_joints(world.q0_rad)
    dt = 1e-4
    for (q, speed), (motion_s, settle_s) in zip(MOVES, account, strict=True):
        assert arm.command_move(q, speed).name == "OK"
        t0 = clock.t
        while arm.status().moving:
            clock.t += dt
        arrived = clock.t - t0
        while not arm.status().in_position:
            clock.t += dt
        settled = clock.t - t0 - arrived
        assert abs(arrived - motion_s) <= dt + 1e-9 and abs(settled - settle_s) <= dt + 1e-9
    assert account[2, 0] == pytest.approx(0.0, abs=1e-12)       # already there: no motion, still a settle
    assert account[3, 0] == pytest.approx(23.0 / 250.0)         # capped at the controller's 250 deg/s
    assert np.all(account[:, 1] == 0.05)


def test_steps_and_totals():
    ledger = StepLedger()
    ledger.close("a", 2, 1)
    ledger.close("nothing", 2, 1)          # no move, no wait: not a step
    ledger.close("b", 3, 2)
    rt = robot_time(ledger, np.array([[1.0, 0.5], [2.0, 0.5], [4.0, 0.5]]), 0.25, SIMULATED_CLOCK)
    assert list(rt["steps"]) == ["a", "b"]
    assert rt["steps"]["a"] == {"moves": 2, "frames_settled": 1, "motion_s": 3.0, "settling_s": 1.25}
    assert rt["motion_s"] == 7.0 and rt["settling_s"] == 2.0 and rt["total_s"] == 9.0 and rt["moves"] == 3
    assert summary_text(rt).startswith("0.1 min (motion 0.1, settling 0.0): simulated arm")


@pytest.mark.xdist_group("realistic_run")
def test_a_run_states_its_robot_time_as_the_simulated_arm_took_it(realistic_run):
    """robot_time.json of conftest.py's realistic run against the session's own
    record, recomputed here from the accepted moves and the arm's rule (synchronous joint move
    at the commanded speed capped at the simulator's 250 deg/s, then 0.05 s to in-position),
    plus the routine's settle (0.002 wall s x time scale 25) before every frame; and the line
    of the summary."""
    session = realistic_run["session"]
    data = json.loads((session / "results" / RESULTS).read_text())
    rt = json.loads((session / "results" / "robot_time.json").read_text())
    assert "robot_time" not in data                 # results.json: the same for a resumed session
    events = SessionReader(session).events
    moves = [e for e in events if e["kind"] == "controller" and e["op"] == "move" and e["reply"]["accepted"]]
    q = np.zeros(6)                                     # the cell's start_joints_deg
    motion = 0.0
    for e in moves:
        target = np.array(e["request"]["joints_deg"])
        motion += np.abs(target - q).max() / min(e["request"]["speed_deg_s"], 250.0)
        q = target
    frames = sum(s["frames_settled"] for s in rt["steps"].values())
    assert frames == len([e for e in events if e["kind"] == "frame"]) - 2    # less the preflight and start frames
    assert rt["clock"] == SIMULATED_CLOCK and rt["moves"] == len(moves)
    assert rt["motion_s"] == pytest.approx(motion, rel=1e-12)
    assert rt["settling_s"] == pytest.approx(0.05 * len(moves) + 0.05 * frames, rel=1e-12)
    assert set(rt["steps"]) >= {"hand_eye_joint6", "board_x", "sphere", "verify"}
    assert sum(s["moves"] for s in rt["steps"].values()) == len(moves)
    line = [ln for ln in realistic_run["out"] if ln.strip().startswith("robot time")]
    assert line == [f"  robot time  {summary_text(rt)}"]
    report = (session / "results" / "report.md").read_text()
    assert "## Robot time" in report and f"| sphere | {rt['steps']['sphere']['moves']} |" in report
