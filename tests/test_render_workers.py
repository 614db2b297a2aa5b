"""The simulated camera's band renderer in worker processes: the same frames bit for bit, the
fall back to this process when a worker dies, and nothing left behind."""

from __future__ import annotations

import logging
import os
import sys

import numpy as np
import pytest

from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.print_shape import PrintShape
from armcal.cell_config.errors import ConfigError, VisionError
from armcal.drivers.camera.render_workers import RenderWorkers
from armcal.drivers.sim import render


def small_camera():
    """640x400 with the sim camera's kind of distortion (its table builds in a blink)."""
    f = 320 / np.tan(np.radians(50))
    return CameraModel((640, 400), [[f, 0, 319.5], [0, f, 199.5], [0, 0, 1]], [-0.05, 0.01, 0.0, 0.0, 0.0])


def bent(layout):
    return PrintShape(layout.size_mm, 0.0025, -0.0015, 0.3, -0.2, 0.25, 0.03, 250.0, (0.4, 1.3))


def pose(layout, distance=250.0):
    centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0.0])
    return render.look_at(centre + [25.0, -15.0, -distance], centre)


def started(workers: RenderWorkers) -> RenderWorkers:
    assert workers.wait_ready(60.0), "the render workers did not start"
    return workers


def test_workers_render_the_frames_threads_render_bit_for_bit(layout):
    cam, shape = small_camera(), bent(layout)
    with started(RenderWorkers(layout, cam, processes=2, print_shape=shape)) as workers:
        for distance in (180.0, 320.0):
            T = pose(layout, distance)
            out = np.full((400, 640), np.nan, np.float32)
            assert workers.scene(T, render.band_rows(400), out, None, 0.6, 0.15)   # the workers did it
            levels, here = np.empty_like(out), np.empty_like(out)
            for rows in render.band_rows(400):
                render.render_band(layout, cam, T, rows, levels, print_shape=shape)
            for rows in render.band_rows(400):
                render.optics_band(levels, cam, rows, here, blur_px=0.6, vignetting=0.15)
            assert np.array_equal(out, here)
            changed = render.render_scene(layout, cam, T, blur_px=0.6, vignetting=0.15, print_shape=shape,
                                          workers=workers)
            changed[:50] += 9.0               # rendered there, then changed: it is writable, so copied
            threads = render.render_scene(layout, cam, T, blur_px=0.6, vignetting=0.15, print_shape=shape)
            scene = render.render_scene(layout, cam, T, blur_px=0.6, vignetting=0.15, print_shape=shape,
                                        workers=workers)
            assert np.array_equal(scene, threads)
            # other arguments than the workers render: rendered here (marks off, no bend)
            for kw in ({"marks": False, "print_shape": shape}, {}):
                assert np.array_equal(render.render_scene(layout, cam, T, workers=workers, **kw),
                                      render.render_scene(layout, cam, T, **kw))
            scene.setflags(write=False)       # as the simulated camera keeps it: used as it lies there
            for exposure, noise in ((1.0, 0.0), (1.07, 2.0)):
                # the scene last rendered there, one the workers have not seen, one changed
                for s in (scene, threads, changed):
                    image = render.sensor_image(s, noise_sigma=noise, exposure=exposure,
                                                rng=np.random.default_rng(5), workers=workers)
                    assert np.array_equal(image, render.sensor_image(s, noise_sigma=noise, exposure=exposure,
                                                                     rng=np.random.default_rng(5)))
            assert workers.alive


def test_a_dead_worker_hands_the_frame_back_to_this_process(layout, caplog):
    cam = small_camera()
    T = pose(layout)
    expected = render.render_scene(layout, cam, T)
    workers = started(RenderWorkers(layout, cam, processes=2))
    procs = list(workers._procs)
    procs[0].kill()
    procs[0].wait(10)
    with caplog.at_level(logging.WARNING, logger="armcal.drivers.camera.render_workers"):
        scene = render.render_scene(layout, cam, T, workers=workers)
    assert np.array_equal(scene, expected)
    assert not workers.alive
    assert "render workers ended" in caplog.text
    assert all(p.poll() is not None for p in procs)
    assert not workers.scene(T, render.band_rows(400), np.empty((400, 640), np.float32))
    assert not workers.sensor(scene, render.band_rows(400), None, 0.0, 1.0, np.empty((400, 640), np.uint8))


def test_close_ends_the_processes_and_removes_the_shared_files(layout):
    workers = RenderWorkers(layout, small_camera(), processes=2)
    procs, paths = list(workers._procs), list(workers._paths)
    assert paths and all(os.path.exists(p) for p in paths)
    workers.close()
    workers.close()                                     # idempotent
    assert all(p.poll() is not None for p in procs)
    assert not any(os.path.exists(p) for p in paths)
    assert not workers.ready() and not workers.alive


def test_a_cancelled_render_stops_handing_out_bands(layout):
    cam = small_camera()
    with started(RenderWorkers(layout, cam, processes=1)) as workers:
        asked = []

        def cancelled():
            asked.append(1)
            return len(asked) > 1             # the first band goes out, the rest do not

        with pytest.raises(render.RenderCancelled):
            render.render_scene(layout, cam, pose(layout), cancelled=cancelled, workers=workers)
        # the worker is idle again, and the next frame is whole
        assert np.array_equal(render.render_scene(layout, cam, pose(layout), workers=workers),
                              render.render_scene(layout, cam, pose(layout)))


def test_bad_bands_and_tables_are_refused(layout):
    cam = small_camera()
    out = np.empty((400, 640), np.float32)
    with pytest.raises(VisionError, match="not a band"):
        render.render_band(layout, cam, pose(layout), (0, 7), out)
    with pytest.raises(VisionError, match="float32 array"):
        render.render_band(layout, cam, pose(layout), render.band_rows(400)[0], out[:, :10])
    with pytest.raises(VisionError, match="float32 rays"):
        render.adopt_camera_tables(cam, np.zeros((10, 1, 2), np.float32), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="at least 1"):
        RenderWorkers(layout, cam, processes=0)


def test_the_simulated_camera_setting(layout):
    from armcal.drivers.camera.simulated import SimulatedCamera

    small = SimulatedCamera(object(), layout, small_camera())
    assert small.render_processes == 0               # frames not rendered ahead: no processes
    big = CameraModel((1920, 1080), [[900.0, 0, 959.5], [0, 900.0, 539.5], [0, 0, 1]], np.zeros(5))
    expected = min(os.cpu_count() or 1, 4) if (os.cpu_count() or 1) >= 2 else 0
    assert SimulatedCamera(object(), layout, big).render_processes == expected
    assert SimulatedCamera(object(), layout, big, render_processes=0).render_processes == 0
    with pytest.raises(ConfigError, match="render_processes"):
        SimulatedCamera(object(), layout, big, render_processes=-1)


def test_the_cell_key_is_checked(layout):
    from types import SimpleNamespace

    from armcal.drivers.camera.simulated import SimulatedCamera
    from armcal.drivers.cell import parse_cell

    world = SimpleNamespace(render_camera=small_camera(), layout=layout)
    cell = {"camera": {"backend": "simulated", "settings": {"width": 640, "height": 400}},
            "simulation": {"render_processes": 3}}
    assert SimulatedCamera.from_cell(parse_cell(cell, "cell.yaml"), world=world).render_processes == 3
    cell["simulation"]["render_processes"] = "many"
    with pytest.raises(ConfigError, match=r"cell.yaml.*simulation.render_processes.*integer"):
        parse_cell(cell, "cell.yaml")      # refused when the cell is read, before any camera


def test_a_full_shared_memory_folder_falls_back_to_the_temporary_one(layout, monkeypatch, tmp_path):
    """Space for the shared frames is reserved up front: where it is missing (a small
    /dev/shm), the files go to the temporary directory instead of failing later."""
    from armcal.drivers.camera import render_workers

    real = os.posix_fallocate
    full = tmp_path / "shm"
    full.mkdir()
    monkeypatch.setattr(render_workers, "_SHARED_DIR", str(full))

    def fallocate(fd, offset, length):
        if os.readlink(f"/proc/self/fd/{fd}").startswith(str(full)):
            raise OSError(28, "No space left on device")
        return real(fd, offset, length)

    monkeypatch.setattr(os, "posix_fallocate", fallocate)
    cam = small_camera()
    with started(RenderWorkers(layout, cam, processes=1)) as workers:
        assert not list(full.iterdir())
        assert np.array_equal(render.render_scene(layout, cam, pose(layout), workers=workers),
                              render.render_scene(layout, cam, pose(layout)))


def test_waiting_for_workers_that_die_at_start_returns_when_they_do(layout, monkeypatch, caplog):
    """A worker that exits before it is ready (here: not Python at all), whether before or
    after it was handed its job, wakes the wait up: False, the workers ended, a warning; not
    the timeout, and no error from the constructor."""
    monkeypatch.setattr(sys, "executable", "/bin/true")
    with caplog.at_level(logging.WARNING, logger="armcal.drivers.camera.render_workers"):
        workers = RenderWorkers(layout, small_camera(), processes=2)
        assert not workers.wait_ready(600.0)
    assert not workers.alive                     # ended, not still starting (a timeout leaves them alive)
    assert "render workers ended" in caplog.text
    assert not workers.wait_ready(600.0)         # and stays so, at once


def test_a_timeout_leaves_starting_workers_alone(layout):
    workers = RenderWorkers(layout, small_camera(), processes=1)
    try:
        assert not workers.wait_ready(0.0)       # asked not to wait: still starting
        assert workers.alive
        assert workers.wait_ready(60.0)
    finally:
        workers.close()


def test_a_worker_gone_before_its_job_is_a_failed_start_not_an_error(layout, monkeypatch, caplog):
    import socket
    import subprocess
    from multiprocessing.connection import Connection

    from armcal.drivers.camera import render_workers

    def gone_worker():
        mine, theirs = socket.socketpair()
        theirs.close()                                  # the worker's end: closed before the job
        proc = subprocess.Popen(["/bin/true"])
        proc.wait()
        return Connection(mine.detach()), proc

    monkeypatch.setattr(render_workers, "_start_worker", gone_worker)
    with caplog.at_level(logging.WARNING, logger="armcal.drivers.camera.render_workers"):
        workers = RenderWorkers(layout, small_camera(), processes=2)
    assert not workers.alive and not workers.wait_ready(600.0)
    assert "ended before it started" in caplog.text
    assert not workers._paths                           # closed: the shared files are gone
