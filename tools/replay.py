"""``armcal replay SESSION``: re-run a recorded calibration offline (docs/routine.md)."""

from __future__ import annotations

import sys

from .common import command, run_command


def build_parser():
    p = command("replay")
    p.add_argument("session", help="a session directory written by armcal run")
    p.add_argument("--out", help="where to write the replay's results (default: SESSION/replay)")
    p.add_argument("--quiet", action="store_true", help="print only the final summary")
    return p


def main(argv: list[str] | None = None) -> int:
    return run_command(_replay, build_parser(), argv)


def _replay(args) -> int:
    from pathlib import Path

    from armcal.tools.common import check_name_lengths, check_output_dir
    from armcal.tools.routine.progress import Progress
    from armcal.tools.routine.replay import replay_session
    from armcal.tools.routine.summary import summary_lines

    check_name_lengths("SESSION", Path(args.session))  # else an OSError from the first stat
    if args.out is not None:
        check_output_dir("--out", args.out)
    outcome = replay_session(args.session, args.out, progress=Progress(quiet=args.quiet))
    print(f"replayed {len(outcome.runs)} run(s): {', '.join(outcome.runs)}; "
          f"{outcome.observations_checked} observations identical to the recording")
    if outcome.result is None:
        print("the session never completed: no results to compare (resume it with armcal run --resume)")
        return 0
    result = outcome.result
    print("\n".join(summary_lines(result.to_dict(), result.settings, [("report", outcome.paths["report"])],
                                   robot_time=result.robot_time)))
    if outcome.identical_to_live is None:
        print("the session has no live results.json to compare with")
    elif outcome.identical_to_live:
        print("results.json is byte-identical to the live run's")
    else:
        print("armcal replay: error: results.json differs from the live run's", file=sys.stderr)
        return 4
    return 0


if __name__ == "__main__":
    sys.exit(main())
