"""What every command shares: error reporting without tracebacks, progress, provenance."""

from __future__ import annotations

import argparse
import functools
import hashlib
import logging
import sys
from collections.abc import Callable
from pathlib import Path

from armcal.cell_config.errors import ArmcalError


def run_command(func: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
                argv: list[str] | None) -> int:
    """Parse ``argv`` and call ``func``; an ArmcalError becomes one line on stderr and its exit code.

    argparse itself exits 2 on bad options. Anything else is a bug and keeps its traceback.
    """
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(args, "log_level", "WARNING"),
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(func(args) or 0)
    except ArmcalError as exc:
        print(f"armcal {parser.prog.split()[-1]}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"armcal {parser.prog.split()[-1]}: interrupted", file=sys.stderr)
        return 130


LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def command(prog: str) -> argparse.ArgumentParser:
    """An ArgumentParser named ``armcal PROG``, described by its line in ``cli.COMMANDS`` (the
    one place help text lives), with the ``--log-level`` every command shares."""
    from armcal.tools.cli import COMMANDS

    p = argparse.ArgumentParser(prog=f"armcal {prog}", description=COMMANDS[prog][1])
    p.add_argument("--log-level", choices=LOG_LEVELS, default="WARNING", type=str.upper,
                   help="what to log on stderr (default WARNING)")
    return p


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(functools.partial(f.read, 1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def armcal_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("armcal")
    except PackageNotFoundError:
        return "unknown"
