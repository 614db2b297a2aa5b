"""``armcal replay``: run the routine offline from a recorded session, through the replay backends.

Each recorded run of the session (the first, then every ``--resume``) is replayed in order with
the same code as the live run: the replay controller answers every operation from the
recording and the replay camera serves the recorded frames, so any difference in what the
routine asks is a :class:`ReplayDivergence`. A run that the recording shows interrupted
(Ctrl-C, kill) or aborted (fault, e-stop) must end the same way in replay. Every observation
the replay measures is compared with the one the live run recorded, and the final
``results.json`` with the live run's, byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from armcal.cell_config.errors import ArmcalError, InputDataError, ReplayDivergence, RoutineError

from .fixed_camera_result import FixedCameraResult
from .live import ABORTED, COMPLETED, INTERRUPTED, RESULTS_DIR
from .observe import OBSERVATION, Observer
from .progress import Progress
from .report import OUTPUT_FILES, RESULTS, results_bytes, write_outputs
from .results import RoutineResult
from .run_context import CONFIRMATION
from .runner import CellContext, Routine

OUTCOMES = (INTERRUPTED, ABORTED, COMPLETED)
DEFAULT_OUT = "replay"
RECORDED_CELL = "recorded-cell"
OUTPUT_NAMES = (RECORDED_CELL, *OUTPUT_FILES)


@dataclass(frozen=True)
class ReplayOutcome:
    """What a replay found: per recorded run its outcome, and whether the results matched."""

    runs: list[str] = field(default_factory=list)
    observations_checked: int = 0
    result: RoutineResult | FixedCameraResult | None = None
    paths: dict = field(default_factory=dict)
    identical_to_live: bool | None = None


def _segments(events: list[dict]) -> list[tuple[int, int]]:
    starts = [i for i, e in enumerate(events) if e["kind"] == "run_start"]
    return [(a, starts[k + 1] if k + 1 < len(starts) else len(events)) for k, a in enumerate(starts)]


def check_out_dir(session_dir: Path, out_dir: Path) -> None:
    """Refuse a replay output folder that would write into the session (or be it).

    The only place inside a session replay writes to is its default, SESSION/replay/, which
    no recording ever uses. Anything else inside (SESSION itself, SESSION/results, ...) would
    overwrite what the live run wrote; an output that contains the session (e.g. a session
    named ``results.json`` in the output folder) is refused as well.
    """
    root = session_dir.resolve()
    allowed = root / DEFAULT_OUT
    out = out_dir.resolve()
    for target in [out] + [out / name for name in OUTPUT_NAMES]:
        if target == allowed or allowed in target.parents:
            continue
        if target == root or root in target.parents or (target != out and target in root.parents):
            raise InputDataError(f"--out {out_dir}: would write {target} inside the session "
                                 f"{session_dir}; replay writes outside it (or to the default "
                                 f"{session_dir / DEFAULT_OUT})")
    if out.exists() and not out.is_dir():
        raise InputDataError(f"--out {out_dir}: exists and is not a folder")


def _recorded_outcome(events: list[dict]) -> str:
    """How a recorded run ended; a run with no marker was killed, which replays as interrupted."""
    for e in reversed(events):
        if e["kind"] in OUTCOMES:
            return e["kind"]
    return INTERRUPTED


def replay_session(session_dir: str | Path, out_dir: str | Path | None = None,
                   progress: Progress | None = None) -> ReplayOutcome:
    """Replay every recorded run of the session in order (see the module docstring); the
    outputs of the last run, when it completed, go to ``out_dir`` (default SESSION/replay)."""
    from armcal.drivers.session.reader import SessionReader

    session_dir = Path(session_dir)
    out_dir = Path(out_dir) if out_dir is not None else session_dir / DEFAULT_OUT
    progress = progress or Progress(quiet=True)
    reader = SessionReader(session_dir)
    check_out_dir(session_dir, out_dir)
    # The cell and every file it named, as recorded: replay needs none of the originals.
    from armcal.drivers.cell import parse_cell

    cell = parse_cell(*reader.materialise_cell(out_dir / RECORDED_CELL))
    ctx = CellContext.from_cell(cell)
    runs: list[str] = []
    checked = 0
    result: RoutineResult | FixedCameraResult | None = None
    for k, (a, b) in enumerate(_segments(reader.events)):
        got, result, n = _replay_run(reader, ctx, k, a, b, progress)
        runs.append(got)
        checked += n
    if result is None:
        return ReplayOutcome(runs, checked)
    paths = write_outputs(out_dir, result, title=f"armcal replay of {session_dir.name}")
    live_results = session_dir / RESULTS_DIR / RESULTS
    identical = (live_results.read_bytes() == results_bytes(result.to_dict())
                 if live_results.is_file() else None)
    return ReplayOutcome(runs, checked, result, paths, identical)


def _replay_run(reader, ctx: CellContext, k: int, a: int, b: int,
                progress: Progress) -> tuple[str, RoutineResult | FixedCameraResult | None, int]:
    """Replay run ``k`` (the session's events [a, b)): (how it ended, its result when it
    completed, the observations checked). Raises ReplayDivergence where it differs from the
    recording."""
    from armcal.drivers.cell import open_camera, open_controller
    from armcal.drivers.session.replay import SessionReplayer

    session_dir, events, cell = reader.path, reader.events, ctx.cell
    recorded = _recorded_outcome(events[a:b])
    killed = not any(e["kind"] in OUTCOMES for e in events[a:b])
    progress.say(f"## replaying run {k} (recorded: {recorded})")
    replayer = SessionReplayer(reader, run=k)
    if killed and not replayer.bridge:
        # killed before its first operation reached the hardware: nothing to replay
        return INTERRUPTED, None, 0
    controller = open_controller(cell, robot=ctx.robot, replayer=replayer)
    camera = open_camera(cell, replayer=replayer)
    routine = Routine(ctx, controller, camera, recorder=None, prior=events[:a],
                      progress=progress, sleep=lambda seconds: None,
                      confirm=_recorded_confirmation(events[a:b]))
    got, error, result = COMPLETED, None, None
    try:
        result = routine.run()
        if recorded == INTERRUPTED and replayer.next_is_interrupt_stop():
            got = INTERRUPTED  # interrupted after the last motion (identifying, writing)
        elif killed and replayer.at_end:
            # killed after its last operation across the bridge (identifying, writing the
            # results, or appending `completed`): the run had done all it recorded
            got = INTERRUPTED
    except ReplayDivergence:
        # An interruption in the live run shows as the recording ending (kill) or turning to
        # the stop that the interrupt handler sent, where the routine would have gone on.
        if recorded != INTERRUPTED or not (replayer.at_end or replayer.next_is_interrupt_stop()):
            raise
        got = INTERRUPTED
    except ArmcalError as exc:
        got, error = ABORTED, exc
    finally:
        # The stop the live run sent after an interrupt or an error (if it had the link).
        nxt = replayer.peek()
        if nxt is not None and nxt.get("op") == "stop":
            controller.stop(reason=(nxt.get("request") or {}).get("reason", ""))
        camera.close()
        controller.close()
    if got != recorded:
        raise ReplayDivergence(f"replay of {session_dir}: run {k} was recorded as {recorded} "
                               f"but replays as {got}" + (f" ({error})" if error else ""))
    if got == ABORTED:
        marker = next(e for e in reversed(events[a:b]) if e["kind"] == ABORTED)["payload"]
        if marker.get("message") != str(error):
            raise ReplayDivergence(f"replay of {session_dir}: run {k} aborted with "
                                   f"{marker.get('message')!r:.200} live but {error!s:.200} in replay")
    if not replayer.at_end:
        raise ReplayDivergence(f"replay of {session_dir}: run {k} left "
                               f"{replayer.remaining_bridge_events()} recorded operations unused")
    checked = _check_observations(session_dir, k, events[a:b], routine.context.observer,
                                  cut_off=got == INTERRUPTED)
    return got, result if got == COMPLETED else None, checked


def _recorded_confirmation(events: list[dict]):
    """The confirmation as the live run got it: refused again where it was refused."""
    answers = [e["payload"] for e in events if e["kind"] == CONFIRMATION]

    def confirm(summary: str) -> None:
        if answers and not answers[0]["given"]:
            raise RoutineError(answers[0]["message"])

    return confirm


def _check_observations(session_dir: Path, run: int, events: list[dict], observer: Observer, *,
                        cut_off: bool = False) -> int:
    """Every observation measured in replay must equal the one recorded live, exactly.

    cut_off: the live run was interrupted. Its last frame may then have been recorded while
    the observation made from it was not (Ctrl-C or kill between the two): the replay's last
    observation may be missing from the recording, never different from it.
    """
    from armcal.drivers.session.format import jsonable

    from .observe import prior_observations

    prior_observations(events)  # every recorded observation well formed (SessionFormatError)
    recorded = {(e["payload"]["step"], e["payload"]["label"]): e["payload"]
                for e in events if e["kind"] == OBSERVATION}
    fresh = observer.fresh_observations()
    if cut_off and fresh and fresh[-1].key not in recorded:
        fresh = fresh[:-1]
    for obs in fresh:
        live = recorded.get(obs.key)
        mine = jsonable(obs.to_event())
        if live is None or live != mine:
            diff = sorted(k for k in mine if live is None or live.get(k) != mine[k])
            raise ReplayDivergence(f"replay of {session_dir}: run {run}: observation {obs.step}/"
                                   f"{obs.label} differs from the recording in {', '.join(diff)}")
    return len(fresh)
