"""The joint estimate's error budget (calibration/joint/budget.py): each source's "removed"
prediction against a solve of the same world where that source really is absent, and the
source each world is limited by."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.joint import budget as budget_module
from armcal.calibration.joint.budget import error_budget
from armcal.calibration.joint.solve import JointPriors, solve_joint
from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, earlier_calibration, synthetic_views
from armcal.calibration.poses import transform_from_rotvec_deg
from armcal.cell_config import ROOT, load_robot

MOUNT_GUESS = transform_from_rotvec_deg([35, 5, -45], [180, 0, 0])


@pytest.fixture(scope="module")
def cell(layout, camera):
    """The shipped EDV6007, default board and simulated camera (conftest.py's layout, camera)."""
    return load_robot(ROOT / "robots" / "edv6007.yaml"), layout, camera


def _world(cell, n_views, max_corners, noise_px, joint_noise_deg, seed=7):
    robot, layout, cam = cell
    rng = np.random.default_rng(seed)
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=(0.0015, -0.0004, 0.35, -0.2, 0.12))
    q = design_joints(truth, layout, n_views, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=noise_px, joint_noise_deg=joint_noise_deg,
                           max_corners=max_corners)
    return truth, data


def _measured(layout, truth, sigma_mm, **kw):
    """Priors with the print measured to its true size with a rule of ``sigma_mm``."""
    w, h = layout.size_mm
    return JointPriors.from_measurement(layout, (w * (1 + truth.geometry[0]), h * (1 + truth.geometry[1])),
                                        sigma_mm, **kw)


def _solve(cell, data, priors, camera=None, **kw):
    robot, _, cam = cell
    return solve_joint(robot, camera or earlier_calibration(cam), cell[1], data, mount_guess=MOUNT_GUESS,
                       priors=priors, **kw)


def _share(res, name):
    return res.error_budget["sources"][name]["share_of_mean_square_error"]


def _removed(res, name):
    return res.error_budget["sources"][name]["predicted_mean_mm_if_removed"]


def test_an_unmeasured_print_is_named_and_its_removal_is_a_measured_print(cell):
    """Office print, rich views: the scale is the limit; "scale removed" predicts what a solve
    with the print measured to 1e-5 mm predicts of itself."""
    truth, data = _world(cell, 50, 400, 0.03, 0.001)
    office = _solve(cell, data, JointPriors())
    b = office.error_budget
    assert b["dominant"] == "print_scale" and _share(office, "print_scale") > 0.9
    assert b["ranked"][0] == "print_scale"
    exact = _solve(cell, data, _measured(cell[1], truth, 1e-5))
    assert _removed(office, "print_scale") == pytest.approx(exact.predicted["mean_mm"], rel=0.1)
    assert _removed(office, "print_scale") < 0.2 * office.predicted["mean_mm"]
    # the older form is the same numbers
    assert office.scale_budget["share_of_mean_square_error"] == _share(office, "print_scale")
    assert office.to_dict()["error_budget"] == b


def test_a_repeatability_limited_arm_is_named_and_its_removal_is_a_zero_scatter_solve(cell):
    """Print measured (0.02 mm), 50 views of 400 corners, the arm scattering 0.001 deg per
    joint and view: the arm's scatter is the limit; "scatter removed" predicts what a solve
    with the per-view offsets held at 1e-7 deg predicts of itself."""
    truth, data = _world(cell, 50, 400, 0.03, 0.001)
    res = _solve(cell, data, _measured(cell[1], truth, 0.02))
    assert res.error_budget["dominant"] == "arm_scatter" and _share(res, "arm_scatter") > 0.8
    pinned = _solve(cell, data, _measured(cell[1], truth, 0.02, joint_noise_deg=1e-7), joint_noise_fixed=True)
    # the budget conditions this solution's information; the pinned solve refits (its x moves):
    # 17 % apart here once the prediction frees the flange point as the truth score does
    assert _removed(res, "arm_scatter") == pytest.approx(pinned.predicted["mean_mm"], rel=0.2)
    assert _removed(res, "arm_scatter") < 0.5 * res.predicted["mean_mm"]


def test_a_noise_limited_world_is_named_and_more_views_is_what_twice_the_views_give(cell):
    """Print measured, 30 views of only 30 corners each at 0.05 px, no scatter: the corner
    noise is the limit; ``more_views`` predicts what a solve of 60 such views predicts."""
    truth, data = _world(cell, 30, 30, 0.05, 0.0)
    res = _solve(cell, data, _measured(cell[1], truth, 0.02))
    b = res.error_budget
    assert b["dominant"] == "corner_noise" and _share(res, "corner_noise") > 0.8
    assert _share(res, "print_scale") < 0.1
    _, twice_data = _world(cell, 60, 30, 0.05, 0.0)
    twice = _solve(cell, twice_data, _measured(cell[1], truth, 0.02))
    more = b["more_views"]["predicted_mean_mm"]
    assert more < 0.85 * res.predicted["mean_mm"]
    assert more == pytest.approx(twice.predicted["mean_mm"], rel=0.25), (more, twice.predicted)


def test_more_references_is_a_solve_with_each_reference_measured_twice_as_finely(cell):
    """Two caliper spans (0.05 mm over 200 mm) and no rule on an arm that does not scatter:
    the scale is the limit; ``more_references`` predicts what a solve with each span's sigma
    divided by sqrt(2) predicts of itself, between today's prediction and the scale known."""
    from armcal.calibration.joint.references import ScaleReference
    from armcal.calibration.vision.print_shape import PrintShape

    truth, data = _world(cell, 40, 200, 0.03, 0.0)
    layout = cell[1]
    sx, sy, bx, by, tw = truth.geometry
    shape = PrintShape(size_mm=layout.size_mm, scale_x=sx, scale_y=sy, bow_x_mm=bx, bow_y_mm=by, twist_mm=tw)
    a, b, c = (460.0, 260.0), (660.0, 260.0), (460.0, 460.0)

    def spans(sigma_mm):
        refs = []
        for label, p, q in (("A-B", a, b), ("A-C", a, c)):
            P = shape.to_physical(np.array([p, q]))
            refs.append(ScaleReference("caliper", label, p, q, float(np.linalg.norm(P[1] - P[0])), sigma_mm))
        return JointPriors(references=tuple(refs))

    res = _solve(cell, data, spans(0.05))
    b_ = res.error_budget
    assert b_["dominant"] == "print_scale"
    finer = _solve(cell, data, spans(0.05 / np.sqrt(2.0)))
    more = b_["more_references"]["predicted_mean_mm"]
    assert _removed(res, "print_scale") < more < 0.9 * res.predicted["mean_mm"]
    assert more == pytest.approx(finer.predicted["mean_mm"], rel=0.05), (more, finer.predicted)
    # without references there is nothing to measure again
    assert _solve(cell, data, _measured(layout, truth, 0.3)).error_budget["more_references"] is None


def test_more_views_of_a_subset_is_a_solve_with_those_views_made_twice(cell):
    """``more_views`` given the sphere's views (here the last 20 of 30): what a solve predicts
    whose data has those 20 poses measured twice (new noise draws); given every view, it is
    the data times two."""
    robot, layout, cam = cell
    rng = np.random.default_rng(11)
    truth = SyntheticTruth.default(robot, rng, cam, layout, geometry=(0.0015, -0.0004, 0.35, -0.2, 0.12))
    q = design_joints(truth, layout, 30, rng)
    data = synthetic_views(truth, layout, q, rng, noise_px=0.05, max_corners=30)
    priors = _measured(layout, truth, 0.02)
    sphere = np.arange(30) >= 10
    res = _solve(cell, data, priors, more_views=sphere, more_views_what="the sphere's views")
    more = res.error_budget["more_views"]
    assert more["factor"] is None and "the sphere's views added once more" in more["what"]
    twice = _solve(cell, synthetic_views(truth, layout, np.vstack([q, q[sphere]]), np.random.default_rng(12),
                                         noise_px=0.05, max_corners=30), priors)
    assert more["predicted_mean_mm"] == pytest.approx(twice.predicted["mean_mm"], rel=0.1), (more, twice.predicted)
    every = _solve(cell, data, priors).error_budget["more_views"]
    assert every["predicted_mean_mm"] < more["predicted_mean_mm"] < res.predicted["mean_mm"]
    all_views = _solve(cell, data, priors, more_views=np.ones(30, bool)).error_budget["more_views"]
    assert all_views["predicted_rms_mm"] == pytest.approx(every["predicted_rms_mm"], rel=1e-6)


def test_camera_removed_is_a_solve_with_the_true_camera_held(cell):
    """The camera source: the prediction with the intrinsics known exactly equals what a solve
    given the TRUE camera with the intrinsics' priors at 1e-9 of a pixel predicts of itself;
    here, few corners per view, the camera is the largest specific source after the noise."""
    truth, data = _world(cell, 30, 30, 0.05, 0.0)
    res = _solve(cell, data, _measured(cell[1], truth, 0.02))
    held = _solve(cell, data, _measured(cell[1], truth, 0.02, focal_rel=1e-12, principal_px=1e-9, k1=1e-12,
                                        k2=1e-12, p=1e-12, k3=1e-12), camera=cell[2])
    assert _removed(res, "camera") == pytest.approx(held.predicted["mean_mm"], rel=0.1)
    assert _share(res, "camera") > 0.1 > _share(res, "print_scale")


def test_the_corner_noise_limit_has_converged(cell, monkeypatch):
    """Dividing the noise by 1000 (the budget's choice) or by 10 000 gives the same share to 1e-3:
    the limit sigma_px -> 0 is reached."""
    truth, data = _world(cell, 30, 30, 0.05, 0.0)
    res = _solve(cell, data, _measured(cell[1], truth, 0.02))
    m = res.model
    x = np.concatenate([res.x, np.deg2rad(res.view_offsets_deg).ravel()])
    Hd = m.normal_equations(x, res.inliers.astype(float))[1]
    from armcal.calibration.joint.solve import _priors_matrix

    C, _ = _priors_matrix(m, m.robot, res.priors, earlier_calibration(cell[2]), res.x_start)
    args = (m, x, Hd, C, res.sigma_px, np.deg2rad(res.sigma_joint_deg), res.predicted)
    again = error_budget(*args)
    assert again["sources"]["corner_noise"] == res.error_budget["sources"]["corner_noise"]
    monkeypatch.setattr(budget_module, "NOISE_REMOVED", 1e4)
    finer = error_budget(*args)
    assert abs(finer["sources"]["corner_noise"]["share_of_mean_square_error"]
               - _share(res, "corner_noise")) < 1e-3
