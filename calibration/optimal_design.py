"""Optimal pose design: choose the measurement views by their information about the arm.

The sphere plan (calibration/pose_design.py ``sphere_plan``) spreads ``points`` views evenly on
a sphere; every view costs robot time, and not every view teaches the joint estimate as much.
This module chooses a budget of views from a pool of candidate poses that passed the plan's
checks (joint limits with a margin, reach, IK branch, the board window in view, the sphere's
tilt and roll caps), by the Fisher information of the joint estimate (calibration/joint/):

- a candidate view's corners are predicted (every inner corner the camera model projects into
  the image from the view's predicted pose; a ``corner_stride`` grid of them, weighted by the
  stride squared, stands for all);
- its information about the global unknowns (MDH, mount, board pose, intrinsics, the print's
  scale and shape) is the pixel model's Gauss-Newton information ``J^T J / sigma_px^2`` with
  the view's own joint offsets (the arm's repeatability and backlash, prior ``sigma_q``)
  marginalised, exactly as the solver treats them (calibration/joint/solve.py), kept as a
  low-rank factor ``B_v`` (n, r): ``I_v = B_v B_v^T``;
- the views already made (start, hand-eye, board frame, centre, step 0's) and the solver's
  priors (the print's measurement and scale references among them) are the base information;
- ``d-optimal``: minimise ``log det`` of the arm block (MDH, compliance) of the posterior
  covariance, the other unknowns marginalised; ``a-optimal``: minimise the mean squared
  flange position error that covariance predicts over the candidates' configurations after
  the best rigid alignment (the base frame a gauge, as calibration/joint/solve.py
  ``predicted_error`` was before it also freed a point in the flange: the parameters that
  matter, weighted by what they do to the flange);
- greedy (each step adds the view that lowers the criterion most), then exchange passes
  (Fedorov: swap a chosen view for a candidate when that lowers the criterion), until no swap
  helps or ``exchange_passes`` are done.

Everything is arrays in, arrays out and a function of its inputs (the candidate pool is drawn
from ``seed``): a resumed or replayed run designs the same plan from the same observations.

Synopsis::

    centre, plan, design = designed_sphere_plan(robot, T_base_board, T_flange_cam, camera,
                                                board_ij, square_mm, size_mm, aim, q_start,
                                                criterion="a-optimal", views=16, base_views=made)
    plan.q            # (views, 6) rad, in travel order
    design.criterion  # criterion after greedy and exchange (design.history: per step)

Units: mm, rad, px. Frames ``T_a_b`` map points from b to a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armcal.cell_config.errors import InputDataError, KinematicsError

from . import pose_design as pd
from .kinematics import compliant_joints
from .robot_model import RobotModel

CRITERIA = ("d-optimal", "a-optimal")
DESIGN_CORNER_NOISE_PX = 0.03
"""Corner noise the design weighs pixels by (saddle refinement through MJPG: 0.02-0.05 px)."""
DESIGN_JOINT_NOISE_DEG = 0.002
"""Per-view joint scatter the design marginalises (repeatability and backlash, 0.0005-0.01 deg
in docs/simulation.md's ranges): what limits one view's information about the arm."""
CORNER_STRIDE = 2
"""Every ``CORNER_STRIDE``-th inner corner in rows and columns stands for its neighbours."""
CANDIDATE_SEED_OFFSET = 2000
"""The pool is drawn from ``seed + CANDIDATE_SEED_OFFSET`` (the verification uses seed + 1 and
seed + 1001): no candidate is a verification pose."""
WEAK_POSE_PRIOR = (1000.0, 1.0)
"""Prior sigma (mm, rad) on the mount and board pose in the design only: keeps the information
invertible before the views that determine them (the base views do); far below what one view
gives, so no choice depends on it."""
CHUNK_VIEWS = 40


@dataclass
class ViewSet:
    """Views to weigh: joint readings and the inner corners each sees.

    q: (V, 6) rad. ij: list of V (K_v, 2) int arrays of inner-corner (i row, j column) ids.
    """

    q: np.ndarray
    ij: list[np.ndarray]


@dataclass
class Design:
    """What :func:`select_views` chose and why.

    chosen: (B,) indices into the candidates, in the order greedy added them (after exchange).
    criterion: the criterion with the chosen views (``d-optimal``: log det of the arm block of
        the covariance, in mm and rad; ``a-optimal``: mean squared flange error, mm^2).
    base_criterion: the criterion with the base information alone.
    history: (B,) the criterion after each greedy step (before exchange).
    swaps: how many exchanges were made.
    """

    criterion_name: str
    chosen: np.ndarray
    criterion: float
    base_criterion: float
    history: np.ndarray
    swaps: int = 0
    candidates: int = 0
    dropped: list[tuple[int, str]] = field(default_factory=list)

    def summary(self) -> str:
        """One line for the routine's progress output."""
        unit = "mm RMS predicted flange error" if self.criterion_name == "a-optimal" else "log det"
        value = (f"{np.sqrt(max(self.criterion, 0.0)):.4f}" if self.criterion_name == "a-optimal"
                 else f"{self.criterion:.2f}")
        return (f"{self.criterion_name}: {len(self.chosen)} of {self.candidates} candidate poses, "
                f"{self.swaps} exchanges; {value} {unit}")


# --- information of one view -------------------------------------------------------------


def visible_corners(camera, T_board_cam: np.ndarray, board_ij: np.ndarray, square_mm: float,
                    border_px: float = 10.0) -> np.ndarray:
    """(K, 2) int inner-corner ids the camera model sees from ``T_board_cam`` (4, 4) mm: in
    front of it, inside the lens' field (no fold-back of the distortion polynomial) and
    ``border_px`` inside the image."""
    import cv2

    ij = np.asarray(board_ij, int).reshape(-1, 2)
    pts = np.c_[ij[:, 1] * square_mm, ij[:, 0] * square_mm, np.zeros(len(ij))]
    px, depth = pd.project_points(camera, T_board_cam, pts)
    w, h = camera.image_size
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float).reshape(-1, 1, 2)
    r_max = float(np.max(np.linalg.norm(cv2.undistortPoints(
        corners, np.asarray(camera.camera_matrix, float), np.asarray(camera.dist_coeffs, float)
    ).reshape(-1, 2), axis=1)))
    T_cam_board = np.linalg.inv(np.asarray(T_board_cam, float))
    pc = pts @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.hypot(pc[:, 0], pc[:, 1]) / pc[:, 2]
    keep = ((depth > 1.0) & (radius <= r_max) & (px[:, 0] >= border_px) & (px[:, 0] <= w - 1 - border_px)
            & (px[:, 1] >= border_px) & (px[:, 1] <= h - 1 - border_px))
    return ij[keep]


def _thin(ij: np.ndarray, stride: int) -> np.ndarray:
    ij = np.asarray(ij, int).reshape(-1, 2)
    return ij[(ij[:, 0] % stride == 0) & (ij[:, 1] % stride == 0)]


class InformationModel:
    """The joint estimate's pixel model linearised at the current estimates, for weighing views.

    Args:
        robot: NOMINAL model (the linearisation point of the arm; its limits unused).
        camera: camera model (``camera_matrix``, ``dist_coeffs`` with 4 or 5 coefficients).
        square_mm, board_size_mm: the board's square and squares area (w, h) mm.
        T_flange_cam, T_base_board: (4, 4) current estimates, mm.
        priors: :class:`armcal.calibration.joint.solve.JointPriors` (default: an office print).
        sigma_px, sigma_q_deg: corner noise (px) and per-view joint scatter (deg).
        compliance: count the compliance terms among the arm's unknowns (True: joints 2 and 3;
            or the 1-based joints, as the joint estimate takes them).
        corner_stride: corner thinning (see :data:`CORNER_STRIDE`).
    """

    def __init__(self, robot: RobotModel, camera, square_mm: float, board_size_mm: tuple[float, float],
                 T_flange_cam: np.ndarray, T_base_board: np.ndarray, *, priors=None,
                 sigma_px: float = DESIGN_CORNER_NOISE_PX, sigma_q_deg: float = DESIGN_JOINT_NOISE_DEG,
                 compliance: bool | tuple[int, ...] = False, corner_stride: int = CORNER_STRIDE):
        from .joint.solve import JointPriors, gauge_free

        if not (sigma_px > 0 and sigma_q_deg > 0):
            raise InputDataError(f"pose design: expected positive noise levels, got sigma_px {sigma_px} "
                                 f"and sigma_q {sigma_q_deg} deg")
        if np.asarray(camera.dist_coeffs).size not in (4, 5):
            raise InputDataError("pose design: the joint model weighs 4 or 5 distortion coefficients, "
                                 f"got {np.asarray(camera.dist_coeffs).size}")
        self.robot, self.camera = robot, camera
        self.square_mm, self.board_size_mm = float(square_mm), (float(board_size_mm[0]), float(board_size_mm[1]))
        self.T_fc = np.asarray(T_flange_cam, float)
        self.T_bb = np.asarray(T_base_board, float)
        self.priors = priors or JointPriors()
        self.sigma_px, self.sigma_q = float(sigma_px), float(np.deg2rad(sigma_q_deg))
        self.compliance = compliance
        self.stride = int(corner_stride)
        self.free, _ = gauge_free(robot)

    def _model(self, views: ViewSet):
        from .joint.model import CornerData, JointModel

        ij = [_thin(v, self.stride) for v in views.ij]
        view = np.concatenate([np.full(len(v), k) for k, v in enumerate(ij)]) if ij else np.zeros(0, int)
        allij = np.concatenate(ij) if ij else np.zeros((0, 2), int)
        data = CornerData(views.q, view, allij, np.zeros((len(allij), 2)))
        K = np.asarray(self.camera.camera_matrix, float)
        m = JointModel(self.robot, self.free, 5 if np.asarray(self.camera.dist_coeffs).size >= 5 else 4,
                       float(K[0, 1]), self.square_mm, self.board_size_mm, data, self.T_fc[:3, :3],
                       self.T_bb[:3, :3], compliance=self.compliance, view_noise=False)
        return m, self.start_vector(m)

    def start_vector(self, m) -> np.ndarray:
        """(n,) the linearisation point: nominal arm, current mount and board, the camera model,
        a flat print at the layout's scale."""
        from .jacobians import params_to_vector

        x = np.zeros(m.n)
        x[m.s_mdh] = params_to_vector(self.robot.params, self.robot.has_beta)[m.free]
        x[m.s_mount_t] = self.T_fc[:3, 3]
        x[m.s_board_t] = self.T_bb[:3, 3]
        K, D = np.asarray(self.camera.camera_matrix, float), np.asarray(self.camera.dist_coeffs, float)
        x[m.s_intr] = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], D[:m.n_dist]])
        return x

    def factors(self, views: ViewSet) -> np.ndarray:
        """(V, n, r) low-rank factors of every view's information about the global unknowns,
        its joint offsets marginalised: ``I_v = B[v] @ B[v].T`` (units of x: mm, rad, px)."""
        out = []
        for a in range(0, len(views.q), CHUNK_VIEWS):
            sub = ViewSet(views.q[a:a + CHUNK_VIEWS], views.ij[a:a + CHUNK_VIEWS])
            out.append(self._chunk_factors(sub))
        if not out:
            return np.zeros((0, 0, 0))
        return np.concatenate(out, axis=0)

    def _chunk_factors(self, views: ViewSet) -> np.ndarray:
        m, x = self._model(views)
        _, Lt, G, Gq = m.local_jacobian(x)
        n_loc = Lt.shape[0]
        b = m.data.bounds()
        w = float(self.stride ** 2) / self.sigma_px ** 2
        P = np.zeros((len(views.q), n_loc, m.n))
        P[:, :6, :m.n_pose] = G
        P[:, 6:, m.n_pose:] = np.eye(n_loc - 6)
        B = np.zeros((len(views.q), m.n, n_loc))
        for v in range(len(views.q)):
            A = Lt[:, :, b[v]:b[v + 1]].reshape(n_loc, -1)
            S = w * (A @ A.T)                                      # local information
            D = np.zeros((n_loc, 6))
            D[:6] = Gq[v]
            SD = S @ D
            # the view's joint offsets marginalised (prior sigma_q): a Schur complement
            S = S - SD @ np.linalg.solve(D.T @ SD + np.eye(6) / self.sigma_q ** 2, SD.T)
            ev, V = np.linalg.eigh(0.5 * (S + S.T))
            R = V * np.sqrt(np.maximum(ev, 0.0))
            B[v] = P[v].T @ R
        return B

    def base_information(self, views: ViewSet, q_workspace: np.ndarray):
        """The information before any candidate, and what the criteria weigh.

        ``views``: the views already made or certain (at least one). ``q_workspace`` (N, 6) rad:
        the configurations that set the MDH prior's workspace metric, as the solver sets it from
        every fitted view (pass the made views' and every candidate's, so the prior does not
        depend on which candidates are chosen). Returns (H0 (n, n) priors + those views, arm
        (k,) indices of the arm's unknowns in x, the JointModel of ``views`` (for
        :meth:`flange_weight`))."""
        from .joint.solve import _priors_matrix, _with_reference_rows

        m, x = self._model(views)
        qw = np.atleast_2d(np.asarray(q_workspace, float))
        workspace, _ = self._model(ViewSet(qw, [np.zeros((0, 2), int)] * len(qw)))
        C, _ = _priors_matrix(workspace, self.robot, self.priors, self.camera, x)
        C = _with_reference_rows(m, C, x, self.priors.references)
        H = C.T @ C
        weak = np.zeros(m.n)
        weak[m.s_mount_t] = weak[m.s_board_t] = 1.0 / WEAK_POSE_PRIOR[0] ** 2
        weak[m.s_mount_w] = weak[m.s_board_w] = 1.0 / WEAK_POSE_PRIOR[1] ** 2
        H += np.diag(weak)
        B = self.factors(views)
        H += np.einsum("vnr,vmr->nm", B, B)
        arm = np.arange(m.s_mdh.start, m.s_mdh.stop)
        if self.compliance:
            arm = np.r_[arm, np.arange(m.s_comp.start, m.s_comp.stop)]
        return H, arm, m

    def flange_weight(self, m, q_region: np.ndarray) -> np.ndarray:
        """(k, k) ``M^T M / N``: the mean squared flange position error (mm^2) a covariance of the
        arm's unknowns gives over the N configurations ``q_region`` (N, 6) rad, after the best
        rigid alignment (the base frame a gauge; the joint estimate's prediction also frees a
        point in the flange, which the designed plans were validated without)."""
        from .identifiability import project_out
        from .jacobians import joint_jacobian, position_jacobian_params
        from .kinematics import fk
        from .prior_fit import _rigid_columns

        q = np.atleast_2d(np.asarray(q_region, float))
        params = self.robot.params
        _, p = fk(params, q)
        cols = [position_jacobian_params(params, q, self.robot.has_beta)[:, :, self.free]]
        joints = compliant_joints(self.compliance)
        if joints:
            from .joint.model import torque_proxy

            Jq = joint_jacobian(params, q)[:, 0:3, :]
            tau = torque_proxy(self.robot, q, joints)
            cols.append(np.stack([Jq[:, :, j] * tau[:, k:k + 1] for k, j in enumerate(joints)], axis=2))
        M = project_out(np.concatenate(cols, axis=2).reshape(3 * len(q), -1), _rigid_columns(p))
        return M.T @ M / len(q)


# --- the criteria and the search -----------------------------------------------------------


def _inverse(H: np.ndarray) -> np.ndarray:
    from .joint.solve import _inverse as inverse

    return inverse(0.5 * (H + H.T))


def _criterion_after(Sigma: np.ndarray, B: np.ndarray, arm: np.ndarray, Q: np.ndarray | None,
                     criterion: str) -> np.ndarray:
    """(C,) the criterion with each candidate's information ``B`` (C, n, r) added to the
    posterior whose covariance is ``Sigma`` (n, n) (Woodbury on the r-wide factor)."""
    SB = np.einsum("nm,cmr->cnr", Sigma, B)
    K = np.eye(B.shape[2])[None] + np.einsum("cnr,cns->crs", B, SB)
    U = SB[:, arm, :]                                                    # (C, k, r)
    Sa = Sigma[np.ix_(arm, arm)][None] - U @ np.linalg.solve(K, np.transpose(U, (0, 2, 1)))
    return _value(Sa, Q, criterion)


def _value(Sa: np.ndarray, Q: np.ndarray | None, criterion: str) -> np.ndarray:
    Sa = 0.5 * (Sa + np.swapaxes(Sa, -1, -2))
    if criterion == "a-optimal":
        if Q is None:
            raise InputDataError("pose design: the a-optimal criterion needs the flange weight Q")
        return np.einsum("...ij,ji->...", Sa, Q)
    sign, logdet = np.linalg.slogdet(Sa)
    return np.where(sign > 0, logdet, np.inf)


def criterion_value(H: np.ndarray, arm: np.ndarray, Q: np.ndarray | None, criterion: str) -> float:
    """The criterion of an information matrix ``H`` (n, n): see the module docstring."""
    Sigma = _inverse(H)
    return float(_value(Sigma[np.ix_(arm, arm)], Q, criterion))


def select_views(B: np.ndarray, H0: np.ndarray, arm: np.ndarray, budget: int, criterion: str, *,
                 Q: np.ndarray | None = None, exchange_passes: int = 3, tol: float = 1e-9) -> Design:
    """Greedy then exchange: ``budget`` of the candidates (information factors ``B`` (C, n, r))
    added to the base information ``H0`` (n, n), minimising ``criterion`` on the arm block
    ``arm`` (k,) (``Q`` (k, k) for ``a-optimal``). Ties go to the lower index."""
    if criterion not in CRITERIA:
        raise InputDataError(f"pose design: criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    if criterion == "a-optimal" and Q is None:
        raise InputDataError("pose design: the a-optimal criterion needs the flange weight Q")
    C = len(B)
    if not 1 <= budget <= C:
        raise KinematicsError(f"pose design: {budget} views wanted from {C} usable candidate poses")
    info = np.einsum("cnr,cmr->cnm", B, B)                              # (C, n, n)
    chosen: list[int] = []
    H = H0.copy()
    history = []
    free = np.ones(C, bool)
    base = criterion_value(H0, arm, Q, criterion)
    for _ in range(budget):
        val = _criterion_after(_inverse(H), B, arm, Q, criterion)
        val = np.where(free, val, np.inf)
        k = int(np.argmin(val))
        chosen.append(k)
        free[k] = False
        H = H + info[k]
        history.append(float(val[k]))
    swaps = 0
    current = criterion_value(H, arm, Q, criterion)
    for _ in range(exchange_passes):
        swapped = False
        for pos in range(len(chosen)):
            out = chosen[pos]
            H_minus = H - info[out]
            val = _criterion_after(_inverse(H_minus), B, arm, Q, criterion)
            allowed = free.copy()
            allowed[out] = True
            val = np.where(allowed, val, np.inf)
            k = int(np.argmin(val))
            if k != out and val[k] < current - tol * max(abs(current), 1.0):
                chosen[pos] = k
                free[out], free[k] = True, False
                H = H_minus + info[k]
                current = criterion_value(H, arm, Q, criterion)
                swaps += 1
                swapped = True
        if not swapped:
            break
    return Design(criterion, np.array(chosen, int), current, base, np.array(history), swaps, C)


# --- the designed sphere plan ----------------------------------------------------------------


def candidate_directions(n: int, seed: int) -> np.ndarray:
    """(n, 3) camera-centre offsets (unit sphere = ``radius_mm``): the Fibonacci shell the sphere
    plan uses (half of them) and seeded points uniform in the ball (the rest)."""
    shell = pd.fibonacci_sphere(max(n // 2, 1))
    rng = np.random.default_rng(seed)
    k = n - len(shell)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(0.0, 1.0, (k, 1)) ** (1 / 3)
    return np.vstack([shell, u])


@dataclass
class DesignProblem:
    """What the search weighs: candidates' information factors ``B`` (C, n, r), the base
    information ``H0`` (n, n), the arm's unknowns ``arm`` (k,) and the flange weight ``Q``
    (k, k; None for d-optimal)."""

    B: np.ndarray
    H0: np.ndarray
    arm: np.ndarray
    Q: np.ndarray | None
    criterion: str

    def value(self, chosen) -> float:
        """The criterion with the candidates ``chosen`` (indices) added to the base."""
        B = self.B[np.asarray(chosen, int)]
        return criterion_value(self.H0 + np.einsum("cnr,cmr->nm", B, B), self.arm, self.Q, self.criterion)


def candidate_pool(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray, camera,
                   board_ij: np.ndarray, square_mm: float, aim_board_mm: np.ndarray, q_start: np.ndarray, *,
                   candidates: int = 400, distance_mm: float = 300.0, radius_mm: float = 75.0,
                   orientation: str = "varied", max_tilt_deg: float = 20.0, max_roll_deg: float = 30.0,
                   seed: int = 0, **check) -> tuple[pd.Plan, pd.Plan, list[np.ndarray]]:
    """(centre plan, pool, corners each pool pose sees): ``candidates`` wanted poses inside the
    sphere plan's geometry (the centre pose as :func:`pose_design.sphere_plan`; camera centres
    on and inside its ``radius_mm`` sphere; ``orientation``, tilt and roll caps as the sphere's),
    kept when they pass :func:`pose_design.plan_camera_poses`' checks (``check``) and the camera
    model predicts at least 6 (thinned) corners in view. ``pool.dropped`` says why the others
    were left out."""
    Tc = pd.centre_pose(aim_board_mm, distance_mm)
    centre = pd.plan_camera_poses(robot, T_base_board, T_flange_cam, camera, Tc[None], q_start,
                                  labels=["centre"], **check).require(1, "sphere centre pose")
    wanted = pd.sphere_camera_poses(Tc, candidates, radius_mm, orientation, aim_board_mm, max_tilt_deg,
                                    max_roll_deg, seed=seed + CANDIDATE_SEED_OFFSET,
                                    directions=candidate_directions(candidates, seed + CANDIDATE_SEED_OFFSET))
    labels = [f"candidate {i + 1}/{candidates}" for i in range(candidates)]
    pool = pd.plan_camera_poses(robot, T_base_board, T_flange_cam, camera, wanted, centre.q[0],
                                labels=labels, **check)
    seen = [visible_corners(camera, T, board_ij, square_mm) for T in pool.T_board_cam]
    usable = np.array([len(_thin(v, CORNER_STRIDE)) >= 6 for v in seen], bool)
    dropped = list(pool.dropped) + [(int(pool.index[i]), "fewer than 6 corners predicted in view")
                                    for i in np.flatnonzero(~usable)]
    keep = np.flatnonzero(usable)
    pool = pd.Plan(q=pool.q[keep], T_board_cam=pool.T_board_cam[keep], index=pool.index[keep],
                   dropped=sorted(dropped), labels=[pool.labels[i] for i in keep])
    return centre, pool, [seen[i] for i in keep]


REGIONS = ("sphere", "box")
REGION_CONFIGURATIONS = 400
"""Configurations the ``box`` region draws (seeded: :data:`CANDIDATE_SEED_OFFSET`)."""


def design_problem(info: InformationModel, centre: pd.Plan, pool: pd.Plan, seen: list[np.ndarray],
                   board_ij: np.ndarray, criterion: str, base_views: ViewSet | None = None,
                   region: str = "sphere") -> DesignProblem:
    """The :class:`DesignProblem` of a pool: the base is ``base_views`` and the centre pose.

    region: where the a-optimal criterion weighs the flange error: ``sphere``, the centre's and
    the pool's configurations; ``box``, configurations uniform in the joint-space box of the
    made views and the pool (the calibrated region the TRUE score draws from,
    calibration/truth_score.py ``sample_joint_box``), so views that keep the box's corners
    accurate count too."""
    from .truth_score import sample_joint_box

    if region not in REGIONS:
        raise InputDataError(f"pose design: region must be one of {', '.join(REGIONS)}, got {region!r}")
    centre_seen = visible_corners(info.camera, centre.T_board_cam[0], board_ij, info.square_mm)
    made = base_views if base_views is not None else ViewSet(np.zeros((0, 6)), [])
    base = ViewSet(np.vstack([np.reshape(made.q, (-1, 6)), centre.q]), [*made.ij, centre_seen])
    H0, arm, m = info.base_information(base, np.vstack([base.q, pool.q]))
    q_region = np.vstack([centre.q, pool.q])
    if region == "box":
        q_region = sample_joint_box(np.vstack([base.q, pool.q]), np.random.default_rng(CANDIDATE_SEED_OFFSET),
                                    REGION_CONFIGURATIONS)
    Q = info.flange_weight(m, q_region) if criterion == "a-optimal" else None
    return DesignProblem(info.factors(ViewSet(pool.q, seen)), H0, arm, Q, criterion)


def designed_sphere_plan(robot: RobotModel, T_base_board: np.ndarray, T_flange_cam: np.ndarray, camera,
                         board_ij: np.ndarray, square_mm: float, board_size_mm: tuple[float, float],
                         aim_board_mm: np.ndarray, q_start: np.ndarray, *, criterion: str = "a-optimal",
                         views: int = 16, candidates: int = 400, distance_mm: float = 300.0,
                         radius_mm: float = 75.0, orientation: str = "varied",
                         max_tilt_deg: float = 20.0, max_roll_deg: float = 30.0, seed: int = 0,
                         base_views: ViewSet | None = None, priors=None,
                         sigma_px: float = DESIGN_CORNER_NOISE_PX,
                         sigma_q_deg: float = DESIGN_JOINT_NOISE_DEG, compliance: bool | tuple[int, ...] = False,
                         order: bool = True, region: str = "sphere", **check) -> tuple[pd.Plan, pd.Plan, Design]:
    """The sphere step with ``views`` poses chosen by ``criterion`` from the
    :func:`candidate_pool` of ``candidates`` (every one through the plan's checks ``check``:
    window_size_mm, board_extent_mm, margin_px, ...).

    board_ij: (K, 2) int every inner corner (i row, j column) of the board (board point
    (j s, i s, 0) mm). base_views: the views made before (their decoded corners); the centre
    pose is added to them. region: where a-optimal weighs the flange error
    (:func:`design_problem`). Returns (centre plan, designed plan in travel order, :class:`Design`).
    Raises KinematicsError when fewer than ``views`` candidates are usable.
    """
    if criterion not in CRITERIA:
        raise InputDataError(f"pose design: criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    centre, pool, seen = candidate_pool(robot, T_base_board, T_flange_cam, camera, board_ij, square_mm,
                                        aim_board_mm, q_start, candidates=candidates, distance_mm=distance_mm,
                                        radius_mm=radius_mm, orientation=orientation, max_tilt_deg=max_tilt_deg,
                                        max_roll_deg=max_roll_deg, seed=seed, **check)
    if len(pool) < views:
        reasons = "; ".join(f"#{i}: {r}" for i, r in pool.dropped[:5])
        raise KinematicsError(f"pose design: only {len(pool)} of {candidates} candidate poses are "
                              f"usable (need {views}); {reasons}")
    info = InformationModel(robot, camera, square_mm, board_size_mm, T_flange_cam, T_base_board,
                            priors=priors, sigma_px=sigma_px, sigma_q_deg=sigma_q_deg, compliance=compliance)
    problem = design_problem(info, centre, pool, seen, board_ij, criterion, base_views, region)
    design = select_views(problem.B, problem.H0, problem.arm, views, criterion, Q=problem.Q)
    design.dropped = pool.dropped
    pick = np.sort(design.chosen)
    ordered = (pd.order_for_travel(pool.q[pick], centre.q[0], robot.max_speed) if order and views > 1
               else np.arange(views))
    pick = pick[ordered]
    plan = pd.Plan(q=pool.q[pick], T_board_cam=pool.T_board_cam[pick], index=pool.index[pick],
                   dropped=pool.dropped, labels=[f"designed {k + 1}/{views}" for k in range(views)])
    return centre, plan, design
