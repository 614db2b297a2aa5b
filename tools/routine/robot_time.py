"""Robot time: how long the arm moved and settled for the routine, step by step.

The arm is out of production while armcal runs, so the report states its time (issue 24
item 5). Per step of the routine (hand-eye, board frame, sphere, ...):

- motion: from each move's command to its arrival;
- settling: from the arrival to in-position (the controller's own settle), plus the
  routine's ``settle_s`` wait before every frame.

Capturing and measuring are left out: the measurement of a pose runs while the arm travels to
the next (tools/routine/observe.py), and a frame takes one frame period.

Clocks: on a simulated cell, simulated seconds of the simulated arm, from the moves this run
sent (:meth:`armcal.drivers.sim.world.SimulatedWorld.move_times_s`: the arm's own motion rule)
and the routine's wall ``settle_s`` times the cell's ``time_scale``; a function of the moves
alone, so it goes into results.json and a replay writes the same. On a real cell, wall seconds
on the controller's clock (``RobotController.move_wall_s``), in the report's Time section and
the summary only: wall time is not a result (a replay has no wall clock to give).
A resumed run counts its own moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from armcal.drivers.controller.base import RobotController

    from .runner import CellContext

SIMULATED_CLOCK = "simulated arm (simulated seconds)"
WALL_CLOCK = "wall seconds (the controller's side, time.monotonic)"


@dataclass
class StepLedger:
    """Which routine step each move and each settle wait belongs to, in order.

    ``steps``: [(step, first move, end move, first wait, end wait)] as the routine closed them.
    """

    steps: list[tuple[str, int, int, int, int]] = field(default_factory=list)
    _moves: int = 0
    _waits: int = 0

    def close(self, step: str, moves: int, waits: int) -> None:
        """Everything since the last close (``moves`` sent, ``waits`` settled, in all) is ``step``'s."""
        if moves > self._moves or waits > self._waits:
            self.steps.append((step, self._moves, moves, self._waits, waits))
        self._moves, self._waits = moves, waits


def robot_time(ledger: StepLedger, move_times_s: np.ndarray, settle_wait_s: float, clock: str) -> dict:
    """The ``robot_time`` section: totals and per step, seconds and minutes.

    move_times_s: (N, 2) (motion, settle) of every move sent, in order. settle_wait_s: the
    routine's wait before each frame, in the same clock's seconds.
    """
    t = np.asarray(move_times_s, float).reshape(-1, 2)
    steps: dict[str, dict] = {}
    for step, m0, m1, w0, w1 in ledger.steps:
        s = steps.setdefault(step, {"moves": 0, "frames_settled": 0, "motion_s": 0.0, "settling_s": 0.0})
        s["moves"] += m1 - m0
        s["frames_settled"] += w1 - w0
        s["motion_s"] += float(t[m0:m1, 0].sum())
        s["settling_s"] += float(t[m0:m1, 1].sum()) + (w1 - w0) * float(settle_wait_s)
    motion = sum(s["motion_s"] for s in steps.values())
    settling = sum(s["settling_s"] for s in steps.values())
    return {"clock": clock, "moves": int(sum(s["moves"] for s in steps.values())),
            "motion_s": motion, "settling_s": settling, "total_s": motion + settling,
            "settle_wait_per_frame_s": float(settle_wait_s), "steps": steps}


def run_robot_time(ctx: CellContext, controller: RobotController, ledger: StepLedger) -> dict:
    """This run's robot time from the moves ``controller`` sent, booked per step by ``ledger``:
    simulated seconds of the simulated arm on a simulated cell, wall seconds on the
    controller's clock otherwise (see the module docstring)."""
    moves = controller.moves_sent
    settle_s = ctx.settings.settle_s
    if ctx.simulated:
        from armcal.drivers.sim.world import SimulatedWorld

        world = SimulatedWorld.from_cell(ctx.cell, robot=ctx.robot, layout=ctx.layout)
        scale = ctx.cell.simulation.time_scale if ctx.cell.simulation else 1.0
        return robot_time(ledger, world.move_times_s(moves), settle_s * scale, SIMULATED_CLOCK)
    walls = np.array(controller.move_wall_s, float).reshape(-1, 2)
    if len(walls) != len(moves):        # a move not waited for (none in a completed run)
        walls = np.vstack([walls, np.zeros((len(moves) - len(walls), 2))])[:len(moves)]
    return robot_time(ledger, walls, settle_s, WALL_CLOCK)


def summary_text(rt: dict) -> str:
    """"6.2 min (motion 4.1, settling 2.1), simulated arm (simulated seconds), 355 moves"."""
    return (f"{rt['total_s'] / 60:.1f} min (motion {rt['motion_s'] / 60:.1f}, settling "
            f"{rt['settling_s'] / 60:.1f}): {rt['clock']}, {rt['moves']} moves")


def report_lines(rt: dict | None) -> list[str]:
    """The report's "Robot time" section (empty without one)."""
    if not rt:
        return []
    lines = ["## Robot time", "",
             f"How long the arm moved and settled for this run, {rt['clock']}: motion from each "
             f"move's command to its arrival; settling from the arrival to in-position plus the "
             f"routine's {rt['settle_wait_per_frame_s']:.3g} s wait before every frame. Total "
             f"{summary_text(rt)}.", "",
             "| step | moves | frames | motion s | settling s | total s |", "|---|---|---|---|---|---|"]
    for step, s in rt["steps"].items():
        lines.append(f"| {step} | {s['moves']} | {s['frames_settled']} | {s['motion_s']:.1f} | "
                     f"{s['settling_s']:.1f} | {s['motion_s'] + s['settling_s']:.1f} |")
    return lines + [""]
