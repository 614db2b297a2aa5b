"""What every command shares: error reporting without tracebacks, progress, provenance."""

from __future__ import annotations

import argparse
import functools
import hashlib
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path

from armcal.cell_config.errors import ArmcalError, InputDataError

MAX_MESSAGE_CHARS = 2000


def run_command(func: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
                argv: list[str] | None) -> int:
    """Parse ``argv`` and call ``func``; an ArmcalError becomes one line on stderr and its exit code.

    argparse itself exits 2 on bad options. Anything else is a bug and keeps its traceback.
    """
    args = parser.parse_args(argv)
    level = getattr(args, "log_level", "WARNING")
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # pymodbus logs a malformed frame at ERROR with a dump of the last frames appended; armcal's
    # drivers and servers say what went wrong in one line themselves. Its own log only at DEBUG.
    logging.getLogger("pymodbus").setLevel(logging.DEBUG if level == "DEBUG" else logging.CRITICAL)
    try:
        return int(func(args) or 0)
    except ArmcalError as exc:
        print(f"armcal {parser.prog.split()[-1]}: error: {one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"armcal {parser.prog.split()[-1]}: interrupted", file=sys.stderr)
        return 130


def one_line(exc: BaseException) -> str:
    """An error message as one line of bounded length (a message quoting a huge value must
    not flood the terminal)."""
    text = " ".join(str(exc).split())
    return text if len(text) <= MAX_MESSAGE_CHARS else text[:MAX_MESSAGE_CHARS] + " ..."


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


# ------------------------------------------------------------------ outputs and inputs

def _same_file(a: Path, b: Path) -> bool:
    """The same file: equal resolved paths, or one file under two names (hard or symbolic link)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def _inputs(inputs: dict[str, object], *, files: bool = False) -> list[tuple[str, Path]]:
    """(label, path) for every path given; ``files``: each must name a file (no trailing
    slash, which Path() would drop: ``--out newdir/`` wrote a file named ``newdir``)."""
    out = []
    for label, value in inputs.items():
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if v is None:
                continue
            if files and str(v).endswith(("/", os.sep)):
                raise InputDataError(f"{label} {v}: ends with a slash, so it names a folder; "
                                     f"expected a file name")
            out.append((label, Path(str(v)).expanduser()))
    return out


# A temporary file ``.NAME.tmp`` is written beside every output (write_atomic): 5 bytes more.
TMP_NAME_EXTRA_BYTES = len(".") + len(".tmp")


def check_name_lengths(label: str, path: Path, extra_bytes: int = 0) -> None:
    """Every component of ``path`` (and the last one plus ``extra_bytes``) within the file
    system's limit (255 bytes on Linux), so the OS never refuses a name after the work."""
    folder = path.parent
    while not os.path.isdir(folder) and folder != folder.parent:  # isdir: False on a too-long name
        folder = folder.parent
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255  # no answer from the file system (or none on this OS): Linux's limit
    parts = path.parts
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        size = len(os.fsencode(part))
        if size + (extra_bytes if last else 0) > name_max:
            shown = part if len(part) <= 40 else part[:40] + "..."
            extra = f" (+{extra_bytes} for its temporary file .NAME.tmp)" if extra_bytes and last else ""
            raise InputDataError(f"{label}: {'name' if last else 'folder name'} {shown!r} is {size} bytes"
                                 f"{extra}; the file system allows {name_max}")


def input_path(name: str | Path | None):
    """The file a configuration name reads (a path, or a shipped name such as
    ``robots/edv6007.yaml``), or the name as given when it resolves to nothing."""
    if name is None:
        return None
    from armcal.cell_config import resolve
    from armcal.cell_config.errors import ConfigError

    try:
        return resolve(name)
    except ConfigError:
        return Path(name)


def _probe_writable(label: str, path: Path, folder: Path) -> None:
    """Create and delete a file in ``folder``: the only test that holds for root, read-only
    mounts and pseudo file systems alike (os.access says yes to root everywhere)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".armcal-probe-"):
            pass
    except OSError as exc:
        raise InputDataError(f"{label} {path}: cannot write in folder {folder} "
                             f"({exc.strerror or exc})") from None


def check_outputs(outputs: dict[str, object], inputs: dict[str, object] | None = None) -> None:
    """Pre-flight checks of output FILES before any work, so a command that exits non-zero
    has written nothing: the folder exists, is a folder and is writable; the name is not a
    folder; no output is an input (same resolved path, or the same file under another name)
    and no two outputs are the same file.

    outputs, inputs: {"--flag": path or None (absent) or a list of paths}. InputDataError.
    """
    ins = _inputs(inputs or {})
    outs = _inputs(outputs, files=True)
    for i, (label, path) in enumerate(outs):
        check_name_lengths(label, path, TMP_NAME_EXTRA_BYTES)
        if path.is_dir():
            raise InputDataError(f"{label} {path}: is a folder, expected a file name")
        parent = path.resolve().parent
        if not parent.exists():
            raise InputDataError(f"{label} {path}: folder {parent} does not exist")
        if not parent.is_dir():
            raise InputDataError(f"{label} {path}: {parent} is not a folder")
        _probe_writable(label, path, parent)
        if path.exists() and not path.is_file():
            raise InputDataError(f"{label} {path}: exists and is not a regular file")
        for in_label, in_path in ins:
            if _same_file(path, in_path):
                raise InputDataError(f"{label} {path}: is the input {in_label} {in_path}; "
                                     f"refusing to overwrite an input (choose another name)")
        for other_label, other in outs[:i]:
            if _same_file(path, other):
                raise InputDataError(f"{label} {path}: is also {other_label}; give two different files")


def check_output_dir(label: str, path: str | Path, inputs: dict[str, object] | None = None,
                     writes: tuple[str, ...] = ()) -> Path:
    """Pre-flight checks of an output FOLDER (created later if missing): not a file, the
    nearest existing folder above it writable, none of the files it will ``writes`` an input,
    and no input inside the folder when it is a session (``writes=("*",)``). Returns the path.
    """
    path = Path(path).expanduser()
    check_name_lengths(label, path)
    if path.exists() and not path.is_dir():
        raise InputDataError(f"{label} {path}: exists and is not a folder")
    existing = path.resolve()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputDataError(f"{label} {path}: cannot create the output directory: {existing} is not a folder")
    _probe_writable(label, path, existing)
    root = path.resolve()
    for in_label, in_path in _inputs(inputs or {}):
        try:
            resolved = in_path.resolve()
        except (OSError, RuntimeError):
            continue
        if writes == ("*",):
            if resolved == root or root in resolved.parents:
                raise InputDataError(f"{label} {path}: holds the input {in_label} {in_path}; "
                                     f"choose a folder that holds no input")
            continue
        for name in writes:
            if _same_file(path / name, in_path):
                raise InputDataError(f"{label} {path}: would overwrite the input {in_label} "
                                     f"{in_path} ({name}); choose another folder")
    return path


# ------------------------------------------------------------------ numbers

MAX_SEED = 2 ** 63 - 1


def check_number(flag: str, value: float | None, lo: float, hi: float, *, lo_open: bool = False,
                 unit: str = "") -> None:
    """``value`` finite and in [lo, hi] (``lo_open``: (lo, hi]); None passes (flag absent).
    InputDataError naming the flag, exit 2 (docs/inputs.md lists every range)."""
    if value is None:
        return
    import math

    ok = isinstance(value, (int, float)) and math.isfinite(value) and value <= hi and (
        value > lo if lo_open else value >= lo)
    if not ok:
        unit = f" {unit}" if unit else ""
        if lo_open and lo == 0:
            wanted = f"a positive number (at most {hi:g}{unit})"
        else:
            wanted = f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]{unit}"
        raise InputDataError(f"{flag}: expected {wanted}, got {value!r}")


def check_integer(flag: str, value: int | None, lo: int, hi: int) -> None:
    """An integer in [lo, hi] (None passes); InputDataError naming the flag."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputDataError(f"{flag}: expected an integer in [{lo}, {hi}], got {value!r}")


def check_seed(flag: str, value: int | None) -> None:
    """A random seed: an integer 0 <= seed < 2^63."""
    check_integer(flag, value, 0, MAX_SEED)
