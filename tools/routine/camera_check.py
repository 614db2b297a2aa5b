"""The camera setup check on live devices: ``armcal camera check`` and the pre-flight of ``armcal run``.

::

    with open_check_camera(load_cell(name)) as cam:        # the cell's backend
        check, extras, frame = check_once(cam, layout, model)
        cv2.imwrite("check.png", annotate(gray, check, extras))

    preflight_camera_check(run)       # in Routine.run, before the first motion (run: the
                                      # RunContext): records a ``camera_check`` event,
                                      # RoutineError when not ready

The numbers themselves are :func:`armcal.calibration.vision.setup_check.check_frame`; the
thresholds and what each figure means are in docs/camera-check.md.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from armcal.calibration.vision.setup_check import FrameCheck, Thresholds, check_frame, print_scale_prior
from armcal.cell_config.cell import Cell
from armcal.cell_config.errors import ConfigError, RoutineError

if TYPE_CHECKING:
    from .run_context import RunContext
    from .settings import RoutineSettings

log = logging.getLogger(__name__)

CAMERA_CHECK = "camera_check"
"""Session event kind of the pre-flight camera check (payload: FrameCheck.to_dict() + frame_number)."""
MODEL_MISFIT = "camera model does not fit"
"""How calibration.vision.setup_check words a camera-model misfit (the one problem a run goes on with)."""
PREFLIGHT_STEP = "preflight/camera/0"
"""The step label of the pre-flight frame (replay serves the recorded one)."""


def check_once(camera, layout, camera_model, thresholds: Thresholds | None = None, *,
               step: str | None = None, after_s: float | None = None, scale_prior=None):
    """Capture one frame and check it: (FrameCheck, extras, Frame). scale_prior: the print's
    measured scale (setup_check.print_scale_prior), for telling the print from the lens."""
    frame = camera.capture(after_s=after_s, step=step)
    check, extras = _check_frame_of(frame, layout, camera_model, thresholds, scale_prior)
    return check, extras, frame


def settings_scale_prior(layout, settings: RoutineSettings):
    """The print's scale prior from the cell's routine.joint.board_measured_mm (None without)."""
    return print_scale_prior(layout, settings.board_measured_mm, settings.board_measured_sigma_mm)


def _check_frame_of(frame, layout, camera_model, thresholds: Thresholds | None, scale_prior=None):
    gray = frame.gray()
    if camera_model is not None and tuple(camera_model.image_size) != (gray.shape[1], gray.shape[0]):
        raise ConfigError(f"camera.model is {camera_model.width}x{camera_model.height} but the camera "
                          f"delivers {gray.shape[1]}x{gray.shape[0]} frames")
    check, extras = check_frame(gray, layout, camera_model, thresholds, scale_prior=scale_prior)
    extras["gray"] = gray
    return check, extras


def preflight_camera_check(run: RunContext) -> FrameCheck:
    """The pre-flight of a run: one frame where the arm stands, checked before anything moves,
    with the cell's camera model (None: step 0 will calibrate one).

    Records a ``camera_check`` session event with every figure, and raises RoutineError
    naming each problem when the camera cannot support the calibration (blurred, clipped,
    board not decoded, a camera model far off: reprojection RMS above
    ``Thresholds.max_model_rms_px``). A model that does not fit but is not far off is said,
    not refused: the run's joint estimate refines the model from every view's corners instead
    of fitting on it (docs/solve.md). In replay the recorded frame is checked again, so the
    verdict (and a refusal) is the live one.
    """
    check, _, frame = check_once(run.camera, run.ctx.layout, run.ctx.camera_model,
                                 step=PREFLIGHT_STEP, after_s=run.camera.now(),
                                 scale_prior=settings_scale_prior(run.ctx.layout, run.settings))
    run.progress.say(f"  camera check: {check.status_line()}")
    for warning in check.warnings:
        run.progress.say(f"  WARNING: {warning}")
    run.event(CAMERA_CHECK, {"frame_number": int(frame.frame_number), **check.to_dict()})
    blocking = [p for p in check.problems if not p.startswith(MODEL_MISFIT)]
    if check.model_fits is False and not blocking:
        run.progress.say(f"  WARNING: the camera model does not fit (reprojection RMS {check.rms_px:.3f} px "
                         f"against a corner noise of {check.corner_noise_px:.3f} px): the staged steps will "
                         f"be biased by it; the joint estimate refines it")
    if blocking:
        raise RoutineError("pre-flight camera check: " + "; ".join(blocking)
                           + " (`armcal camera check --cell CELL --watch` shows the figures live)")
    return check


class _CheckCamera:
    """The cell's camera opened for the check, and the simulated world it may need."""

    def __init__(self, cell: Cell):
        from armcal.drivers.cell import open_camera

        self.world = None
        if cell.require_camera().backend == "simulated":
            from armcal.drivers.sim.world import SimulatedWorld

            # the arm stands at the cell's start joints; nothing is served, nothing moves
            self.world = SimulatedWorld.from_cell(cell)
        self.camera = open_camera(cell, world=self.world)

    def __enter__(self):
        return self.camera

    def __exit__(self, *exc) -> None:
        self.camera.close()


def open_check_camera(cell: Cell) -> _CheckCamera:
    """Context manager yielding the cell's camera, opened (simulated: at the start joints)."""
    return _CheckCamera(cell)


class _LatestFrame:
    """Captures continuously on a worker thread and keeps only the newest frame, so a check
    never works on a frame older than the one before it finished (the camera is touched by
    this thread alone). A capture error is re-raised to the reader."""

    def __init__(self, camera):
        import threading

        self.camera = camera
        self._cond = threading.Condition()
        self._frame = None
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-check capture", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.camera.capture()
            except BaseException as exc:      # handed to the reader, which raises it
                with self._cond:
                    self._error = exc
                    self._cond.notify_all()
                return
            with self._cond:
                self._frame = frame
                self._cond.notify_all()

    def next(self):
        """The newest frame not returned before (waits for one)."""
        with self._cond:
            while self._frame is None and self._error is None:
                self._cond.wait(0.1)
            if self._frame is None:
                assert self._error is not None
                raise self._error
            frame, self._frame = self._frame, None
            return frame

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def watch(camera, layout, camera_model, *, out: Callable[[str], None] = print,
          frames: int | None = None, thresholds: Thresholds | None = None, scale_prior=None):
    """Check frame after frame, one status line each, until Ctrl-C (or ``frames`` frames).

    Capturing runs on its own thread and each check takes the newest frame, so the status
    follows the camera live however long a check takes (frames that arrive meanwhile are
    skipped; the frame number shows it). Returns (last FrameCheck, its extras, frames
    checked). Ctrl-C ends the loop cleanly.
    """
    last = None
    n = 0
    t0 = time.monotonic()
    source = _LatestFrame(camera)
    try:
        while frames is None or n < frames:
            frame = source.next()
            check, extras = _check_frame_of(frame, layout, camera_model, thresholds, scale_prior)
            n += 1
            fps = n / max(time.monotonic() - t0, 1e-9)
            out(f"[{frame.frame_number:5d} {fps:4.1f} fps] {check.status_line()}")
            last = (check, extras)
    except KeyboardInterrupt:
        out("(stopped)")
    finally:
        source.close()
    if last is None:
        return None, None, n
    return last[0], last[1], n


# --- the annotated picture --------------------------------------------------------------

def _colour(value: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(N, 3) BGR uint8 on OpenCV's TURBO map: lo blue ... hi red."""
    t = np.clip((np.asarray(value, float) - lo) / max(hi - lo, 1e-12), 0, 1)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0]
    return lut[np.round(t * 255).astype(int)]


def annotate(gray: np.ndarray, check: FrameCheck, extras: dict[str, Any],
             thresholds: Thresholds | None = None) -> np.ndarray:
    """BGR picture of a check: sharpness heat map (edge width at every measured edge,
    blurred into a translucent layer: blue sharp .. red at the blur limit), corners coloured
    by their reprojection residual (green 0 .. red at 3x the corner noise), decoded ids
    (every fifth row and column), the centre window (the paper's; magenta) and the figures."""
    th = thresholds or Thresholds()
    h, w = gray.shape
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    edges = extras.get("edges")
    if edges is not None and edges.valid.any():
        heat = np.zeros((h // 8, w // 8, 3), np.float32)
        weight = np.zeros((h // 8, w // 8), np.float32)
        col = _colour(edges.width_px[edges.valid], 1.0, th.max_edge_width_px).astype(np.float32)
        xy = np.clip((edges.xy[edges.valid] / 8).astype(int), 0, [w // 8 - 1, h // 8 - 1])
        np.add.at(heat, (xy[:, 1], xy[:, 0]), col)
        np.add.at(weight, (xy[:, 1], xy[:, 0]), 1.0)
        heat = cv2.GaussianBlur(heat, (0, 0), 3)
        weight = cv2.GaussianBlur(weight, (0, 0), 3)
        heat = np.where((weight > 1e-3)[..., None], heat / np.maximum(weight, 1e-3)[..., None], 0.0)
        big = cv2.resize(heat.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        alpha = cv2.resize((np.minimum(weight / max(weight.max(), 1e-9) * 4, 1) * 0.45).astype(np.float32),
                           (w, h))[..., None]
        img = (img * (1 - alpha) + big * alpha).astype(np.uint8)
    det = extras.get("detection")
    res = extras.get("residuals_px")
    if det is not None and det.ok:
        limit = 3 * check.corner_noise_px if np.isfinite(check.corner_noise_px) else 0.1
        cols = (_colour(res, 0, max(limit, 1e-3)) if res is not None and len(res) == len(det.ids)
                else np.tile([[0, 200, 0]], (len(det.ids), 1)))
        for (u, v), c in zip(det.pixels, cols, strict=True):
            cv2.circle(img, (int(round(u)), int(round(v))), 3, tuple(int(x) for x in c), -1, cv2.LINE_AA)
        for (i, j), (u, v) in zip(det.ids, det.pixels, strict=True):
            if i % 5 == 0 and j % 5 == 0:
                cv2.putText(img, f"{i},{j}", (int(u) + 4, int(v) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                            (255, 255, 255), 2, cv2.LINE_AA)
                cv2.putText(img, f"{i},{j}", (int(u) + 4, int(v) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                            (0, 0, 0), 1, cv2.LINE_AA)
        if check.window is not None:
            r, c = check.window
            m, n = extras.get("window_shape", (4, 9))
            at = {(int(a), int(b)): p for (a, b), p in zip(det.ids, det.pixels, strict=True)}
            ring = [(r, c + k) for k in range(n + 1)] + [(r + k, c + n) for k in range(1, m + 1)] \
                + [(r + m, c + n - k) for k in range(1, n + 1)] + [(r + m - k, c) for k in range(1, m)]
            poly = [at[q] for q in ring if q in at]
            if len(poly) >= 3:
                cv2.polylines(img, [np.round(poly).astype(np.int32)], True, (255, 0, 255), 2, cv2.LINE_AA)
    lines = [check.status_line()[i:i + 110] for i in range(0, len(check.status_line()), 110)]
    for k, text in enumerate(lines):
        y = 28 + 26 * k
        cv2.putText(img, text, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(img, text, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (80, 255, 80) if check.ready else (80, 80, 255), 1, cv2.LINE_AA)
    return img


def write_outputs(out_dir: Path, gray: np.ndarray, check: FrameCheck, extras: dict[str, Any],
                  layout=None) -> dict[str, Path]:
    """DIR/camera-check.png (annotated) and DIR/camera-check.yaml (the figures)."""
    from armcal.cell_config import save_yaml

    out_dir.mkdir(parents=True, exist_ok=True)
    if layout is not None:
        extras = {**extras, "window_shape": tuple(layout.window)}
    png = out_dir / "camera-check.png"
    if not cv2.imwrite(str(png), annotate(gray, check, extras)):
        raise ConfigError(f"{png}: could not write the picture")
    yml = out_dir / "camera-check.yaml"
    save_yaml(check.to_dict(), yml)
    return {"png": png, "yaml": yml}
