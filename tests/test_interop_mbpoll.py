"""A third-party Modbus client (Debian's mbpoll) against the simulated controller, using only the
documented register map (docs/drivers-controller.md). Runs under `make test-interop`."""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT
from armcal.drivers.controller.modbus_map import load_register_map
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.modbus_server import ModbusSimServer

pytestmark = pytest.mark.interop


@pytest.fixture(scope="module")
def mbpoll():
    path = shutil.which("mbpoll")
    assert path, "mbpoll is not installed (Debian: apt-get install mbpoll)"
    return path


def run(mbpoll, port, *args):
    out = subprocess.run([mbpoll, "-m", "tcp", "-a", "1", "-0", "-o", "2", *args, "127.0.0.1", "-p", str(port)]
                         if "--" not in args else
                         [mbpoll, "-m", "tcp", "-a", "1", "-0", "-o", "2",
                          *args[:args.index("--")], "127.0.0.1", "-p", str(port), *args[args.index("--"):]],
                         capture_output=True, text=True, timeout=20)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def values(text):
    return {int(a): int(b) for a, b in re.findall(r"^\[(\d+)\]:\s+(-?\d+)", text, re.M)}


def read_joints_mdeg(mbpoll, port):
    got = values(run(mbpoll, port, "-r", "0", "-c", "6", "-t", "3:int", "-B", "-1"))
    return [got[a] for a in range(0, 12, 2)]


def test_mbpoll_reads_joints_and_drives_a_move(mbpoll, edv6007):
    arm = SimulatedArm(edv6007.limits, q0_rad=np.deg2rad([1.5, -2.25, 0, 0, 30, -45]),
                       time_scale=50.0, settle_time_s=0.01)
    rmap = load_register_map("controllers/default-modbus.yaml")
    with ModbusSimServer(arm, rmap, port=0) as srv:
        port = srv.address[1]
        assert read_joints_mdeg(mbpoll, port) == [1500, -2250, 0, 0, 30000, -45000]
        # targets (int32 mdeg, high word first), then speed/command/seq in one FC16 write
        run(mbpoll, port, "-r", "100", "-t", "4:int", "-B", "--", "10000", "-5000", "0", "0", "25000", "-40000")
        run(mbpoll, port, "-r", "112", "-t", "4", "--", "3000", "1", "1")
        ack = {}
        for _ in range(100):
            ack = values(run(mbpoll, port, "-r", "12", "-c", "5", "-t", "3", "-1"))
            if ack[14] == 1 and ack[12] & 0b100:
                break
            time.sleep(0.05)
        assert ack[14] == 1 and ack[15] == 0             # ack_seq echoed, accepted
        assert ack[12] & 0b100101 == 0b100101            # ready, in_position, remote_mode
        assert read_joints_mdeg(mbpoll, port) == [10000, -5000, 0, 0, 25000, -40000]
        assert arm.command_log[-1] == ("move", ((10.0, -5.0, 0.0, 0.0, 25.0, -40.0), 30.0))
        # a target outside the controller's limits is refused with ack_result 2
        run(mbpoll, port, "-r", "100", "-t", "4:int", "-B", "--", "0", "170000", "0", "0", "0", "0")
        run(mbpoll, port, "-r", "112", "-t", "4", "--", "3000", "1", "2")
        ack = values(run(mbpoll, port, "-r", "14", "-c", "2", "-t", "3", "-1"))
        assert ack == {14: 2, 15: 2}


def test_standalone_sim_controller_with_mbpoll(mbpoll, tmp_path, sigint_as_in_a_terminal):
    """`armcal sim-controller` as a user runs it; mbpoll talks to it; Ctrl-C stops it cleanly."""
    cell = str(CELL_CONFIG_ROOT / "cells" / "sim-edv6007.yaml")
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell", cell,
                             "--modbus", "127.0.0.1:0", "--serial-link", str(tmp_path / "tty"), "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_in_a_terminal)
    try:
        port = None
        for line in proc.stdout:
            m = re.match(r"modbus: 127\.0\.0\.1:(\d+)", line)
            if m:
                port = int(m.group(1))
            if line.startswith("joints:"):
                break
        assert port, proc.stderr.read()
        assert (tmp_path / "tty").is_symlink()
        assert read_joints_mdeg(mbpoll, port) == [0, 0, 0, 0, 0, 0]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "stopped" in out
        assert not (tmp_path / "tty").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
