"""What every command shares: error reporting without tracebacks, progress, provenance."""

from __future__ import annotations

import argparse
import functools
import hashlib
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
    try:
        return int(func(args) or 0)
    except ArmcalError as exc:
        print(f"armcal {parser.prog.split()[-1]}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"armcal {parser.prog.split()[-1]}: interrupted", file=sys.stderr)
        return 130


def command(prog: str, description: str) -> argparse.ArgumentParser:
    """An ArgumentParser named ``armcal PROG``."""
    return argparse.ArgumentParser(prog=f"armcal {prog}", description=description)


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
