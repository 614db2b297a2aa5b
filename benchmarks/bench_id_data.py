"""Synthetic identification cases shared by identification_accuracy.py and figaroh_peer.py.

Both scripts build their data with :func:`make_case` from the same seeds, so every method
sees identical arrays (each script prints :func:`fingerprint` of every case to show it).
Everything is made with armcal's own synthetic module (:mod:`armcal.calibration.synthetic`),
in the paper's setting (METHOD.md sections 2, 6, 7):

- a "true" robot = nominal EDV6007 + ``random_error_set`` (sigma 1 mm on d, a and 0.1 deg on
  theta, alpha, beta: the nominal model is then off by a few tenths of a mm on the sphere,
  about 1 mm at twice its radius);
- ``sphere_design``: the centre pose (flange 650 mm in front of the base, 450 mm up, tool
  looking down at a level board 300 mm below) and ``n`` points spread evenly on a 75 mm sphere
  around it; ``paper`` design = fixed orientation, ``varied`` = each pose tilted by up to 15
  deg and spun by up to 30 deg about the tool axis. Joint readings from ``design_joints``
  (IK with the NOMINAL model, as a user would command); the arm really goes to
  ``fk(true, q)``. Row 0 is the centre, so a case has n + 1 measured rows.
- ``measure_end_points``: the true end points in a frame with axes parallel to the base and an
  arbitrary origin (:data:`T_MEAS_BASE_MM`), plus Gaussian noise of ``noise_mm`` per axis;
- held-out truth (noise free, same orientation rule) at :data:`N_HELDOUT` points uniformly
  INSIDE the sampled ball and on a sphere of TWICE its radius.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from armcal.calibration import synthetic
from armcal.calibration.kinematics import fk
from armcal.calibration.robot_model import RobotModel
from armcal.cell_config import ROOT, load_robot

RADIUS_MM = 75.0
LENGTH_SIGMA_MM = 1.0
ANGLE_SIGMA_DEG = 0.1
T_MEAS_BASE_MM = np.array([-400.0, 300.0, -150.0])
"""Origin offset of the measurement frame (board corner): m = p_base + T_MEAS_BASE_MM."""
DESIGNS = {"paper": "fixed", "varied": "varied"}
"""Benchmark design name -> ``sphere_design`` orientation mode."""
N_HELDOUT = 300


@dataclass
class Case:
    """One identification problem and its held-out truth. Lengths mm, angles rad."""

    design: str
    n_points: int
    noise_mm: float
    seed: int
    nominal: RobotModel
    true_params: np.ndarray          # (6, 5)
    q: np.ndarray                    # (n + 1, 6) joint readings, row 0 the centre
    measured_mm: np.ndarray          # (n + 1, 3) measured end points, measurement frame
    q_inside: np.ndarray             # (H, 6) held-out configurations inside the ball
    truth_inside_mm: np.ndarray      # (H, 3) their true end points, measurement frame
    q_twice: np.ndarray              # (H, 6) held-out configurations at twice the radius
    truth_twice_mm: np.ndarray       # (H, 3)


def nominal_robot() -> RobotModel:
    return load_robot(ROOT / "robots" / "edv6007.yaml")


def ball_points(n: int, radius_mm: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points uniform inside a ball centred on zero."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * radius_mm * rng.uniform(size=(n, 1)) ** (1.0 / 3.0)


def make_case(design: str, n_points: int, noise_mm: float, seed: int) -> Case:
    """A deterministic case: same arguments, same arrays, in any process.

    The error set and the held-out set depend on ``seed`` only (so cases with more points
    or more noise are the same arm scored on the same postures).
    """
    nominal = nominal_robot()
    mode = DESIGNS[design]
    T_c = synthetic.centre_pose()
    true_params = synthetic.random_error_set(nominal, np.random.default_rng(seed),
                                             LENGTH_SIGMA_MM, ANGLE_SIGMA_DEG)
    rng = np.random.default_rng([seed, n_points, int(round(noise_mm * 1e4))])
    T = synthetic.sphere_design(T_c, RADIUS_MM, n_points, mode, rng)
    q = synthetic.design_joints(nominal, T)
    measured = synthetic.measure_end_points(true_params, q, rng, noise_mm,
                                            t_meas_base_mm=T_MEAS_BASE_MM)
    held = np.random.default_rng([seed, 99])
    T_in = synthetic.sphere_design(T_c, RADIUS_MM, N_HELDOUT, mode, held)
    T_in[1:, :3, 3] = T_c[:3, 3] + ball_points(N_HELDOUT, RADIUS_MM, held)
    T_tw = synthetic.sphere_design(T_c, 2 * RADIUS_MM, N_HELDOUT, mode, held)
    q_in = synthetic.design_joints(nominal, T_in[1:])
    q_tw = synthetic.design_joints(nominal, T_tw[1:])
    return Case(design, n_points, noise_mm, seed, nominal, true_params, q, measured,
                q_in, fk(true_params, q_in)[1] + T_MEAS_BASE_MM,
                q_tw, fk(true_params, q_tw)[1] + T_MEAS_BASE_MM)


def fingerprint(case: Case) -> str:
    """Short hash of every array a method sees or is scored on."""
    h = hashlib.sha256()
    for a in (case.q, case.measured_mm, case.q_inside, case.truth_inside_mm, case.q_twice,
              case.truth_twice_mm):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:12]


def position_errors(predict, case: Case) -> dict:
    """Held-out error statistics (mm) of a predictor ``q (H, 6) -> (H, 3)`` measurement frame."""
    out = {}
    for label, q, truth in (("inside", case.q_inside, case.truth_inside_mm),
                            ("twice", case.q_twice, case.truth_twice_mm)):
        e = np.linalg.norm(predict(q) - truth, axis=1)
        out[label] = {"max": float(e.max()), "mean": float(e.mean()), "std": float(e.std())}
    return out


def offset_predictor(params: np.ndarray, q_fit: np.ndarray, measured_mm: np.ndarray):
    """Predictor from a kinematic model whose measurement-frame origin is fitted afterwards.

    The origin (a translation; the axes are parallel) that best fits ``measured_mm`` in least
    squares is the mean residual. Used for the nominal model (the "before" figures) and for
    any method that identifies displacements only.
    """
    origin = np.mean(measured_mm - fk(params, q_fit)[1], axis=0)
    return lambda q: fk(params, q)[1] + origin
