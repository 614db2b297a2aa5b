"""A simulated 6-axis arm: joint motion at limited speed, settling, faults, e-stop, noise.

This is the physics and the controller logic behind the simulated controller's servers
(:mod:`.modbus_server`, :mod:`.serial_server`); it knows nothing about wires. Motion is
evaluated lazily from a clock, so no thread runs it: a synchronous point-to-point move
(every joint starts and arrives together, the one with the longest travel at the
commanded speed, constant velocity) followed by ``settle_time_s`` before in-position.

Time: ``clock()`` returns simulated seconds. The default is wall time scaled by
``time_scale`` (20 makes a 1 s move take 50 ms), so tests and the demo run fast while the
drivers still see real sockets and real waits.

Where it differs from a real arm: no acceleration ramps, no following error, joint readings
are exact up to ``joint_noise_deg`` Gaussian noise (the register map then quantises them),
and the arm reaches exactly the commanded joint values (the geometry error lives in
:mod:`.world`, not in the servo loop).

Test-only hooks carry the ``sim_`` prefix (ophyd style) and are never used by drivers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from armcal.drivers.controller.base import CommandResult, ControllerStatus

N_JOINTS = 6


def scaled_wall_clock(time_scale: float = 1.0) -> Callable[[], float]:
    """A clock in simulated seconds: ``time_scale`` times the wall time since its creation."""
    t0 = time.monotonic()
    return lambda: (time.monotonic() - t0) * time_scale


@dataclass
class _Motion:
    start_rad: np.ndarray
    target_rad: np.ndarray
    t_start: float
    duration_s: float


class SimulatedArm:
    """Joint-space state of a simulated arm and the controller rules around it.

    Args:
        limits_rad: (6, 2) joint limits the *controller* enforces (the robot's own).
        q0_rad: (6,) starting joint position (default zeros).
        clock: simulated-time clock in seconds (default: wall time x ``time_scale``).
        time_scale: used only when ``clock`` is None.
        settle_time_s: simulated seconds between arrival and in-position.
        joint_noise_deg: standard deviation of the Gaussian noise on joint readings.
        max_speed_deg_s: controller's own speed cap (commands above are clipped).
        seed: seed of the reading noise.
        remote_mode: whether the pendant starts in remote mode.
    """

    def __init__(self, limits_rad, *, q0_rad=None, clock: Callable[[], float] | None = None,
                 time_scale: float = 1.0, settle_time_s: float = 0.05, joint_noise_deg: float = 0.0,
                 max_speed_deg_s: float = 250.0, seed: int = 0, remote_mode: bool = True):
        self.limits_rad = np.array(limits_rad, dtype=float)
        self.clock = clock if clock is not None else scaled_wall_clock(time_scale)
        self.settle_time_s = float(settle_time_s)
        self.joint_noise_deg = float(joint_noise_deg)
        self.max_speed_deg_s = float(max_speed_deg_s)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        q0 = np.zeros(N_JOINTS) if q0_rad is None else np.array(q0_rad, dtype=float)
        self._motion = _Motion(q0, q0.copy(), self.clock() - 1e9, 0.0)
        self._fault_code = 0
        self._estop = False
        self._remote = bool(remote_mode)
        self.command_log: list[tuple[str, tuple]] = []
        """Every command the arm received: ("move", (q_deg tuple, speed)), ("stop", ()), ..."""

    # --- state ----------------------------------------------------------------------

    def true_joints(self) -> np.ndarray:
        """(6,) rad: where the joints really are now (no reading noise)."""
        with self._lock:
            m = self._motion
            if m.duration_s <= 0:
                return m.target_rad.copy()
            s = np.clip((self.clock() - m.t_start) / m.duration_s, 0.0, 1.0)
            return m.start_rad + s * (m.target_rad - m.start_rad)

    def read_joints_deg(self) -> np.ndarray:
        """(6,) deg: the joint reading the controller reports (true + reading noise)."""
        q = np.rad2deg(self.true_joints())
        if self.joint_noise_deg > 0:
            with self._lock:
                q = q + self._rng.normal(0.0, self.joint_noise_deg, N_JOINTS)
        return q

    def status(self) -> ControllerStatus:
        with self._lock:
            m = self._motion
            elapsed = self.clock() - m.t_start
            halted = self._estop or self._fault_code != 0
            moving = not halted and elapsed < m.duration_s
            in_pos = not halted and elapsed >= m.duration_s + self.settle_time_s
            return ControllerStatus(ready=not halted and self._remote, moving=moving,
                                    in_position=in_pos, fault=self._fault_code != 0,
                                    fault_code=self._fault_code, estop=self._estop,
                                    remote_mode=self._remote)

    # --- commands (what a controller program does on a request) -----------------------

    def command_move(self, q_deg, speed_deg_s: float) -> CommandResult:
        """Start a synchronous joint move; returns why it was refused, or OK."""
        q = np.deg2rad(np.asarray(q_deg, dtype=float))
        with self._lock:
            self.command_log.append(("move", (tuple(float(v) for v in q_deg), float(speed_deg_s))))
            if self._estop:
                return CommandResult.ESTOP
            if self._fault_code:
                return CommandResult.FAULT
            if not self._remote:
                return CommandResult.NOT_REMOTE
            if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
                return CommandResult.BAD_VALUE
            if not (np.isfinite(speed_deg_s) and speed_deg_s > 0):
                return CommandResult.BAD_VALUE
            if np.any(q < self.limits_rad[:, 0] - 1e-9) or np.any(q > self.limits_rad[:, 1] + 1e-9):
                return CommandResult.OUT_OF_RANGE
            speed = np.deg2rad(min(float(speed_deg_s), self.max_speed_deg_s))
            start = self.true_joints()
            travel = float(np.max(np.abs(q - start)))
            self._motion = _Motion(start, q, self.clock(), travel / speed)
            return CommandResult.OK

    def command_stop(self) -> CommandResult:
        """Halt where the arm is now (always accepted)."""
        with self._lock:
            self.command_log.append(("stop", ()))
            self._halt()
            return CommandResult.OK

    def command_reset_fault(self) -> CommandResult:
        with self._lock:
            self.command_log.append(("reset_fault", ()))
            if self._estop:
                return CommandResult.ESTOP
            self._fault_code = 0
            return CommandResult.OK

    def _halt(self) -> None:
        q = self.true_joints()
        self._motion = _Motion(q, q.copy(), self.clock() - 1e9, 0.0)

    @property
    def move_count(self) -> int:
        return sum(1 for kind, _ in self.command_log if kind == "move")

    # --- test-only hooks -----------------------------------------------------------

    def sim_inject_fault(self, code: int) -> None:
        """Raise controller fault ``code`` (non-zero): the arm halts where it is."""
        if not code:
            raise ValueError("a fault code is non-zero")
        with self._lock:
            self._halt()
            self._fault_code = int(code)

    def sim_clear_fault(self) -> None:
        with self._lock:
            self._fault_code = 0

    def sim_press_estop(self) -> None:
        """Press the emergency stop: the arm halts; moves are refused until released."""
        with self._lock:
            self._halt()
            self._estop = True

    def sim_release_estop(self) -> None:
        with self._lock:
            self._estop = False

    def sim_set_remote_mode(self, remote: bool) -> None:
        with self._lock:
            self._remote = bool(remote)

    def sim_set_joints(self, q_rad) -> None:
        """Teleport the arm (setup only)."""
        q = np.array(q_rad, dtype=float)
        with self._lock:
            self._motion = _Motion(q, q.copy(), self.clock() - 1e9, 0.0)
