"""A live run of the routine: the session directory, the simulated controller of a simulated
cell, the devices, and what is recorded when the run ends, is interrupted or fails.

::

    with LiveSession.open("cells/sim-edv6007.yaml", "sessions/s1", progress=Progress()) as live:
        result, paths = live.run()          # or live.dry_run()

The session's manifest embeds the files the cell names (robot, board, camera, register map),
so ``armcal replay`` rebuilds exactly the same context on another machine.
"""

from __future__ import annotations

import datetime as _dt
import logging
import signal
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from armcal.cell_config.cell import Cell
from armcal.cell_config.errors import ArmcalError, ConfigError, RoutineError

from .progress import Progress
from .runner import CellContext, Routine

if TYPE_CHECKING:
    from armcal.drivers.camera.base import Camera
    from armcal.drivers.controller.base import RobotController
    from armcal.drivers.sim.controller import SimulatedController

log = logging.getLogger(__name__)

INTERRUPTED = "interrupted"
ABORTED = "aborted"
COMPLETED = "completed"
RESULTS_DIR = "results"


def default_session_dir(cell: Cell) -> Path:
    """sessions/NAME-YYYYmmdd-HHMMSS, NAME the cell's name made a safe file name (no slash, no
    ``..``), so the session always lands under sessions/."""
    from armcal.drivers.cell import safe_file_name

    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("sessions") / f"{safe_file_name(cell.name if cell.name is not None else 'cell')}-{stamp}"


class LiveSession:
    """Owns everything a live run opens; a context manager that closes it all."""

    def __init__(self, ctx: CellContext, session_dir: Path, recorder, prior: list[dict],
                 progress: Progress):
        self.ctx = ctx
        self.session_dir = session_dir
        self.recorder = recorder
        self.prior = prior
        self.progress = progress
        self.sim: SimulatedController | None = None
        self.controller: RobotController | None = None
        self.camera: Camera | None = None

    @classmethod
    def open(cls, cell_or_name: CellContext | str, session: str | None, *, resume: bool = False,
             dry_run: bool = False, progress: Progress | None = None) -> LiveSession:
        """The run's session: ``cell_or_name`` the routine's context of the parsed cell
        (``armcal run`` has it from its check), or a cell file to load."""
        from armcal.drivers.cell import load_cell
        from armcal.drivers.session.lock import SessionLock
        from armcal.drivers.session.reader import SessionReader, read_manifest
        from armcal.drivers.session.recorder import SessionRecorder

        progress = progress or Progress(quiet=True)
        ctx = (CellContext.from_cell(load_cell(cell_or_name)) if isinstance(cell_or_name, str)
               else cell_or_name)
        cell = ctx.cell
        session_dir = Path(session) if session else default_session_dir(cell)
        recorder, prior = None, []
        if dry_run:
            resume = False  # a dry run records nothing and reads no session
        if resume:
            # The lock first: what is read below is then what no other run is still appending to.
            read_manifest(session_dir)
            lock = SessionLock.acquire(session_dir)
            try:
                reader = SessionReader(session_dir)
                _check_same_cell(reader, cell)
                prior = reader.events
                recorder = SessionRecorder.resume(session_dir, lock=lock)
            except BaseException:
                lock.release()
                raise
        elif not dry_run:
            recorder = SessionRecorder.create(session_dir, dict(cell.data), cell_path=cell.source)
        live = cls(ctx, session_dir, recorder, prior, progress)
        try:
            live._open_devices()
        except BaseException:
            live.close()
            raise
        return live

    def _open_devices(self) -> None:
        from armcal.drivers.cell import open_camera, open_controller

        cell = self.ctx.cell
        world = None
        if self.ctx.simulated:
            from armcal.drivers.sim.controller import start_sim_controller

            sim = self.sim = start_sim_controller(cell, robot=self.ctx.robot, layout=self.ctx.layout)
            cell = sim.controller_cell(cell)
            _check_controller_is_simulated(cell, sim)
            world = sim.world
            if sim.ur is not None:
                self.progress.say("simulated UR controller on " + ", ".join(
                    f"{name} {h}:{p}" for name, (h, p) in sim.ur.addresses.items()))
            else:
                self.progress.say(f"simulated controller on {sim.modbus.address[0]}:"
                                  f"{sim.modbus.address[1]}" if sim.modbus else "simulated controller")
        self.controller = open_controller(cell, robot=self.ctx.robot, recorder=self.recorder)
        self.camera = open_camera(cell, world=world, recorder=self.recorder)

    def __enter__(self) -> LiveSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for part in (self.camera, self.controller):
            if part is not None:
                try:
                    part.close()
                except ArmcalError as exc:
                    log.warning("closing %s: %s", type(part).__name__, exc)
        if self.sim is not None:
            self.sim.close()
        if self.recorder is not None:
            self.recorder.close()

    # --- runs ---------------------------------------------------------------------------

    def _devices(self) -> tuple[RobotController, Camera]:
        if self.controller is None or self.camera is None:
            raise RoutineError("live session: the controller and camera are not open")
        return self.controller, self.camera

    def run(self, confirm=None):
        """The whole routine; writes the outputs under SESSION/results/. Returns (result, paths).

        A write into the session that fails (disk full) raises SessionWriteError, results included."""
        from armcal.cell_config.errors import SessionWriteError

        from .report import write_outputs

        controller, camera = self._devices()
        routine = Routine(self.ctx, controller, camera, recorder=self.recorder,
                          prior=self.prior, progress=self.progress, confirm=confirm)
        result = routine.run()
        try:
            paths = write_outputs(self.session_dir / RESULTS_DIR, result,
                                  title=f"armcal calibration report: {self.ctx.cell.name or ''}")
        except OSError as exc:
            raise SessionWriteError(f"{_written_file(exc, self.session_dir / RESULTS_DIR)}: cannot write "
                                    f"the results: {exc.strerror or exc}") from None
        self.recorder.record_event(COMPLETED, {"results": str(paths["results"].name)})
        return result, paths

    def interrupted(self, reason: str = "KeyboardInterrupt", message: str | None = None) -> None:
        """Ctrl-C, SIGTERM, SIGHUP or a failed session write: stop the arm, record that the run
        was interrupted (the session stays resumable). reason: "KeyboardInterrupt", the
        signal's name, or the session error's class; message: the error's text."""
        self._stop_arm(reason="interrupt")
        payload = {"reason": reason} if message is None else {"reason": reason, "message": message}
        self._mark(INTERRUPTED, payload)

    def aborted(self, error: BaseException) -> None:
        """A fault, e-stop, bug or other error ended the run: stop the arm, record why."""
        self._stop_arm()
        self._mark(ABORTED, {"error": type(error).__name__, "message": str(error)})

    def _mark(self, kind: str, payload: dict) -> None:
        """Record how the run ended, if the session can still be written."""
        from armcal.cell_config.errors import SessionError

        if self.recorder is None:
            return
        try:
            self.recorder.record_event(kind, payload)
        except SessionError as exc:
            log.error("the run's end (%s) could not be recorded: %s; resume and replay take the "
                      "run as cut off at its last recorded event", kind, exc)

    def _stop_arm(self, reason: str = "") -> None:
        if self.controller is None or not self.controller.connected:
            return
        from armcal.drivers.session.signals import INTERRUPT_SIGNALS

        # A second Ctrl-C (or SIGTERM, SIGHUP) must not cut the stop short.
        previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in INTERRUPT_SIGNALS}
        try:
            self.controller.stop(reason=reason)
        except ArmcalError as exc:  # a stop that failed to be recorded was still sent
            log.warning("stopping the arm: %s", exc)
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)

    def dry_run(self) -> None:
        """Plan every step from the current pose and the cell's guesses, print every target."""
        controller, camera = self._devices()
        routine = Routine(self.ctx, controller, camera, progress=self.progress)
        if self.ctx.cell.fixed_camera:
            self.progress.say("(dry run: nothing moves. Every step is planned from the current pose, "
                              "routine.camera_guess and routine.board_mount_guess; a real run replans the "
                              "sphere from the transforms its first views measure, and the verification "
                              "from the joint estimate's)")
        else:
            self.progress.say("(dry run: nothing moves. Every step is planned from the current pose and "
                              "routine.mount_guess; a real run replans the board-frame, sphere and "
                              "verification targets after the hand-eye step has measured the mount)")
        for name, plan in routine.plan_all().items():
            self.progress.say(f"== {name}: {len(plan)} targets"
                              + (f" ({len(plan.dropped)} dropped at planning)" if plan.dropped else ""))
            for label, q in zip(plan.labels, plan.q, strict=True):
                self.progress.say(f"  {label:<28} q = {np.round(np.rad2deg(q), 3).tolist()} deg")
            for index, reason in plan.dropped:
                self.progress.say(f"  (dropped #{index}: {reason})")


def _written_file(exc: OSError, folder: Path) -> Path:
    """The file a failed write was making: write_atomic's ``.NAME.tmp`` stands for NAME."""
    if not exc.filename:
        return folder
    path = Path(str(exc.filename))
    name = path.name
    if name.startswith(".") and name.endswith(".tmp"):
        return path.with_name(name[1:-4])
    return path


def _check_same_cell(reader, cell: Cell) -> None:
    """Resume only with the cell (and the files it names) that the session was recorded with."""
    from armcal.drivers.session.format import jsonable
    from armcal.drivers.session.recorder import referenced_files

    source = cell.source
    where = f"{reader.path}/manifest.json"
    if reader.cell != jsonable(dict(cell.data)):
        raise ConfigError(f"{source}: differs from the cell this session was recorded with ({where}): "
                          f"resume with the same cell")
    recorded = {k: v["sha256"] for k, v in reader.manifest.get("files", {}).items()}
    now = {k: v["sha256"] for k, v in referenced_files(dict(cell.data), source).items()}
    for key in sorted(set(recorded) | set(now)):
        if recorded.get(key) != now.get(key):
            raise ConfigError(f"{source}: {key}: the file changed since the session was recorded "
                              f"({where}): resume with the same files, or start a new session")


def _check_controller_is_simulated(cell: Cell, sim) -> None:
    """A simulated cell must drive the simulator, never a real controller it also names."""
    source = cell.source
    ctrl = cell.controller
    backend = ctrl.backend if ctrl is not None else None
    options = ctrl.options if ctrl is not None else {}
    if backend == "modbus_tcp" and sim.modbus is not None and \
            (options.get("host"), options.get("port")) == tuple(sim.modbus.address):
        return
    if backend == "serial" and sim.serial is not None and options.get("device") == sim.serial.device:
        return
    if backend == "ur" and sim.ur is not None and options.get("host") == sim.ur.host and \
            [options.get(k) for k in ("rtde_port", "script_port", "dashboard_port")] == \
            [p for _, p in sim.ur.addresses.values()]:
        return
    raise ConfigError(f"{source}: controller.backend: {backend!r} is not served by the simulated "
                      f"controller (simulation.serve); a simulated cell never drives a real one")

