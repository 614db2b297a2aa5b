"""Real measurements of an arm no one here made (FIGAROH's UR10 data, Apache-2.0; source and
conversion in benchmarks/datasets/figaroh_ur10/README.md): the defaults must work on them.

Bounds are honest ones from docs/benchmarks.md (real data, no truth: the held-out measurements
are the reference): FIGAROH's structural calibration reaches 3.74 mm leave-one-out on these
rows; nominal (tool unknown, frame fitted) is ~120 mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from armcal.calibration.cross_validation import cross_validate
from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.cell_config import load_robot, save_robot
from armcal.tools.identify import read_measurements

DATA = Path(__file__).resolve().parent.parent / "benchmarks" / "datasets" / "figaroh_ur10"


@pytest.fixture(scope="module")
def ur10():
    robot = load_robot(DATA / "robot.yaml")
    q, m, centre, R = read_measurements(str(DATA / "measurements.csv"), with_rotations=True)
    return robot, q, m, R


def test_default_cross_validated_error_on_real_ur10(ur10):
    robot, q, m, _ = ur10
    assert len(q) == 23
    cv = cross_validate(robot, q, m, folds=4)                 # defaults, positions only
    assert cv["frame_rotation"] == {"full": 4}                # axes found rotated in every fold
    assert cv["after"]["mean"] < 0.1 * cv["before"]["mean"]
    assert cv["after"]["mean"] < 4.5                          # measured 3.98 mm (4 folds)


def test_default_identify_with_orientations_on_real_ur10(ur10, tmp_path):
    robot, q, m, R = ur10
    res = identify(robot, q, m, IdentifySettings(holdout=0.25, seed=0), R_meas_tool=R)
    assert res.solver["frame_rotation"] == "full"
    assert any("not parallel to the base" in w for w in res.warnings)
    assert res.regularisation["widened"]                      # a tool 10 cm off its nominal
    after, before = res.stats["after"]["holdout"], res.stats["before"]["holdout"]
    assert after["mean"] < 0.1 * before["mean"] and after["mean"] < 6.0
    assert res.stats["after"]["holdout_orientation_deg"]["mean"] < 1.0
    save_robot(res.robot, tmp_path / "ur10.yaml")             # the output always loads
    back = load_robot(tmp_path / "ur10.yaml")
    np.testing.assert_allclose(back.params, res.robot.params, atol=1e-12)
    assert back.tool.is_frame
