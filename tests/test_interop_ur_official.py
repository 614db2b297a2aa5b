"""Universal Robots' own RTDE client (UniversalRobots/RTDE_Python_Client_Library, BSD-3-Clause,
not on PyPI) against the simulated UR controller of ``armcal sim-controller --ur``.

It is not on any package registry, so neither ``make test-interop`` nor CI can install it: point
``ARMCAL_UR_RTDE_CLIENT`` at a checkout's folder that holds its ``rtde`` package (docs/ur.md,
"Conformance") and run ``make test-interop-ur-official``. The module has its own marker, which no
other target selects, so it never passes by skipping: selected without the client, it fails.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.interop_ur_official

START_DEG = [0.0, -90.0, -90.0, -90.0, 90.0, 0.0]      # cells/sim-ur10e-rtde.yaml's start


@pytest.fixture(scope="module")
def rtde():
    """UR's ``rtde.rtde`` module from ``ARMCAL_UR_RTDE_CLIENT`` (a failure, saying why, without it)."""
    folder = os.environ.get("ARMCAL_UR_RTDE_CLIENT")
    if not folder or not (Path(folder) / "rtde" / "rtde.py").is_file():
        pytest.fail(f"ARMCAL_UR_RTDE_CLIENT={folder!r} does not name a folder holding UR's rtde "
                    f"package (rtde/rtde.py): docs/ur.md, \"Conformance\"", pytrace=False)
    sys.path.insert(0, folder)
    import rtde.rtde as module

    return module


@pytest.fixture(scope="module")
def ports():
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell",
                             "cells/sim-ur10e-rtde.yaml", "--ur-ports", "0,0,0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        found: dict[str, int] = {}
        assert proc.stdout is not None
        while len(found) < 3:
            line = proc.stdout.readline()
            assert line, f"sim-controller ended: {proc.wait()}"
            name, _, address = line.strip().partition(" ")
            if name in ("rtde", "script", "dashboard") and ":" in address:
                found[name] = int(address.rsplit(":", 1)[1])
        yield found
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_urs_client_reads_the_simulated_arms_joints_and_modes(rtde, ports):
    con = rtde.RTDE("127.0.0.1", ports["rtde"])
    con.connect()
    try:
        assert con.get_controller_version()[0] == 5
        assert con.negotiate_protocol_version()
        assert con.send_output_setup(["actual_q", "target_q", "robot_mode", "safety_status", "runtime_state",
                                      "speed_scaling"],
                                     ["VECTOR6D", "VECTOR6D", "INT32", "INT32", "UINT32", "DOUBLE"], frequency=125)
        assert con.send_start()
        for _ in range(5):
            state = con.receive()
            np.testing.assert_allclose(np.rad2deg(state.actual_q), START_DEG, atol=1e-9)
            assert (state.robot_mode, state.safety_status, state.runtime_state) == (7, 1, 1)  # running, normal, stopped
        con.send_pause()
    finally:
        con.disconnect()


def test_an_unknown_recipe_field_is_answered_not_found_as_a_controller_does(rtde, ports):
    """The controller answers NOT_FOUND in the recipe; UR's client itself refuses that reply."""
    con = rtde.RTDE("127.0.0.1", ports["rtde"])
    con.connect()
    try:
        assert con.negotiate_protocol_version()
        with pytest.raises(ValueError, match="NOT_FOUND"):
            con.send_output_setup(["no_such_field"], ["DOUBLE"], frequency=125)
    finally:
        con.disconnect()
