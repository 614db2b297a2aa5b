"""Where the test suite's time goes: a pytest plugin that writes, per test, its CPU and wall
seconds (setup + call + teardown), its xdist worker and its xdist group; and, run as a script,
the summary docs/benchmarks.md ("The test suite's time") quotes.

    PYTHONPATH=tests CPU_TIME_DIR=/tmp/cpu .venv/bin/python -m pytest -q -n 2 --dist loadgroup -p cpu_time
    .venv/bin/python tests/cpu_time.py /tmp/cpu

CPU is user + sys of the worker process and of the children it waited for (``armcal run``
subprocesses, render workers), from getrusage: on a machine shared with other work it is the
figure that does not depend on the others' load, while the wall time does. One JSON line per
test in CPU_TIME_DIR/<worker>.jsonl (default: cpu-time under the current folder).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest


def _cpu_s() -> float:
    """User + sys seconds of this process and of its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    wall0, cpu0, start = time.perf_counter(), _cpu_s(), time.time()
    yield
    mark = item.get_closest_marker("xdist_group")
    group = (mark.args[0] if mark.args else mark.kwargs.get("name")) if mark is not None else None
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    folder = Path(os.environ.get("CPU_TIME_DIR", "cpu-time"))
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"{worker}.jsonl", "a") as out:
        out.write(json.dumps({"id": item.nodeid, "worker": worker, "group": group, "start": start,
                              "wall": time.perf_counter() - wall0, "cpu": _cpu_s() - cpu0}) + "\n")


def summary(folder: Path, top: int = 15) -> list[str]:
    """Totals, per worker (CPU, and when its last test ended), per xdist group and the ``top``
    tests by CPU, as lines."""
    rows = [json.loads(line) for f in sorted(folder.glob("*.jsonl")) for line in f.read_text().splitlines()]
    t0 = min(r["start"] for r in rows)
    lines = [f"{len(rows)} tests, {sum(r['cpu'] for r in rows):.0f} CPU s"]
    for worker in sorted({r["worker"] for r in rows}):
        mine = [r for r in rows if r["worker"] == worker]
        end = max(r["start"] + r["wall"] for r in mine) - t0
        lines.append(f"worker {worker}: {len(mine)} tests, {sum(r['cpu'] for r in mine):.0f} CPU s, "
                     f"last test ended at {end:.0f} s")
    groups: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0])
    for r in rows:
        g = groups[r["group"] or "(no group)"]
        g[0] += r["cpu"]
        g[1] += r["wall"]
        g[2] += 1
    for name, (cpu, wall, n) in sorted(groups.items(), key=lambda kv: -kv[1][0]):
        lines.append(f"group {name}: {n} tests, {cpu:.1f} CPU s, {wall:.0f} wall s")
    for r in sorted(rows, key=lambda r: -r["cpu"])[:top]:
        lines.append(f"{r['cpu']:7.1f} CPU s  {r['wall']:7.1f} wall s  {r['worker']}  {r['id']}")
    return lines


if __name__ == "__main__":
    print("\n".join(summary(Path(sys.argv[1]))))
