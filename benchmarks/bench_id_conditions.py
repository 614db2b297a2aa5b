"""Shared by the identification benchmarks: pin BLAS to one thread, print run conditions.

Import this module BEFORE numpy in every benchmark script: it sets the thread variables that
numpy's BLAS reads once at load time. Running this file alone prints the conditions.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--",
                                "calibration"], capture_output=True, text=True).stdout.strip()
        return out + (" (calibration/ modified)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def conditions(extra: dict | None = None) -> dict:
    """What a reader needs to reproduce a figure: machine, versions, threads, commit."""
    import numpy
    import scipy

    out = {
        "cpu": f"{cpu_model()} ({os.cpu_count()} logical cores visible)",
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "blas threads": "1 (OMP/OPENBLAS/MKL_NUM_THREADS=1)",
        "armcal commit": git_commit(),
        "load average (1/5/15 min) at start": " / ".join(f"{v:.1f}" for v in os.getloadavg()),
        "command": " ".join([Path(sys.executable).name] + sys.argv),
    }
    out.update(extra or {})
    return out


def print_conditions(title: str, extra: dict | None = None) -> None:
    print(f"# {title}")
    for key, value in conditions(extra).items():
        print(f"#   {key}: {value}")


if __name__ == "__main__":
    print_conditions("benchmark conditions")
