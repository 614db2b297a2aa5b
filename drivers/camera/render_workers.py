"""The simulated camera's frames rendered in worker processes: the same images, bit for bit,
without the interpreter lock.

::

    workers = RenderWorkers(layout, camera_model, processes=2, print_shape=shape)
    scene = render_scene(layout, camera_model, T, print_shape=shape, blur_px=0.6, workers=workers)
    image = sensor_image(scene, noise_sigma=2.0, rng=rng, workers=workers)
    workers.close()

The renderer splits a frame into four bands of rows (:func:`render.band_rows`). In one
process their threads hand the interpreter lock back and forth around every numpy call: on
the 2-core VM of docs/benchmarks.md two band threads spend a quarter more CPU on a frame
than one thread alone does, and hold the lock against the routine's own threads (the
controller link, the measurement). Worker processes do the bands instead, each stage band by
band as the threads would (:func:`render.render_band`, then :func:`render.optics_band` once
every band's levels are in, and :func:`render.sensor_band`), in shared frames (grey levels,
scene, image) the caller copies the scene and the image from.

- Started in the background, as ``python -m armcal.drivers.camera.render_workers`` (so no
  part of the caller's own script runs in them, whatever its ``__main__`` guard), talking
  over a socket pair each: the processes import the renderer and map the camera's ray table,
  which the calling process built (:func:`render.camera_table_arrays`). Until every one of
  them is ready, the hooks return False and the caller renders the frame itself
  (render_scene and sensor_image do), so the first frames never wait for them.
- The same images: each worker runs the very code a band thread runs, on the same tables,
  so a frame is bit for bit the one rendered in threads (tests/test_render_workers.py).
- A worker that dies, or any error on the way, ends the workers (logged once); the frame
  under way and every later one are rendered in the calling process.
- One frame at a time (a lock); a render cancelled between bands stops handing out bands.
- ``close()`` stops and joins the processes and removes the shared files. The workers ignore
  SIGINT: Ctrl-C reaches the routine, which closes the camera.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

_SHARED_DIR = "/dev/shm"
"""Where the shared frame and ray table live (a RAM file system on Linux); elsewhere the
temporary directory."""
_JOIN_S = 2.0
"""How long close() waits for a worker to end before terminating it."""
_FRAMES = {"levels": np.float32, "scene": np.float32, "image": np.uint8}
"""The shared frames: every band's grey levels, the scene after the optics, the sensor's image."""


class RenderWorkers:
    """Worker processes rendering the bands of ``camera_model``'s frames of ``layout``.

    processes:   how many (at least 1); each renders one band at a time.
    supersample, marks, print_shape, bar: as :func:`render.render_scene` (fixed for the workers).
    """

    def __init__(self, layout, camera_model, *, processes: int, supersample: int = 4, marks: bool = True,
                 print_shape=None, bar=None):
        from armcal.drivers.sim import render

        if processes < 1:
            raise ValueError(f"RenderWorkers: processes must be at least 1, got {processes}")
        self.layout = layout
        self.camera_model = camera_model
        self.options = {"supersample": int(supersample), "marks": bool(marks), "print_shape": print_shape,
                        "bar": bar}
        w, h = camera_model.image_size
        self.shape = (h, w)
        self._lock = threading.RLock()       # one frame at a time; close() waits for it
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        self._ready: list[bool] = []
        self._paths: list[str] = []
        self._alive = True
        self._frames: dict[str, np.ndarray] = {}
        self._scene_of: weakref.ref | None = None     # the scene array whose copy the shared scene is
        rays32, box = render.camera_table_arrays(camera_model)
        try:
            rays_path = self._shared_file("rays", rays32.nbytes)
            np.memmap(rays_path, np.float32, "r+", shape=rays32.shape)[:] = rays32
            files = {}
            for name, dtype in _FRAMES.items():
                files[name] = self._shared_file(name, h * w * np.dtype(dtype).itemsize)
                self._frames[name] = np.memmap(files[name], dtype, "r+", shape=self.shape)
            job = (layout, camera_model, rays_path, rays32.shape, box, files, self.shape, self.options)
            gone: OSError | None = None
            for _ in range(int(processes)):
                conn, proc = _start_worker()
                self._conns.append(conn)
                self._procs.append(proc)
                self._ready.append(False)
                try:
                    conn.send(job)
                except OSError as exc:        # it died before taking its job: as after it (ready())
                    gone = exc
        except BaseException:
            self.close()
            raise
        if gone is not None:
            self._give_up(RuntimeError(f"a worker ended before it started: {gone}"))

    def _shared_file(self, what: str, nbytes: int) -> str:
        """A file of ``nbytes`` for a shared map, its space reserved now: a RAM file system
        that filled up later would kill the process touching the page (SIGBUS), not raise.
        /dev/shm first (a container's may be small), else the temporary directory."""
        folders = [_SHARED_DIR] if os.path.isdir(_SHARED_DIR) else []
        error: OSError | None = None
        for folder in [*folders, None]:
            fd, path = tempfile.mkstemp(prefix=f"armcal-render-{what}-", dir=folder)
            try:
                if hasattr(os, "posix_fallocate"):
                    os.posix_fallocate(fd, 0, nbytes)
                else:
                    os.ftruncate(fd, nbytes)
            except OSError as exc:
                error = exc
                os.close(fd)
                os.unlink(path)
                continue
            os.close(fd)
            self._paths.append(path)
            return path
        assert error is not None
        raise error

    @property
    def alive(self) -> bool:
        """False once the workers have ended (closed, or given up after an error)."""
        return self._alive

    def ready(self) -> bool:
        """Whether every worker has started (never blocks; one thread at a time: the hooks
        ask under their lock)."""
        if not self._alive:
            return False
        try:
            for k, conn in enumerate(self._conns):
                if not self._ready[k] and conn.poll():
                    reply = conn.recv()
                    if reply != "ready":
                        raise RuntimeError(f"worker {k} did not start: {reply}")
                    self._ready[k] = True
        except (OSError, EOFError, RuntimeError) as exc:
            self._give_up(exc)
            return False
        if all(self._ready):
            self._unlink()        # every worker has mapped the files: the names are not needed
            return True
        return False

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Block until every worker has started (True), one has failed or they have ended
        (False, at once: a worker's exit wakes this up), or ``timeout_s`` has passed (False,
        the workers still starting)."""
        from multiprocessing.connection import wait

        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._lock:
            while not self.ready():
                if not self._alive:
                    return False
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                wait([c for c, up in zip(self._conns, self._ready, strict=True) if not up], left)
            return True

    def scene(self, T_board_cam: np.ndarray, bands: list[tuple[int, int]], out: np.ndarray, cancelled=None,
              blur_px: float = 0.0, vignetting: float = 0.0, *, of: tuple | None = None) -> bool:
        """The ``workers.scene`` hook of :func:`render.render_scene`: every band's grey levels
        (:func:`render.render_band`), then its optics (:func:`render.optics_band`), rendered
        by the workers and copied into ``out``: True. False (nothing written) when they are
        not (all) ready or have ended, or when ``of`` (the caller's layout, camera,
        supersample, marks, print_shape, bar) is not what they render: then the caller renders
        the scene itself."""
        if out.shape != self.shape or (of is not None and not self._renders(*of)):
            return False
        T = np.ascontiguousarray(T_board_cam, dtype=np.float64)
        with self._lock:
            if not self.ready():
                return False
            with self._failing_over():
                if self._run([("levels", band, T) for band in bands], cancelled):
                    self._run([("optics", band, float(blur_px), float(vignetting)) for band in bands])
                    np.copyto(out, self._frames["scene"])
                    self._scene_of = weakref.ref(out)
                # else cancelled: render_scene asks cancelled() again and stops; ``out`` is
                # garbage it never returns
                return True
        return False

    def _renders(self, layout, camera, supersample, marks, print_shape, bar=None) -> bool:
        o = self.options
        return (layout is self.layout and camera.key() == self.camera_model.key()
                and supersample == o["supersample"] and bool(marks) == o["marks"] and print_shape is o["print_shape"]
                and bar == o["bar"])

    def sensor(self, scene: np.ndarray, bands: list[tuple[int, int]], seeds, noise_sigma: float,
               exposure: float, out: np.ndarray) -> bool:
        """The ``workers.sensor`` hook of :func:`render.sensor_image`: every band of the frame
        (:func:`render.sensor_band` with its seed) made by the workers into ``out``: True.
        False (nothing written) when they are not ready or have ended."""
        if scene.shape != self.shape or scene.dtype != np.float32:
            return False
        with self._lock:
            if not self.ready():
                return False
            with self._failing_over():
                # the shared scene is this one only if it is the last rendered here and nobody
                # can have changed it since (the simulated camera keeps its scenes read-only)
                if scene.flags.writeable or self._scene_of is None or self._scene_of() is not scene:
                    np.copyto(self._frames["scene"], scene)
                    self._scene_of = weakref.ref(scene)
                self._run([("sensor", band, None if seeds is None else int(seeds[k]), float(noise_sigma),
                            float(exposure)) for k, band in enumerate(bands)])
                np.copyto(out, self._frames["image"])
                return True
        return False

    @contextlib.contextmanager
    def _failing_over(self):
        """An error on the way ends the workers (the caller then renders itself); Ctrl-C
        mid-frame too (replies would be left in the pipes), and goes on."""
        try:
            yield
        except (OSError, EOFError, ValueError, RuntimeError) as exc:
            self._give_up(exc)
        except BaseException:
            self._give_up(None)
            raise

    def _run(self, jobs: list[tuple], cancelled=None) -> bool:
        """Hand the jobs (kind, rows, arguments...) out to the idle workers and wait for all
        handed out; False when ``cancelled()`` stopped handing them out."""
        from multiprocessing.connection import wait

        idle = list(range(len(self._conns)))
        busy: dict[int, tuple] = {}
        stop = False
        while jobs or busy:
            while jobs and idle and not stop:
                if cancelled is not None and cancelled():
                    stop = True          # the render is for a pose the arm will not rest in
                    break
                k = idle.pop()
                busy[k] = jobs.pop(0)
                self._conns[k].send(busy[k])
            if not busy:
                break
            for conn in wait([self._conns[k] for k in busy]):
                k = self._conns.index(conn)
                status, detail = self._conns[k].recv()
                if status != "ok":
                    raise RuntimeError(f"worker {k}: {detail}")
                del busy[k]
                idle.append(k)
        return not stop

    def _give_up(self, exc: BaseException | None) -> None:
        if exc is not None and self._alive:
            log.warning("simulated camera: render workers ended (%s); rendering in this process", exc)
        self.close()

    def close(self) -> None:
        """Stop the workers (idempotent; after the frame under way); never raises."""
        with self._lock:
            self._close()

    def _close(self) -> None:
        self._alive = False
        for conn in self._conns:
            try:
                conn.send(None)
            except OSError:
                continue          # that worker has gone already: its wait below returns at once
        for proc in self._procs:
            try:
                proc.wait(_JOIN_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                try:
                    proc.wait(_JOIN_S)
                except subprocess.TimeoutExpired:
                    log.warning("simulated camera: render worker %d did not end after SIGKILL", proc.pid)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
        self._frames = {}
        self._scene_of = None
        self._unlink()

    def _unlink(self) -> None:
        for path in self._paths:
            try:
                os.unlink(path)
            except FileNotFoundError:
                continue          # removed by someone else (a /dev/shm clean-up): nothing left
            except OSError as exc:
                log.warning("simulated camera: could not remove the render workers' file %s (%s); "
                            "delete it by hand", path, exc)
        self._paths = []

    def __enter__(self) -> RenderWorkers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _start_worker():
    """A worker process (``python -m`` this module, so nothing of the caller's main script
    runs in it) and the connection to it: one end of a socket pair it inherits."""
    import socket
    from multiprocessing.connection import Connection

    mine, theirs = socket.socketpair()
    try:
        # one BLAS thread: the bands' arithmetic is element-wise, and idle BLAS threads spin
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        proc = subprocess.Popen([sys.executable, "-m", __name__, str(theirs.fileno())], env=env,
                                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, close_fds=True)
    finally:
        theirs.close()
    return Connection(mine.detach()), proc


def _serve(conn) -> None:
    """A worker: take the job (the layout, camera, shared files and options), then do the
    bands asked for in the shared frames until told to stop (None) or the caller has gone
    (its end of the connection closed)."""
    # Ctrl-C, and the SIGTERM or SIGHUP a service manager or a dropped terminal sends the whole
    # group, are the routine's to handle (it stops the arm); a worker ends when the caller's
    # end of the connection closes.
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)
    try:
        layout, camera_model, rays_path, rays_shape, box, files, shape, options = conn.recv()
        import cv2

        from armcal.drivers.sim import render

        cv2.setNumThreads(1)        # the processes are the parallelism
        render.adopt_camera_tables(camera_model, np.memmap(rays_path, np.float32, "r", shape=rays_shape), box)
        frames = {name: np.memmap(files[name], dtype, "r+", shape=shape) for name, dtype in _FRAMES.items()}
    except EOFError:
        return
    except Exception as exc:  # noqa: BLE001  (reported to the caller, who renders itself)
        conn.send(f"{type(exc).__name__}: {exc}")
        return
    conn.send("ready")
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        kind, rows, *args = job
        try:
            if kind == "levels":
                render.render_band(layout, camera_model, args[0], rows, frames["levels"], **options)
            elif kind == "optics":
                render.optics_band(frames["levels"], camera_model, rows, frames["scene"], blur_px=args[0],
                                   vignetting=args[1])
            elif kind == "sensor":
                seed, noise_sigma, exposure = args
                render.sensor_band(frames["scene"], rows, frames["image"], noise_sigma=noise_sigma,
                                   exposure=exposure, seed=seed)
            else:
                raise ValueError(f"unknown job {kind!r}")
        except Exception as exc:  # noqa: BLE001  (the caller renders the frame itself and raises it there)
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        else:
            conn.send(("ok", rows))


if __name__ == "__main__":
    from multiprocessing.connection import Connection

    _serve(Connection(int(sys.argv[1])))
