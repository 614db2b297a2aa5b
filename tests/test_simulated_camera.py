"""The simulated camera renders the board where the world says the camera is, reproducibly."""

from __future__ import annotations

import numpy as np
import pytest

from armcal.calibration.vision.board import board_from_dict
from armcal.calibration.vision.camera_model import CameraModel
from armcal.cell_config import ROOT, load_yaml
from armcal.cell_config.errors import SettingsMismatch
from armcal.drivers.camera.base import CameraSettings
from armcal.drivers.camera.simulated import FrameFollowsMoves, SimulatedCamera
from armcal.drivers.registry import camera_class
from armcal.drivers.sim.render import look_at

SMALL = CameraModel((320, 180), [[92.4, 0, 159.5], [0, 92.4, 89.5], [0, 0, 1]],
                    [-0.035, 0.0045, 0.0002, -0.0001, 0.0], "small")


class World:
    """The one thing the camera asks a world: where the camera is (T_board_cam, mm)."""

    def __init__(self, T):
        self.T = np.asarray(T, float)

    def T_board_cam(self):
        return self.T


@pytest.fixture(scope="module")
def layout():
    path = ROOT / "boards" / "default.yaml"
    return board_from_dict(load_yaml(path), str(path))


def _facing(layout, dx=0.0, dy=0.0, distance=300.0):
    w, h = layout.cols * layout.square_mm, layout.rows * layout.square_mm
    c = np.array([w / 2 + dx, h / 2 + dy, 0.0])
    return look_at(c - [0, 0, distance], c)


def _camera(world, layout, **kw):
    return SimulatedCamera(world, layout, SMALL, CameraSettings(width=320, height=180, pixel_format="GREY"),
                           seed=7, blur_px=0.6, noise_sigma=2.0, vignetting=0.15, **kw)


def test_registered_backend():
    assert camera_class("simulated") is SimulatedCamera


def test_board_appears_where_the_world_says(layout):
    world = World(_facing(layout))
    with _camera(world, layout) as cam:
        img = cam.capture().image
    assert img.shape == (180, 320) and img.dtype == np.uint8
    # points a quarter square below each square centre (away from the marks in the upper half)
    s = layout.square_mm
    r, c = np.mgrid[0:layout.rows, 0:layout.cols]
    pts = np.stack([(c.ravel() + 0.5) * s, (r.ravel() + 0.75) * s, np.zeros(r.size)], axis=1)
    uv = SMALL.project(world.T, pts)
    inside = (uv[:, 0] > 3) & (uv[:, 0] < 316) & (uv[:, 1] > 3) & (uv[:, 1] < 176)
    assert inside.sum() > 100
    ui, vi = np.round(uv[inside]).astype(int).T
    seen = img[vi, ui].astype(float)
    printed = layout.reflectance(pts[inside, 0], pts[inside, 1], marks=False)
    # white squares are bright and black squares dark, at the projected places
    assert np.corrcoef(seen, printed)[0, 1] > 0.95
    assert seen[printed > 0.5].min() > seen[printed < 0.5].max()


def test_board_disappears_when_the_camera_looks_away(layout):
    world = World(_facing(layout))
    with _camera(world, layout) as cam:
        on_board = cam.capture().image
        # 5 m to the side of the board: only background
        world.T = _facing(layout, dx=5000.0)
        away = cam.capture().image
    assert on_board.std() > 40
    assert away.std() < 10  # noise and vignetting only


def test_moving_the_pose_moves_the_image(layout):
    world = World(_facing(layout))
    with _camera(world, layout) as cam:
        a = cam.capture().image.astype(float)
        world.T = _facing(layout, dx=layout.square_mm)  # one square to the side
        b = cam.capture().image.astype(float)
    # the checkerboard shifted by one square: the colours invert in the middle of the view
    mid = (slice(60, 120), slice(110, 210))
    assert np.corrcoef(a[mid].ravel(), b[mid].ravel())[0, 1] < -0.5


def test_deterministic_per_seed_and_frame_number(layout):
    world = World(_facing(layout))
    with _camera(world, layout) as cam:
        first = [cam.capture().image for _ in range(2)]
    with _camera(world, layout) as cam:
        again = [cam.capture().image for _ in range(2)]
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert not np.array_equal(first[0], first[1])  # a new noise draw per frame
    with _camera(world, layout, first_frame_number=1) as cam:
        assert np.array_equal(cam.capture().image, first[1])  # seeded by (seed, frame number)


def test_size_must_match_the_intrinsics(layout):
    cam = SimulatedCamera(World(_facing(layout)), layout, SMALL, CameraSettings(width=1920, height=1080))
    with pytest.raises(SettingsMismatch, match="asked 1920x1080, the simulated sensor .* is 320x180"):
        cam.open()


def test_frames_are_fresh_after_a_settle_instant(layout):
    import time

    with _camera(World(_facing(layout)), layout, stale_frames=5) as cam:
        f = cam.capture(after_s=time.monotonic())
    assert f.discarded == 0 and f.timestamp_source == "device" and cam.grab_count == 1


def test_a_camera_standing_still_renders_its_scene_once(layout, monkeypatch):
    """Frames at an unchanged pose reuse the scene (render_scene) and differ only by what the
    sensor adds (noise, exposure jitter, JPEG); each equals what a fresh camera renders for
    that pose and frame number, and the JPEG bytes delivered decode to the frame exactly."""
    import cv2

    from armcal.drivers.sim import render

    calls = []
    scene = render.render_scene
    monkeypatch.setattr(render, "render_scene", lambda *a, **k: calls.append(1) or scene(*a, **k))
    world = World(_facing(layout))
    opts = dict(exposure_jitter=0.05, jpeg_quality=90)
    with _camera(world, layout, **opts) as cam:
        frames = [cam.capture() for _ in range(4)]
        assert len(calls) == 1
        world.T = _facing(layout, dx=3.0)
        moved = cam.capture()
        assert len(calls) == 2
    images = [f.image for f in frames]
    assert not np.array_equal(images[0], images[1])             # fresh noise in every frame
    assert np.abs(images[0].astype(float) - images[1]).mean() < 4.0
    for f in frames + [moved]:
        assert np.array_equal(cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_UNCHANGED), f.image)
    # the same frames rendered afresh, each by render_view, with frame k's generator
    from armcal.drivers.camera.simulated import jpeg_round_trip

    for k, f in enumerate(frames + [moved]):
        rng = np.random.default_rng([7, k])
        gain = 1.0 + 0.05 * float(rng.standard_normal())
        img = render.render_view(layout, SMALL, _facing(layout, dx=3.0 if k == 4 else 0.0), blur_px=0.6,
                                 noise_sigma=2.0, vignetting=0.15, exposure=gain, rng=rng)
        assert np.array_equal(jpeg_round_trip(img, 90), f.image)
    # without MJPG there are no bytes to store
    with _camera(World(_facing(layout)), layout) as cam:
        assert cam.capture().jpeg is None


def test_frames_come_at_most_at_the_frame_rate(layout):
    """A capture sooner than a frame period after the last frame waits for the rest of it
    (a device's next frame), and a late one does not wait. On an injected clock that only the
    camera's own sleeps (and the test) advance."""
    now = [100.0]
    sleeps: list[float] = []

    def sleep(dt: float) -> None:
        sleeps.append(dt)
        now[0] += dt

    settings = CameraSettings(width=320, height=180, pixel_format="GREY", fps=10.0)
    cam = SimulatedCamera(World(_facing(layout)), layout, SMALL, settings, seed=7,
                          clock=lambda: now[0], sleep=sleep)
    with cam:
        stamps = [cam.capture().timestamp_s for _ in range(3)]
        now[0] += 0.03                                   # a capture 30 ms into the next period
        paced = cam.capture().timestamp_s
        now[0] += 0.15                                   # one well after the period
        n_sleeps = len(sleeps)
        late = cam.capture().timestamp_s
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-9)
    np.testing.assert_allclose(paced - stamps[-1], 0.1, atol=1e-9)
    assert sleeps[-1] == pytest.approx(0.07)
    assert len(sleeps) == n_sleeps and late == pytest.approx(paced + 0.15)


def _guesses(events: str) -> str:
    """Feed "m" (the arm accepted a move) and "f" (a frame was taken) to a fresh
    FrameFollowsMoves; for every move, "y" if a frame is expected to follow it, else "n"."""
    follows = FrameFollowsMoves()
    out = ""
    for e in events:
        if e == "m":
            out += "y" if follows.moved() else "n"
        else:
            follows.frame()
    return out


def test_the_move_a_frame_follows_is_learnt_from_the_moves_between_frames():
    # every move until the first frame after a move; then the last leg of each two-move approach
    assert _guesses("mmf" "mmf" "mmf") == "yy" "ny" "ny"
    # frames without a move between them (retries, camera check --watch) teach nothing
    assert _guesses("ff" "mmf" "f" "f" "mmf") == "yy" "ny"
    # a pose reached in more moves (a plan's first): every move from the fewest lately seen on
    assert _guesses("mmf" "mmmf" "mmmf" "mmf" "mmf") == "yy" "nyy" "nyy" "ny" "ny"
    # the fewest among the last four counts: a one-move gap is forgotten four frames later
    assert _guesses("mmf" "mf" "mmf" "mmf" "mmf" "mmf" "mmf") == "yy" "n" "yy" "yy" "yy" "yy" "ny"
