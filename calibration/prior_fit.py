"""MAP identification: measurements weighed against a prior on the parameter deviations.

The default identification. The arm's real geometry differs from its drawing by manufacturing
and assembly tolerances, so before any measurement each parameter deviation from nominal is
known to be of a certain size ``s_i`` (lengths in mm, angles in rad here; the user gives mm
and deg). The measurements add ``r(x) ~ N(0, sigma^2 I)``. The maximum a posteriori estimate
minimises::

    |r(x)|^2 / sigma^2 + (x - x_nom)^T G (x - x_nom)

with G the prior precision: ``diag(1 / s_i^2)`` (``tolerance``), or by default
(:func:`workspace_prior_root`) a prior isotropic in a workspace metric, i.e. in how much a
deviation changes the arm's shape around the data and over the joint range, sized by the
tolerances. The latter takes, among the deviations the data allow, the one that changes the
arm least where it was not measured (in the linear noise-free limit the remaining error is a
projection of nominal's, so never larger in that metric).

A combination of parameters that the data determines to much better than its prior sigma
follows the data; one that the data barely sees (the near-singular directions of the paper's
fixed-orientation sphere) stays near nominal, because moving it by a whole tolerance would
buy less than one noise sigma of fit. Unlike a ridge chosen by cross-validation on the same
data, this does not reward directions that only help on the sampled manifold.

The noise sigma is either given or estimated from the residuals, iterated to consistency:
``sigma^2 = |r|^2 / (m - edf)`` with ``edf`` the effective number of fitted parameters (the
nuisance ones plus ``sum s_k^2 / (s_k^2 + sigma^2)`` over the singular values of the
prior-scaled, nuisance-projected Jacobian). Noiseless data drive sigma to zero and the prior
out, so exact data are still reproduced exactly.

Nuisance parameters (the measurement frame) have a flat prior.

Tolerances per kind of parameter (:data:`PRIOR_GROUPS`): link lengths (d, a), joint offsets
(theta), twists (alpha, beta), the tool point and the tool axes. Their sizes are the user's
statement; :func:`evidence_scales` checks them against the data (empirical Bayes: the
marginal likelihood of the linearised problem, maximised over one scale factor per kind and
the noise sigma). A kind whose stated size the data clearly contradict is widened by that
factor (never narrowed: a stated tolerance is a ceiling on trust, not a floor).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from .identifiability import project_out
from .jacobians import position_jacobian_params
from .kinematics import fk

SIGMA_FLOOR_MM = 1e-12
"""Smallest noise sigma used (noiseless data converge toward it), mm."""


PRIOR_GROUPS = ("length", "offset", "twist", "tool_position", "tool_rotation")
"""Kinds of parameter with their own tolerance: d and a; theta; alpha and beta; the tool
point; the tool axes."""


def prior_group(name: str) -> str:
    """The :data:`PRIOR_GROUPS` kind of a parameter name (``a2`` -> ``length``)."""
    if name.startswith("tool_r"):
        return "tool_rotation"
    if name.startswith("tool_"):
        return "tool_position"
    kind = name.rstrip("0123456789")
    return {"theta": "offset", "alpha": "twist", "beta": "twist"}.get(kind, "length")


def prior_sigmas(names: list[str], prior_length_mm: float, prior_angle_rad: float, *,
                 prior_offset_rad: float | None = None, prior_tool_mm: float | None = None,
                 prior_tool_rad: float | None = None) -> np.ndarray:
    """(P,) prior sigma per parameter: mm for lengths and the tool point, rad for angles.

    Joint offsets (theta) default to ``prior_angle_rad``; the tool to 10x the arm's (a tool
    is rarely known to better than millimetres).
    """
    sizes = {"length": prior_length_mm, "twist": prior_angle_rad,
             "offset": prior_angle_rad if prior_offset_rad is None else prior_offset_rad,
             "tool_position": 10 * prior_length_mm if prior_tool_mm is None else prior_tool_mm,
             "tool_rotation": 10 * prior_angle_rad if prior_tool_rad is None else prior_tool_rad}
    return np.array([sizes[prior_group(n)] for n in names], dtype=float)


def effective_parameters(J_kin_free: np.ndarray, J_nui: np.ndarray, prior_root: np.ndarray,
                         sigma: float) -> float:
    """Effective number of fitted parameters (trace of the hat matrix) at noise ``sigma``.

    ``prior_root`` (F, F): C with prior precision C^T C (diag(1 / prior_sd) for independent
    parameter priors).
    """
    A = project_out(J_kin_free @ np.linalg.inv(prior_root), J_nui)
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.zeros(0)
    return float(J_nui.shape[1] + np.sum(s**2 / (s**2 + sigma**2)))


def posterior_covariance(J_free: np.ndarray, n_kin: int, prior_root: np.ndarray, w: np.ndarray,
                         sigma: float) -> np.ndarray:
    """Posterior covariance of [free kinematic params, nuisance] (linearised), their units.

    ``(J^T J / sigma^2 + Lambda)^-1`` with ``Lambda = C^T C`` (``prior_root`` C, (F, F)) on the
    kinematic part and 0 (flat) on the nuisance; computed in scaled units (columns times
    ``1 / w``).
    """
    A = J_free / w
    precision = A.T @ A / sigma**2
    Cs = prior_root / w[:n_kin]
    precision[:n_kin, :n_kin] += Cs.T @ Cs
    C = np.linalg.pinv(precision, rcond=1e-15, hermitian=True)
    return C / np.outer(w, w)


def solve_map(problem, x0: np.ndarray, w: np.ndarray, prior_root: np.ndarray,
              noise_mm: float | None, max_nfev: int, max_passes: int = 40):
    """MAP fit of ``problem`` (an identification ``_Problem``) from ``x0``.

    Args:
        x0: start [free kinematic params, nuisance]; w: (len(x0),) mm-equivalent per unit.
        prior_root: (F, F) C, the prior precision of the free kinematic deviations being
            C^T C (``diag(1 / prior_sd)`` or :func:`workspace_prior_root`).
        noise_mm: known measurement noise sigma per axis, or None to estimate it.

    Returns:
        (x, sigma_mm, info): the estimate, the noise sigma used at the end, and a dict with
        ``sigma_history_mm``, ``effective_parameters``, ``passes``, ``function_evaluations``,
        ``status``, ``message``.
    """
    F = len(problem.free)
    x_nom = problem.x_nom[problem.free]
    x = np.asarray(x0, float).copy()
    r = problem.residual(x)
    n_res = len(r)
    if noise_mm is not None:
        sigma = max(float(noise_mm), SIGMA_FLOOR_MM)
    else:                               # nominal misfit: an upper bound, refined below
        sigma = max(float(np.sqrt(r @ r / max(n_res - problem.n_nuisance, 1))), SIGMA_FLOOR_MM)
    history = [sigma]
    nfev, status, message, edf = 0, 1, "", 0.0
    passes = 0
    for passes in range(1, max_passes + 1):
        s = sigma

        def fun(z, s=s):
            return np.concatenate([problem.residual(z), s * (prior_root @ (z[:F] - x_nom))])

        def jac(z, s=s):
            J = problem.jacobian(z)
            reg = np.zeros((F, J.shape[1]))
            reg[:, :F] = s * prior_root
            return np.concatenate([J, reg], axis=0)

        res = scipy.optimize.least_squares(fun, x, jac=jac, method="lm", x_scale=1.0 / w,
                                           xtol=1e-10, ftol=1e-10, gtol=1e-10,
                                           max_nfev=max_nfev)
        nfev += int(res.nfev)
        status, message = int(res.status), str(res.message)
        if status < 0 or not np.all(np.isfinite(res.x)):
            return res.x, sigma, {"status": status, "message": message}
        x = res.x
        J_kin, J_nui = problem.jacobians(x)
        edf = effective_parameters(J_kin[:, problem.free], J_nui, prior_root, sigma)
        if noise_mm is not None:
            break
        r = problem.residual(x)
        new = max(float(np.sqrt(r @ r / max(n_res - edf, 1.0))), SIGMA_FLOOR_MM)
        history.append(new)
        settled = abs(np.log(new / sigma)) < 1e-2
        sigma = new
        if settled or (new <= SIGMA_FLOOR_MM * 10 and passes > 1):
            break
    info = {"sigma_history_mm": [float(v) for v in history], "effective_parameters": edf,
            "passes": passes, "function_evaluations": nfev, "status": status,
            "message": message}
    return x, sigma, info


WORKSPACE_SPREADS = (1.0, 2.0, 4.0)
"""Neighbourhoods of the workspace metric: joints at the data's centre plus N(0, (k sd)^2)."""
WORKSPACE_POINTS = 100
"""Configurations per neighbourhood (and in the whole-workspace block)."""
TOLERANCE_WEIGHT = 0.1
"""Share of the tolerance prior's precision added to the workspace-metric prior.

It bounds each parameter (no deviation of many tolerances in a direction the workspace metric
barely sees, e.g. rigid motions of the base) and adds a little of the per-parameter prior's
average gain. Measured on 20 true arms of the paper's fixed design (seeds 30-49, noise 0.001
and 0.05 mm): 0.01 let angles drift to 0.76 deg and was worse than nominal over the whole
workspace on 3 of 20 arms; 0.3 was worse than nominal on 1-2; 0.1 on none, angles <= 0.33 deg.
On a second centre (650, 0, 450) mm, seeds 70-89: 0.1 left 1 of 20 arms 5 % worse at 1x-4x
at 0.001 mm noise (0.03: none there, but 2 of 20 on the first design): no value is perfect.
"""


def _rigid_columns(p: np.ndarray) -> np.ndarray:
    """(3N, 6) derivatives of N points under a small rigid motion (translation, rotation)."""
    n = len(p)
    c = p - p.mean(axis=0)
    cols = []
    for i in range(3):
        e = np.zeros((n, 3))
        e[:, i] = 1.0
        axis = np.zeros(3)
        axis[i] = 1.0
        cols += [e.ravel(), np.cross(axis, c).ravel()]
    return np.stack(cols, axis=1)


def workspace_configurations(robot, q_centre: np.ndarray, q_sd: np.ndarray,
                             rng: np.random.Generator) -> list[np.ndarray]:
    """Blocks of configurations (rad) the metric is taken over: around ``q_centre`` with
    per-joint sigma ``k * q_sd`` for k in WORKSPACE_SPREADS (inside the limits), and uniform
    in the joint limits (the whole workspace)."""
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    blocks = []
    for k in WORKSPACE_SPREADS:
        qs = q_centre + rng.normal(size=(WORKSPACE_POINTS * 4, len(q_centre))) * k * q_sd
        qs = qs[np.all((qs >= lo) & (qs <= hi), axis=1)][:WORKSPACE_POINTS]
        if len(qs):
            blocks.append(qs)
    blocks.append(rng.uniform(lo, hi, (WORKSPACE_POINTS, len(q_centre))))
    return blocks


def workspace_grams(robot, blocks: list[np.ndarray], point_jacobian=None) -> list[np.ndarray]:
    """(P, P) per block: J_b^T J_b / n_b, J_b the position Jacobian (every parameter, nominal
    geometry) of the block's configurations with a rigid motion projected out (only the shape
    of the workspace matters: the measurement frame is free).

    ``point_jacobian(q) -> (p (N, 3), J (N, 3, K))`` gives the measured point and its
    Jacobian (default: the flange and the MDH parameters).
    """
    if point_jacobian is None:
        def point_jacobian(qs):
            return fk(robot.params, qs)[1], position_jacobian_params(robot.params, qs,
                                                                     robot.has_beta)
    grams = []
    for qs in blocks:
        p, J = point_jacobian(qs)
        Jp = project_out(J.reshape(-1, J.shape[2]), _rigid_columns(p))
        grams.append(Jp.T @ Jp / len(qs))
    return grams


def workspace_precision(grams: list[np.ndarray], prior_sd: np.ndarray,
                        free: np.ndarray) -> np.ndarray:
    """(F, F) prior precision G of the workspace-metric prior (see :func:`workspace_prior_root`)."""
    F = len(free)
    Sig = prior_sd**2
    G = np.zeros((F, F))
    for gram in grams:
        Gb = gram[np.ix_(free, free)]
        G += Gb / max(float(np.sum(np.diag(Gb) * Sig)), 1e-300)
    G *= F / max(float(np.sum(np.diag(G) * Sig)), 1e-300)
    G += TOLERANCE_WEIGHT * np.diag(1.0 / Sig)
    return 0.5 * (G + G.T)


def workspace_prior_root(grams: list[np.ndarray], prior_sd: np.ndarray,
                         free: np.ndarray) -> np.ndarray:
    """(F, F) C with C^T C the prior precision of the workspace-metric prior.

    ``grams`` from :func:`workspace_grams`, restricted to the ``free`` parameters. Each block
    is normalised so the tolerance prior (``prior_sd``, (F,)) predicts the same mean squared
    error in it; their sum is scaled so ``E[d^T G d] = F`` under the tolerance prior. The
    prior is then isotropic in the workspace metric with the size the tolerances imply: among
    the deviations the data allow, the one that changes the arm's workspace least.
    ``TOLERANCE_WEIGHT`` times the tolerance precision is added, which keeps every parameter
    within a few tolerances.
    """
    ev, V = np.linalg.eigh(workspace_precision(grams, prior_sd, free))
    return (V * np.sqrt(np.maximum(ev, 0.0))).T


EVIDENCE_GAIN_MIN = 5.0
"""Log-evidence gain (nats) over the stated prior needed to widen it: 2 ln B > 10, "very
strong" evidence on Kass and Raftery's scale (J. Am. Stat. Assoc. 90, 1995), so a prior
is widened only when the data clearly contradict it, never by a chance fluctuation."""
MAX_WIDENING = 1e3
"""Largest factor a stated tolerance is widened by."""


def evidence_scales(A: np.ndarray, y: np.ndarray, J_nui: np.ndarray, groups: list[str],
                    precision_of, noise_mm: float | None) -> dict:
    """Empirical-Bayes check of the prior's size: one scale factor per kind, and the noise.

    The problem linearised at the current estimate: ``y = A d + J_nui n + e`` with ``d`` the
    free kinematic deviations from nominal (prior N(0, G(s)^-1)), ``n`` the nuisance (flat),
    ``e ~ N(0, sigma^2)``. With the nuisance projected out the marginal likelihood is
    Gaussian, ``y ~ N(0, sigma^2 I + A G^-1 A^T)``, evaluated in parameter space:

        -2 log p = m log sigma^2 + logdet(G + K / sigma^2) - logdet(G)
                   + (y^T y - b^T (G + K / sigma^2)^-1 b / sigma^2) / sigma^2

    (K = A^T A, b = A^T y, m the residual count less the nuisance). It is maximised over
    ``log s_g >= 0`` per kind in ``groups`` and over ``log sigma`` unless ``noise_mm`` is given.

    Args:
        A: (m, F) residual Jacobian w.r.t. the free kinematic parameters (their units).
        y: (m,) linearised data ``A d_current - r_current``.
        J_nui: (m, N) nuisance Jacobian.
        groups: F kind labels (:func:`prior_group`).
        precision_of: ``scales (F,) -> G (F, F)``, the prior precision when each parameter's
            tolerance is multiplied by its scale.
        noise_mm: known noise sigma, or None.

    Returns:
        {"scales": {kind: factor}, "sigma_mm", "log_evidence_gain"} (gain of the maximum over
        the stated prior, nats).
    """
    import scipy.optimize as opt

    A = project_out(A, J_nui)
    if J_nui.shape[1]:
        Q = np.linalg.qr(J_nui)[0]
        y = y - Q @ (Q.T @ y)
    m = len(y) - J_nui.shape[1]
    K, b, yy = A.T @ A, A.T @ y, float(y @ y)
    kinds = sorted(set(groups))
    idx = np.array([kinds.index(g) for g in groups])

    def neg2logp(z):
        s = np.exp(z[:len(kinds)])
        sigma2 = np.exp(2 * z[-1]) if noise_mm is None else noise_mm**2
        G = precision_of(s[idx])
        M = G + K / sigma2
        sg, ldG = np.linalg.slogdet(G)
        sm, ldM = np.linalg.slogdet(M)
        if sg <= 0 or sm <= 0:
            return 1e300
        quad = (yy - b @ np.linalg.solve(M, b) / sigma2) / sigma2
        return m * np.log(sigma2) + ldM - ldG + quad

    sigma0 = np.sqrt(max(yy / max(m, 1), 1e-24))
    z0 = np.concatenate([np.zeros(len(kinds)), [np.log(sigma0)]])
    base = neg2logp(np.concatenate([np.zeros(len(kinds)), [z0[-1]]]))
    if noise_mm is None:       # the stated prior's own best sigma, for a fair gain
        r = opt.minimize_scalar(lambda ls: neg2logp(np.concatenate([np.zeros(len(kinds)), [ls]])),
                                bounds=(np.log(sigma0) - 15, np.log(sigma0) + 2),
                                method="bounded")
        base, z0[-1] = float(r.fun), float(r.x)
    bounds = [(0.0, np.log(MAX_WIDENING))] * len(kinds) + \
        [(z0[-1] - 15, z0[-1] + 5) if noise_mm is None else (z0[-1], z0[-1])]
    zs = z0.copy()
    zs[:len(kinds)] = 1.0           # start inside: the evidence is flat at the lower bound
    best = opt.minimize(neg2logp, zs, method="L-BFGS-B", bounds=bounds,
                        options={"ftol": 1e-8, "maxiter": 200})
    if best.fun > base:
        best.x, best.fun = np.concatenate([np.zeros(len(kinds)), [z0[-1]]]), base
    gain = 0.5 * (base - float(best.fun))
    scales = {k: float(np.exp(best.x[i])) for i, k in enumerate(kinds)}
    sigma = float(np.exp(best.x[-1])) if noise_mm is None else float(noise_mm)
    return {"scales": scales, "sigma_mm": sigma, "log_evidence_gain": float(gain)}
