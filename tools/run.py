"""``armcal run``: the automated calibration routine on a cell (docs/routine.md)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .common import command, one_line, run_command

if TYPE_CHECKING:
    from armcal.cell_config.cell import Cell
    from armcal.tools.routine.runner import CellContext

RESUME_HINT = "resume with: armcal run --cell {cell} --session {session} --resume"


def build_parser():
    p = command("run")
    p.add_argument("--cell", required=True, help="cell description YAML (docs/cell-format.md)")
    p.add_argument("--session", help="session directory (default: sessions/CELLNAME-YYYYmmdd-HHMMSS)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted session in --session without repeating finished poses")
    p.add_argument("--dry-run", action="store_true",
                   help="connect, read, plan and print every target; never move the arm")
    p.add_argument("--yes", action="store_true",
                   help="do not ask for confirmation before the first motion of a real arm")
    p.add_argument("--quiet", action="store_true", help="print only the final summary")
    return p


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, build_parser(), argv)


def _confirm_real_motion(cell_name: str, assume_yes: bool):
    """The confirmation asked before the first motion of a real (not simulated) arm."""
    from armcal.cell_config.errors import RoutineError

    def confirm(summary: str) -> None:
        if assume_yes:
            return
        if not sys.stdin or not sys.stdin.isatty():
            raise RoutineError("refusing to move a real arm without confirmation: run in a terminal "
                               "and answer the prompt, or pass --yes")
        print(f"About to move the arm of cell {cell_name!r} through the calibration poses:\n{summary}\n"
              f"Keep the work area clear and the e-stop within reach. Type 'yes' to start: ",
              end="", flush=True)
        if sys.stdin.readline().strip().lower() != "yes":
            raise RoutineError("not confirmed: nothing moved")

    return confirm


def _check_session_dir(session: str, cell: Cell) -> None:
    """--session: a folder (created if missing) in a writable place that holds none of the
    run's inputs (the cell file and the files it names), so recording never touches them."""
    from armcal.drivers.session.recorder import referenced_files
    from armcal.tools.common import check_output_dir

    inputs: dict[str, object] = {"--cell": cell.source}
    inputs.update({f"cell {key}": entry["path"]
                   for key, entry in referenced_files(dict(cell.data), cell.source).items()})
    check_output_dir("--session", session, inputs, writes=("*",))


def _check_cell(cell: Cell | str) -> CellContext:
    """The whole cell (a parsed Cell, or a cell file to load), every section, read before
    anything is created (a session folder, a simulator): a bad value is exit 2 and leaves
    nothing behind (docs/inputs.md). Returns the routine's context of it."""
    from armcal.drivers.cell import check_cell, load_cell
    from armcal.tools.routine.runner import CellContext

    ctx = CellContext.from_cell(load_cell(cell) if isinstance(cell, str) else cell)
    check_cell(ctx.cell, robot=ctx.robot, layout=ctx.layout)
    return ctx


def _run(args) -> int:
    from armcal.drivers.session.signals import interrupt_exit_code, interrupt_on_signals

    # SIGTERM (kill, a service manager's stop) and SIGHUP (the terminal or SSH session gone)
    # end the run exactly as Ctrl-C does: the arm stopped, the session marked, resumable.
    with interrupt_on_signals():
        try:
            return _run_session(args)
        except KeyboardInterrupt as exc:  # before or after the routine (opening, closing)
            _tell("armcal run: interrupted")
            return interrupt_exit_code(exc)


def _tell(text: str) -> None:
    """A message on stderr that may find no terminal (SIGHUP: the SSH session is gone)."""
    try:
        print(text, file=sys.stderr, flush=True)
    except OSError as exc:  # EIO or EPIPE: nobody left to read it; the session says it all
        logging.getLogger(__name__).debug("stderr gone: %s", exc)


def _run_session(args) -> int:
    from armcal.cell_config.errors import ArmcalError, ConfigError, SessionError
    from armcal.drivers.session.signals import interrupt_exit_code, interrupt_name
    from armcal.tools.routine.live import LiveSession
    from armcal.tools.routine.progress import Progress
    from armcal.tools.routine.summary import summary_lines

    progress = Progress(quiet=args.quiet)
    if args.resume and not args.session:
        raise ConfigError("--resume needs --session DIR (the session to continue)")
    ctx = _check_cell(args.cell)          # the cell read once: every later step takes this
    if args.session and not args.dry_run:
        _check_session_dir(args.session, ctx.cell)
    with LiveSession.open(ctx, args.session, resume=args.resume, dry_run=args.dry_run,
                          progress=progress) as live:
        if args.dry_run:
            live.dry_run()
            return 0
        confirm = None if live.ctx.simulated else _confirm_real_motion(live.ctx.cell.name or args.cell, args.yes)
        hint = RESUME_HINT.format(cell=args.cell, session=live.session_dir)
        try:
            result, paths = live.run(confirm=confirm)
        except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP
            name = interrupt_name(exc)
            live.interrupted(name)
            by = "" if name == "KeyboardInterrupt" else f" by {name}"
            _tell(f"armcal run: interrupted{by}; the arm was stopped and the session is kept.\n{hint}")
            return interrupt_exit_code(exc)
        except SessionError as exc:  # disk full: the run ends as an interruption at its last recorded event
            live.interrupted(type(exc).__name__, message=str(exc))
            _tell(f"armcal run: error: {one_line(exc)}\nthe arm was stopped; the session is kept and "
                  f"resumes from its last recorded event: {live.session_dir}\n{hint}")
            return exc.exit_code
        except ArmcalError as exc:
            live.aborted(exc)
            _tell(f"armcal run: error: {one_line(exc)}\nthe session is kept: {live.session_dir}\n{hint}")
            return exc.exit_code
        except Exception as exc:  # a bug: stop the arm and mark the session before the traceback
            live.aborted(exc)
            raise
    places = [("report", paths["report"])]
    if not result.contradicted:
        places.append(("model", f"{paths['corrected_yaml']} (and {Path(paths['corrected_urdf']).name})"))
    places.append(("session", live.session_dir))
    print()
    print("\n".join(summary_lines(result.to_dict(), result.settings, places, robot_time=result.robot_time)))
    if result.contradicted:
        print("armcal run: error: the joint estimate's residuals contradict its own standard "
              "errors (" + "; ".join(result.contradicted) + "); no corrected model is written",
              file=sys.stderr)
        return 3
    # the deployed model is the joint estimate's: its own verification decides
    verification = result.to_dict().get("verification_joint") or result.to_dict().get("verification")
    if verification and not verification["improved"]:
        print("armcal run: error: on fresh poses the identified model is worse than the nominal "
              "one; the corrected model is written for inspection but must not be deployed",
              file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
