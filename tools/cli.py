"""``armcal COMMAND ...``: dispatch to one module per command, imported only when chosen.

Each command module exposes ``main(argv: list[str] | None) -> int``, parses its arguments
first and imports heavy libraries after, so ``armcal --help`` stays fast.
"""

from __future__ import annotations

import importlib
import os
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "fk": ("armcal.tools.fk", "forward kinematics of joint configurations (CSV in, CSV out)"),
    "identify": ("armcal.tools.identify", "identify kinematic parameters from measured end points"),
    "solve": ("armcal.tools.solve", "joint estimate of arm, mount, board and camera from images and joints"),
    "synth": ("armcal.tools.synth", "write synthetic measurements and their truth"),
    "board": ("armcal.tools.board", "generate the coded checkerboard (PNG, SVG, PDF, layout)"),
    "measure": ("armcal.tools.measure", "camera pose in the board frame, one row per image"),
    "camera": ("armcal.tools.camera", "camera intrinsics from views of the coded board; the setup check"),
    "sim-controller": ("armcal.tools.sim_controller",
                       "run the simulated controller of a cell standalone (until Ctrl-C)"),
    "run": ("armcal.tools.run",
            "drive the arm through the calibration poses, measure, identify, report"),
    "replay": ("armcal.tools.replay", "run the whole routine offline from a recorded session; "
                                      "the results must match the live run's exactly"),
    "robot": ("armcal.tools.robot", "import a robot file from a URDF's serial chain; the chain as data"),
    "compensate": ("armcal.tools.compensate", "joint angles and corrected targets that reach "
                                              "Cartesian targets on the identified arm"),
}
"""Command name -> (module, one-line help). The one place a command's help text lives: both
``armcal --help`` and ``armcal COMMAND --help`` (:func:`armcal.tools.common.command`) show it."""


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: armcal COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "armcal COMMAND --help shows a command's options."]
    return "\n".join(lines)


SWITCH_INTERVAL_S = 0.001
"""The interpreter's thread switch interval of the commands in SHORT_SWITCH_INTERVAL
(CPython's default: 0.005 s)."""

ONE_BLAS_THREAD = frozenset({"run", "replay", "solve"})
"""Commands that run with one OpenBLAS thread (unless the user's environment sets another).
armcal's numerics are small matrices and wide element-wise passes, where OpenBLAS's extra
threads only spin: the joint estimate (``solve``, the routine's final step) took 1.7-1.9 s CPU
with one thread against 2.3-2.7 s with the default ones, and in ``run`` they spun against the
simulated camera's render (system CPU 13.5 -> 4.1 s; docs/benchmarks.md, "Speed of `armcal
solve`'s solver" and "`make demo` wall time"). ``replay`` re-runs what ``run`` ran under the
same BLAS setting: its bit-for-bit checks expect the same arithmetic, which another thread
count may round differently in the last bits (drivers/session/replay.py, ``atol``)."""

SHORT_SWITCH_INTERVAL = frozenset({"run"})
"""Commands that run with the interpreter switch interval SWITCH_INTERVAL_S: ``run`` mixes
Python-heavy threads (the controller link, an in-process simulator's server, the recorder)
with numpy and OpenCV work that gives the interpreter lock back in many short stretches; at
the default 5 ms every return to a numeric thread can wait that long (make demo 39-40 -> 34 s
when measured, before the render worker processes; re-measured since at a load of 20-28,
within the spread: docs/benchmarks.md, "Interpreter and BLAS settings of the CLI")."""


def tune_for(command: str) -> None:
    """The interpreter and BLAS settings measured to help ``command`` (ONE_BLAS_THREAD,
    SHORT_SWITCH_INTERVAL); every other command, and every library call, runs with the
    defaults. Only this entry point may call it, before the command's module (and numpy) is
    imported: OpenBLAS reads its thread count once, when it is loaded."""
    if command in ONE_BLAS_THREAD:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # a user's own setting wins
    if command in SHORT_SWITCH_INTERVAL:
        sys.setswitchinterval(SWITCH_INTERVAL_S)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        try:
            print(_usage(), flush=True)
        except BrokenPipeError:
            return _stdout_closed()
        return 0 if argv else 2
    if argv[0] == "--version":
        from importlib.metadata import version

        print(f"armcal {version('armcal')}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"armcal: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    tune_for(name)
    module = importlib.import_module(COMMANDS[name][0])
    try:
        code = module.main(rest)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        return _stdout_closed()


def _stdout_closed() -> int:
    """The reader of stdout went away (``armcal fk ... | head -1``): end quietly, as a Unix
    tool does. Point stdout at /dev/null so the interpreter's final flush finds no pipe."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by a closed pipe


if __name__ == "__main__":
    sys.exit(main())
