"""The realistic simulated world: every error source is there, with the size the cell asks for.

Print (scale, bow, twist in the rendered images), camera (the rendering model is not the one
handed to the routine; JPEG; exposure), arm (compliance, backlash, repeatability, encoder,
thermal: the reported joints are not where the links are), seeds, and the truth helper.
"""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest
import yaml

from armcal.calibration.kinematics import fk_matrix
from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.print_shape import PrintShape
from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import ConfigError
from armcal.drivers.camera.base import CameraSettings
from armcal.drivers.camera.simulated import SimulatedCamera, jpeg_round_trip
from armcal.drivers.cell import parse_cell
from armcal.drivers.sim.arm import ArmErrors, SimulatedArm, gravity_torques
from armcal.drivers.sim.render import look_at, render_view, visible_corners
from armcal.drivers.sim.world import SimulatedWorld

REALISTIC = ROOT / "cells" / "sim-edv6007.yaml"
IDEAL = ROOT / "cells" / "sim-edv6007-ideal.yaml"


@pytest.fixture(scope="module")
def layout():
    path = ROOT / "boards" / "default.yaml"
    return board_from_dict(load_yaml(path), str(path))


@pytest.fixture(scope="module")
def camera():
    path = ROOT / "cameras" / "sim-1080p-120.yaml"
    return CameraModel.from_dict(load_yaml(path), str(path))


def camera_1080p() -> CameraModel:
    path = ROOT / "cameras" / "sim-1080p-120.yaml"
    return CameraModel.from_dict(load_yaml(path), str(path))


def _world(cell: dict, layout, name="cell.yaml") -> SimulatedWorld:
    return SimulatedWorld.from_cell(parse_cell(cell, str(ROOT / "cells" / name)), layout=layout)


def _cell(path=REALISTIC) -> dict:
    return load_yaml(path)


def refine(img, uv, win=5):
    pts = uv.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    return cv2.cornerSubPix(img, pts, (win, win), (-1, -1), crit).reshape(-1, 2).astype(float)


# --- the print ---------------------------------------------------------------------------

def test_print_shape_geometry(layout):
    w, h = layout.size_mm
    shape = PrintShape((w, h), scale_x=0.003, scale_y=-0.001, bow_x_mm=0.4, bow_y_mm=-0.2, twist_mm=0.25)
    cx, cy = w / 2, h / 2
    P = shape.to_physical([[cx, cy], [0.0, cy], [w, cy], [cx, 0.0], [0.0, 0.0], [w, 0.0], [w, h]])
    assert P[0] == pytest.approx([cx, cy, 0.4 - 0.2])               # middle: both bows
    assert P[1, 2] == pytest.approx(-0.2) and P[2, 2] == pytest.approx(-0.2)   # x edges: y bow only
    assert P[3, 2] == pytest.approx(0.4)
    assert P[4, 2] == pytest.approx(0.25) and P[5, 2] == pytest.approx(-0.25) and P[6, 2] == pytest.approx(0.25)
    # scale about the centre: the width grows by 0.3 %, the height shrinks by 0.1 %
    assert P[2, 0] - P[1, 0] == pytest.approx(w * 1.003)
    assert P[6, 1] - P[5, 1] == pytest.approx(h * 0.999)
    x, y = shape.to_layout_xy(P[:, 0], P[:, 1])
    assert np.allclose(x, [cx, 0, w, cx, 0, w, w]) and np.allclose(y, [cy, cy, cy, 0, 0, 0, h])


@pytest.mark.parametrize("kind", ["scaled", "bent"])
def test_rendered_corners_of_a_deformed_print_are_where_the_print_has_them(layout, camera, kind):
    """The renderer draws the DEFORMED print: corners found in the image sit on the projection
    of the true 3-D corners, and are off the nominal layout's projection by the expected amount."""
    w, h = layout.size_mm
    if kind == "scaled":
        shape = PrintShape((w, h), scale_x=0.005, scale_y=-0.004)
    else:
        shape = PrintShape((w, h), bow_x_mm=1.5, bow_y_mm=-1.0, twist_mm=1.2, wave_amplitude_mm=0.3,
                           wave_wavelength_mm=200.0, wave_phase_rad=(0.3, 1.1))
    centre = np.array([w / 2 + 60.0, h / 2 - 40.0, 0.0])
    T = look_at(centre + [90.0, -60.0, -260.0], centre)
    img = render_view(layout, camera, T, supersample=8, marks=False, print_shape=shape)
    ids, uv_true = visible_corners(layout, camera, T, border_px=40, print_shape=shape)
    ids_n, uv_nom = visible_corners(layout, camera, T, border_px=40)
    common, a, b = np.intersect1d(ids, ids_n, return_indices=True)
    uv_true, uv_nom = uv_true[a], uv_nom[b]
    keep = np.linalg.norm(uv_true - [960, 540], axis=1) < 380       # squares >= 30 px there
    uv_true, uv_nom = uv_true[keep], uv_nom[keep]
    assert len(uv_true) > 150
    shift = np.linalg.norm(uv_true - uv_nom, axis=1)
    # the deformation moves the corners by much more than the renderer's error
    assert np.median(shift) > 0.5
    found = refine(img, uv_nom + np.random.default_rng(2).uniform(-0.3, 0.3, uv_nom.shape))
    err = np.linalg.norm(found - uv_true, axis=1)
    # cornerSubPix's own scatter on the exact flat print is 0.063 px median here
    assert np.median(err) < 0.08 and np.percentile(err, 95) < 0.13
    assert np.abs((found - uv_true).mean(axis=0)).max() < 0.01           # no systematic offset
    assert np.median(np.linalg.norm(found - uv_nom, axis=1)) > 0.4


def test_world_print_section_reaches_the_camera_and_the_corner_truth(layout):
    cell = _cell()
    world = _world(cell, layout)
    s = world.print_shape
    assert (s.scale_x, s.scale_y, s.bow_x_mm, s.bow_y_mm, s.twist_mm) == pytest.approx(
        (0.0025, -0.0015, 0.3, -0.2, 0.25))
    ids, P = world.board_corners()
    nominal = layout.inner_corner_points(ids)
    d = P - nominal
    # the squares area's x extent grows by 0.25 %: the outermost corners move ~1.4 mm apart
    span = P[:, 0].max() - P[:, 0].min()
    assert span / (nominal[:, 0].max() - nominal[:, 0].min()) == pytest.approx(1.0025)
    assert 0.1 < np.abs(d[:, 2]).max() < 0.6                          # bent by tenths of a mm
    ideal = _world(_cell(IDEAL), layout)
    assert ideal.print_shape is None
    assert np.array_equal(ideal.board_corners()[1], layout.inner_corner_points(ids))


# --- the camera --------------------------------------------------------------------------

def test_rendering_model_is_not_the_model_handed_to_the_routine(layout, camera):
    cell = _cell()
    cell["camera"]["model"] = "cameras/sim-1080p-120.yaml"     # as after an earlier calibration
    world = _world(cell, layout)
    g, r = world.given_camera, world.render_camera
    assert g.key() == camera.key()                          # the routine gets the cell's file
    assert r.fx / g.fx == pytest.approx(1.003) and r.fy / g.fy == pytest.approx(1.0025)
    assert np.subtract(r.principal_point, g.principal_point) == pytest.approx([2.0, -1.5])
    assert r.dist_coeffs[0] == pytest.approx(-0.035 * 0.95) and np.array_equal(r.dist_coeffs[1:], g.dist_coeffs[1:])
    ideal = _world(_cell(IDEAL), layout)
    assert ideal.render_camera.key() == ideal.given_camera.key()


def test_the_reported_camera_error_is_the_one_applied_without_a_camera_model(layout):
    """The realistic cell has no camera.model (step 0 calibrates): its images are still rendered
    with camera.simulated_model off by simulation.camera_error, and the truth's sources say so."""
    cell = _cell()
    assert "model" not in cell["camera"]
    world = _world(cell, layout)
    assert world.given_camera is None
    err = world.sources()["camera_error"]
    assert err is not None
    assert (err["fx_pct"], err["fy_pct"]) == pytest.approx((0.3, 0.25))
    assert (err["cx_px"], err["cy_px"]) == pytest.approx((2.0, -1.5))
    assert err["k1_pct"] == pytest.approx(-5.0)
    assert _world(_cell(IDEAL), layout).sources()["camera_error"]["fx_pct"] == pytest.approx(0.0)


def test_the_reported_camera_error_is_the_applied_one_when_the_handed_model_differs(layout, tmp_path):
    """camera.model (what the routine is handed) 1 % off camera.simulated_model in fx: the
    images are the simulated model off by simulation.camera_error, and sources() reports that
    error, not the handed model's distance from the truth."""
    model = load_yaml(ROOT / "cameras" / "sim-1080p-120.yaml")
    model["camera_matrix"][0][0] *= 1.01
    (tmp_path / "handed.yaml").write_text(yaml.safe_dump(model))
    cell = _cell()
    cell["camera"]["model"] = str(tmp_path / "handed.yaml")
    world = _world(cell, layout)
    assert world.given_camera.fx == pytest.approx(554.26 * 1.01)
    assert world.render_camera.fx == pytest.approx(554.26 * 1.003)
    assert world.sources()["camera_error"]["fx_pct"] == pytest.approx(0.3)


def test_ranges_are_drawn_from_the_seed(layout):
    cell = _cell()
    cell["camera"]["model"] = "cameras/sim-1080p-120.yaml"
    cell["simulation"]["camera_error"] = {"fx_pct": [0.1, 0.5], "cx_px": [1.0, 3.0]}
    cell["simulation"]["print"]["scale_x_pct"] = [0.05, 0.5]
    a, b = _world(cell, layout), _world(copy.deepcopy(cell), layout)
    assert a.render_camera.key() == b.render_camera.key() and a.print_shape == b.print_shape
    fx = 100 * (a.render_camera.fx / a.given_camera.fx - 1)
    assert 0.1 <= fx <= 0.5 and 0.05 <= 100 * a.print_shape.scale_x <= 0.5
    cell["simulation"]["seed"] += 1
    c = _world(cell, layout)
    assert c.render_camera.fx != a.render_camera.fx and c.print_shape.scale_x != a.print_shape.scale_x
    cell["simulation"]["camera_error"]["fx_pct"] = [0.5, 0.1]
    with pytest.raises(ConfigError, match=r"simulation.camera_error.fx_pct: a range \[lo, hi\] needs lo <= hi"):
        _world(cell, layout)
    cell = _cell()
    cell["simulation"]["arm"]["backlash"] = 0.01
    with pytest.raises(ConfigError, match="simulation.arm.backlash: unknown key"):
        _world(cell, layout)


class _Still:
    def __init__(self, T):
        self.T = T

    def T_board_cam(self):
        return self.T


def test_jpeg_round_trip_and_exposure_jitter(layout, camera):
    w, h = layout.size_mm
    T = look_at([w / 2, h / 2, -300.0], [w / 2, h / 2, 0.0])
    small = CameraModel((480, 270), [[138.6, 0, 239.5], [0, 138.6, 134.5], [0, 0, 1]], camera.dist_coeffs)
    settings = CameraSettings(width=480, height=270, pixel_format="MJPG")

    def frames(**kw):
        cam = SimulatedCamera(_Still(T), layout, small, settings, seed=3, noise_sigma=2.0, **kw)
        with cam:
            return [cam.capture().image.astype(float) for _ in range(6)]

    plain = frames()
    jpeg = frames(jpeg_quality=80)
    diff = np.abs(jpeg[0] - plain[0])
    assert diff.mean() > 0.5 and diff.max() >= 5                    # compression changed pixels
    raw = plain[0].astype(np.uint8)
    assert np.array_equal(jpeg_round_trip(raw, 80), jpeg[0].astype(np.uint8))
    assert np.abs(jpeg_round_trip(raw, 95).astype(float) - plain[0]).mean() < diff.mean()
    jitter = frames(exposure_jitter=0.05)
    means = np.array([f.mean() for f in jitter]) / np.array([f.mean() for f in plain])
    assert 0.005 < np.std(means) < 0.15                             # ~5 % gain changes
    assert np.array_equal(jitter[2], frames(exposure_jitter=0.05)[2])   # seeded per frame


# --- the arm -----------------------------------------------------------------------------

class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def _settled_arm(robot, errors, deflection=None):
    clock = Clock()
    arm = SimulatedArm(robot.limits, clock=clock, errors=errors, deflection=deflection, seed=4)
    return arm, clock


def _move(arm, clock, q_deg):
    assert arm.command_move(q_deg, 100.0).name == "OK"
    clock.t += 100.0


def test_backlash_flips_with_the_approach_direction(edv6007):
    arm, clock = _settled_arm(edv6007, ArmErrors(backlash_deg=0.008))
    target = [10.0, 20.0, -30.0, 5.0, 15.0, 25.0]
    _move(arm, clock, [t - 5 for t in target])
    _move(arm, clock, target)                               # approached from below
    from_below = np.rad2deg(arm.true_joints()) - target
    _move(arm, clock, [t + 5 for t in target])
    _move(arm, clock, target)                               # approached from above
    from_above = np.rad2deg(arm.true_joints()) - target
    assert from_below == pytest.approx([-0.004] * 6, abs=1e-12)
    assert from_above == pytest.approx([0.004] * 6, abs=1e-12)
    assert np.allclose(arm.read_joints_deg(), target)       # the encoder sees none of it


def test_repeatability_and_encoder_resolution(edv6007):
    arm, clock = _settled_arm(edv6007, ArmErrors(repeatability_deg=0.002, encoder_resolution_deg=0.01))
    target = np.array([10.0, 20.0, -30.0, 5.0, 15.0, 25.0]) + 0.00337
    scatter, reads = [], []
    for k in range(300):
        _move(arm, clock, target + (0.5 if k % 2 else 0.0))
        if k % 2 == 0:
            scatter.append(np.rad2deg(arm.true_joints()) - target)
            reads.append(arm.read_joints_deg())
    scatter = np.array(scatter)
    assert np.std(scatter) == pytest.approx(0.002, rel=0.15)
    assert np.abs(scatter.mean(axis=0)).max() < 0.0006
    # reported: the commanded motor angle rounded to the encoder's 0.01 deg
    assert np.allclose(reads, np.round(target / 0.01) * 0.01)


def test_gravity_compliance_follows_the_torque_model(edv6007):
    errors = ArmErrors(gravity_compliance_deg=[0, 0.02, 0.015, 0, 0, 0])
    params = edv6007.params

    def deflection(q):
        return errors.gravity_deflection(params, q)

    arm, clock = _settled_arm(edv6007, errors, deflection)
    configs = np.array([[0, 0, 0, 0, 0, 0], [0, 30, -20, 0, 30, 0], [20, -60, 40, 0, 0, 0], [0, 90, 0, 0, 0, 0]], float)
    d = []
    for q in configs:
        _move(arm, clock, q)
        assert np.allclose(arm.read_joints_deg(), q)
        d.append(np.rad2deg(arm.true_joints()) - q)
    d = np.array(d)
    tau, tau_max = gravity_torques(params, np.deg2rad(configs), errors.link_masses_kg, errors.payload_kg)
    assert np.allclose(d[:, 1], 0.02 * tau[:, 1] / tau_max[1], atol=1e-12)
    assert np.allclose(d[:, 2], 0.015 * tau[:, 2] / tau_max[2], atol=1e-12)
    assert np.allclose(d[:, [0, 3, 4, 5]], 0.0, atol=1e-12)
    assert 0.004 < np.abs(d[:, 1]).max() <= 0.02 and len(np.unique(np.sign(d[:, 1]))) == 2   # configuration-dependent
    # the torque itself: an arm stretched horizontally forward (q2 = 90: upper arm level)
    # sees the largest joint-2 torque of these; the model's tau equals r x F by hand there
    q = np.deg2rad([0, 90, 0, 0, 0, 0])
    from armcal.calibration.kinematics import chain_frames

    R, o = chain_frames(params, q[None])
    m = np.append(errors.link_masses_kg, errors.payload_kg)
    pts = np.vstack([0.5 * (o[0, :-1] + o[0, 1:]), o[0, -1:]])
    by_hand = sum(np.cross((pts[k] - o[0, 1]) * 1e-3, [0, 0, -9.81 * m[k]]) for k in range(1, 7)) @ R[0, 1, :, 2]
    assert tau[-1, 1] == pytest.approx(by_hand)


def test_thermal_growth_over_the_session(layout):
    cell = _cell()
    world = _world(cell, layout)
    cold, warm = world.true_params(0.0), world.true_params(1.0)
    assert np.allclose(warm[:, 1:3], cold[:, 1:3] * (1 + 30e-6))
    assert np.array_equal(world.true_params(), cold)                    # no move made yet
    for k in range(150):
        world.arm.sim_set_joints(np.zeros(6))
        world.arm.command_move([0.0, 0.0, 0.0, 0.0, 0.0, 0.1 * (k % 2)], 250.0)
    assert world.true_params()[3, 1] - cold[3, 1] == pytest.approx(cold[3, 1] * 30e-6 * (1 - np.exp(-1)), rel=1e-6)


def test_world_sample_matches_the_live_arm_and_is_seeded(layout, edv6007):
    """sample() (no servers) and the arm driven like the controller does agree on the truth."""
    world = _world(_cell(), layout)
    q_cmd = np.deg2rad([2.0, 3.0, -2.0, 1.0, 4.0, 5.0])          # the board in view
    world.arm.command_move(np.rad2deg(q_cmd) - 3.0, 250.0)
    world.arm.sim_set_joints(q_cmd - np.deg2rad(3.0))
    world.arm.command_move(np.rad2deg(q_cmd), 250.0)                   # every joint from below
    world.arm.clock = lambda: 1e12
    warm = world.arm.errors.thermal_fraction(world.arm.moves_made)
    s = world.sample(q_cmd, rng=np.random.default_rng(1), approach=np.ones(6), thermal_fraction=warm)
    live_true = world.arm.true_joints()
    # the same except the repeatability draw (different generators)
    rep = np.deg2rad(world.arm_errors.repeatability_deg)
    assert np.abs(s.q_true_rad[0] - live_true).max() < 6 * rep
    assert np.allclose(s.T_base_flange[0], fk_matrix(world.true_params(), s.q_true_rad)[0])
    assert np.allclose(s.T_board_cam[0], np.linalg.inv(world.T_base_board) @ s.T_base_flange[0] @ world.T_flange_cam)
    # reported joints: the command on the wire's 0.001 deg grid; the truth is elsewhere
    assert np.allclose(np.rad2deg(s.q_reported_rad[0]), np.round(np.rad2deg(q_cmd), 3))
    assert 0.003 < np.rad2deg(np.abs(s.q_true_rad - s.q_reported_rad)).max() < 0.05
    again = world.sample(q_cmd, rng=np.random.default_rng(1), approach=np.ones(6), thermal_fraction=warm)
    assert np.array_equal(s.T_base_flange, again.T_base_flange)
    # the camera's true pixels of the true corners: what a renderer-free solver test needs
    ids, P = world.board_corners()
    uv = world.render_camera.project(s.T_board_cam[0], P[:5])
    assert uv.shape == (5, 2) and np.all(np.isfinite(uv))
    seen, uv_seen = world.corner_pixels(s.T_board_cam[0], border_px=10)
    assert len(seen) > 500 and np.all((uv_seen >= 9.5) & (uv_seen <= [1909.5, 1069.5]))
    assert np.allclose(uv_seen, world.render_camera.project(s.T_board_cam[0], world.board_corners(seen)[1]))


def test_ideal_cell_has_no_link_errors(layout):
    world = _world(_cell(IDEAL), layout)
    q = np.deg2rad(np.random.default_rng(0).uniform(-30, 30, (20, 6)))
    s = world.sample(q, wire_resolution_deg=0.0)
    assert np.array_equal(s.q_true_rad, q) and np.allclose(s.q_reported_rad, q, rtol=0, atol=1e-15)


def _rendering_ahead(layout, **camera_kw):
    """A world at the zero pose on a hand-driven clock, and a small MJPG camera that renders
    ahead of its arm: (world, clock, camera model, camera)."""
    cell = _cell()
    cell["simulation"]["start_joints_deg"] = [0, 0, 0, 0, 0, 0]
    world = _world(cell, layout)
    clock = Clock()
    world.arm.clock = clock
    small = CameraModel((320, 180), [[92.4, 0, 159.5], [0, 92.4, 89.5], [0, 0, 1]],
                        [-0.035, 0.0045, 0.0002, -0.0001, 0.0])
    camera_kw.setdefault("render_processes", 0)      # this process's band threads (workers: below)
    cam = SimulatedCamera(world, layout, small, CameraSettings(width=320, height=180, pixel_format="MJPG"),
                          seed=9, noise_sigma=2.0, jpeg_quality=90, render_ahead=True, **camera_kw)
    return world, clock, small, cam


def test_rendering_ahead_in_worker_processes_gives_the_same_frames(layout):
    """With render workers the frames rendered ahead are the ones this process renders, bit
    for bit; the workers start with the first render ahead and end with the camera."""
    world, clock, small, cam = _rendering_ahead(layout, render_processes=2, exposure_jitter=0.05)
    _, _, _, here = _rendering_ahead(layout, exposure_jitter=0.05)      # the same camera, no workers
    done_by_workers = []
    with cam:
        frames = []
        for i, q in enumerate(([2.0, 3.0, -2.0, 1.0, 4.0, 5.0], [-3.0, 5.0, 1.0, -2.0, 2.0, -4.0],
                               [1.0, -2.0, 3.0, 2.0, -1.0, 3.0])):
            assert world.arm.command_move(q, 30.0).name == "OK"     # rendered ahead: one move a frame
            clock.t += 10.0
            frame = cam.capture()
            frames.append((frame.image, world.T_board_cam(), frame.frame_number))
            if i == 0:                       # the first render ahead started them: let them get ready
                assert cam._workers.wait_ready(60.0)
                def spy(*a, _scene=cam._workers.scene, **k):
                    done = _scene(*a, **k)
                    done_by_workers.append(done)
                    return done

                cam._workers.scene = spy
        workers = cam._workers
        procs = list(workers._procs)
    assert done_by_workers == [True, True]
    assert cam._workers is None and all(p.poll() is not None for p in procs)
    for image, T, k in frames:
        assert np.array_equal(image, here._render(T, k)[0])


def _renders_ahead_done() -> None:
    """Wait for every render ahead still under way (one for a move the arm has since left)."""
    import threading

    for thread in threading.enumerate():
        if thread.name == "sim-camera-ahead":
            thread.join(10.0)


def test_rendering_ahead_of_the_arm_gives_the_same_frames(layout):
    """Nobody tells the simulated camera which move a frame follows: it learns it from the
    arm's moves between its frames, and renders that move's resting pose while the arm
    travels. Every pose reached in two moves (the point below, then the pose): once the first
    frame is taken the point below, which the arm only passes through, is no longer rendered.
    A capture takes a frame rendered ahead only for exactly its pose and frame number, so the
    frames equal a fresh render."""
    import threading

    world, clock, small, cam = _rendering_ahead(layout, exposure_jitter=0.05)
    rendered_in = []
    plain = cam._render

    def spy(T, k, cancelled=None):
        rendered_in.append((k, threading.current_thread().name == "sim-camera-ahead"))
        return plain(T, k, cancelled)

    cam._render = spy
    with cam:
        frames = []
        for q in ([2.0, 3.0, -2.0, 1.0, 4.0, 5.0], [-3.0, 5.0, 1.0, -2.0, 2.0, -4.0], [1.0, -2.0, 3.0, 2.0, -1.0, 3.0]):
            assert world.arm.command_move([v - 0.5 for v in q], 30.0).name == "OK"   # passing through
            clock.t += 10.0
            assert world.arm.command_move(q, 30.0).name == "OK"
            clock.t += 10.0                                        # arrived and settled
            frames.append((cam.capture().image, world.T_board_cam()))
        # one move, where two came before every frame: not rendered ahead, rendered at the capture
        assert world.arm.command_move([0.0] * 6, 30.0).name == "OK"
        assert cam._ahead is None
        clock.t += 10.0
        frames.append((cam.capture().image, world.T_board_cam()))
        # mid-move (the frame after one move is now expected): the pose is not the resting
        # one, so the frame rendered ahead is not taken and the capture renders afresh
        assert world.arm.command_move([5.0] * 6, 30.0).name == "OK"     # 0.17 s of travel
        assert cam._ahead is not None
        clock.t += 0.05
        frames.append((cam.capture().image, world.T_board_cam()))
    _renders_ahead_done()
    # frame 0: the point below and the pose (nothing learnt yet); frames 1, 2: the pose only;
    # frame 3 at its capture; frame 4 ahead (the resting pose) and at its capture (mid-move)
    assert sorted(rendered_in) == [(0, True), (0, True), (1, True), (2, True), (3, False), (4, False), (4, True)]
    assert not SimulatedCamera(world, layout, small).render_ahead          # small: not worth it
    assert SimulatedCamera(world, layout, camera_1080p()).render_ahead
    for k, (image, T) in enumerate(frames):
        assert np.array_equal(image, plain(T, k)[0])


def test_a_render_ahead_stops_when_the_arm_moves_on(layout):
    """A move the camera expects a frame to follow, and then another: the frame rendered ahead
    for the first one's end stops at its next band when the next move is accepted, and the
    capture at the final pose gets the frame of that pose, the same as a fresh render."""
    from armcal.drivers.sim import render

    world, clock, small, cam = _rendering_ahead(layout)
    import threading

    gate, started = threading.Event(), threading.Event()
    band = render._band_levels

    def held_band(args):                       # bands wait until the second move is accepted
        started.set()
        gate.wait(5.0)
        return band(args)

    render._band_levels = held_band
    try:
        with cam:
            assert world.arm.command_move([1.5, 2.5, -2.5, 0.5, 3.5, 4.5], 30.0).name == "OK"
            first = cam._ahead
            assert started.wait(5.0)
            assert world.arm.command_move([2.0, 3.0, -2.0, 1.0, 4.0, 5.0], 30.0).name == "OK"
            gate.set()
            with pytest.raises(render.RenderCancelled):
                first.result(timeout=10.0)
            clock.t += 10.0
            frame = cam.capture()
            T = world.T_board_cam()
    finally:
        render._band_levels = band
    assert np.array_equal(frame.image, cam._render(T, frame.frame_number)[0])
