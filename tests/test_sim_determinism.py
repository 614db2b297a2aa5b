"""The simulated world is deterministic: two ``armcal run``s of one cell write the same
results.json byte for byte, whatever the run's timing (issue 24 item 4).

Every random draw of the simulated world is a function of the seed and the move or frame
number it belongs to (docs/simulation.md, "Determinism"); the unit tests of each draw site are
in tests/test_sim_arm.py (the arm: repeatability scatter and reading noise, whatever polls and
refused moves come between) and tests/test_simulated_camera.py and tests/test_sim_world.py
(the camera: frame k from ``[seed, k]``, rendered ahead or not, in worker processes or not).
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest
import yaml

from armcal.tools.routine.report import RESULTS

pytestmark = pytest.mark.xdist_group("realistic_run")


def test_two_runs_of_the_realistic_cell_write_the_same_results(realistic_run, tmp_path):
    """conftest.py's realistic_run against a second run of the same cell with its timing
    changed everywhere a timing can enter: the frames rendered in this process instead of the
    render workers, another status-poll period, the simulated arm 100 times faster than wall
    time instead of 25 (and the routine's wall settle scaled to the same simulated 0.05 s).
    results.json, TRUE error included, is the same byte for byte."""
    from armcal.tools import run

    cell = yaml.safe_load(realistic_run["cell"].read_text())
    cell["simulation"]["render_processes"] = 0
    cell["controller"]["poll_period_s"] = 0.011
    cell["simulation"]["time_scale"] = 100
    cell["routine"]["settle_s"] = 0.0005
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = run.main(["--cell", str(path), "--session", str(tmp_path / "session"), "--yes"])
    assert realistic_run["code"] == 0 and code == 0, printed.getvalue()[-500:]
    first = (realistic_run["session"] / "results" / RESULTS).read_bytes()
    second = (tmp_path / "session" / "results" / RESULTS).read_bytes()
    truth = [json.loads(b)["truth"]["calibrated_region"]["unidirectional"]["corrected"]["any_flange_point"]
             for b in (first, second)]
    assert truth[0]["mean_mm"] == truth[1]["mean_mm"]
    assert first == second
