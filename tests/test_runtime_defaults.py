"""Library calls leave the interpreter and BLAS as they found them; only the ``armcal`` command
line tunes them, and only for the commands where that was measured to help (tools/cli.py,
docs/benchmarks.md "Interpreter and BLAS settings of the CLI").

Each case runs in a fresh interpreter (OpenBLAS reads its thread count once, when numpy loads
it), with the thread variables that the test session itself may set (conftest.py, under
xdist) removed, so the defaults are the libraries' own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "GOTO_NUM_THREADS")

BLAS_THREADS = r'''
def blas_threads():
    """OpenBLAS's thread count now, from numpy's bundled OpenBLAS (loads numpy)."""
    import ctypes
    from pathlib import Path

    import numpy

    libs = sorted((Path(numpy.__file__).parent.parent / "numpy.libs").glob("*openblas*.so*"))
    for lib in libs:
        handle = ctypes.CDLL(str(lib))
        for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_",
                     "openblas_get_num_threads"):
            if hasattr(handle, name):
                return int(getattr(handle, name)())
    raise SystemExit(f"no OpenBLAS thread query in {libs}: numpy is not the locked wheel")
'''

DEFAULTS = BLAS_THREADS + r'''
import json, sys
import cv2
print(json.dumps({"switch_s": sys.getswitchinterval(), "blas": blas_threads(), "cv2": cv2.getNumThreads()}))
'''

LIBRARY = BLAS_THREADS + r'''
import importlib, json, os, pkgutil, sys

import cv2

import armcal.calibration, armcal.cell_config, armcal.drivers

# every module of the library, imported (a setting changed at import would show)
for package in (armcal.calibration, armcal.drivers, armcal.cell_config):
    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(info.name)

import numpy as np

from armcal.calibration.vision.pose import measure_pose
from armcal.drivers.camera.simulated import SimulatedCamera
from armcal.drivers.sim.world import SimulatedWorld

# the simulated cell's camera on its arm: a move, the frame rendered ahead of the arm in the
# render worker processes, captured, and the camera pose measured from it (detection, PnP)
world = SimulatedWorld.from_cell_file("cells/sim-edv6007.yaml")
now_s = [0.0]
world.arm.clock = lambda: now_s[0]      # simulated time by hand: the move below has ended at the capture
camera = SimulatedCamera(world, world.layout, world.render_camera, seed=1, noise_sigma=2.0,
                         render_ahead=True, render_processes=2)
with camera:
    q_deg = np.rad2deg(world.arm.motor_joints())
    assert world.arm.command_move(q_deg + 0.5, 30.0).name == "OK"
    now_s[0] += 10.0
    frame = camera.capture()
    measured = measure_pose(frame.gray(), world.layout, world.render_camera)
assert measured.ok, measured
print(json.dumps({"switch_s": sys.getswitchinterval(), "blas": blas_threads(), "cv2": cv2.getNumThreads(),
                  "variables": {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
                                if k in os.environ}}))
'''

COMMAND = BLAS_THREADS + r'''
import json, os, sys
from armcal.tools import cli

try:
    code = cli.main([sys.argv[1], "--help"])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "switch_s": sys.getswitchinterval(), "blas": blas_threads(),
                  "variable": os.environ.get("OPENBLAS_NUM_THREADS")}))
'''


def _fresh_python(script: str, *args: str, **variables: str) -> dict:
    """The last stdout line, as JSON, of ``script`` run by a fresh interpreter in an
    environment without the thread variables (plus ``variables``)."""
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    env.update(variables)
    done = subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def defaults() -> dict:
    """The settings of a fresh interpreter that imports numpy and OpenCV and nothing else."""
    found = _fresh_python(DEFAULTS)
    if (os.cpu_count() or 1) > 1:    # else one thread is the default, and a library setting it would not show
        assert found["blas"] > 1
    return found


def test_library_calls_leave_the_interpreter_and_blas_at_their_defaults(defaults):
    after = _fresh_python(LIBRARY)
    assert after["switch_s"] == defaults["switch_s"]
    assert after["blas"] == defaults["blas"]
    assert after["cv2"] == defaults["cv2"]
    assert after["variables"] == {}


@pytest.mark.parametrize("command", ["fk", "identify", "camera", "measure", "sim-controller"])
def test_commands_not_measured_to_gain_run_with_the_defaults(defaults, command):
    after = _fresh_python(COMMAND, command)
    assert after["code"] == 0
    assert (after["switch_s"], after["blas"], after["variable"]) == (defaults["switch_s"], defaults["blas"], None)


def test_the_routine_runs_with_one_blas_thread_and_a_short_switch_interval(defaults):
    from armcal.tools.cli import SWITCH_INTERVAL_S

    run = _fresh_python(COMMAND, "run")
    assert (run["code"], run["switch_s"], run["blas"], run["variable"]) == (0, SWITCH_INTERVAL_S, 1, "1")
    assert SWITCH_INTERVAL_S != defaults["switch_s"]
    # replay runs what run ran with the same BLAS (byte-identical results); solve is the joint estimate
    for command in ("replay", "solve"):
        tuned = _fresh_python(COMMAND, command)
        assert (tuned["code"], tuned["switch_s"], tuned["blas"]) == (0, defaults["switch_s"], 1)


def test_a_users_own_blas_setting_wins(defaults):
    run = _fresh_python(COMMAND, "run", OPENBLAS_NUM_THREADS="2")
    assert (run["blas"], run["variable"]) == (2, "2")
