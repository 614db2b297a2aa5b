"""Identification on synthetic truth: exact recovery, noise, the paper's near-singular design."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.identification import frame_rotation_matrix, identify
from armcal.calibration.identify_settings import IdentifySettings, PriorTolerances
from armcal.calibration.jacobians import params_to_vector
from armcal.calibration.kinematics import fk
from armcal.calibration.synthetic import (
    centre_pose,
    design_joints,
    measure_end_points,
    random_error_set,
    sphere_design,
    sphere_points,
)
from armcal.cell_config.errors import InputDataError


@pytest.fixture(scope="module")
def robot():
    from armcal.cell_config import ROOT, load_robot

    return load_robot(ROOT / "robots" / "edv6007.yaml")


@pytest.fixture(scope="module")
def designs(robot):
    rng = np.random.default_rng(0)
    return {o: design_joints(robot, sphere_design(centre_pose(), 75.0, 94, o, rng))
            for o in ("fixed", "varied")}


@pytest.fixture(scope="module")
def test_q(robot):
    """Fresh configurations inside the sphere (varied orientation) for checking predictions."""
    rng = np.random.default_rng(42)
    T = sphere_design(centre_pose(), 60.0, 60, "varied", rng)
    return design_joints(robot, T)[1:]


def test_sphere_points_are_on_the_sphere_and_spread():
    pts = sphere_points([1.0, 2.0, 3.0], 75.0, 94)
    np.testing.assert_allclose(np.linalg.norm(pts - [1, 2, 3], axis=1), 75.0)
    np.testing.assert_allclose(pts.mean(axis=0), [1, 2, 3], atol=1.0)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(94) * 1e9
    assert d.min() > 0.5 * np.sqrt(4 * np.pi * 75.0**2 / 94)       # no clumping


def test_noiseless_recovery_of_every_identifiable_parameter(robot, designs, test_q):
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(1), 0.5, 0.05)
    m = measure_end_points(truth, q, np.random.default_rng(2), 0.0,
                           t_meas_base_mm=np.array([-650.0, 10.0, -150.0]))
    res = identify(robot, q, m)
    held = set(res.identifiability.held)
    # a displacement-type model cannot see the base height; d2/d3 act along parallel axes;
    # alpha6 does not move the flange origin.
    assert "d1" in held and "alpha6" in held and len(held & {"d2", "d3"}) == 1
    assert res.identifiability.rank == 25 - len(held)
    # The model reproduces the truth everywhere, not only at the measured points.
    np.testing.assert_allclose(res.predict_measurements(test_q),
                               fk(truth, test_q)[1] + [-650.0, 10.0, -150.0], atol=1e-6)

    # With the undeterminable part of the truth at nominal, every parameter comes back.
    truth2 = truth.copy()
    for name, (j, c) in robot.parameter_index():
        if name in held:
            truth2[j, c] = robot.params[j, c]
    m2 = measure_end_points(truth2, q, np.random.default_rng(2), 0.0)
    res2 = identify(robot, q, m2)
    assert set(res2.identifiability.held) == held
    np.testing.assert_allclose(res2.identified_vector, params_to_vector(truth2, robot.has_beta),
                               atol=1e-6)
    assert res2.stats["after"]["fit"]["max"] < 1e-6
    assert np.all(np.isnan(res2.std_error[[res2.names.index(n) for n in held]]))


@pytest.mark.parametrize("residual", ["absolute", "displacement"])
def test_noise_gives_held_out_error_near_noise_level(robot, designs, test_q, residual):
    q = designs["varied"]
    sigma = 0.05
    truth = random_error_set(robot, np.random.default_rng(3), 0.5, 0.05)
    m = measure_end_points(truth, q, np.random.default_rng(4), sigma)
    res = identify(robot, q, m, IdentifySettings(residual=residual, holdout=0.25, seed=5))
    h = res.stats["after"]["holdout"]
    assert h["n"] == 24 and res.stats["after"]["fit"]["n"] == 71
    # rms of a 3-D Gaussian error is sigma*sqrt(3); the model adds a little on top
    assert 0.7 * sigma * np.sqrt(3) < h["rms"] < 1.4 * sigma * np.sqrt(3)
    assert h["rms"] < res.stats["before"]["holdout"]["rms"] / 3
    err = np.linalg.norm(res.predict_measurements(test_q) - fk(truth, test_q)[1], axis=1)
    assert np.sqrt(np.mean(err**2)) < sigma                # the model itself is better still
    assert 0.5 * sigma < res.residual_sigma_mm < 1.5 * sigma


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_fixed_sphere_never_worse_than_nominal(robot, designs, seed):
    """Fixed orientation on a 75 mm sphere: near singular; the default must still help."""
    q = designs["fixed"]
    rng = np.random.default_rng(100 + seed)
    truth = random_error_set(robot, rng, 0.5, 0.05)
    m = measure_end_points(truth, q, rng, 0.1)
    res = identify(robot, q, m)
    assert res.solver["converged"]
    assert res.identifiability.condition_number > 1e4          # it is near singular
    # Only what no data can see is held; the directions this design leaves blind are left to
    # the prior instead of being pinned one parameter at a time (the old behaviour, which let
    # the partner parameter absorb the whole combination and made the arm worse elsewhere).
    assert res.identifiability.rank < 25 - len(res.identifiability.held)
    # the ridge holds weak directions: the data alone would leave them far more uncertain
    assert np.nanmax(res.std_error_unregularised / res.std_error) > 10
    # prediction error against the true end points on fresh points inside the sphere
    q_test = design_joints(robot, sphere_design(centre_pose(), 50.0, 80, "fixed"))
    true = fk(truth, q_test)[1]
    t_nom = np.mean(m - fk(robot.params, q)[1], axis=0)
    e_nom = np.linalg.norm(fk(robot.params, q_test)[1] + t_nom - true, axis=1)
    e_id = np.linalg.norm(res.predict_measurements(q_test) - true, axis=1)
    assert np.sqrt(np.mean(e_id**2)) < np.sqrt(np.mean(e_nom**2))
    assert e_id.max() < e_nom.max()


def test_perfect_arm_is_not_made_worse_than_the_noise(robot, designs):
    """Truth == nominal: whatever is fitted to pure noise must stay below the noise level."""
    q = designs["fixed"]
    m = measure_end_points(robot.params, q, np.random.default_rng(7), 0.1)
    res = identify(robot, q, m)
    q_test = design_joints(robot, sphere_design(centre_pose(), 50.0, 80, "fixed"))
    e = np.linalg.norm(res.predict_measurements(q_test) - fk(robot.params, q_test)[1], axis=1)
    assert np.sqrt(np.mean(e**2)) < 0.05


def test_paper_gauss_newton_is_kept_for_comparison(robot, designs, test_q):
    """The paper's Gauss-Newton on noiseless displacements: it returns a model (it does not
    raise) that predicts fresh configurations as the true arm does."""
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(8), 0.5, 0.05)
    m = measure_end_points(truth, q, np.random.default_rng(9), 0.0)
    res = identify(robot, q, m, IdentifySettings(method="gn", residual="displacement"))
    assert res.solver["method"] == "gn" and res.solver["residual"] == "displacement"
    np.testing.assert_allclose(res.predict_measurements(test_q), fk(truth, test_q)[1], atol=1e-6)


@pytest.mark.parametrize("mode,angles", [("z", (0.0, 0.0, np.deg2rad(2.0))),
                                         ("full", (np.deg2rad(0.3), np.deg2rad(-0.2),
                                                   np.deg2rad(2.0)))])
def test_frame_rotation_estimated_jointly(robot, designs, test_q, mode, angles):
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(10), 0.5, 0.05)
    R = frame_rotation_matrix(np.eye(3), np.array(angles))
    m = measure_end_points(truth, q, np.random.default_rng(11), 0.0, R, np.array([5.0, -3, 1]))
    res = identify(robot, q, m, IdentifySettings(frame_rotation=mode))
    assert "theta1" in res.identifiability.held          # indistinguishable from a Z rotation
    np.testing.assert_allclose(res.predict_measurements(test_q),
                               fk(truth, test_q)[1] @ R.T + [5.0, -3, 1], atol=1e-6)
    res_none = identify(robot, q, m, IdentifySettings(frame_rotation="none"))
    res_auto = identify(robot, q, m)
    if mode == "z":
        # a rotation about Z alone is what theta1 does: without the frame, theta1 absorbs it
        k = res_none.names.index("theta1")
        assert res_none.identified_vector[k] - truth[0, 0] == pytest.approx(angles[2], abs=1e-9)
    else:
        # a tilt is not: without estimating the rotation the fit is visibly worse, and the
        # default (auto) sees it, says so and estimates the rotation
        assert res_none.stats["after"]["fit"]["rms"] > 100 * res.stats["after"]["fit"]["rms"]
        assert res_auto.solver["frame_rotation"] == "full"
        assert any("not parallel" in w for w in res_auto.warnings)
        np.testing.assert_allclose(res_auto.predict_measurements(test_q),
                                   res.predict_measurements(test_q), atol=1e-6)


def test_known_rotation_is_used(robot, designs):
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(12), 0.5, 0.05)
    R = frame_rotation_matrix(np.eye(3), np.array([0.0, 0.0, np.deg2rad(30.0)]))
    m = measure_end_points(truth, q, np.random.default_rng(13), 0.0, R)
    res = identify(robot, q, m, R_meas_base=R)
    assert "theta1" not in res.identifiability.held
    assert res.stats["after"]["fit"]["max"] < 1e-6


def test_standard_errors_match_monte_carlo(robot, designs):
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(14), 0.5, 0.05)
    sigma = 0.05
    runs = [identify(robot, q, measure_end_points(truth, q, np.random.default_rng(200 + k), sigma))
            for k in range(12)]
    est = np.array([r.identified_vector for r in runs])
    se = np.median(np.array([r.std_error for r in runs]), axis=0)   # nan where held
    free = np.isfinite(se)
    spread = est[:, free].std(axis=0, ddof=1)
    ratio = spread / se[free]
    # 12 draws: the sample std scatters by ~20 %; the median ratio must be near 1
    assert 0.6 < np.median(ratio) < 1.5


def test_bad_inputs(robot, designs):
    q = designs["varied"]
    m = measure_end_points(robot.params, q, np.random.default_rng(0), 0.0)
    m_nan = m.copy()
    m_nan[3, 1] = np.nan
    with pytest.raises(InputDataError, match="finite"):
        identify(robot, q, m_nan)
    with pytest.raises(InputDataError, match="7 fitted points give 21 equations"):
        identify(robot, q[:7], m[:7], IdentifySettings(frame_rotation="none"))
    # equations, not points, decide: 8 points (24 equations) determine the 19 + 3 unknowns,
    # though there are fewer points than parameters
    assert identify(robot, q[:8], m[:8], IdentifySettings(frame_rotation="none")).stats["after"]["fit"]["n"] == 8
    with pytest.raises(InputDataError, match="holdout"):
        IdentifySettings(holdout=1.0)
    with pytest.raises(InputDataError, match=r"holds out 28, leaving 2 to fit"):
        identify(robot, q[:30], m[:30], IdentifySettings(holdout=0.95))
    with pytest.raises(InputDataError, match="expected q"):
        identify(robot, q[:, :5], m)
    with pytest.raises(InputDataError, match="method must be one of lm, gn, got 'newton'"):
        IdentifySettings(method="newton")


# ---- the default prior fit judged in the workspace, not only on the sampling manifold ----

def _aligned_mean_error(p_model, p_true):
    """Mean |R p_model + t - p_true| after the best rigid alignment (the frame is free), mm."""
    from scipy.spatial.transform import Rotation

    a, b = p_model - p_model.mean(0), p_true - p_true.mean(0)
    rot, _ = Rotation.align_vectors(b, a)
    return float(np.linalg.norm(rot.apply(a) - b, axis=1).mean())


@pytest.fixture(scope="module")
def paper_design(robot):
    """The paper's design: fixed orientation, 94 points on a 75 mm sphere, flange centre 300 mm
    above the board (at the EDV6007's zero pose), and the evaluation sets around it."""
    q = design_joints(robot, sphere_design(centre_pose((460.0, 0.0, 846.0)), 75.0, 94, "fixed"),
                      q_seed=np.zeros(6))
    rng = np.random.default_rng(99)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    sets = {}
    for k in (1, 2, 4):
        qs = q[0] + rng.normal(size=(800, 6)) * k * q.std(axis=0)
        sets[f"{k}x"] = qs[np.all((qs >= lo) & (qs <= hi), axis=1)][:200]
    sets["whole"] = rng.uniform(lo, hi, (200, 6))
    return q, sets


# Seeds 10 and 21 are true arms on which the previous default (CV ridge, weak parameters held
# one at a time) ended worse than nominal at 1x-4x; 13 is one where nominal is far off.
@pytest.mark.parametrize("seed", [10, 13, 21])
@pytest.mark.parametrize("noise", [0.001, 0.05])
def test_paper_design_never_worse_than_nominal_in_the_workspace(robot, paper_design, seed, noise):
    q, sets = paper_design
    rng = np.random.default_rng(seed)
    truth = random_error_set(robot, rng, length_sigma_mm=0.8, angle_sigma_deg=0.1)
    m = measure_end_points(truth, q, rng, noise)
    res = identify(robot, q, m, IdentifySettings(holdout=0.2, seed=1))
    assert res.regularisation["kind"] == "prior"
    assert res.stats["after"]["holdout"]["mean"] < res.stats["before"]["holdout"]["mean"]
    for name, qs in sets.items():
        true = fk(truth, qs)[1]
        e_nom = _aligned_mean_error(fk(robot.params, qs)[1], true)
        e_id = _aligned_mean_error(fk(res.robot.params, qs)[1], true)
        assert e_id <= e_nom, f"{name}: identified {e_id:.3f} mm vs nominal {e_nom:.3f} mm"
    # physically plausible: no deviation beyond a few tolerances
    length = np.array([n.rstrip("0123456789") in ("d", "a") for n in res.names])
    assert np.max(np.abs(res.delta[length])) < 5.0
    assert np.max(np.abs(np.rad2deg(res.delta[~length]))) < 0.5


def test_cv_ridge_is_kept_and_is_what_failed(robot, paper_design):
    """The previous default stays available; on this arm it is worse than nominal at 1x."""
    q, sets = paper_design
    rng = np.random.default_rng(21)
    truth = random_error_set(robot, rng, 0.8, 0.1)
    m = measure_end_points(truth, q, rng, 0.001)
    res = identify(robot, q, m, IdentifySettings(regularisation="cv"))
    assert res.regularisation["kind"] == "cv"
    true = fk(truth, sets["1x"])[1]
    assert _aligned_mean_error(fk(res.robot.params, sets["1x"])[1], true) > \
        _aligned_mean_error(fk(robot.params, sets["1x"])[1], true)


def test_prior_sigmas_set_how_far_the_fit_may_move(robot, paper_design):
    q, _ = paper_design
    rng = np.random.default_rng(13)
    truth = random_error_set(robot, rng, 0.8, 0.1)
    m = measure_end_points(truth, q, rng, 0.05)
    scale = np.where([n.rstrip("0123456789") in ("d", "a") for n in robot.parameter_names()],
                     1.0, 800.0)                                   # mm-equivalent
    moves = {}
    for s in (0.01, 1.0, 100.0):
        res = identify(robot, q, m, IdentifySettings(
            prior=PriorTolerances(length_mm=s, angle_deg=0.1 * s, offset_deg=0.1 * s), widen_prior=False))
        assert res.regularisation["prior_length_mm"] == s
        assert res.regularisation["prior_angle_deg"] == pytest.approx(0.1 * s)
        moves[s] = float(np.linalg.norm(res.delta * scale))
    assert moves[0.01] < moves[1.0] < moves[100.0]
    assert moves[0.01] < 0.5                       # a tight prior keeps the arm near nominal
    # ... unless the data contradict it: by default such a prior is widened, and reported
    res = identify(robot, q, m, IdentifySettings(
        prior=PriorTolerances(length_mm=0.01, angle_deg=0.001, offset_deg=0.001)))
    assert res.regularisation["widened"]
    assert min(res.regularisation["widened"].values()) > 2
    assert float(np.linalg.norm(res.delta * scale)) > 10 * moves[0.01]
    # a known noise level is used as given
    res = identify(robot, q, m, IdentifySettings(noise_mm=0.05))
    assert res.regularisation["noise"] == "given" and res.residual_sigma_mm == 0.05
    for bad, says in ((lambda: PriorTolerances(length_mm=0.0), "prior_length_mm = 0.0"),
                      (lambda: PriorTolerances(angle_deg=-1.0), "prior_angle_deg = -1.0"),
                      (lambda: IdentifySettings(noise_mm=0.0), "noise_mm must be a positive number"),
                      (lambda: IdentifySettings(regularisation="lasso"), "regularisation must be one of")):
        with pytest.raises(InputDataError, match=says):
            bad()


@pytest.mark.parametrize("regularisation", ["prior", "tolerance"])
def test_posterior_standard_errors_match_monte_carlo(robot, designs, regularisation):
    """Well-conditioned (varied) design: the posterior standard errors are the spread of the
    estimate over noise draws, and close to the data-only ones."""
    q = designs["varied"]
    truth = random_error_set(robot, np.random.default_rng(15), 0.8, 0.1)
    runs = [identify(robot, q, measure_end_points(truth, q, np.random.default_rng(300 + k), 0.05),
                     IdentifySettings(regularisation=regularisation)) for k in range(12)]
    est = np.array([r.identified_vector for r in runs])
    se = np.median(np.array([r.std_error for r in runs]), axis=0)
    se_data = np.median(np.array([r.std_error_unregularised for r in runs]), axis=0)
    free = np.isfinite(se)
    ratio = est[:, free].std(axis=0, ddof=1) / se[free]
    assert 0.6 < np.median(ratio) < 1.5
    assert np.all(se[free] <= se_data[free] * (1 + 1e-9))     # the prior only adds information
    strong = free & (se_data < 0.1 * np.where([n.rstrip("0123456789") in ("d", "a")
                                                for n in runs[0].names], 1.0, np.deg2rad(0.1)))
    assert strong.sum() >= 3                 # where the data decide, the prior hardly matters
    np.testing.assert_allclose(se[strong], se_data[strong], rtol=0.1)


def test_posterior_keeps_weak_directions_at_prior_size(robot, paper_design):
    """Paper's design: where the data alone knows nothing the posterior falls back to the
    prior, instead of reporting a tiny error for a value the fit invented."""
    q, _ = paper_design
    rng = np.random.default_rng(13)
    m = measure_end_points(random_error_set(robot, rng, 0.8, 0.1), q, rng, 0.01)
    res = identify(robot, q, m, IdentifySettings(regularisation="tolerance"))
    free = np.isfinite(res.std_error)
    length = np.array([n.rstrip("0123456789") in ("d", "a") for n in res.names])
    prior = np.where(length, 1.0, np.deg2rad(0.1))
    assert np.all(res.std_error[free] <= prior[free] * (1 + 1e-6))
    weak = free & (res.std_error_unregularised > 10 * prior)
    assert weak.sum() >= 3
    # (data-determined combinations pull the marginals somewhat below the prior)
    assert np.all(res.std_error[weak] > 0.5 * prior[weak])
