"""RobotController's shared behaviour through a minimal in-memory backend: the chokepoint,
recording, error replies, and the safety checks before anything is sent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armcal.cell_config.errors import (
    ConfigError,
    ControllerFault,
    DriverError,
    DriverTimeoutError,
    EmergencyStop,
    LimitViolation,
    ProtocolError,
)
from armcal.drivers.controller.base import (
    RAW_OPS,
    ControllerStatus,
    RobotController,
    SafetyLimits,
    error_from_reply,
    error_reply,
)

IDLE = dict(ready=True, moving=False, in_position=True, fault=False, fault_code=0, estop=False,
            remote_mode=True)


class ScriptedController(RobotController):
    """Answers raw ops from lists; records every raw call."""

    backend = "scripted"

    def __init__(self, statuses=None, **kw):
        super().__init__(**kw)
        self.calls = []
        self.statuses = list(statuses or [])
        self.q = [0.0] * 6

    def _handshake(self):
        self.calls.append("connect")
        return {}

    def _close_link(self):
        self.calls.append("close")

    def _raw_read_joints(self, request):
        self.calls.append("read_joints")
        return {"joints_deg": list(self.q)}

    def _raw_status(self, request):
        self.calls.append("status")
        st = self.statuses.pop(0) if self.statuses else IDLE
        if isinstance(st, Exception):
            raise st
        return dict(st)

    def _raw_move(self, request):
        self.calls.append("move")
        return {"accepted": True, "result": 0, "seq": 7}

    def _raw_stop(self, request):
        self.calls.append("stop")
        return {"accepted": True, "result": 0}


class Recorder:
    def __init__(self):
        self.events = []

    def record_controller(self, op, request, reply):
        self.events.append(json.loads(json.dumps([op, request, reply])))


@pytest.fixture
def limits(edv6007):
    return SafetyLimits(edv6007.limits, max_speed_deg_s=30.0, max_step_deg=20.0, move_timeout_s=1.0)


def make(limits, **kw):
    return ScriptedController(limits=limits, recorder=Recorder(), poll_period_s=0.0, **kw)


def test_connect_close_idempotent_and_context_manager(limits):
    c = make(limits)
    with c:
        c.connect()
        assert c.connected
    c.close()
    assert c.calls == ["connect", "close"]


def test_every_op_goes_through_the_chokepoint_in_degrees(limits):
    c = make(limits)
    with c:
        c.q = [10.0, 0, 0, 0, 0, 0]
        assert c.read_joints()[0] == pytest.approx(np.deg2rad(10.0))
        c.move_joints(np.deg2rad([15.0, 0, 0, 0, 0, 0]), speed_deg_s=10.0)
        c.wait_in_position()
        c.stop()
    ops = [e[0] for e in c.recorder.events]
    assert ops == ["connect", "read_joints", "status", "move", "status", "stop"]
    assert set(ops) <= set(RAW_OPS)
    move = c.recorder.events[3]
    assert move[1] == {"joints_deg": pytest.approx([15.0, 0, 0, 0, 0, 0]), "speed_deg_s": 10.0}


def test_raw_errors_are_recorded_and_reraised(limits):
    c = make(limits, statuses=[ProtocolError("checksum")])
    c.connect()
    with pytest.raises(ProtocolError, match="checksum"):
        c.status()
    op, req, reply = c.recorder.events[-1]
    assert op == "status" and reply["error"]["type"] == "ProtocolError"
    # a replay backend can return the recorded reply; the base raises it
    exc = error_from_reply(error_reply(ControllerFault("f", 9)))
    assert isinstance(exc, ControllerFault) and exc.code == 9
    assert type(error_from_reply({"error": {"type": "NoSuchThing", "message": "x"}})).__name__ == "DriverError"


def test_step_check_uses_the_last_read_or_commanded_position(limits):
    c = make(limits)
    with c:
        c.move_joints(np.deg2rad([19.0, 0, 0, 0, 0, 0]))       # reads first: 19 from 0 is fine
        assert c.calls[:2] == ["connect", "read_joints"]
        n = len(c.calls)
        with pytest.raises(LimitViolation, match="joint 1 would move 21.000 deg"):
            c.move_joints(np.deg2rad([-2.0, 0, 0, 0, 0, 0]))   # 21 from the commanded 19
        assert len(c.calls) == n                               # nothing sent, not even a poll


def test_speed_cap_and_fraction(limits):
    c = make(limits)
    with c:
        assert c.check_move(np.zeros(6), speed_deg_s=100.0)[1] == 30.0
        assert c.check_move(np.zeros(6), speed_fraction=0.25)[1] == 7.5
        with pytest.raises(LimitViolation):
            c.check_move(np.zeros(6), speed_deg_s=-1.0)
        with pytest.raises(LimitViolation):
            c.check_move(np.zeros(6), speed_deg_s=1.0, speed_fraction=0.5)


def test_wait_in_position_polls_until_settled(limits):
    moving = dict(IDLE, moving=True, in_position=False)
    c = make(limits, statuses=[IDLE, moving, moving, dict(IDLE, in_position=False), IDLE])
    with c:
        c.move_joints(np.deg2rad([5.0, 0, 0, 0, 0, 0]))
        st = c.wait_in_position()
    assert isinstance(st, ControllerStatus) and st.in_position
    assert c.calls.count("status") == 5


def test_wait_raises_on_estop_and_fault_and_timeout(limits):
    c = make(limits, statuses=[dict(IDLE, estop=True, ready=False)])
    with c:
        with pytest.raises(EmergencyStop):
            c.wait_in_position()
    c = make(limits, statuses=[dict(IDLE, fault=True, fault_code=42)])
    with c:
        with pytest.raises(ControllerFault) as info:
            c.wait_in_position()
        assert info.value.code == 42 and c.calls[-1] == "stop"
    moving = dict(IDLE, moving=True, in_position=False)
    c = make(limits, statuses=[moving] * 1000)
    c.poll_period_s = 0.001
    with c:
        with pytest.raises(DriverTimeoutError):
            c.wait_in_position(timeout_s=0.02)
        assert c.calls[-1] == "stop"


def test_move_refused_on_estop_before_sending(limits):
    c = make(limits, statuses=[dict(IDLE, estop=True)])
    with c:
        c.read_joints()
        with pytest.raises(EmergencyStop):
            c.move_joints(np.zeros(6))
    assert "move" not in c.calls


def test_a_backend_without_its_request_hooks_is_refused_when_defined():
    with pytest.raises(TypeError, match="Half must implement _raw_move, _raw_stop"):
        class Half(RobotController):
            def _raw_read_joints(self, request):
                return {"joints_deg": [0.0] * 6}

            def _raw_status(self, request):
                return dict(IDLE)
    with pytest.raises(TypeError, match="RobotController is abstract"):
        RobotController(limits=None)


def test_not_connected_is_an_error(limits):
    c = make(limits)
    with pytest.raises(DriverError, match="controller is not connected"):
        c.read_joints()


def test_safety_section_parsing(edv6007):
    cell = {"safety": {"max_joint_speed_deg_s": 30, "max_step_deg": 45, "joint_limits_deg": None,
                       "move_timeout_s": 30}}
    from armcal.drivers.cell import parse_cell

    def limits(cell):
        return SafetyLimits.from_section(parse_cell(cell, "c.yaml").require_safety(), edv6007)

    lim = limits(cell)
    assert np.array_equal(lim.joint_limits_rad, edv6007.limits) and lim.max_step_deg == 45
    cell["safety"]["joint_limits_deg"] = [[-10, 10]] * 5 + [[10, -10]]
    with pytest.raises(ConfigError, match="c.yaml: safety.joint_limits_deg: row 5: expected .min, max."):
        limits(cell)
    cell["safety"]["joint_limits_deg"] = [[-200, 10]] + [[-10, 10]] * 5
    with pytest.raises(ConfigError, match="c.yaml: safety.joint_limits_deg: row 0: wider than the robot's own limits"):
        limits(cell)
    # with the robot in the cell, the parse itself refuses the wider limits
    with pytest.raises(ConfigError, match="c.yaml: safety.joint_limits_deg: row 0: wider than the robot's own limits"):
        parse_cell({**cell, "robot": "robots/edv6007.yaml"}, "c.yaml")
    del cell["safety"]["max_joint_speed_deg_s"]
    cell["safety"]["joint_limits_deg"] = None
    with pytest.raises(ConfigError, match="safety.max_joint_speed_deg_s: missing"):
        limits(cell)


@pytest.mark.parametrize("name", ["sim-edv6007", "example-real-modbus", "example-serial", "sim-edv6007-ur",
                                  "sim-ur10e-rtde"])
def test_shipped_cells_build_their_controller(name, edv6007, cell_config_root):
    from armcal.drivers.cell import load_cell, open_controller

    path = cell_config_root / "cells" / f"{name}.yaml"
    c = open_controller(load_cell(path), robot=edv6007, connect=False)
    assert not c.connected
    assert c.limits.max_speed_deg_s > 0 and np.all(c.limits.joint_limits_rad[:, 0] < 0)


def test_after_an_estop_the_next_move_reads_where_the_arm_halted(limits):
    c = make(limits, statuses=[IDLE, dict(IDLE, estop=True, ready=False)])
    with c:
        c.move_joints(np.deg2rad([10.0, 0, 0, 0, 0, 0]))
        with pytest.raises(EmergencyStop):
            c.wait_in_position()
        c.q = [4.0, 0, 0, 0, 0, 0]                 # halted on the way
        n = len(c.calls)
        with pytest.raises(LimitViolation, match="joint 1 would move 21.000 deg"):
            c.move_joints(np.deg2rad([25.0, 0, 0, 0, 0, 0]))   # fine from 10, not from 4
        assert c.calls[n:] == ["read_joints"]


@pytest.mark.parametrize("value", [2147483.647, -540.0])
def test_a_reading_no_arm_can_give_is_refused_at_the_driver(limits, value):
    """A joint reading a full turn past the limits (an int32's largest value in thousandths, a
    wrong word order) is a protocol error at read_joints itself, not left to the pre-flight."""
    c = make(limits)
    c.connect()
    c.q = [0.0, value, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(ProtocolError, match=r"joint 2 reads .* outside its limits"):
        c.read_joints()
    c.q = [0.0, 175.0, 0.0, 0.0, 0.0, 0.0]          # past a limit, but where an arm can stand
    assert np.rad2deg(c.read_joints())[1] == pytest.approx(175.0)
