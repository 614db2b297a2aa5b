"""What the CLI's interpreter and BLAS settings do to `armcal run` (make demo), in alternating runs.

    .venv/bin/python benchmarks/cli_tuning.py [--runs 2] [--cell cell_config/cells/sim-edv6007.yaml]

tools/cli.py tunes two settings for the commands measured to gain (``tune_for``): one
OpenBLAS thread and, for ``run``, a 1 ms interpreter switch interval. This runs the routine
on the cell (a fresh session in a temporary folder each time, in a fresh interpreter, as
``armcal run --yes`` does) under three settings, alternating so that all see the same
moments of a shared machine:

- ``cli``: what ``armcal run`` sets (one BLAS thread, the 1 ms switch interval);
- ``default interval``: one BLAS thread, CPython's 5 ms switch interval;
- ``default BLAS``: OpenBLAS's default threads (one per core), the 1 ms switch interval.

Prints per run the wall time, the CPU time (user + system of the run and its render worker
processes) and the load before it; then the median of each setting.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
SETTINGS = {
    "cli": {"blas_one": True, "switch_s": 0.001},
    "default interval": {"blas_one": True, "switch_s": None},
    "default BLAS": {"blas_one": False, "switch_s": 0.001},
}
RUN = ("import sys\n"
       "{switch}"
       "from armcal.tools.run import main\n"
       "sys.exit(main(sys.argv[1:]))\n")


def _run(setting: dict, cell: str, session: Path) -> tuple[float, float]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if setting["blas_one"]:
        env["OPENBLAS_NUM_THREADS"] = "1"
    switch = "" if setting["switch_s"] is None else f"sys.setswitchinterval({setting['switch_s']})\n"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", RUN.format(switch=switch), "--cell", cell, "--session", str(session),
                    "--yes"], cwd=HERE, env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--cell", default="cell_config/cells/sim-edv6007.yaml")
    args = ap.parse_args()
    results: dict[str, list[tuple[float, float]]] = {name: [] for name in SETTINGS}
    print(f"cell {args.cell}; {os.cpu_count()} cpus; {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for name, setting in SETTINGS.items():
                load = os.getloadavg()[0]
                wall, cpu = _run(setting, args.cell, Path(tmp) / f"{name.replace(' ', '-')}-{i}")
                results[name].append((wall, cpu))
                print(f"run {i + 1} {name}: wall {wall:.1f} s, CPU {cpu:.1f} s (load {load:.1f} before)", flush=True)
    for name, runs in results.items():
        print(f"{name}: median wall {statistics.median(w for w, _ in runs):.1f} s, "
              f"median CPU {statistics.median(c for _, c in runs):.1f} s over {len(runs)} runs")


if __name__ == "__main__":
    main()
