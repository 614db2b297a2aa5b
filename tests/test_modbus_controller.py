"""modbus_tcp backend against the simulated controller on a real loopback Modbus/TCP server.

What every backend promises is in test_controller_contract.py; this module holds what only
the Modbus/TCP backend has (register encoding, exception responses, the heartbeat and its
watchdog, the map file, the in-process simulator)."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes

from armcal.cell_config.errors import ConfigError, DriverTimeoutError, LimitViolation, ProtocolError
from armcal.drivers.controller.base import SafetyLimits
from armcal.drivers.controller.modbus_map import RegisterMap, load_register_map
from armcal.drivers.controller.modbus_tcp import ModbusTcpController
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.modbus_server import ModbusSimServer


class ListRecorder:
    def __init__(self):
        self.events = []

    def record_controller(self, op, request, reply):
        json.dumps([op, request, reply])          # the contract: plain JSON-able dicts
        self.events.append((op, request, reply))


@pytest.fixture
def rmap():
    return load_register_map("controllers/default-modbus.yaml")


@pytest.fixture
def arm(edv6007):
    return SimulatedArm(edv6007.limits, time_scale=50.0, settle_time_s=0.05)


@pytest.fixture
def server(arm, rmap):
    with ModbusSimServer(arm, rmap, port=0) as srv:
        yield srv


def make_controller(server, rmap, edv6007, **kw):
    limits = SafetyLimits(edv6007.limits, max_speed_deg_s=30.0, max_step_deg=45.0, move_timeout_s=5.0)
    opts = dict(timeout_s=0.3, retries=1, reconnect_attempts=2, ack_timeout_s=1.0, poll_period_s=0.005)
    opts.update(kw)
    return ModbusTcpController(*server.address, rmap, limits=limits,
                               robot_max_speed_rad_s=edv6007.max_speed, **opts)


@pytest.fixture
def ctrl(server, rmap, edv6007):
    c = make_controller(server, rmap, edv6007, recorder=ListRecorder())
    with c:
        yield c


def moves(arm):
    return [args for kind, args in arm.command_log if kind == "move"]


def test_register_encoding_is_what_the_map_documents(ctrl, server, rmap):
    """Decoded by hand (int32 high word first, millidegrees), not by the shared codec."""
    ctrl.move_joints(np.deg2rad([12.345, -1.0, 0, 0, 0, 0]))
    ctrl.wait_in_position()
    raw = ModbusTcpClient("127.0.0.1", port=server.address[1], timeout=1)
    try:
        assert raw.connect()
        regs = raw.read_input_registers(0, count=12, device_id=1).registers
        hold = raw.read_holding_registers(100, count=15, device_id=1).registers
    finally:
        raw.close()

    def int32(hi, lo):
        v = hi << 16 | lo
        return v - (1 << 32) if v & 0x80000000 else v

    assert int32(regs[0], regs[1]) == 12345
    assert int32(regs[2], regs[3]) == -1000
    assert int32(hold[0], hold[1]) == 12345
    assert hold[12] == 3000                  # speed 30 deg/s at 0.01 deg/s
    assert hold[13] == 1 and hold[14] == 1   # command move_joints, seq 1


def test_exception_response_is_a_protocol_error_and_a_move_is_not_resent(ctrl, server, arm):
    server.sim_exception_next(ExcCodes.ILLEGAL_ADDRESS)
    with pytest.raises(ProtocolError, match="exception 2 .ILLEGAL_ADDRESS"):
        ctrl.read_joints()
    assert np.allclose(ctrl.read_joints(), 0.0)      # the link survives
    ctrl.status()
    # Fail the command write itself (the status poll before it passes).
    real = server._on_write

    def fail_command_write(address, values):
        if address == 100:
            return ExcCodes.DEVICE_FAILURE
        return real(address, values)

    server._on_write = fail_command_write
    with pytest.raises(ProtocolError, match="DEVICE_FAILURE"):
        ctrl.move_joints(np.deg2rad([1, 0, 0, 0, 0, 0]))
    server._on_write = real
    assert moves(arm) == []
    assert ctrl.recorder.events[-1][2]["error"]["type"] == "ProtocolError"


def test_a_lost_heartbeat_write_is_simply_written_again(ctrl, server, arm):
    """The heartbeat is idempotent: unlike a motion command it may be re-sent."""
    ctrl.read_joints()
    server.sim_drop_on_next_write(after_apply=True)
    assert ctrl.status().ready
    assert ctrl.reconnects == 1 and moves(arm) == []


def test_timeout_then_read_retry(server, rmap, edv6007):
    with make_controller(server, rmap, edv6007, retries=0, timeout_s=0.15) as c:
        server.sim_stall_next(0.5)
        with pytest.raises(DriverTimeoutError, match="no answer"):
            c.read_joints()
        assert np.allclose(c.read_joints(), 0.0)     # fresh socket: the late answer is not taken
    with make_controller(server, rmap, edv6007, retries=1, timeout_s=0.15) as c:
        server.sim_stall_next(0.5)
        assert np.allclose(c.read_joints(), 0.0)     # one stalled answer, retried


def test_from_cell_reads_controller_and_safety(tmp_path, edv6007, server, arm):
    from armcal.drivers.cell import open_controller, parse_cell

    cell = {"controller": {"backend": "modbus_tcp", "host": "127.0.0.1", "port": server.address[1],
                           "map": "controllers/default-modbus.yaml", "timeout_s": 0.5},
            "safety": {"max_joint_speed_deg_s": 12, "max_step_deg": 10,
                       "joint_limits_deg": [[-10, 10]] * 6}}
    with open_controller(parse_cell(cell, str(tmp_path / "cell.yaml")), robot=edv6007) as c:
        assert c.limits.max_speed_deg_s == 12
        with pytest.raises(LimitViolation, match="outside its limits"):
            c.move_joints(np.deg2rad([11, 0, 0, 0, 0, 0]))
        c.move_joints(np.deg2rad([5, 0, 0, 0, 0, 0]))
        assert moves(arm)[-1][1] == 12.0
    bad = {**cell, "controller": {**cell["controller"], "prot": 1}}
    with pytest.raises(ConfigError, match="cell.yaml: controller.prot: unknown key"):
        parse_cell(bad, str(tmp_path / "cell.yaml"))       # refused when the cell is read


def test_register_map_validation_names_file_and_key(rmap):
    import copy

    from armcal.cell_config import load_yaml, resolve

    data = load_yaml(resolve("controllers/default-modbus.yaml"))
    broken = copy.deepcopy(data)
    del broken["fields"]["ack_seq"]
    with pytest.raises(ConfigError, match="m.yaml: fields.ack_seq: missing"):
        RegisterMap.from_dict(broken, "m.yaml")
    broken = copy.deepcopy(data)
    broken["fields"]["speed"]["address"] = 111
    with pytest.raises(ConfigError, match="overlaps joint_target"):
        RegisterMap.from_dict(broken, "m.yaml")
    broken = copy.deepcopy(data)
    broken["fields"]["joint_actual"]["dtype"] = "int64"
    with pytest.raises(ConfigError, match="fields.joint_actual.dtype: expected one of"):
        RegisterMap.from_dict(broken, "m.yaml")


def test_codec_word_order_and_float32():
    from armcal.drivers.controller.modbus_map import RegisterField

    big = RegisterField("x", "holding", 0, "float32", count=2, word_order="big")
    little = RegisterField("x", "holding", 0, "float32", count=2, word_order="little")
    rb, rl = big.encode([1.5, -2.25]), little.encode([1.5, -2.25])
    assert rb == [0x3FC0, 0x0000, 0xC010, 0x0000]
    assert rl == [0x0000, 0x3FC0, 0x0000, 0xC010]
    assert little.decode(rl) == [1.5, -2.25]
    i16 = RegisterField("y", "holding", 0, "int16", scale=0.001)
    with pytest.raises(ProtocolError, match="does not fit int16"):
        i16.encode([40.0])


def sim_cell_dict():
    from armcal.cell_config import ROOT, load_yaml

    path = ROOT / "cells" / "sim-edv6007.yaml"
    return load_yaml(path), str(path)


def test_in_process_sim_controller_for_the_shipped_cell(edv6007):
    """What `armcal run` does on the simulated cell: start the servers, talk to them for real."""
    from armcal.drivers.cell import open_controller, parse_cell
    from armcal.drivers.sim import start_sim_controller

    data, source = sim_cell_dict()
    data["controller"]["port"] = 15020
    cell = parse_cell(data, source)
    with start_sim_controller(cell, port=0) as sim:
        live = sim.controller_cell(cell)
        assert live.controller.options["port"] == sim.modbus_address[1] not in (0, 15020)
        assert cell.controller.options["port"] == 15020                 # the original is untouched
        recorder = ListRecorder()
        with open_controller(live, robot=edv6007, recorder=recorder) as c:
            q = np.deg2rad([5.0, 10.0, -10.0, 0.0, 20.0, 0.0])
            c.move_joints(q)
            c.wait_in_position()
            assert np.allclose(c.read_joints(), q, atol=1e-5)
            T = sim.world.T_board_cam()
            # the camera moves with the links, which the realistic cell's arm errors put a
            # few thousandths of a degree away from the reported joints
            q_link = sim.world.arm.true_joints()
            assert np.allclose(T, sim.world.T_board_cam_at(q_link), atol=1e-9)
            assert 0 < np.rad2deg(np.abs(q_link - q)).max() < 0.05
        assert [e[0] for e in recorder.events][:2] == ["connect", "read_joints"]


def test_sim_controller_command_line(capsys, tmp_path):
    from armcal.tools.sim_controller import main

    cell, source = sim_cell_dict()
    assert main(["--cell", source, "--modbus", "127.0.0.1:0", "--serial-link", str(tmp_path / "tty"),
                 "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"modbus: 127\.0\.0\.1:\d+", out) and "serial: /dev/pts/" in out and "stopped" in out
    assert not (tmp_path / "tty").exists()
    assert main(["--cell", source, "--modbus", "nohost", "--duration", "0"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "armcal sim-controller: error: --modbus 'nohost': expected HOST:PORT, e.g. 127.0.0.1:1502"]
    assert main(["--cell", "robots/edv6007.yaml"]) == 2
    assert "simulation: missing" in capsys.readouterr().err


def test_watchdog_stops_a_move_when_the_heartbeat_stalls(arm, rmap, edv6007):
    with ModbusSimServer(arm, rmap, port=0, watchdog_s=0.1) as srv:
        with make_controller(srv, rmap, edv6007) as c:
            c.move_joints(np.deg2rad([30.0, 0, 0, 0, 0, 0]), speed_deg_s=1.0)   # 30 s simulated
            assert c.status().moving
            deadline = time.monotonic() + 5.0
            while arm.command_log[-1][0] != "stop" and time.monotonic() < deadline:
                time.sleep(0.02)                  # the client stops sending heartbeats
            assert arm.command_log[-1][0] == "stop"
            assert not c.status().moving




def test_sim_controller_prints_no_pymodbus_frame_dumps_without_verbose(tmp_path, sigint_as_in_a_terminal):
    """A malformed frame sent to `armcal sim-controller` (a real process on loopback) is not
    echoed as pymodbus' ERROR line with its dump of the last frames (issue 23). The server is
    then stopped with Ctrl-C, after it has handled the frames, instead of serving on to the end
    of its --duration."""
    import signal
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell",
                             "cells/sim-edv6007-ideal.yaml", "--modbus", f"127.0.0.1:{port}",
                             "--duration", "60"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=sigint_as_in_a_terminal)
    try:
        assert proc.stdout is not None
        lines = []
        while not any(line.startswith("joints:") for line in lines):     # serving from here on
            line = proc.stdout.readline()
            assert line, f"sim-controller ended: {lines}"
            lines.append(line)
        with socket.create_connection(("127.0.0.1", port), timeout=5) as bad, \
                socket.create_connection(("127.0.0.1", port), timeout=5) as good:
            bad.sendall(b"\x00\x01\x00\x05\x00\x02\x01\x03")           # protocol id 5: invalid
            # a valid read on a second connection, sent after the bad frame reached the server's
            # socket: its reply comes from the same event loop once it has read the bad frame
            # (pymodbus answers nothing more on the bad frame's connection: a client times out)
            good.sendall(b"\x00\x02\x00\x00\x00\x06\x01\x03\x00\x00\x00\x01")
            reply = good.recv(64)
            assert reply[:2] == b"\x00\x02", reply
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    out = "".join(lines) + rest
    assert "modbus: 127.0.0.1" in out                                    # it did serve
    assert ">>>>>" not in out and "pymodbus" not in out, out


def test_a_real_cells_robot_time_is_the_wall_time_of_every_move(ctrl, arm):
    """What the routine's robot time is made of on a real cell: every accepted move as sent,
    and its wall time from the reply to arrival and on to in-position, parts of the time the
    caller spent in move_joints and wait_in_position."""
    import time

    targets = ([10.0, -5.0, 0, 0, 0, 0], [10.0, -5.0, 0, 0, 0, 3.0])
    t0 = time.monotonic()
    for q in targets:
        ctrl.move_joints(np.deg2rad(q), speed_deg_s=30.0)
        ctrl.wait_in_position()
    spent = time.monotonic() - t0
    assert np.allclose([q for q, _ in ctrl.moves_sent], [args[0] for args in moves(arm)], rtol=0, atol=1e-9)
    assert [s for _, s in ctrl.moves_sent] == [30.0, 30.0]
    walls = np.array(ctrl.move_wall_s)
    assert walls.shape == (2, 2) and np.all(walls >= 0) and walls.sum() <= spent
