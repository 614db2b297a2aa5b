"""`armcal run` end to end with a FIXED camera (cells/sim-edv6007-eye-to-hand.yaml: the camera
in the base frame, the board on the flange): step 0 calibrates the camera, the sphere of views
is planned on the controller's limits, the eye-to-hand joint estimate identifies the arm, its
TRUE error falls far below the nominal arm's, and `armcal replay` reproduces the run.

Kept cheap (docs/development.md, "Long tests first"): a 960 x 540 sensor (the shipped camera
at half resolution), 24 sphere and 6 verification views."""

from __future__ import annotations

import contextlib
import io
import json

import pytest
import yaml

from armcal.cell_config import ROOT, load_yaml
from armcal.drivers.session.reader import SessionReader
from armcal.tools.routine.report import RESULTS

CELL = "sim-edv6007-eye-to-hand.yaml"


def _half_resolution_cell(tmp, at_half_resolution) -> object:
    """The shipped eye-to-hand cell with its camera at half resolution and a shorter routine."""
    cell = load_yaml(ROOT / "cells" / CELL)
    cell["robot"], cell["board"] = str(ROOT / cell["robot"]), str(ROOT / cell["board"])
    cell["controller"]["map"] = str(ROOT / cell["controller"]["map"])
    cell["routine"]["sphere"]["points"] = 24
    cell["routine"]["verification_points"] = 6
    path = tmp / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return at_half_resolution(path)


@pytest.fixture(scope="module")
def fixed_camera_run(tmp_path_factory, recorded_run, at_half_resolution):
    """ONE ``armcal run --yes`` of the half-resolution eye-to-hand cell."""
    tmp = tmp_path_factory.mktemp("fixed_camera")
    return recorded_run(tmp, _half_resolution_cell(tmp, at_half_resolution))


@pytest.mark.long_run
def test_a_fixed_camera_cell_calibrates_end_to_end_and_replays(
        fixed_camera_run, completed_with_step0, true_error_is_well_below_nominal):
    from armcal.tools import replay

    data = completed_with_step0(fixed_camera_run)
    assert data["setup"] == "eye-to-hand" and "T_base_cam" in data["joint"]
    assert "skipped" in data["staged_steps"]
    # measured once: 0.2767 -> 0.0208 mm (calibrated region), 0.5555 -> 0.0381 mm (twice)
    true_error_is_well_below_nominal(data["truth"], ratio=0.2, limit_mm=0.04)
    # the camera-measured verification on fresh views says so too
    assert data["verification_joint"]["improved"]
    assert data["verification_joint"]["after_mm"]["mean"] < 0.3 * data["verification"]["before_mm"]["mean"]
    # the fixed camera's pose is named by its frames, with standard errors (its position is
    # not compared with simulation.base_cam: the base frame is a gauge, held by the nominal
    # theta1 and d1, which the true arm does not have)
    cam = data["joint"]["T_base_cam"]
    assert len(cam["std_error_translation_mm"]) == 3 and max(cam["std_error_translation_mm"]) < 1.0
    # every move the routine sent was one the controller accepted: within the cell's limits
    events = SessionReader(fixed_camera_run["session"]).events
    obs = [e["payload"] for e in events if e["kind"] == "observation"]
    assert {o["step"] for o in obs} == {"start", "centre", "sphere", "verify"}
    assert sum(o["ok"] for o in obs) >= 0.95 * len(obs)
    # armcal replay re-measures every frame and writes the same results.json
    out = fixed_camera_run["tmp"] / "replay"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = replay.main([str(fixed_camera_run["session"]), "--out", str(out), "--quiet"])
    assert code == 0, printed.getvalue()[-500:]
    assert (out / RESULTS).read_bytes() == (fixed_camera_run["session"] / "results" / RESULTS).read_bytes()
    assert json.loads((out / RESULTS).read_text())["truth"] == data["truth"]
