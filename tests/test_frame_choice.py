"""``frame_rotation="auto"``: the measurement frame model chosen by held-out error.

The case of issue 21, reproduced with synthetic data: a UR10 measured at 50 configurations,
positions only, by a tracker whose axes are turned 20 deg about vertical and 0.2 deg from
level, with 1.2 mm of scatter the geometry does not explain (real arms' non-geometric errors).
The previous rule (a rotation only when the parallel fit is 2x worse) kept the axes there:
theta1 absorbed the 20 deg, the offset tolerance was widened ~36x, and nothing was said.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armcal.calibration.identification import (
    _fit_with_solution,
    _setup,
    choose_frame_model,
    identify,
    loo_position_errors,
)
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.synthetic import measure_end_points, random_error_set
from armcal.cell_config import load_robot

LIMITS_DEG = np.array([[-170, 170], [-170, -10], [-150, 150], [-170, 170], [-120, 120], [-170, 170]])
ORIGIN_MM = np.array([1500.0, -300.0, 200.0])


@pytest.fixture(scope="module")
def ur10():
    return load_robot("robots/ur10.yaml").chain_only()


def tracker_data(robot, seed, angles_deg, noise_mm, n=50):
    """(q, m, true, R, rng): n random configurations measured in a frame rotated by ``angles_deg``
    (about z, then x), plus fresh configurations' noiseless measurements for scoring."""
    rng = np.random.default_rng(seed)
    true = robot.with_params(random_error_set(robot, rng, 0.5, 0.05))
    lim = np.deg2rad(LIMITS_DEG)
    q = rng.uniform(lim[:, 0], lim[:, 1], (n, 6))
    R = Rotation.from_euler("zx", angles_deg, degrees=True).as_matrix()
    m = measure_end_points(true, q, rng, noise_mm=noise_mm, R_meas_base=R, t_meas_base_mm=ORIGIN_MM)
    q_fresh = rng.uniform(lim[:, 0], lim[:, 1], (300, 6))
    m_fresh = measure_end_points(true, q_fresh, rng, 0.0, R_meas_base=R, t_meas_base_mm=ORIGIN_MM)
    return q, m, q_fresh, m_fresh


def fresh_error(res, q_fresh, m_fresh) -> float:
    return float(np.mean(np.linalg.norm(res.predict_measurements(q_fresh) - m_fresh, axis=1)))


@pytest.mark.parametrize("seed", [1, 2])
def test_issue_case_rotation_is_estimated_and_said(ur10, seed):
    q, m, q_fresh, m_fresh = tracker_data(ur10, seed, [20.0, 0.2], 1.2)
    auto = identify(ur10, q, m)
    none = identify(ur10, q, m, IdentifySettings(frame_rotation="none"))
    full = identify(ur10, q, m, IdentifySettings(frame_rotation="full"))
    # the parallel fit is less than 2x worse: the old ratio rule would have kept the axes
    par, rot = (np.sqrt(np.mean((r.predict_measurements(q) - m) ** 2)) for r in (none, full))
    assert par < 2.0 * rot
    assert auto.solver["frame_rotation"] == "full"
    assert fresh_error(auto, q_fresh, m_fresh) < 0.8 * fresh_error(none, q_fresh, m_fresh)
    assert any("not parallel to the base (rotated 20" in w for w in auto.warnings)
    # forced to keep the axes, theta1 takes the 20 deg and the run says the offsets were widened
    assert any("offset tolerance was widened" in w and "theta1" in w for w in none.warnings)


@pytest.mark.parametrize("seed", [3, 4, 5])
@pytest.mark.parametrize("noise_mm", [0.05, 1.2])
def test_parallel_axes_are_kept(ur10, seed, noise_mm):
    q, m, _, _ = tracker_data(ur10, seed, [0.0, 0.0], noise_mm)
    res = identify(ur10, q, m)
    assert res.solver["frame_rotation"] == "none"
    assert not any("not parallel" in w for w in res.warnings)


def test_small_tilt_is_found_when_the_noise_allows(ur10):
    q, m, q_fresh, m_fresh = tracker_data(ur10, 6, [0.0, 0.05], 0.05)
    auto = identify(ur10, q, m)
    none = identify(ur10, q, m, IdentifySettings(frame_rotation="none"))
    assert auto.solver["frame_rotation"] == "full"
    assert fresh_error(auto, q_fresh, m_fresh) < 0.5 * fresh_error(none, q_fresh, m_fresh)
    assert not any("not parallel" in w for w in auto.warnings)        # 0.05 deg: under 1 deg


@pytest.mark.parametrize("frame", ["none", "full"])
def test_linearised_leave_one_out_matches_refitting(ur10, frame):
    """The hat-matrix errors are what refitting without each point gives (to first order)."""
    q, m, _, _ = tracker_data(ur10, 7, [20.0, 0.2], 0.3, n=30)
    settings = IdentifySettings(frame_rotation=frame)
    everything = np.arange(len(q))
    setup = _setup(ur10, q, m, None, 0, everything, np.zeros(0, int), frame, np.eye(3), settings)
    _, sol = _fit_with_solution(setup)
    fast = loo_position_errors(sol, setup.scale[sol.problem.free])
    exact = np.array([
        np.linalg.norm(identify(ur10, q, m, settings, centre=1 if k == 0 else 0,
                                holdout_index=np.array([k])).predict_measurements(q[k:k + 1])[0] - m[k])
        for k in range(len(q))])
    assert np.sqrt(np.mean(fast**2)) == pytest.approx(np.sqrt(np.mean(exact**2)), rel=0.15)
    assert np.corrcoef(fast, exact)[0, 1] > 0.9


def test_choice_rule():
    base = np.array([1.0, 1.1, 0.9, 1.0, 1.05, 0.95])
    assert choose_frame_model({"none": base, "z": base, "full": base}) == "none"
    assert choose_frame_model({"none": base, "z": base, "full": 0.5 * base}) == "full"
    assert choose_frame_model({"none": base, "z": 0.5 * base, "full": 0.5 * base}) == "z"
    # one point much better, the rest a little worse: not a reliable gain
    noisy = base.copy()
    noisy[0] = 0.0
    noisy[1:] *= 1.02
    assert choose_frame_model({"none": base, "z": base, "full": noisy}) == "none"
