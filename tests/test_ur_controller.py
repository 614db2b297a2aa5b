"""What only the ``ur`` backend has, against the simulated UR controller on loopback sockets
(ephemeral ports): exact double-precision joints, protocol negotiation, recipes the controller
refuses, a dropped link and a protective stop mid-move, the modes that forbid motion, what the
script interface received, the cell section, and the standalone ``armcal sim-controller --ur``.
The behaviour every backend shares is in test_controller_contract.py (``ur``, ``replay-ur``)."""

from __future__ import annotations

import ctypes
import os
import re
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.cell_config.errors import (
    ConfigError,
    ConnectionLostError,
    ControllerFault,
    DriverError,
    EmergencyStop,
    LimitViolation,
    ProtocolError,
)
from armcal.drivers.controller import rtde_protocol as rp
from armcal.drivers.controller import ur_script as us
from armcal.drivers.controller.base import SafetyLimits
from armcal.drivers.controller.ur_rtde import URController
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.ur_server import URSimServer

Q0_DEG = [12.345678901234, -33.000000000123, 7.5e-7, 0.0, 98.7654321, -170.123456789]


class ListRecorder:
    def __init__(self):
        self.events: list[tuple[str, dict, dict]] = []

    def record_controller(self, op, request, reply):
        self.events.append((op, request, reply))

    @property
    def ops(self) -> list[str]:
        return [op for op, _, _ in self.events]


@pytest.fixture
def arm(edv6007):
    limits = edv6007.limits.copy()
    limits[5] = np.deg2rad([-350, 350])
    return SimulatedArm(limits, q0_rad=np.deg2rad(Q0_DEG), time_scale=50.0)


@pytest.fixture
def limits(edv6007):
    lim = edv6007.limits.copy()
    lim[5] = np.deg2rad([-350, 350])
    return SafetyLimits(lim, max_speed_deg_s=30.0, max_step_deg=None, move_timeout_s=5.0,
                        max_acceleration_deg_s2=60.0)


def client(server: URSimServer, limits, **kw) -> URController:
    ports = {f"{name}_port": port for name, (_, port) in server.addresses.items()}
    opts = dict(limits=limits, timeout_s=0.5, ack_timeout_s=0.5, poll_period_s=0.002, reconnect_attempts=2,
                recorder=ListRecorder())
    opts.update(kw)
    return URController("127.0.0.1", **ports, **opts)


def test_joints_are_the_simulated_arms_to_1e_9_deg_and_the_handshake_is_recorded(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        q = np.rad2deg(c.read_joints())
        assert np.max(np.abs(q - arm.read_joints_deg())) < 1e-9
        op, request, info = c.recorder.events[0]
        assert op == "connect" and info["rtde_protocol"] == 2 and info["urcontrol"] == "5.11.1.108318"
        assert info["frequency_hz"] == 500.0 and "safety_status" in info["recipe"]
        st = c.status()
        assert st.ready and st.in_position and not st.moving and st.remote_mode
        reply = c.recorder.events[-1][2]
        assert reply["ur"]["robot_mode"] == rp.ROBOT_MODE_RUNNING and reply["ur"]["speed_scaling"] == 1.0


def test_a_move_is_one_program_with_the_capped_speed_and_acceleration(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        target = np.deg2rad([10.0, -20.0, 5.0, 0.0, 90.0, -160.0])
        assert c.move_joints(target, speed_deg_s=500.0) == 1
        st = c.wait_in_position()
        assert st.in_position and np.max(np.abs(np.rad2deg(c.read_joints() - target))) < 1e-9
        program = srv.scripts[-1]
        assert program == us.move_program(1, target, np.deg2rad(60.0), np.deg2rad(30.0), 24)
        assert srv.register(24) == srv.register(25) == 1
        c.stop()
        assert "stopj(" in srv.scripts[-1] and srv.register(24) == 2


def test_protocol_version_1_is_used_when_the_controller_offers_only_it(arm, limits):
    with URSimServer(arm, protocol_versions=(1,), controller_version=(3, 15, 7, 0)) as srv:
        with client(srv, limits) as c:
            info = c.recorder.events[0][2]
            assert info["rtde_protocol"] == 1 and info["frequency_hz"] == 125.0
            assert np.max(np.abs(np.rad2deg(c.read_joints()) - arm.read_joints_deg())) < 1e-9


def test_a_protocol_version_mismatch_is_a_clear_error_and_leaves_nothing_open(arm, limits):
    with URSimServer(arm, protocol_versions=(3,)) as srv:
        c = client(srv, limits)
        with pytest.raises(ProtocolError, match=r"accepts neither RTDE protocol version 2 nor 1"):
            c.connect()
        assert not c.connected and not c._socks
        op, _, reply = c.recorder.events[-1]
        assert op == "connect" and reply["error"]["type"] == "ProtocolError"


def test_an_unknown_recipe_field_is_named(arm, limits):
    with URSimServer(arm, missing_fields={"speed_scaling"}) as srv:
        c = client(srv, limits)
        with pytest.raises(ProtocolError, match=r"does not know the output field\(s\) speed_scaling \(NOT_FOUND\)"):
            c.connect()
        assert not c._socks and "speed_scaling" in c.recorder.events[-1][2]["error"]["message"]


def test_a_controller_without_safety_status_is_read_through_safety_mode(arm, limits):
    with URSimServer(arm, missing_fields={"safety_status"}) as srv, client(srv, limits) as c:
        assert "safety_mode" in c.recorder.events[0][2]["recipe"]
        assert c.status().ready


def test_an_output_frequency_above_the_controllers_is_refused_with_its_message(arm, limits):
    with URSimServer(arm, max_frequency_hz=125.0) as srv:
        c = client(srv, limits, frequency_hz=500.0)
        with pytest.raises(ProtocolError, match=r"refused the output recipe .*500 Hz is outside"):
            c.connect()


def test_a_link_dropped_mid_move_is_reopened_and_the_move_completes_with_every_op_recorded(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        # 20 s simulated, 0.4 s of wall time: still moving however long a loaded machine stalls here
        c.move_joints(np.deg2rad([40.0, -33.0, 0.0, 0.0, 98.0, -170.0]), speed_deg_s=2.0)
        assert c.status().moving
        srv.sim_drop_connection()
        st = c.wait_in_position()
        assert st.in_position and c.reconnects == 1
        assert len(arm.command_log) == 1                           # the move was not re-sent
        assert c.recorder.ops[-1] == "status" and "error" not in c.recorder.events[-1][2]


def test_a_controller_gone_mid_move_is_connection_lost_and_the_recording_keeps_it(arm, limits):
    srv = URSimServer(arm).start()
    try:
        c = client(srv, limits, sleep=lambda s: None).connect()
        c.move_joints(np.deg2rad([40.0, -33.0, 0.0, 0.0, 98.0, -170.0]), speed_deg_s=20.0)
    finally:
        srv.close()
    with pytest.raises(ConnectionLostError, match="2 reconnection attempts failed"):
        c.wait_in_position()
    op, _, reply = c.recorder.events[-1]
    assert op == "status" and reply["error"]["type"] == "ConnectionLostError"
    assert c.recorder.ops.count("move") == 1
    c.close()


def test_a_protective_stop_mid_move_stops_and_names_it(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        c.move_joints(np.deg2rad([40.0, -33.0, 0.0, 0.0, 98.0, -170.0]), speed_deg_s=2.0)  # 0.4 s wall
        assert c.status().moving
        srv.sim_protective_stop()
        with pytest.raises(ControllerFault, match="safety mode PROTECTIVE_STOP") as info:
            c.wait_in_position()
        assert info.value.code == rp.SAFETY_PROTECTIVE_STOP
        assert c.recorder.ops[-1] == "stop" and "stopj(" in srv.scripts[-1]    # stopj sent
        assert srv.messages == [] or "safety mode" in srv.messages[-1].text      # refused during the stop
        n = len(srv.scripts)
        with pytest.raises(ControllerFault):
            c.move_joints(np.deg2rad([20.0, -33.0, 0.0, 0.0, 98.0, -170.0]))
        assert len(srv.scripts) == n                                # refused before sending
        assert "Protective stop releasing" in _dashboard(srv, "unlock protective stop")
        c.move_joints(np.deg2rad([20.0, -33.0, 0.0, 0.0, 98.0, -170.0]))
        c.wait_in_position()


def test_an_estop_while_waiting_sends_stopj(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        c.move_joints(np.deg2rad([40.0, -33.0, 0.0, 0.0, 98.0, -170.0]), speed_deg_s=10.0)
        arm.sim_press_estop()
        with pytest.raises(EmergencyStop, match="ROBOT_EMERGENCY_STOP"):
            c.wait_in_position()
        assert "stopj(" in srv.scripts[-1]


@pytest.mark.parametrize("setup, match", [
    (lambda srv: srv.arm.sim_set_remote_mode(False), "not in remote mode"),
    (lambda srv: srv.sim_set_robot_mode(5), "robot mode IDLE, not RUNNING"),
])
def test_no_program_is_sent_outside_remote_control_and_normal_mode(arm, limits, setup, match):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        setup(srv)
        with pytest.raises(DriverError, match=match):
            c.move_joints(np.deg2rad([13.0, -33.0, 0.0, 0.0, 98.0, -170.0]))
        assert srv.scripts == [] and arm.move_count == 0


def test_reduced_mode_moves(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        srv.sim_set_reduced(True)
        c.move_joints(np.deg2rad([13.0, -33.0, 0.0, 0.0, 98.0, -170.0]))
        assert "REDUCED" in c.wait_in_position().detail


def test_targets_outside_the_limits_never_reach_the_script_interface(arm, limits):
    with URSimServer(arm) as srv, client(srv, limits) as c:
        with pytest.raises(LimitViolation, match="joint 2 .*outside its limits"):
            c.move_joints(np.deg2rad([0, 170.0, 0, 0, 0, 0]))
        # a request that does not come through the base class's checks is checked again
        with pytest.raises(LimitViolation, match="ur: joint 2 target 170.000 deg is outside"):
            c._raw_move({"joints_deg": [0, 170.0, 0, 0, 0, 0], "speed_deg_s": 10.0})
        with pytest.raises(LimitViolation, match="ur: speed 100.0 deg/s"):
            c._raw_move({"joints_deg": [0, 0, 0, 0, 0, 0], "speed_deg_s": 100.0})
        assert srv.scripts == [] and arm.command_log == []


def test_a_program_the_controller_does_not_know_runs_nothing_and_is_answered(arm):
    with URSimServer(arm) as srv:
        with socket.create_connection(srv.addresses["script"], timeout=2.0) as s:
            s.sendall(b"movel(p[0.1, 0, 0.3, 0, 3.14, 0])\n")
            data = b""
            while not us.split_secondary(data)[0]:
                data += s.recv(4096)
        message = us.decode_robot_message(us.split_secondary(data)[0][0][1])
        assert message.kind == us.RM_RUNTIME_EXCEPTION and message.text.startswith("syntax_error_on_line:1:")
        assert arm.command_log == [] and srv.scripts == ["movel(p[0.1, 0, 0.3, 0, 3.14, 0])\n"]


def test_a_controller_without_the_remote_query_has_no_local_mode(arm, limits):
    with URSimServer(arm) as srv:
        srv._dashboard_answers = None
        original = srv._dashboard
        srv._dashboard = lambda cmd: "could not understand: 'is in remote control'" \
            if cmd == "is in remote control" else original(cmd)
        with client(srv, limits) as c:
            assert c.status().remote_mode


def _dashboard(srv: URSimServer, command: str) -> str:
    with socket.create_connection(srv.addresses["dashboard"], timeout=2.0) as s:
        f = s.makefile("rwb")
        assert f.readline().startswith(b"Connected")
        f.write(command.encode() + b"\n")
        f.flush()
        return f.readline().decode().strip()


def test_the_dashboard_reports_the_modes(arm):
    with URSimServer(arm) as srv:
        assert _dashboard(srv, "is in remote control") == "true"
        assert _dashboard(srv, "robotmode") == "Robotmode: RUNNING"
        assert _dashboard(srv, "safetystatus") == "Safetystatus: NORMAL"
        assert _dashboard(srv, "hello") == "could not understand: 'hello'"
        assert _dashboard(srv, "power off") == "Powering off"
        assert _dashboard(srv, "robotmode") == "Robotmode: POWER_OFF"
        assert _dashboard(srv, "power on") == "Powering on" and _dashboard(srv, "brake release") == "Brake releasing"
        assert _dashboard(srv, "robotmode") == "Robotmode: RUNNING"


def _ur_cell(**controller) -> dict:
    return {"controller": {"backend": "ur", "host": "192.168.0.20", **controller},
            "safety": {"max_joint_speed_deg_s": 20.0, "max_joint_acceleration_deg_s2": 50.0}}


def test_the_cell_section(edv6007):
    from armcal.drivers.cell import open_controller, parse_cell

    c = open_controller(parse_cell(_ur_cell(frequency_hz=250, acceleration_deg_s2=80), "ur.yaml"), robot=edv6007,
                        connect=False)
    assert isinstance(c, URController) and c.ports == {"rtde": 30004, "script": 30002, "dashboard": 29999}
    assert c.frequency_hz == 250.0 and c.acceleration_deg_s2 == 50.0      # capped by the safety section
    with pytest.raises(ConfigError, match=r"ur.yaml: controller.port: unknown key"):
        parse_cell(_ur_cell(port=502), "ur.yaml")
    with pytest.raises(ConfigError, match=r"ur.yaml: controller.frequency_hz: expected a number <= 500"):
        parse_cell(_ur_cell(frequency_hz=1000), "ur.yaml")
    with pytest.raises(ConfigError, match=r"ur.yaml: controller.ack_register: expected an integer <= 46"):
        parse_cell(_ur_cell(ack_register=47), "ur.yaml")
    with pytest.raises(ConfigError, match=r"ur.yaml: controller.host: missing"):
        parse_cell({"controller": {"backend": "ur"}, "safety": {"max_joint_speed_deg_s": 5}}, "ur.yaml")


def _stopped_or_why(proc: subprocess.Popen, timeout_s: float) -> tuple[str, str]:
    """The (stdout, stderr) of a child told to stop; if it has not ended within ``timeout_s``,
    an AssertionError with its signal state (/proc: pending, blocked, ignored, caught) and every
    thread's Python stack (the child runs with faulthandler, which SIGABRT makes print them)."""
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        with open(f"/proc/{proc.pid}/status") as f:
            state = [line.strip() for line in f if line.startswith(("SigQ", "SigPnd", "ShdPnd", "SigBlk",
                                                                   "SigIgn", "SigCgt", "Threads"))]
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate()
        raise AssertionError(f"still running {timeout_s:g} s after it was told to stop; {state}; "
                             f"{err[-8000:]}") from None


def test_sim_controller_ur_prints_its_ports_and_serves_them(tmp_path, sigint_as_in_a_terminal):
    cell = str(CELL_CONFIG_ROOT / "cells" / "sim-edv6007-ur.yaml")
    proc = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "armcal.tools.cli", "sim-controller",
                             "--cell", cell, "--ur-ports", "0,0,0", "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_in_a_terminal)
    try:
        ports = {}
        for line in proc.stdout:
            m = re.fullmatch(r"(rtde|script|dashboard) 127\.0\.0\.1:(\d+)\n", line)
            if m:
                ports[m.group(1)] = int(m.group(2))
            if line.startswith("joints:"):
                break
        assert set(ports) == {"rtde", "script", "dashboard"}, proc.stderr.read()
        with socket.create_connection(("127.0.0.1", ports["dashboard"]), timeout=5.0) as s, \
                s.makefile("rwb") as f:                 # closed with the socket, whatever fails
            assert f.readline().startswith(b"Connected")
            f.write(b"robotmode\n")
            f.flush()
            assert f.readline() == b"Robotmode: RUNNING\n"
        proc.send_signal(signal.SIGINT)
        _, err = _stopped_or_why(proc, 20)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


TGKILL = {"x86_64": 234, "aarch64": 131}
"""Linux's tgkill(2) syscall number: a signal to one thread of another process."""


def test_sim_controller_stops_on_a_ctrl_c_the_kernel_gives_a_server_thread(tmp_path, sigint_as_in_a_terminal):
    """The kernel may deliver a process's SIGINT to any of its threads; Python then runs the
    handler when the main thread next runs. Sent here to a server thread on purpose: the
    standalone simulator stops at once, not when its --duration runs out (it once blocked in
    one wait of the whole duration, and a loaded test run timed out on it)."""
    cell = str(CELL_CONFIG_ROOT / "cells" / "sim-edv6007-ur.yaml")
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell", cell,
                             "--ur-ports", "0,0,0", "--duration", "120"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_in_a_terminal)
    try:
        for line in proc.stdout:
            if line.startswith("joints:"):
                break
        threads = [int(t) for t in os.listdir(f"/proc/{proc.pid}/task") if int(t) != proc.pid]
        assert threads, "the simulator serves from threads of its own"
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.syscall(TGKILL[os.uname().machine], proc.pid, threads[0], signal.SIGINT) == 0, ctypes.get_errno()
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "stopped" in out, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize("ports, match", [("30004,30002", "expected RTDE,SCRIPT,DASHBOARD"),
                                          ("1,1,2", "the three ports must differ"),
                                          ("1,2,70000", "expected RTDE,SCRIPT,DASHBOARD")])
def test_sim_controller_refuses_bad_ur_ports(ports, match, capsys):
    from armcal.tools.sim_controller import main

    cell = str(CELL_CONFIG_ROOT / "cells" / "sim-edv6007-ur.yaml")
    assert main(["--cell", cell, "--ur-ports", ports]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--ur-ports '{ports}': {match}" in err


@pytest.mark.parametrize("name", ["sim-edv6007-ur", "sim-ur10e-rtde"])
def test_armcal_run_on_a_ur_cell_goes_through_the_preflight_on_the_simulated_ur(name, run_to_confirmation, tmp_path):
    said, moves = run_to_confirmation(CELL_CONFIG_ROOT / "cells" / f"{name}.yaml", tmp_path / "session")
    assert re.match(r"simulated UR controller on rtde 127\.0\.0\.1:\d+, script 127\.0\.0\.1:\d+, "
                    r"dashboard 127\.0\.0\.1:\d+$", said[0])
    assert any("controller ready, remote mode" in line for line in said) and moves == 0
