"""One contract, every controller backend: what RobotController promises, through each wire.

The live backends run against the simulated controller on real transports: ``modbus_tcp`` on
a loopback Modbus/TCP server, ``serial`` on a pseudo-terminal, ``ur`` on the simulated UR's
RTDE, script and dashboard sockets. ``replay`` runs the same test body twice: first live on
Modbus/TCP while a SessionRecorder records it, then on the replay backend built from that
recording by ``open_controller(..., replayer=...)``; the body must pass both times and the
replay must consume the whole recording. ``replay-ur`` does the same over a live ``ur`` run. Actions on the simulated
arm (pressing the e-stop, injecting a fault) happen in the live run only: in the replay the
recording holds their effect.

Backend-specific behaviour (register encoding, line framing, checksums, the watchdog) stays
in test_modbus_controller.py and test_serial_controller.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from armcal.cell_config.errors import (
    ConnectionLostError,
    ControllerFault,
    DriverError,
    DriverTimeoutError,
    EmergencyStop,
    LimitViolation,
    ProtocolError,
)
from armcal.drivers.controller.base import RobotController, SafetyLimits
from armcal.drivers.controller.line_protocol import load_line_protocol
from armcal.drivers.controller.modbus_map import load_register_map
from armcal.drivers.controller.modbus_tcp import ModbusTcpController
from armcal.drivers.controller.serial_line import SerialController
from armcal.drivers.controller.ur_rtde import URController
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.modbus_server import ModbusSimServer
from armcal.drivers.sim.serial_server import SerialSimServer
from armcal.drivers.sim.ur_server import URSimServer

SAFETY = {"max_joint_speed_deg_s": 30.0, "max_step_deg": 45.0, "move_timeout_s": 5.0}
LIVE = ["modbus_tcp", "serial", "ur"]
EVERY = LIVE + ["replay", "replay-ur"]


class ListRecorder:
    """Keeps every op in memory; forwards to a session recorder when one is given."""

    def __init__(self, forward=None):
        self.events: list[tuple[str, dict, dict]] = []
        self.forward = forward

    def record_controller(self, op, request, reply):
        self.events.append((op, request, reply))
        if self.forward is not None:
            self.forward.record_controller(op, request, reply)

    @property
    def ops(self) -> list[str]:
        return [op for op, _, _ in self.events]


def _move_key(joints_deg, speed) -> tuple:
    return tuple(float(v) for v in np.round(joints_deg, 3)), float(speed)


class Live:
    """A live backend against its simulated controller; ``make`` builds an unconnected client."""

    def __init__(self, backend: str, edv6007, tmp_path, forward=None):
        self.backend = backend
        self.robot = edv6007
        self.forward = forward
        self.arm = SimulatedArm(edv6007.limits, time_scale=50.0, settle_time_s=0.05)
        self.limits = SafetyLimits(edv6007.limits, max_speed_deg_s=30.0, max_step_deg=45.0, move_timeout_s=5.0)
        if backend == "modbus_tcp":
            self.rmap = load_register_map("controllers/default-modbus.yaml")
            self.server = ModbusSimServer(self.arm, self.rmap, port=0).start()
        elif backend == "ur":
            self.server = URSimServer(self.arm).start()
        else:
            self.proto = load_line_protocol("controllers/default-serial.yaml")
            self.server = SerialSimServer(self.arm, self.proto, link=tmp_path / "tty").start()

    def close(self) -> None:
        self.server.close()

    def make(self, **kw) -> RobotController:
        opts = dict(limits=self.limits, robot_max_speed_rad_s=self.robot.max_speed, timeout_s=0.3, retries=1,
                    reconnect_attempts=2, poll_period_s=0.005, recorder=ListRecorder(self.forward))
        opts.update(kw)
        if self.backend == "modbus_tcp":
            return ModbusTcpController(*self.server.address, self.rmap, ack_timeout_s=1.0, **opts)
        if self.backend == "ur":
            opts.pop("retries")
            ports = {f"{name}_port": port for name, (_, port) in self.server.addresses.items()}
            return URController("127.0.0.1", ack_timeout_s=0.3, **ports, **opts)
        return SerialController(self.server.device, self.proto, **opts)

    def make_absent(self) -> RobotController:
        """A client of a device that is not there."""
        if self.backend == "modbus_tcp":
            with ModbusSimServer(self.arm, self.rmap, port=0) as gone:
                port = gone.address[1]
            return ModbusTcpController("127.0.0.1", port, self.rmap, limits=self.limits, timeout_s=0.2)
        if self.backend == "ur":
            with URSimServer(self.arm) as gone:
                ports = {f"{name}_port": port for name, (_, port) in gone.addresses.items()}
            return URController("127.0.0.1", limits=self.limits, timeout_s=0.2, **ports)
        return SerialController(str(self.server.device) + "-absent", self.proto, limits=self.limits)

    # what reached the controller
    def moves(self) -> list[tuple]:
        return [_move_key(*args) for kind, args in self.arm.command_log if kind == "move"]

    def last_command(self) -> str | None:
        if self.backend == "ur":     # what was sent: a real UR runs no program during a safety stop
            scripts = self.server.scripts
            return None if not scripts else "stop" if "stopj(" in scripts[-1] else "move"
        return self.arm.command_log[-1][0] if self.arm.command_log else None

    def requests(self) -> int:
        if self.backend == "ur":     # RTDE streams by itself: count what the driver asked for
            return len(self.server.scripts) + len(self.server.dashboard_commands)
        return self.server.request_count if self.backend == "modbus_tcp" else len(self.server.requests)

    def fault_code(self, code: int) -> int:
        """The code a controller reports for an injected fault ``code`` (UR: its safety mode FAULT)."""
        return 9 if self.backend == "ur" else code

    # the world
    def press_estop(self) -> None:
        self.arm.sim_press_estop()

    def release_estop(self) -> None:
        self.arm.sim_release_estop()

    def inject_fault(self, code: int) -> None:
        self.arm.sim_inject_fault(code)

    def set_remote_mode(self, on: bool) -> None:
        self.arm.sim_set_remote_mode(on)

    # link faults
    def drop_connection(self) -> None:
        self.server.sim_drop_connection()

    def drop_next_move(self, *, after_apply: bool) -> None:
        if self.backend == "modbus_tcp":
            self.server.sim_drop_on_next_write(after_apply=after_apply)
        else:
            self.server.sim_drop_on_next_move(after_apply=after_apply)

    def fail_next_replies(self, n: int) -> None:
        if self.backend == "modbus_tcp":
            from pymodbus.constants import ExcCodes

            self.server.sim_exception_next(ExcCodes.DEVICE_BUSY, n=n)
        elif self.backend == "ur":
            self.server.sim_stall_dashboard(n)
        else:
            self.server.sim_stall_next(n)

    @staticmethod
    def link_open(c: RobotController) -> bool:
        if isinstance(c, URController):
            return bool(c._socks)
        return (c._client if isinstance(c, ModbusTcpController) else c._port) is not None


class Replay:
    """The replay backend over a recording of the same body; world actions are in the recording."""

    def __init__(self, replayer, edv6007, live_fault_code=lambda code: code):
        self.replayer = replayer
        self.robot = edv6007
        self.live_fault_code = live_fault_code

    def make(self, **kw) -> RobotController:
        from armcal.drivers.cell import open_controller, parse_cell

        # the live section as a recorded cell holds it (a valid one: the cell is parsed whole)
        cell = {"controller": {"backend": "modbus_tcp", "host": "192.0.2.1"}, "safety": dict(SAFETY)}
        return open_controller(parse_cell(cell, "contract-cell.yaml"), robot=self.robot, replayer=self.replayer,
                               recorder=ListRecorder(), connect=False)

    def _served(self) -> list[dict]:
        return [e for e in self.replayer.bridge[:self.replayer.position] if e["kind"] == "controller"]

    def moves(self) -> list[tuple]:
        return [_move_key(e["request"]["joints_deg"], e["request"]["speed_deg_s"])
                for e in self._served() if e["op"] == "move" and "error" not in e["reply"]]

    def last_command(self) -> str | None:
        cmds = [e["op"] for e in self._served() if e["op"] in ("move", "stop")]
        return cmds[-1] if cmds else None

    def requests(self) -> int:
        return self.replayer.position

    def press_estop(self) -> None:
        pass

    def release_estop(self) -> None:
        pass

    def inject_fault(self, code: int) -> None:
        pass

    def set_remote_mode(self, on: bool) -> None:
        pass

    def fault_code(self, code: int) -> int:
        return self.live_fault_code(code)


@pytest.fixture
def run(request, edv6007, tmp_path):
    """``run(body)``: body(h) on the backend of this parametrisation (replay: live, then replayed)."""
    backend = request.param

    def go(body):
        if not backend.startswith("replay"):
            h = Live(backend, edv6007, tmp_path)
            try:
                body(h)
            finally:
                h.close()
            return
        from armcal.drivers.session import SessionReader, SessionRecorder
        from armcal.drivers.session.replay import SessionReplayer

        rec = SessionRecorder.create(tmp_path / "session", {"name": "contract", "safety": dict(SAFETY)},
                                     fsync="never")
        live = Live("ur" if backend == "replay-ur" else "modbus_tcp", edv6007, tmp_path, forward=rec)
        try:
            body(live)
        finally:
            live.close()
            rec.close()
        replayer = SessionReplayer(SessionReader(tmp_path / "session"))
        assert replayer.remaining_bridge_events() > 0
        body(Replay(replayer, edv6007, live.fault_code))
        assert replayer.at_end, f"replay left {replayer.remaining_bridge_events()} recorded events unasked"

    return go


def contract(backends: list[str]):
    """Make ``body(h)`` a test run on each of ``backends`` (the fixture ``run`` does it)."""
    def make_test(body):
        def test(run):
            run(body)
        test.__name__, test.__doc__ = body.__name__, body.__doc__
        return pytest.mark.parametrize("run", backends, indirect=True)(test)
    return make_test


every = contract(EVERY)
live_only = contract(LIVE)


@every
def test_move_read_back_and_sequence_numbers(h):
    with h.make() as c:
        assert np.allclose(c.read_joints(), 0.0)
        st = c.status()
        assert st.ready and st.remote_mode and st.in_position and not st.fault and not st.estop
        target = np.deg2rad([10.0, -5.0, 3.25, 0.0, 12.5, -20.0])
        assert c.move_joints(target, speed_fraction=0.5) == 1
        assert h.moves() == [_move_key(np.rad2deg(target), 15.0)]
        st = c.wait_in_position()
        assert st.in_position and not st.moving
        assert np.allclose(np.rad2deg(c.read_joints()), np.rad2deg(target), atol=5e-4)
        assert c.move_joints(target * 0.5) == 2
        c.wait_in_position()
        ops = c.recorder.ops
        assert ops[:4] == ["connect", "read_joints", "status", "status"] and ops.count("move") == 2
        move_req = [req for op, req, _ in c.recorder.events if op == "move"][0]
        assert move_req["joints_deg"] == pytest.approx(np.rad2deg(target).tolist())
        assert move_req["speed_deg_s"] == 15.0
    assert not c.connected


@every
def test_speed_is_capped_at_the_cell_maximum(h):
    with h.make() as c:
        c.move_joints(np.deg2rad([5, 0, 0, 0, 0, 0]), speed_deg_s=1000.0)
        assert h.moves()[-1][1] == 30.0
        c.wait_in_position()


@every
def test_limits_steps_and_bad_speeds_are_refused_before_anything_is_sent(h):
    with h.make() as c:
        c.read_joints()
        sent = h.requests()
        with pytest.raises(LimitViolation, match="joint 2 .*outside its limits"):
            c.move_joints(np.deg2rad([0, 160.0, 0, 0, 0, 0]))
        with pytest.raises(LimitViolation, match="max_step_deg"):
            c.move_joints(np.deg2rad([50.0, 0, 0, 0, 0, 0]))
        with pytest.raises(LimitViolation, match="6 finite joint angles"):
            c.move_joints(np.array([0, np.nan, 0, 0, 0, 0]))
        with pytest.raises(LimitViolation, match="6 finite joint angles"):
            c.move_joints(np.zeros(5))
        with pytest.raises(LimitViolation, match="speed_fraction"):
            c.move_joints(np.zeros(6), speed_fraction=1.5)
        assert h.requests() == sent
        assert h.moves() == []


@every
def test_estop_during_a_move_raises_and_refuses_the_next_move_until_released(h):
    with h.make() as c:
        c.move_joints(np.deg2rad([40.0, 0, 0, 0, 0, 0]), speed_deg_s=10.0)   # 4 s simulated
        assert c.status().moving
        h.press_estop()
        with pytest.raises(EmergencyStop):
            c.wait_in_position()
        q_stop = float(np.rad2deg(c.read_joints()[0]))
        assert 0.0 < q_stop < 40.0
        n = len(h.moves())
        with pytest.raises(EmergencyStop):
            c.move_joints(np.deg2rad([q_stop + 1, 0, 0, 0, 0, 0]))
        assert len(h.moves()) == n                         # refused before sending
        h.release_estop()
        c.move_joints(np.deg2rad([q_stop + 1, 0, 0, 0, 0, 0]))
        c.wait_in_position()
        assert len(h.moves()) == n + 1


@every
def test_fault_during_a_move_stops_the_arm_and_raises_with_its_code(h):
    with h.make() as c:
        c.move_joints(np.deg2rad([0, 0, 30.0, 0, 0, 0]), speed_deg_s=10.0)
        h.inject_fault(1234)
        with pytest.raises(ControllerFault) as info:
            c.wait_in_position()
        assert info.value.code == h.fault_code(1234)
        assert h.last_command() == "stop"
        assert c.recorder.ops[-1] == "stop"


@every
def test_not_in_remote_mode_sends_nothing(h):
    h.set_remote_mode(False)
    with h.make() as c:
        with pytest.raises(DriverError, match="not in remote mode"):
            c.move_joints(np.deg2rad([1, 0, 0, 0, 0, 0]))
        assert h.moves() == []


@every
def test_wait_timeout_stops_the_arm(h):
    with h.make() as c:
        c.move_joints(np.deg2rad([30.0, 0, 0, 0, 0, 0]), speed_deg_s=1.0)   # 30 s simulated
        with pytest.raises(DriverTimeoutError, match="not in position"):
            c.wait_in_position(timeout_s=0.05)
        assert h.last_command() == "stop"
        assert not c.status().moving


@live_only
def test_a_dropped_link_is_reopened_then_given_up_when_the_device_is_gone(h):
    with h.make() as c:
        c.read_joints()
        h.drop_connection()
        assert np.allclose(c.read_joints(), 0.0)
        assert c.reconnects == 1
        h.close()
        with pytest.raises(ConnectionLostError, match="2 reconnection attempts failed"):
            c.read_joints()
        assert c.reconnects == 1


@live_only
def test_a_backoff_between_reconnection_attempts_goes_through_the_injected_sleep(h):
    slept: list[float] = []
    with h.make(reconnect_attempts=3, sleep=slept.append) as c:
        c.read_joints()
        h.close()
        with pytest.raises(ConnectionLostError, match="3 reconnection attempts failed"):
            c.read_joints()
    assert slept[-2:] == [0.05, 0.1]   # between the 3 attempts, doubling


@live_only
def test_a_move_lost_after_the_controller_took_it_is_confirmed_not_resent(h):
    with h.make() as c:
        c.read_joints()
        h.drop_next_move(after_apply=True)
        reply = c._raw_move({"joints_deg": [2.0, 0, 0, 0, 0, 0], "speed_deg_s": 20.0})
        assert reply == {"accepted": True, "result": 0, "seq": 1}
        assert len(h.moves()) == 1
        c.wait_in_position()
        assert np.allclose(np.rad2deg(c.read_joints()), [2, 0, 0, 0, 0, 0], atol=5e-4)


@live_only
def test_a_move_lost_before_the_controller_took_it_raises_and_is_not_resent(h):
    with h.make() as c:
        c.read_joints()
        h.drop_next_move(after_apply=False)
        with pytest.raises(ConnectionLostError, match=r"did not take \w+ seq 1 \(not re-sent\)"):
            c._raw_move({"joints_deg": [2.0, 0, 0, 0, 0, 0], "speed_deg_s": 20.0})
        assert h.moves() == []
        assert c.move_joints(np.deg2rad([2, 0, 0, 0, 0, 0])) == 1   # a fresh sequence number
        assert len(h.moves()) == 1
        c.wait_in_position()


@live_only
def test_an_absent_device_is_connection_lost(h):
    c = h.make_absent()
    with pytest.raises(ConnectionLostError, match="cannot (connect to|open)"):
        c.connect()
    assert not c.connected and not h.link_open(c)
    c.close()


@live_only
def test_a_failed_handshake_leaves_nothing_open(h):
    c = h.make()
    h.fail_next_replies(2)           # more than the read retries
    with pytest.raises((ProtocolError, DriverTimeoutError)):
        c.connect()
    assert not c.connected and not h.link_open(c)
    assert c.recorder.events[-1][0] == "connect" and "error" in c.recorder.events[-1][2]
    c.close()
