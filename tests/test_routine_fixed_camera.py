"""`armcal run` end to end with a FIXED camera (cells/sim-edv6007-eye-to-hand.yaml: the camera
in the base frame, the board on the flange): step 0 calibrates the camera, the sphere of views
is planned on the controller's limits, the eye-to-hand joint estimate identifies the arm, its
TRUE error falls far below the nominal arm's, a run interrupted in its sphere sweep resumes
without measuring a pose twice, and `armcal replay` reproduces the run.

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
    """The shipped eye-to-hand cell with its camera at half resolution, a shorter routine and a
    faster simulated arm (conftest.py's with_fast_arm)."""
    from .conftest import with_fast_arm

    cell = with_fast_arm(load_yaml(ROOT / "cells" / CELL))
    cell["robot"], cell["board"] = str(ROOT / cell["robot"]), str(ROOT / cell["board"])
    cell["controller"]["map"] = str(ROOT / cell["controller"]["map"])
    cell["routine"]["sphere"]["points"] = 24
    cell["routine"]["verification_points"] = 6
    path = tmp / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return at_half_resolution(path)


SPHERE_DONE_AT_CTRL_C = 12
"""Sphere poses measured when the first run is interrupted (Ctrl-C during the next move)."""


@pytest.fixture(scope="module")
def fixed_camera_run(tmp_path_factory, at_half_resolution):
    """ONE calibration of the half-resolution eye-to-hand cell, interrupted by Ctrl-C in the
    middle of the sphere sweep and resumed to the end (as tests/test_routine_e2e.py does for
    the flange camera)."""
    from armcal.tools.routine.progress import Progress

    from .conftest import no_leaks
    from .test_routine_e2e import Hook, ctrl_c, during_next_move, run_live

    tmp = tmp_path_factory.mktemp("fixed_camera")
    cell = _half_resolution_cell(tmp, at_half_resolution)
    session = tmp / "session"
    with no_leaks():
        _, result, stop = run_live(cell, session, Hook("sphere", SPHERE_DONE_AT_CTRL_C, during_next_move(ctrl_c)))
        assert stop is KeyboardInterrupt and result is None
        _, result, stop = run_live(cell, session, Progress(quiet=True), resume=True)
    assert stop is None
    return {"cell": cell, "session": session, "tmp": tmp}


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
    # interrupted in the sphere sweep and resumed: no finished pose measured again, none lost
    kinds = [e["kind"] for e in events]
    assert kinds.count("run_start") == 2 and kinds.count("interrupted") == 1 and kinds[-1] == "completed"
    keys = [(o["step"], o["label"]) for o in obs]
    assert len(keys) == len(set(keys)), "a finished pose was measured twice"
    resumed_at = [i for i, e in enumerate(events) if e["kind"] == "run_start"][1]
    before = [e["payload"] for e in events[:resumed_at] if e["kind"] == "observation"]
    # (the pose whose frame was taken before the Ctrl-C is measured while the arm moves on)
    assert SPHERE_DONE_AT_CTRL_C <= sum(o["step"] == "sphere" for o in before) < 24
    assert sum(o["step"] == "sphere" for o in obs) == data["poses"]["sphere_planned"] == 24
    # armcal replay re-measures every frame and writes the same results.json
    out = fixed_camera_run["tmp"] / "replay"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = replay.main([str(fixed_camera_run["session"]), "--out", str(out), "--quiet"])
    assert code == 0, printed.getvalue()[-500:]
    assert (out / RESULTS).read_bytes() == (fixed_camera_run["session"] / "results" / RESULTS).read_bytes()
    assert json.loads((out / RESULTS).read_text())["truth"] == data["truth"]
