"""The simulated cell: the arm, its true geometry, the board and the camera mount.

Frames (``T_a_b`` maps points from b to a; mm)::

    T_base_flange(q)  = fk(true params, q)                 the arm with its error set
    T_base_board      board lying nearly level below the camera (from ``simulation``)
    T_flange_cam      the camera mount on the flange
    T_board_cam(q)    = inv(T_base_board) @ T_base_flange(q) @ T_flange_cam

A cell whose ``camera.mount`` is ``fixed`` (eye-to-hand) swaps the roles: the camera is fixed
in the base at ``T_base_cam`` (``simulation.base_cam``) and the board rides on the flange at
``T_flange_board`` (``simulation.flange_board``)::

    T_board_cam(q)    = inv(T_base_flange(q) @ T_flange_board) @ T_base_cam

The simulated camera renders from ``T_board_cam()`` either way, so it draws the board on the
flange from ``T_cam_board = inv(T_base_cam) @ T_base_flange(q) @ T_flange_board``; every error
source of the arm, the print and the camera stays as it is.

Board frame (calibration/vision/board.py): origin at the outer top-left corner of the
squares, x along the columns, y along the rows, z into the board, i.e. pointing down and
away from the camera, which looks down. ``board_centre_base_mm`` is where the centre of the
squares area lies; the origin follows from the layout's ``size_mm``. The level board's
rotation is ``Rz(board_yaw_deg) @ Rx(board_tilt_deg) @ diag(1, -1, -1)``.

What a real cell adds (docs/simulation.md; the ``simulation`` keys in docs/cell-format.md):

- the print (``simulation.print``): scale in x and y, bow, twist and waviness
  (:class:`~armcal.calibration.vision.print_shape.PrintShape`); the camera sees the bent
  print, so the true 3-D corners are :meth:`SimulatedWorld.board_corners`, not the layout's;
- the camera (``simulation.camera_error``): the images are rendered with
  :attr:`SimulatedWorld.render_camera`, the cell's ``camera.model`` (what the routine is
  given) off from it as after an earlier calibration;
- the arm (``simulation.arm``): repeatability, backlash, gravity compliance of joints 2-3,
  encoder resolution and thermal growth (:class:`~.arm.ArmErrors`): the controller reports
  the motor encoders, the camera moves with the links.

Values given as ``[lo, hi]`` are drawn uniformly with the cell's seed (``default_rng([seed,
7])``, a stream of its own, so a world without these keys is the one it always was).

Synopsis::

    world = SimulatedWorld.from_cell(load_cell("cells/sim-edv6007.yaml"))   # armcal.drivers.cell
    world.arm.command_move(q_deg, 30.0)      # what the simulated controller's servers do
    T = world.T_board_cam()                  # (4, 4) true camera pose now (the sim camera)

    # without servers or images: truth for any joint configurations (docs/simulation.md)
    world = SimulatedWorld.from_cell_file("cells/sim-edv6007.yaml")
    s = world.sample(q_commanded_rad, rng=np.random.default_rng(1))
    s.T_base_flange, s.q_reported_rad        # (N, 4, 4) true flange, (N, 6) what is reported
    ids, P = world.board_corners()           # true 3-D corners in the board frame, mm
    uv = world.render_camera.project(s.T_board_cam[0], P)   # exact pixels of view 0
    ids, uv = world.corner_pixels(s.T_board_cam[0])          # only those the camera sees
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from armcal.calibration.joint.synthetic import level_board
from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.poses import transform_from_rotvec_deg
from armcal.calibration.robot_model import RobotModel
from armcal.calibration.synthetic import random_error_set
from armcal.cell_config.cell import Cell
from armcal.cell_config.simulation import (
    ArmSection,
    CameraErrorSection,
    PrintSection,
    SimulationSection,
    draw,
)

from .arm import ArmErrors, SimulatedArm

WIRE_RESOLUTION_DEG = 0.001
"""What the shipped register map (int32 millidegrees) rounds reported joints to."""


@dataclass
class PoseSample:
    """Truth for N joint configurations (:meth:`SimulatedWorld.sample`); rad and mm.

    q_commanded_rad (N, 6): what was commanded. q_reported_rad (N, 6): what the controller
    reports (encoder, wire rounding). q_true_rad (N, 6): where the links are.
    T_base_flange (N, 4, 4): the true flange. T_base_cam, T_board_cam (N, 4, 4): the true
    camera in the base and in the board frame.
    """

    q_commanded_rad: np.ndarray
    q_reported_rad: np.ndarray
    q_true_rad: np.ndarray
    T_base_flange: np.ndarray
    T_base_cam: np.ndarray
    T_board_cam: np.ndarray


def board_size_mm(layout) -> tuple[float, float]:
    """(width along x, height along y) of the board's squares area, mm."""
    if hasattr(layout, "size_mm"):
        w, h = layout.size_mm
        return float(w), float(h)
    return float(layout.cols * layout.square_mm), float(layout.rows * layout.square_mm)


class SimulatedWorld:
    """The true state of a simulated cell.

    Attributes:
        arm: the :class:`SimulatedArm` (joint state; the servers drive it).
        robot: the nominal RobotModel (what the solver starts from).
        true_robot: nominal + error set (what the arm really is; unknown to the solver).
        T_base_board: (4, 4) board frame in the base frame, mm (None with a fixed camera).
        T_flange_cam: (4, 4) camera frame in the flange frame, mm (OpenCV camera axes; None
            with a fixed camera).
        fixed_camera: the camera is fixed in the base (``camera.mount: fixed``).
        T_base_cam: (4, 4) the fixed camera in the base frame, mm (None on the flange).
        T_flange_board: (4, 4) the board on the flange, mm (None with the board fixed).
        layout: the board layout given (or None).
        print_shape: the print as it really is (PrintShape; the exact print when not set).
        render_camera: the TRUE intrinsics the images are rendered with (None: no camera).
        given_camera: the intrinsics the cell hands the routine (``camera.model``), or None.
        nominal_camera: the intrinsics ``simulation.camera_error`` is applied to
            (``camera.simulated_model``, else ``camera.model``); default ``given_camera``.
        arm_errors: the arm's link and encoder errors (:class:`~.arm.ArmErrors`).
        scale_bar: a loose scale bar lying on the board (:class:`~.scale_bar.SimulatedScaleBar`),
            which the camera sees, or None.
    """

    def __init__(self, arm: SimulatedArm, robot: RobotModel, true_robot: RobotModel,
                 T_base_board: np.ndarray | None, T_flange_cam: np.ndarray | None, layout=None,
                 settings: dict[str, Any] | None = None, *, print_shape=None, render_camera=None,
                 given_camera=None, nominal_camera=None, T_base_cam=None, T_flange_board=None,
                 scale_bar=None):
        self.arm = arm
        self.robot = robot
        self.true_robot = true_robot
        self.fixed_camera = T_base_cam is not None
        if self.fixed_camera == (T_flange_board is None) or self.fixed_camera != (T_base_board is None):
            raise ValueError("a simulated world has a board in the base and a camera on the flange, "
                             "or a camera in the base and a board on the flange")
        self.T_base_board = None if T_base_board is None else np.asarray(T_base_board, float)
        self.T_flange_cam = None if T_flange_cam is None else np.asarray(T_flange_cam, float)
        self.T_base_cam = None if T_base_cam is None else np.asarray(T_base_cam, float)
        self.T_flange_board = None if T_flange_board is None else np.asarray(T_flange_board, float)
        self.layout = layout
        self.settings = dict(settings or {})
        self.print_shape = print_shape
        self.scale_bar = scale_bar
        self.render_camera = render_camera
        self.given_camera = given_camera
        self.nominal_camera = nominal_camera if nominal_camera is not None else given_camera
        self.arm_errors = arm.errors
        self.q0_rad = arm.motor_joints()
        """(6,) rad: where the arm starts (a run's first move starts here)."""
        if self.arm_errors.gravity_compliance_deg.any() and arm.deflection is None:
            arm.deflection = self._deflection

    def _deflection(self, q_motor_rad: np.ndarray) -> np.ndarray:
        return self.arm_errors.gravity_deflection(self.true_robot.params, q_motor_rad)

    def true_params(self, thermal_fraction: float | None = None) -> np.ndarray:
        """(6, 5) MDH params of the true arm, grown by the warm-up (default: as far as the
        moves made so far have got it)."""
        e = self.arm_errors
        if not e.thermal_growth_ppm:
            return self.true_robot.params
        if thermal_fraction is None:
            thermal_fraction = e.thermal_fraction(self.arm.moves_made)
        return e.thermal_params(self.true_robot.params, thermal_fraction)

    @property
    def error_set(self) -> np.ndarray:
        """(6, 5) true minus nominal parameters (mm, rad)."""
        return self.true_robot.params - self.robot.params

    def T_base_flange_at(self, q_rad) -> np.ndarray:
        """(4, 4) true flange pose with the LINKS at ``q_rad`` (6,) (no link errors added)."""
        return fk_matrix(self.true_params(), np.asarray(q_rad, float)[None])[0]

    def T_board_cam_at(self, q_rad) -> np.ndarray:
        """(4, 4) true camera pose in the board frame with the links at ``q_rad`` (6,) rad."""
        return self._board_cam(self.T_base_flange_at(q_rad)[None])[0]

    def _board_cam(self, T_base_flange: np.ndarray) -> np.ndarray:
        """(N, 4, 4) T_board_cam of the (N, 4, 4) true flange poses (either mount)."""
        if self.T_base_cam is not None and self.T_flange_board is not None:
            return np.linalg.inv(T_base_flange @ self.T_flange_board) @ self.T_base_cam
        assert self.T_base_board is not None and self.T_flange_cam is not None   # the constructor's rule
        return np.linalg.inv(self.T_base_board) @ T_base_flange @ self.T_flange_cam

    def T_base_cam_of(self, T_base_flange: np.ndarray) -> np.ndarray:
        """(N, 4, 4) the true camera in the base frame at the (N, 4, 4) true flange poses."""
        if self.T_base_cam is not None:
            return np.broadcast_to(self.T_base_cam, T_base_flange.shape).copy()
        assert self.T_flange_cam is not None                                     # the constructor's rule
        return T_base_flange @ self.T_flange_cam

    # --- truth without servers or images (docs/simulation.md) ------------------------------

    def sample(self, q_commanded_rad, *, rng: np.random.Generator | None = None, approach=None,
               scatter: bool = True, thermal_fraction: float = 1.0,
               wire_resolution_deg: float = WIRE_RESOLUTION_DEG) -> PoseSample:
        """Truth for arbitrary commanded configurations, as the simulated controller would
        have it after moving there (at rest).

        q_commanded_rad: (N, 6) or (6,). rng: draws the repeatability scatter and the reading
        noise (default ``default_rng([seed, 11])``). approach: (N, 6) or (6,) signs (+1: the
        joint arrived moving positive) for the backlash; default random per joint. scatter: False
        for the arm's mean position over repeated moves (the repeatability scatter left out: what
        ISO 9283's pose accuracy measures, the barycentre of many visits). thermal_fraction:
        warm-up state (1 warm, 0 cold). wire_resolution_deg: the register map's rounding of
        the reported joints (0 for none).
        """
        q = np.atleast_2d(np.asarray(q_commanded_rad, dtype=float))
        n = len(q)
        rng = np.random.default_rng([int(self.settings.get("seed", 0)), 11]) if rng is None else rng
        e = self.arm_errors
        if approach is None:
            approach = np.where(rng.uniform(size=(n, 6)) < 0.5, -1.0, 1.0)
        approach = np.broadcast_to(np.asarray(approach, dtype=float), (n, 6))
        drawn = np.deg2rad(rng.normal(0.0, e.repeatability_deg, (n, 6))) if e.repeatability_deg else 0.0
        link_scatter = drawn if scatter else 0.0
        params = self.true_params(thermal_fraction)
        q_true = (q + link_scatter - 0.5 * np.deg2rad(e.backlash_deg) * approach
                  + e.gravity_deflection(self.true_robot.params, q))
        reported = np.rad2deg(q)
        if self.arm.joint_noise_deg > 0:
            reported = reported + rng.normal(0.0, self.arm.joint_noise_deg, (n, 6))
        for res in (e.encoder_resolution_deg, wire_resolution_deg):
            if res > 0:
                reported = np.round(reported / res) * res
        T_base_flange = fk_matrix(params, q_true)
        return PoseSample(q, np.deg2rad(reported), q_true, T_base_flange,
                          self.T_base_cam_of(T_base_flange), self._board_cam(T_base_flange))

    def move_times_s(self, moves) -> np.ndarray:
        """(N, 2) simulated seconds (motion, settle) the simulated arm takes for ``moves``, a
        run's accepted moves in order as [(joints_deg (6,), speed_deg_s)], from the start pose:
        the arm's own motion rule on a clock of its own (the live arm's clock would show the
        same: tests/test_robot_time.py). Settle is the controller's in-position delay."""
        clock = [0.0]
        arm = SimulatedArm(self.arm.limits_rad, q0_rad=self.q0_rad, clock=lambda: clock[0],
                           settle_time_s=self.arm.settle_time_s, max_speed_deg_s=self.arm.max_speed_deg_s)
        out = np.zeros((len(moves), 2))
        for k, (q_deg, speed) in enumerate(moves):
            if arm.command_move(q_deg, speed).name != "OK":
                raise ValueError(f"move {k + 1}: the simulated arm refuses it ({q_deg}, {speed} deg/s)")
            out[k] = arm.last_move_duration_s, arm.settle_time_s
            clock[0] += out[k].sum()
        return out

    def board_corners(self, ids=None) -> tuple[np.ndarray, np.ndarray]:
        """(ids (K,), P (K, 3)): the board's inner corners where the print really has them,
        in the board frame (mm). ``ids`` None: all of them."""
        if ids is None:
            ids, pts = self.layout.inner_corners()
        else:
            ids = np.asarray(ids)
            pts = self.layout.inner_corner_points(ids)
        if self.print_shape is not None:
            pts = self.print_shape.to_physical(pts)
        return ids, np.asarray(pts, dtype=float)

    def corner_pixels(self, T_board_cam: np.ndarray, *, border_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(ids (K,), uv (K, 2)): the exact pixels of the true 3-D corners that the TRUE camera
        at ``T_board_cam`` (4, 4) sees inside the image (at least ``border_px`` from its edge),
        as :func:`~armcal.drivers.sim.render.visible_corners` of the rendered print.
        No corner noise is added."""
        from armcal.drivers.sim.render import visible_corners

        if self.render_camera is None:
            raise ValueError("this world has no camera model to project with (camera.model)")
        return visible_corners(self.layout, self.render_camera, T_board_cam, border_px=border_px,
                               print_shape=self.print_shape)

    def board_corners_base(self, ids=None) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`board_corners`, in the base frame (a board lying in the cell)."""
        if self.T_base_board is None:
            raise ValueError("the board rides on the flange: its corners have no fixed base position")
        ids, P = self.board_corners(ids)
        return ids, P @ self.T_base_board[:3, :3].T + self.T_base_board[:3, 3]

    def sources(self) -> dict:
        """Every error source of this world in the cell file's units (for reports).

        ``camera_error`` is the error the world applied: the rendering intrinsics against the
        ones it was applied to (``camera.simulated_model``, else ``camera.model``), not how far
        the model handed to the routine is from them when the two files differ."""
        cam = None
        if self.render_camera is not None and self.nominal_camera is not None:
            # against the model the error was applied to: a cell with no camera.model (step 0
            # calibrates) still renders its simulated_model off by simulation.camera_error
            g, r = self.nominal_camera, self.render_camera
            cam = {"fx_pct": 100.0 * (r.fx / g.fx - 1.0), "fy_pct": 100.0 * (r.fy / g.fy - 1.0),
                   "cx_px": r.principal_point[0] - g.principal_point[0],
                   "cy_px": r.principal_point[1] - g.principal_point[1],
                   "k1_pct": (100.0 * (r.dist_coeffs[0] / g.dist_coeffs[0] - 1.0)
                              if g.dist_coeffs.size and g.dist_coeffs[0] else 0.0)}
        err = self.error_set
        return {"seed": self.settings.get("seed", 0),
                "geometry": {"length_rms_mm": float(np.sqrt(np.mean(err[:, 1:3] ** 2))),
                             "angle_rms_deg": float(np.rad2deg(np.sqrt(np.mean(err[:, [0, 3]] ** 2))))},
                "print": None if self.print_shape is None else self.print_shape.summary(),
                "camera_error": cam, "arm": self.arm_errors.summary(),
                "joint_reading_noise_deg": self.arm.joint_noise_deg,
                "image": self.settings.get("image", {})}

    @classmethod
    def from_cell_file(cls, name: str | Path, **kw) -> SimulatedWorld:
        """The world of a cell file (a path, or a name among the shipped cells)."""
        from armcal.drivers.cell import load_cell

        return cls.from_cell(load_cell(name), **kw)

    def T_board_cam(self) -> np.ndarray:
        """(4, 4) true camera pose in the board frame now (where the arm really is)."""
        return self.T_board_cam_at(self.arm.true_joints())

    def T_board_cam_settled(self) -> np.ndarray:
        """(4, 4) what :meth:`T_board_cam` will be once the current move has ended."""
        return self.T_board_cam_at(self.arm.settled_true_joints())

    @classmethod
    def from_cell(cls, cell: Cell, *, robot: RobotModel | None = None, layout=None,
                  clock=None) -> SimulatedWorld:
        """Build the world from a cell's ``simulation`` section (``cell.simulation``).

        robot: the nominal model (default: the cell's robot). layout: the board (default:
        the cell's). clock: simulated-time clock for the arm (default: wall time x
        ``time_scale``).
        """
        sim = cell.simulation
        if sim is None:
            raise cell.missing("simulation")
        # The simulated arm is the MDH chain from frame 0 to frame 6, as the routine sees it
        # (tools/routine/runner.py CellContext): a robot file's fixed ends play no part.
        robot = (robot if robot is not None else cell.require_robot()).chain_only()
        layout = layout if layout is not None else cell.require_board()
        rng = np.random.default_rng(sim.seed)
        if sim.error_set is not None:
            true_params = random_error_set(robot, rng, *sim.error_set)
        else:
            true_params = robot.params.copy()
        true_robot = robot.with_params(true_params, name=f"{robot.name} (simulated truth)")
        yaw, tilt = sim.board_yaw_deg, sim.board_tilt_deg
        T_flange_cam = None if sim.flange_cam is None else transform_from_rotvec_deg(*sim.flange_cam)
        T_base_board: np.ndarray | None
        fixed: dict[str, Any] = {}
        if cell.fixed_camera:      # the parse made base_cam and flange_board required
            if sim.base_cam is None or sim.flange_board is None:
                raise sim.error("base_cam", "missing: camera.mount is fixed")
            fixed = {"T_base_cam": transform_from_rotvec_deg(*sim.base_cam),
                     "T_flange_board": transform_from_rotvec_deg(*sim.flange_board)}
            home = np.zeros(robot.n_joints) if robot.home is None else robot.home
            q0 = _start_joints(sim) if sim.start_joints_deg is not None else np.asarray(home, float)
            T_base_board = T_flange_cam = None
        elif sim.board_centre_base_mm is not None and T_flange_cam is not None:    # laid out by hand
            T_base_board = level_board(sim.board_centre_base_mm, yaw, tilt, board_size_mm(layout))
            home = np.zeros(robot.n_joints) if robot.home is None else robot.home
            q0 = _start_joints(sim) if sim.start_joints_deg is not None else np.asarray(home, float)
        else:
            T_base_board, T_flange_cam, q0 = _derived_layout(cell, sim, layout, T_flange_cam)
        if not robot.within_limits(q0):
            raise sim.error("start_joints_deg", "outside the robot's joint limits")
        draws = np.random.default_rng([sim.seed, 7])        # the realistic sources' own stream
        print_shape = _print_shape(sim.print, layout, draws)
        arm_errors = _arm_errors(sim.arm, draws)
        given, nominal, render_camera = _cameras(cell, sim.camera_error, draws)
        arm = SimulatedArm(robot.limits, q0_rad=q0, clock=clock, time_scale=sim.time_scale,
                           settle_time_s=sim.settle_time_s, joint_noise_deg=sim.joint_noise_deg,
                           max_speed_deg_s=sim.max_speed_deg_s, seed=sim.seed, errors=arm_errors)
        settings = {"serve": sim.serve, "watchdog_s": sim.watchdog_s, "seed": sim.seed,
                    "image": dict(sim.image_given)}
        bar = None if sim.scale_bar is None else _scale_bar(sim, layout, print_shape)
        return cls(arm, robot, true_robot, T_base_board, T_flange_cam, layout, settings,
                   print_shape=print_shape, render_camera=render_camera, given_camera=given,
                   nominal_camera=nominal, scale_bar=bar, **fixed)


DERIVED_KEYS = ("start_joints_deg", "board_centre_base_mm", "flange_cam")
"""The ``simulation`` keys :mod:`.placement` derives from the arm's reach when the board or the
mount is left out (given both, a missing ``start_joints_deg`` is the robot's home, as always)."""


def _start_joints(sim: SimulationSection) -> np.ndarray:
    return np.deg2rad(np.asarray(sim.start_joints_deg, float))


def _derived_layout(cell: Cell, sim: SimulationSection, layout,
                    T_frame6_cam: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T_base_board, T_flange_cam, q0) in the chain's frames for a cell that leaves out some of
    :data:`DERIVED_KEYS`: :func:`.placement.derive_placement` for the cell's robot (with its
    fixed ends, which the world's chain drops) and its ``routine.sphere``; the given keys are
    kept, the others derived. The derived board is level, its x axis along the placement's
    heading turned by ``board_yaw_deg``."""
    from armcal.cell_config.routine import RoutineSettings

    from .placement import cached_placement

    full = cell.require_robot()
    routine = cell.routine or RoutineSettings()
    T6 = np.eye(4) if full.T_frame6_flange is None else full.T_frame6_flange
    mount = None if T_frame6_cam is None else np.linalg.inv(T6) @ T_frame6_cam
    p = cached_placement(full, routine.sphere_distance_mm, routine.sphere_radius_mm, mount)
    T_frame0_base, T_frame6_cam_derived = p.in_chain_frames(full)
    yaw_deg, tilt_deg = sim.board_yaw_deg, sim.board_tilt_deg
    if sim.board_centre_base_mm is not None:
        T_base_board = level_board(sim.board_centre_base_mm, yaw_deg, tilt_deg, board_size_mm(layout))
    else:
        T_base_board = T_frame0_base @ level_board(p.board_centre_base_mm, p.heading_deg + yaw_deg,
                                                        tilt_deg, board_size_mm(layout))
    q0 = _start_joints(sim) if sim.start_joints_deg is not None else p.q_start_rad
    mount_chain = T_frame6_cam_derived if T_frame6_cam is None else T_frame6_cam
    return T_base_board, mount_chain, q0


def _scale_bar(sim: SimulationSection, layout, print_shape):
    """The :class:`~.scale_bar.SimulatedScaleBar` of ``simulation.scale_bar`` on ``layout``,
    resting on the highest point of the (bent) print under it."""
    from .scale_bar import SimulatedScaleBar

    b = sim.scale_bar
    if b is None:
        raise ValueError("_scale_bar: the cell has no simulation.scale_bar")
    if not hasattr(layout, "bits"):
        raise sim.error("scale_bar", f"the simulated camera draws a scale bar on the coded board "
                                     f"only, this cell's board is a {type(layout).__name__}")
    w, h = board_size_mm(layout)
    centre = b.centre_mm if b.centre_mm is not None else (w / 2, h / 2 + 70.0)
    bar = SimulatedScaleBar((float(centre[0]), float(centre[1])), b.yaw_deg, b.length_mm, b.width_mm,
                            b.height_mm, b.distance_mm, (int(b.ids[0]), int(b.ids[1])), b.mark)
    if print_shape is None:
        return bar
    # the print's height (towards the camera: -z) along the bar's middle line
    s = np.linspace(-0.5, 0.5, 41)[:, None] * bar.length_mm
    line = s * np.array([np.cos(np.radians(bar.yaw_deg)), np.sin(np.radians(bar.yaw_deg))]) + centre
    lift = max(0.0, -float(np.min(print_shape.to_physical(line)[:, 2])))
    return dataclasses.replace(bar, lift_mm=lift)


def _print_shape(given: PrintSection | None, layout, rng: np.random.Generator):
    """The PrintShape of ``simulation.print`` (None when the section is absent; its draws are
    taken all the same, so the draws after them do not depend on it)."""
    from armcal.calibration.vision.print_shape import PrintShape

    p = given or PrintSection()
    sx = draw(p.scale_x_pct, 0.0, rng)
    sy = draw(p.scale_y_pct, 0.0, rng)
    bx = draw(p.bow_x_mm, 0.0, rng)
    by = draw(p.bow_y_mm, 0.0, rng)
    tw = draw(p.twist_mm, 0.0, rng)
    amp = draw(p.waviness_amplitude_mm, 0.0, rng)
    wl = draw(p.waviness_wavelength_mm, 300.0, rng)
    px, py = (float(v) for v in rng.uniform(0.0, 2 * np.pi, 2))
    if given is None:
        return None
    return PrintShape(board_size_mm(layout), sx / 100.0, sy / 100.0, bx, by, tw, amp, wl, (px, py))


def _arm_errors(a: ArmSection, rng: np.random.Generator) -> ArmErrors:
    rep = draw(a.repeatability_deg, 0.0, rng)
    backlash = [draw(a.backlash_deg, 0.0, rng) for _ in range(6)]
    comp = [0.0, draw(a.gravity_joint2_deg, 0.0, rng), draw(a.gravity_joint3_deg, 0.0, rng), 0.0, 0.0, 0.0]
    growth = draw(a.thermal_growth_ppm, 0.0, rng)
    kw: dict[str, Any] = {}
    if a.link_masses_kg is not None:
        kw["link_masses_kg"] = np.array(a.link_masses_kg)
    return ArmErrors(repeatability_deg=rep, backlash_deg=np.array(backlash),
                     encoder_resolution_deg=a.encoder_resolution_deg,
                     gravity_compliance_deg=np.array(comp), payload_kg=a.payload_kg,
                     thermal_growth_ppm=growth, thermal_moves=a.thermal_time_constant_moves, **kw)


def _cameras(cell: Cell, c: CameraErrorSection, rng: np.random.Generator):
    """(given, nominal, render): the intrinsics handed to the routine (``camera.model``), the
    ones ``simulation.camera_error`` is applied to (``camera.simulated_model``, else
    ``camera.model``) and the TRUE ones the images are rendered with (nominal off by the
    error). Any may be None when the cell has no camera model."""
    fx = draw(c.fx_pct, 0.0, rng)
    fy = draw(c.fy_pct, fx, rng)           # default: the same as fx
    cx = draw(c.cx_px, 0.0, rng)
    cy = draw(c.cy_px, 0.0, rng)
    k1 = draw(c.k1_pct, 0.0, rng)
    if cell.camera is None:
        return None, None, None
    given = cell.camera.model
    base = cell.camera.simulated_model or given
    if base is None:
        return given, None, None
    from armcal.calibration.vision.camera_model import CameraModel

    K = base.camera_matrix.copy()
    K[0, 0] *= 1.0 + fx / 100.0
    K[1, 1] *= 1.0 + fy / 100.0
    K[0, 2] += cx
    K[1, 2] += cy
    dist = base.dist_coeffs.copy()
    if dist.size:
        dist[0] *= 1.0 + k1 / 100.0
    render = CameraModel(base.image_size, K, dist, (base.name or "camera") + " (simulated truth)")
    return given, base, render
