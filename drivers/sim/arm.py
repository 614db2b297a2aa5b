"""A simulated 6-axis arm: joint motion at limited speed, settling, faults, e-stop, noise.

This is the physics and the controller logic behind the simulated controller's servers
(:mod:`.modbus_server`, :mod:`.serial_server`); it knows nothing about wires. Motion is
evaluated lazily from a clock, so no thread runs it: a synchronous point-to-point move
(every joint starts and arrives together, the one with the longest travel at the
commanded speed, constant velocity) followed by ``settle_time_s`` before in-position.

Time: ``clock()`` returns simulated seconds. The default is wall time scaled by
``time_scale`` (20 makes a 1 s move take 50 ms), so tests and the demo run fast while the
drivers still see real sockets and real waits.

Motor and link: the servo brings each MOTOR exactly to the commanded angle, and the
controller reports the motor's encoder (rounded to ``ArmErrors.encoder_resolution_deg``,
plus the optional ``joint_noise_deg`` reading noise; the register map then quantises again).
The LINK, which is what moves the camera, is somewhere else (:class:`ArmErrors`)::

    q_link = q_motor + repeatability noise (drawn per move)
                     - backlash / 2 * sign(direction of the joint's last move)
                     + gravity deflection(q_motor)      (joints 2 and 3, from the world)

:meth:`SimulatedArm.true_joints` is the link, :meth:`SimulatedArm.read_joints_deg` what the
controller reports, so the errors are invisible to the joint readings, as on a real arm.

Where it differs from a real arm: no acceleration ramps, no following error, no dynamic
deflection while moving (the link errors are those of the arm at rest), backlash is the
same on every joint whatever the load (a real joint 2 under gravity mostly stays on one
flank), and the geometry error lives in :mod:`.world`, not here.

Determinism: every random draw is a function of the seed and the index of the move it belongs
to (:func:`move_draws`), never of how many times, or when, the arm was asked something. The
repeatability scatter of move m and the reading noise of every reading taken between move m
and move m + 1 come from ``default_rng([seed, ARM_DRAWS, stream, m])``: a controller that
polls its status more often under load, a refused move or a reading taken from another
thread change no draw, so two runs of the same cell see the same arm (tests/test_sim_arm.py).

Test-only hooks carry the ``sim_`` prefix (ophyd style) and are never used by drivers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from armcal.drivers.controller.base import CommandResult, ControllerStatus

N_JOINTS = 6
ARM_DRAWS = 0x41524D
"""The arm's key word in its draws' seeds (``[seed, ARM_DRAWS, stream, move]``): keeps them apart
from the world's and the camera's two-word keys (``[seed, 7]``, ``[seed, frame]``)."""
SCATTER_STREAM = 1
"""The repeatability scatter of a move."""
READING_STREAM = 2
"""The reading noise of the joint readings taken after a move."""
DEFAULT_LINK_MASSES_KG = (0.0, 12.0, 3.0, 6.0, 1.5, 1.0)
"""Lumped link masses of a 6 kg-payload arm of the EDV6007's size (upper arm 12 kg, elbow
3 kg, forearm 6 kg, wrist 1.5 + 1 kg); only their ratios matter for the deflection model."""


def scaled_wall_clock(time_scale: float = 1.0) -> Callable[[], float]:
    """A clock in simulated seconds: ``time_scale`` times the wall time since its creation."""
    t0 = time.monotonic()
    return lambda: (time.monotonic() - t0) * time_scale


def move_draws(seed: int, stream: int, move: int) -> np.random.Generator:
    """The generator of draw ``stream`` (:data:`SCATTER_STREAM`, :data:`READING_STREAM`) for
    move number ``move`` (accepted moves counted from 1; 0 before the first): a function of
    these three alone, whatever was drawn before."""
    return np.random.default_rng([int(seed), ARM_DRAWS, int(stream), int(move)])


def _per_joint(value, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(N_JOINTS, float(v))
    if v.shape != (N_JOINTS,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{name}: expected a non-negative number or {N_JOINTS} of them")
    return v


@dataclass(frozen=True)
class ArmErrors:
    """The simulated arm's non-geometric errors (docs/cell-format.md, ``simulation.arm``).

    repeatability_deg: sigma of the link's scatter about where it should be, per joint,
        drawn afresh for every move (from the seed and the move's number: :func:`move_draws`;
        ISO 9283 repeatability at joint level; the encoder does not see it).
    backlash_deg: (6,) full play per joint; the link lags the motor by half of it, on the
        side it came from (the direction of that joint's last move).
    encoder_resolution_deg: the reported joint angles are the motor's rounded to this
        (0: not rounded).
    gravity_compliance_deg: (6,) deflection of each joint when the arm beyond it is stretched
        out horizontally (the largest gravity torque it can see); the deflection in any pose
        is that times the gravity torque there over that maximum (:func:`gravity_torques`).
        Only joints 2 and 3 carry a torque worth modelling on a 6-axis arm.
    link_masses_kg: (6,) mass of link i lumped at the middle of its segment o_{i-1} -> o_i.
    payload_kg: mass at the flange (camera and mount).
    thermal_growth_ppm: growth of every link length (d and a) once warm.
    thermal_moves: warm-up time constant, in moves (growth = ppm * (1 - exp(-moves / this))).
    """

    repeatability_deg: float = 0.0
    backlash_deg: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    encoder_resolution_deg: float = 0.0
    gravity_compliance_deg: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    link_masses_kg: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_LINK_MASSES_KG))
    payload_kg: float = 1.0
    thermal_growth_ppm: float = 0.0
    thermal_moves: float = 100.0

    def __post_init__(self) -> None:
        for name in ("backlash_deg", "gravity_compliance_deg", "link_masses_kg"):
            object.__setattr__(self, name, _per_joint(getattr(self, name), name))
        for name in ("repeatability_deg", "encoder_resolution_deg", "payload_kg", "thermal_growth_ppm"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name}: expected a non-negative number")
        if not self.thermal_moves > 0:
            raise ValueError("thermal_moves: expected a positive number")

    @property
    def any_link_error(self) -> bool:
        return bool(self.repeatability_deg or self.backlash_deg.any() or self.gravity_compliance_deg.any())

    def thermal_fraction(self, moves: float) -> float:
        """How far the warm-up has got after ``moves`` moves (0 cold .. 1 warm)."""
        return float(1.0 - np.exp(-float(moves) / self.thermal_moves))

    def thermal_params(self, params: np.ndarray, fraction: float) -> np.ndarray:
        """(n, 5) MDH params with every length (d, a) grown by ``fraction`` of the warm growth."""
        out = np.array(params, dtype=float)
        out[:, 1:3] *= 1.0 + 1e-6 * self.thermal_growth_ppm * float(fraction)
        return out

    def gravity_deflection(self, params: np.ndarray, q_rad) -> np.ndarray:
        """(N, 6) or (6,) rad: the joints' gravity deflection at motor angles ``q_rad``."""
        q = np.asarray(q_rad, dtype=float)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        out = np.zeros_like(q)
        if self.gravity_compliance_deg.any():
            tau, tau_max = gravity_torques(params, q, self.link_masses_kg, self.payload_kg)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(tau_max > 0, tau / tau_max, 0.0)
            out = np.deg2rad(self.gravity_compliance_deg) * ratio
        return out[0] if single else out

    def summary(self) -> dict:
        return {"repeatability_deg": self.repeatability_deg, "backlash_deg": self.backlash_deg.tolist(),
                "encoder_resolution_deg": self.encoder_resolution_deg,
                "gravity_compliance_deg": self.gravity_compliance_deg.tolist(),
                "thermal_growth_ppm": self.thermal_growth_ppm, "thermal_moves": self.thermal_moves}


def gravity_torques(params: np.ndarray, q_rad: np.ndarray, link_masses_kg, payload_kg: float):
    """Static gravity torque about every joint axis, and its largest possible value.

    Joint i turns about z of frame i-1 through o_{i-1} (armcal's MDH: T_{i-1}_{i} starts with
    RotZ(q_i)); link i's mass sits at the middle of o_{i-1} -> o_i, the payload at the
    flange; gravity is -z of the base. Returns (tau (N, 6), tau_max (6,)), N*m: tau_i =
    z_{i-1} . sum_k>=i (p_k - o_{i-1}) x m_k g, and tau_max_i = g * sum_k>=i m_k * (length
    of the chain from o_{i-1} to p_k), the torque with everything beyond joint i stretched
    out horizontally. Lengths in mm inside, converted to m.
    """
    from armcal.calibration.kinematics import chain_frames

    R, o = chain_frames(params, np.atleast_2d(q_rad))            # (N, 7, 3, 3), (N, 7, 3)
    n = o.shape[1] - 1
    m = np.append(np.asarray(link_masses_kg, float), float(payload_kg))          # (n + 1,)
    p = np.concatenate([0.5 * (o[:, :-1] + o[:, 1:]), o[:, -1:]], axis=1)      # (N, n + 1, 3)
    g = np.array([0.0, 0.0, -9.81])
    seg = np.linalg.norm(np.diff(o[0], axis=0), axis=1)                         # (n,) mm
    tau = np.zeros((len(o), n))
    tau_max = np.zeros(n)
    for i in range(n):                       # joint i + 1: axis z_i through o_i
        arm = (p[:, i:] - o[:, i:i + 1]) * 1e-3                                 # (N, K, 3) m
        moment = np.cross(arm, m[i:, None] * g).sum(axis=1)                     # (N, 3)
        tau[:, i] = np.einsum("nj,nj->n", moment, R[:, i, :, 2])
        reach = np.concatenate([np.cumsum(seg[i:]) - 0.5 * seg[i:], [seg[i:].sum()]]) * 1e-3
        tau_max[i] = 9.81 * float(m[i:] @ reach)
    return tau, tau_max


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
        joint_noise_deg: standard deviation of the Gaussian noise on joint readings, drawn once
            per move (every reading between two moves carries the same noise, so the readings do
            not depend on how often the controller is polled).
        max_speed_deg_s: controller's own speed cap (commands above are clipped).
        seed: seed of every draw (:func:`move_draws`: the repeatability scatter and the reading
            noise, per move).
        remote_mode: whether the pendant starts in remote mode.
        errors: the link errors and the encoder (:class:`ArmErrors`; default none).
        deflection: q_motor (6,) rad -> (6,) rad gravity deflection of the links (the world
            supplies it from the true geometry); None for none.
    """

    def __init__(self, limits_rad, *, q0_rad=None, clock: Callable[[], float] | None = None,
                 time_scale: float = 1.0, settle_time_s: float = 0.05, joint_noise_deg: float = 0.0,
                 max_speed_deg_s: float = 250.0, seed: int = 0, remote_mode: bool = True,
                 errors: ArmErrors | None = None,
                 deflection: Callable[[np.ndarray], np.ndarray] | None = None):
        self.limits_rad = np.array(limits_rad, dtype=float)
        self.clock = clock if clock is not None else scaled_wall_clock(time_scale)
        self.settle_time_s = float(settle_time_s)
        self.joint_noise_deg = float(joint_noise_deg)
        self.max_speed_deg_s = float(max_speed_deg_s)
        self.seed = int(seed)
        self.errors = errors or ArmErrors()
        self.deflection = deflection
        self._reading_noise_deg: tuple[int, np.ndarray] | None = None   # (move, its reading noise)
        self._direction = np.ones(N_JOINTS)          # +1: the joint last moved positive
        self._scatter = np.zeros(N_JOINTS)           # rad, this move's repeatability draw
        self._moves = 0
        self._listeners: list[Callable[[], None]] = []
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
        """(6,) rad: where the LINKS really are now (motor + repeatability, backlash, gravity)."""
        return self._link(self.motor_joints())

    def settled_true_joints(self) -> np.ndarray:
        """(6,) rad: what :meth:`true_joints` will return once the current move has ended
        (bit for bit: the same arithmetic), for a camera that renders ahead of the arm."""
        with self._lock:
            m = self._motion
            if m.duration_s <= 0:
                q = m.target_rad.copy()
            else:
                q = m.start_rad + np.float64(1.0) * (m.target_rad - m.start_rad)
        return self._link(q)

    def _link(self, q: np.ndarray) -> np.ndarray:
        with self._lock:
            offset = self._scatter - 0.5 * np.deg2rad(self.errors.backlash_deg) * self._direction
        if self.deflection is not None:
            offset = offset + self.deflection(q)
        return q + offset

    def add_move_listener(self, listener: Callable[[], None]) -> None:
        """Call ``listener()`` (no arguments, from the commanding thread) after every accepted move."""
        self._listeners.append(listener)

    def remove_move_listener(self, listener: Callable[[], None]) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    @property
    def last_move_duration_s(self) -> float:
        """Simulated seconds the last accepted move takes from its command to its arrival
        (in-position follows ``settle_time_s`` later)."""
        with self._lock:
            return float(self._motion.duration_s)

    @property
    def moves_made(self) -> int:
        """Moves accepted so far (the thermal warm-up clock)."""
        return self._moves

    def motor_joints(self) -> np.ndarray:
        """(6,) rad: where the motors are now (the commanded trajectory; what the encoders see)."""
        with self._lock:
            m = self._motion
            if m.duration_s <= 0:
                return m.target_rad.copy()
            s = np.clip((self.clock() - m.t_start) / m.duration_s, 0.0, 1.0)
            return m.start_rad + s * (m.target_rad - m.start_rad)

    def motor_speeds_deg_s(self) -> np.ndarray:
        """(6,) deg/s: the motors' joint velocities now (constant during a move, else zero)."""
        with self._lock:
            m = self._motion
            if m.duration_s <= 0 or not 0.0 <= self.clock() - m.t_start < m.duration_s:
                return np.zeros(N_JOINTS)
            return np.rad2deg((m.target_rad - m.start_rad) / m.duration_s)

    def read_joints_deg(self) -> np.ndarray:
        """(6,) deg: the joint reading the controller reports: the motor's encoder (plus the
        optional reading noise), rounded to the encoder resolution."""
        q = np.rad2deg(self.motor_joints())
        if self.joint_noise_deg > 0:
            q = q + self._reading_noise()
        res = self.errors.encoder_resolution_deg
        return np.round(q / res) * res if res > 0 else q

    def _reading_noise(self) -> np.ndarray:
        """(6,) deg: the reading noise since the last move (drawn once per move)."""
        with self._lock:
            move = self._moves
            if self._reading_noise_deg is None or self._reading_noise_deg[0] != move:
                noise = move_draws(self.seed, READING_STREAM, move).normal(0.0, self.joint_noise_deg, N_JOINTS)
                self._reading_noise_deg = (move, noise)
            return self._reading_noise_deg[1]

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
        result = self._command_move(q_deg, speed_deg_s)
        if result == CommandResult.OK:
            for listener in list(self._listeners):
                listener()
        return result

    def _command_move(self, q_deg, speed_deg_s: float) -> CommandResult:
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
            start = self.motor_joints()
            travel = float(np.max(np.abs(q - start)))
            self._motion = _Motion(start, q, self.clock(), travel / speed)
            step = q - start
            self._direction = np.where(np.abs(step) > 1e-12, np.sign(step), self._direction)
            self._moves += 1
            if self.errors.repeatability_deg > 0:
                draws = move_draws(self.seed, SCATTER_STREAM, self._moves)
                self._scatter = np.deg2rad(draws.normal(0.0, self.errors.repeatability_deg, N_JOINTS))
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
        q = self.motor_joints()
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
