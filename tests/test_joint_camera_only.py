"""The joint estimate's camera-only mode: per-view joint offsets with a large, held sigma free
every view's camera pose, so the camera and the print come from the board alone (what
benchmarks/mrcal_peer.py compares with mrcal)."""

import numpy as np

from armcal.calibration.joint.solve import JointPriors, solve_joint
from armcal.calibration.joint.synthetic import SyntheticTruth, design_joints, synthetic_views
from armcal.calibration.vision.camera_model import CameraModel


def test_camera_only_recovers_camera_and_print_despite_joint_readings_that_lie(edv6007, layout, camera):
    rng = np.random.default_rng(5)
    truth = SyntheticTruth.default(edv6007, rng, camera, layout, geometry=(0.0, 0.0, 0.6, -0.4, 0.25))
    q = design_joints(truth, layout, 14, rng)
    # 0.3 deg of per-view joint noise: 50x a servo's repeatability, millimetres at the camera
    data = synthetic_views(truth, layout, q, rng, noise_px=0.03, joint_noise_deg=0.3, max_corners=400)
    K = camera.camera_matrix.copy()
    K[0, 0] *= 1.003
    K[1, 1] *= 1.003
    K[0, 2] += 1.5
    given = CameraModel(camera.image_size, K, camera.dist_coeffs + [0.002, 0, 0, 0, 0], "given")
    free = solve_joint(edv6007, given, layout, data, priors=JointPriors(joint_noise_deg=30.0),
                       joint_noise_fixed=True)
    assert abs(free.sigma_joint_deg - 30.0) < 1e-9           # held, not estimated
    Kt = camera.camera_matrix
    for name, true in (("fx", Kt[0, 0]), ("fy", Kt[1, 1]), ("cx", Kt[0, 2]), ("cy", Kt[1, 2])):
        assert abs(free.value(name) - true) < 0.1, name
    assert abs(free.value("k1") - camera.dist_coeffs[0]) < 5e-4
    for name, true in zip(("bow_x_mm", "bow_y_mm", "twist_mm"), truth.geometry[2:], strict=True):
        assert abs(free.value(name) - true) < 0.03, name
    assert free.rms_px < 0.06                                # the corner noise: 0.03 * sqrt(2)
    # the views' offsets carry the joint noise (a few tenths of a degree), not a bounded prior
    assert 0.1 < np.sqrt(np.mean(free.view_offsets_deg**2)) < 1.0
