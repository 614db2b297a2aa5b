"""A camera that renders the cell's board at the pose the simulated world says the camera has.

::

    cam = SimulatedCamera(world, layout, camera_model, seed=20260101,
                          blur_px=0.6, noise_sigma=2.0, vignetting=0.15)
    with cam:
        frame = cam.capture(after_s=time.monotonic())   # (1080, 1920) uint8 gray

Each capture asks ``world.T_board_cam()`` (4x4, mm: maps camera-frame points to the board
frame) for the camera's true pose at that instant and renders it with the simulated world's
renderer (:func:`armcal.drivers.sim.render.render_view`), with the cell's
``simulation.image`` blur, noise, vignetting and exposure, through the world's TRUE
intrinsics (``world.render_camera``) and onto the print as it really is
(``world.print_shape``: scaled, bent). A ChArUco or chessboard target (a
:class:`~armcal.calibration.vision.grid_board.GridBoard` as ``layout``) is drawn by
:func:`armcal.drivers.sim.target_scene.render_target_scene` through the same geometry and
optics, in this process. Then, as a real camera would:

- ``exposure_jitter``: the frame's gain is ``exposure * (1 + N(0, exposure_jitter))``
  (auto exposure and gain settling differently for every frame);
- ``jpeg_quality``: the frame goes through a JPEG round trip at that quality
  (``cv2.imencode`` / ``cv2.imdecode``), as an MJPG camera delivers it.

The noise, the gain and everything else random in frame k are drawn from
``numpy.random.default_rng([seed, k])``: the same pose and frame number give the same image
bit for bit, so a live simulated run is reproducible (its replay uses the recorded frames).

Where it differs from a real camera (python-can's virtual bus style):

- No buffering and no latency: a frame shows the pose at the instant it is asked for, so it
  is never stale; its timestamp is the camera clock's time of the request (a "device"
  timestamp for the base class), and ``stale_frames`` never costs a render. Frames come at
  most at the settings' ``fps``: a capture sooner than a frame period after the last frame
  waits for the rest of the period, as a device's next frame would.
- A camera that stands still renders its scene once: frames at an unchanged pose differ
  only by what the sensor adds (exposure jitter, noise, JPEG), as a real camera's do.
- Rendering ahead (frames of 0.5 MP and more, or ``render_ahead=True``): the camera hears of
  every move the simulated arm accepts (``world.arm.add_move_listener``) and, for the move
  it expects a frame to follow, renders the frame of the pose the arm will come to rest in
  (``world.T_board_cam_settled()``) on a worker thread while the arm travels and settles.
  Which move that is, it learns from the arm and its own captures, as nobody tells it: the
  n-th move after the last frame and every one beyond it, n the fewest moves between two of
  the last four frames (:class:`FrameFollowsMoves`). A routine that reaches every pose the same way (the approach
  from below: a move to the point below, then the last leg) makes that the last leg every
  time, so the point below is not rendered. A render under way stops at its next band when
  the arm accepts another move. The capture takes it only when the pose and frame number it
  was rendered for are exactly (bit for bit) the ones at the capture, else renders afresh,
  so the images are the same whichever move was guessed, and a wrong guess costs time only.
- Rendering in processes (``render_processes``; by default one per core, at most four, on a
  machine with two or more cores, for frames rendered ahead): the bands of a frame (grey
  levels, optics, sensor) are done by worker processes (:mod:`.render_workers`), the same
  images bit for bit, without the band threads' contention for the interpreter lock. They
  start with the first frame rendered ahead; until they are ready, and if they fail, frames
  render in this process.
- Settings are not negotiated: any pixel format and rate are "accepted" and reported as in
  force; the image is always 8-bit gray. Only the size is checked: it must equal the
  intrinsics' image_size (SettingsMismatch otherwise, as a real camera that cannot do the
  asked resolution). Exposure, focus and gain settings have no effect (``simulation.image``
  ``exposure`` scales brightness instead).
- Ideal optics apart from what the renderer models (pinhole + OpenCV distortion, Gaussian
  blur, vignetting, additive Gaussian noise) and the two effects above: no rolling shutter,
  motion blur, chroma subsampling, or focus breathing.
- The device never disappears (no reconnects) and a capture takes as long as the render.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import deque
from concurrent.futures import Future
from typing import Any, ClassVar

import numpy as np

from armcal.cell_config.cell import Cell
from armcal.cell_config.errors import ConfigError, DriverError, SettingsMismatch

from .base import Camera, CameraSettings, RawFrame, with_settings

RENDER_KEYS = ("blur_px", "noise_sigma", "vignetting", "exposure", "marks")
RENDER_AHEAD_MIN_PIXELS = 500_000
MAX_RENDER_PROCESSES = 4
"""The renderer's bands per frame: more processes would idle."""

log = logging.getLogger(__name__)


class SimulatedCamera(Camera):
    """Renders the board seen from ``world.T_board_cam()``; see the module docstring.

    world:        anything with ``T_board_cam() -> (4, 4)`` (mm), e.g. the SimulatedWorld.
    layout:       the board (BoardLayout of the vision package).
    camera_model: the TRUE intrinsics the images are rendered with (CameraModel).
    seed:         the cell's simulation seed; frame k uses rng([seed, k]).
    blur_px, noise_sigma, vignetting, exposure, marks: passed to render_view.
    exposure_jitter: relative sigma of the per-frame gain (0: none).
    jpeg_quality: JPEG round trip at this quality 1..100 (None: none).
    print_shape:  the print as it really is (default ``world.print_shape`` if the world has one).
    render_ahead: render the resting pose's frame while the arm moves, for the move a frame is
                  expected to follow (default None: for frames of at least RENDER_AHEAD_MIN_PIXELS, where it
                  pays; small frames render in milliseconds, and a thread beside them only competes for
                  the interpreter with the caller's timing).
    render_processes: worker processes rendering the bands of frames rendered ahead (0: none,
                  the bands render on this process's threads; default None: one per core,
                  at most four, when there are two or more cores and render_ahead is on).
    """

    backend: ClassVar[str] = "simulated"
    BACKEND_KEYS: ClassVar[set[str]] = {"simulated_model"}

    def __init__(self, world, layout, camera_model, settings: CameraSettings | None = None, *,
                 seed: int = 0, blur_px: float = 0.0, noise_sigma: float = 0.0,
                 vignetting: float = 0.0, exposure: float = 1.0, marks: bool = True,
                 exposure_jitter: float = 0.0, jpeg_quality: int | None = None, print_shape=None,
                 render_ahead: bool | None = None, render_processes: int | None = None, **kw):
        if settings is None:
            settings = CameraSettings(width=camera_model.width, height=camera_model.height)
        super().__init__(settings, name=kw.pop("name", "simulated camera"), **kw)
        self.world = world
        self.layout = layout
        self.camera_model = camera_model
        self.seed = int(seed)
        self.render_options: dict[str, Any] = {"blur_px": float(blur_px), "noise_sigma": float(noise_sigma),
                                               "vignetting": float(vignetting), "exposure": float(exposure),
                                               "marks": bool(marks)}
        self.exposure_jitter = float(exposure_jitter)
        self.jpeg_quality = None if jpeg_quality is None else int(jpeg_quality)
        self.print_shape = print_shape if print_shape is not None else getattr(world, "print_shape", None)
        self.scale_bar = getattr(world, "scale_bar", None)      # a loose scale bar on the board, drawn too
        self._ahead: Future | None = None      # of (T_board_cam, frame number, image, jpeg) rendered ahead
        self._scene_lock = threading.Lock()
        self._last_stamp: float | None = None   # the last frame's timestamp (frame-rate pacing)
        self._moves = 0                          # moves the arm accepted (renders ahead are for the last)
        self._frame_follows = FrameFollowsMoves()
        self._moves_lock = threading.Lock()      # moves arrive on the commanding thread, frames on the caller's
        self._scene_cache: tuple[tuple, np.ndarray] | None = None   # (pose and options, render_scene image)
        self._listening = False
        if render_ahead is None:
            render_ahead = camera_model.width * camera_model.height >= RENDER_AHEAD_MIN_PIXELS
        self.render_ahead = bool(render_ahead)
        if render_processes is None:
            cores = os.cpu_count() or 1
            render_processes = min(cores, MAX_RENDER_PROCESSES) if cores >= 2 and self.render_ahead else 0
        if isinstance(render_processes, bool) or not isinstance(render_processes, int) or render_processes < 0:
            raise ConfigError(f"simulated camera: render_processes must be an integer >= 0, got {render_processes!r}")
        self.render_processes = render_processes
        self._workers: Any = None                # RenderWorkers, started with the first render ahead
        self._workers_lock = threading.Lock()    # two renders ahead under way start them once

    @classmethod
    def from_cell(cls, cell: Cell, *, world: Any = None, replayer: Any = None,
                  **kwargs: Any) -> SimulatedCamera:
        """The camera of a simulated cell: the ``camera`` section, the TRUE intrinsics
        (``camera.simulated_model``, else ``camera.model``), the board (the world's, else the
        cell's ``board``) and ``simulation.image`` / ``simulation.seed``."""
        source = cell.source
        if world is None:
            raise ConfigError(f"{source}: camera.backend: simulated needs the simulated world "
                              f"(run the cell with its simulated controller)")
        camera = cell.require_camera()
        # the world's TRUE intrinsics (simulated_model or model, off by simulation.camera_error)
        true_model = getattr(world, "render_camera", None)
        if true_model is None:
            true_model = camera.simulated_model or camera.model
        if true_model is None:
            raise ConfigError(f"{source}: camera: the simulated camera needs intrinsics to render with: "
                              f"give camera.simulated_model (or camera.model)")
        layout = getattr(world, "layout", None)
        if layout is None:
            layout = cell.require_board()
        sim = cell.simulation
        image = sim.image.render_options() if sim is not None and sim.image is not None else {}
        options = cls.section_options(cell)
        settings, (w, h) = options["settings"], true_model.image_size
        if (settings.width, settings.height) != (w, h):  # a fact of the cell: refused before any session
            raise ConfigError(f"{source}: camera.settings: width x height {settings.width}x{settings.height} "
                              f"differ from the simulated sensor's {w}x{h} (the intrinsics' image_size)")
        options.update(kwargs)
        if sim is not None and sim.render_processes is not None and "render_processes" not in options:
            options["render_processes"] = sim.render_processes
        return cls(world, layout, true_model, seed=sim.seed if sim is not None else 0, **image, **options)

    def _open(self) -> CameraSettings:
        if self.world is None:
            raise DriverError("simulated camera: no simulated world to look at "
                              "(the simulated camera needs the simulated controller's world)")
        w, h = self.camera_model.image_size
        s = self.settings
        if (s.width, s.height) != (w, h):
            raise SettingsMismatch(f"simulated camera: width x height: asked {s.width}x{s.height}, "
                                   f"the simulated sensor (intrinsics image_size) is {w}x{h}")
        from armcal.drivers.sim import render  # noqa: F401  (fail at open, not at first capture)

        arm = getattr(self.world, "arm", None)
        if (self.render_ahead and arm is not None and hasattr(arm, "add_move_listener")
                and hasattr(self.world, "T_board_cam_settled")):
            arm.add_move_listener(self._arm_moved)
            self._listening = True
        return with_settings(s)

    def _close(self) -> None:
        arm = getattr(self.world, "arm", None)
        if arm is not None and hasattr(arm, "remove_move_listener"):
            arm.remove_move_listener(self._arm_moved)
        self._listening = False
        if self._ahead is not None:
            self._ahead.exception()       # let a render under way finish before closing
        self._ahead = None
        with self._workers_lock:
            if self._workers is not None:
                self._workers.close()
                self._workers = None

    def _arm_moved(self) -> None:
        """The arm accepted a move (called in the commanding thread): a render under way for
        the end of an earlier one stops at its next band, and if a frame is expected to follow
        this one, the frame of its resting pose is rendered ahead."""
        with self._moves_lock:
            self._moves += 1
            move = self._moves
            if not (self._listening and self._frame_follows.moved()):
                return
            future: Future = Future()
            self._ahead = future

        def work() -> None:
            try:
                self._start_workers()
                # a later move stops this render at its next band
                future.set_result(self._ahead_frame(lambda: self._moves != move))
            except BaseException as exc:  # noqa: BLE001  (the capture decides what to do with it)
                future.set_exception(exc)

        # a thread of its own that ends with the render (nothing is left running between moves)
        threading.Thread(target=work, name="sim-camera-ahead", daemon=True).start()

    def _start_workers(self) -> None:
        """Start the render workers once (in the render-ahead thread: the processes' start and
        the ray table's copy stay off the caller's critical path)."""
        if self.render_processes == 0 or self._workers is not None or self._standard_target:
            return
        from .render_workers import RenderWorkers

        with self._workers_lock:
            if self._workers is not None or not self._listening:
                return
            try:
                self._workers = RenderWorkers(self.layout, self.camera_model, processes=self.render_processes,
                                              marks=self.render_options["marks"], print_shape=self.print_shape,
                                              bar=self.scale_bar)
            except (OSError, ValueError) as exc:
                log.warning("simulated camera: no render workers (%s); rendering in this process", exc)
                self.render_processes = 0

    @property
    def _standard_target(self) -> bool:
        """The board is a ChArUco or chessboard target (drawn by drivers/sim/target_scene.py, in
        this process; the worker processes render the coded board only)."""
        from armcal.calibration.vision.grid_board import GridBoard

        return isinstance(self.layout, GridBoard)

    def _live_workers(self):
        workers = self._workers
        return workers if workers is not None and workers.alive else None

    def _ahead_frame(self, cancelled=None):
        """(T_board_cam, frame number, image, JPEG bytes) of the resting pose of the move under way."""
        T = np.asarray(self.world.T_board_cam_settled(), dtype=float)
        k = self._next_frame_number
        return (T, k, *self._render(T, k, cancelled))

    def _grab(self, timeout_s: float, step: str | None) -> RawFrame:
        fps = self.settings_in_force.fps
        if fps and self._last_stamp is not None:
            # a device delivers at most its frame rate: wait out the frame period (once)
            wait = self._last_stamp + 1.0 / float(fps) - self._clock()
            if wait > 0:
                self._sleep(min(wait, 1.0 / float(fps)))
        stamp = self._clock()
        self._last_stamp = stamp
        T_board_cam = np.asarray(self.world.T_board_cam(), dtype=float)
        k = self._next_frame_number
        with self._moves_lock:
            future, self._ahead = self._ahead, None
            self._frame_follows.frame()
        try:
            ahead = future.result() if future is not None else None
        except Exception:             # rendered for a pose that is not this one: render it here
            ahead = None
        if ahead is not None and ahead[1] == k and np.array_equal(ahead[0], T_board_cam):
            image, jpeg = ahead[2], ahead[3]
        else:
            image, jpeg = self._render(T_board_cam, k)
        return RawFrame(image=image, timestamp_s=stamp, jpeg=jpeg)

    def _scene(self, T_board_cam: np.ndarray, cancelled=None) -> np.ndarray:
        """The noiseless scene (render_scene) at ``T_board_cam``; the last one is kept, so a
        camera that stands still (``camera check --watch``, retries) renders it once."""
        from armcal.drivers.sim.render import render_scene

        opts = self.render_options
        key = (np.ascontiguousarray(T_board_cam, dtype=np.float64).tobytes(), opts["blur_px"],
               opts["vignetting"], opts["marks"], self.print_shape, self.scale_bar, self.camera_model.key())
        with self._scene_lock:
            if self._scene_cache is not None and self._scene_cache[0] == key:
                return self._scene_cache[1]
        if self._standard_target:
            from armcal.drivers.sim.target_scene import render_target_scene

            scene = render_target_scene(self.layout, self.camera_model, T_board_cam, blur_px=opts["blur_px"],
                                        vignetting=opts["vignetting"], print_shape=self.print_shape,
                                        cancelled=cancelled)
        else:
            scene = render_scene(self.layout, self.camera_model, T_board_cam, blur_px=opts["blur_px"],
                                 vignetting=opts["vignetting"], marks=opts["marks"], print_shape=self.print_shape,
                                 cancelled=cancelled, workers=self._live_workers(), bar=self.scale_bar)
        scene.setflags(write=False)
        with self._scene_lock:
            self._scene_cache = (key, scene)
        return scene

    def _render(self, T_board_cam: np.ndarray, k: int, cancelled=None) -> tuple[np.ndarray, bytes | None]:
        """Frame number ``k`` of the camera at ``T_board_cam`` (a function of these alone):
        (image, its JPEG bytes when the camera delivers MJPG, else None).

        The scene is the pose's (cached while the pose does not change); what a sensor adds
        differs in every frame: the exposure jitter, the noise and the JPEG coding."""
        from armcal.drivers.sim.render import sensor_image

        rng = np.random.default_rng([self.seed, k])
        exposure = self.render_options["exposure"]
        if self.exposure_jitter > 0:
            gain = 1.0 + self.exposure_jitter * float(rng.standard_normal())
            exposure = float(np.clip(exposure * gain, 0.0, 100.0))
        image = sensor_image(self._scene(T_board_cam, cancelled), noise_sigma=self.render_options["noise_sigma"],
                             exposure=exposure, rng=rng, workers=self._live_workers())
        if self.jpeg_quality is None:
            return image, None
        jpeg = jpeg_encode(image, self.jpeg_quality)
        return jpeg_decode(jpeg), jpeg


class FrameFollowsMoves:
    """Which of the arm's moves a frame will follow, learnt from the moves and the frames.

    Nobody tells the simulated camera when the arm is sent to where a frame is wanted; the
    routine reaches every pose the same way (a move to the point below it, then the last leg:
    docs/routine.md, "Approach"), so the number of moves between two frames repeats. The
    guess: a frame follows every move from the ``moves_per_frame``-th after the last frame on,
    the fewest moves between two frames among the last ``remembered`` (a plan's first pose,
    reached in more moves, then still gets its frame rendered ahead, at the cost of a render
    of the move before its last, and does not make the next pose wait for its own). Before
    the first frame after a move, every move is guessed. A frame taken without a move in
    between (a retry at the pose, ``camera check --watch``) teaches nothing.

    Not thread-safe: the simulated camera calls it under its own lock.
    """

    def __init__(self, remembered: int = 4) -> None:
        self._counts: deque[int] = deque(maxlen=remembered)
        self.moves_since_frame = 0

    @property
    def moves_per_frame(self) -> int:
        """The fewest moves between two frames among the last ones remembered (1 before any)."""
        return min(self._counts, default=1)

    def moved(self) -> bool:
        """The arm accepted a move: is a frame expected to follow it?"""
        self.moves_since_frame += 1
        return self.moves_since_frame >= self.moves_per_frame

    def frame(self) -> None:
        """A frame was taken."""
        if self.moves_since_frame > 0:
            self._counts.append(self.moves_since_frame)
        self.moves_since_frame = 0


def jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    """``image`` (h, w) uint8 as an MJPG camera delivers it: JPEG-encoded at ``quality``
    (1..100) and decoded again, through OpenCV."""
    return jpeg_decode(jpeg_encode(image, quality))


def jpeg_encode(image: np.ndarray, quality: int) -> bytes:
    """The JPEG file bytes of ``image`` at ``quality`` (1..100), through OpenCV."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise DriverError("simulated camera: JPEG encoding failed")
    return buf.tobytes()


def jpeg_decode(data: bytes) -> np.ndarray:
    """(h, w) uint8 gray of JPEG bytes, decoded as the session reader decodes them
    (cv2.imread unchanged: a gray JPEG stays one channel)."""
    import cv2

    out = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if out is None or out.ndim != 2:
        raise DriverError("simulated camera: JPEG decoding failed")
    return out
