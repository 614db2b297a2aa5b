"""Frames per second of `armcal camera check --watch` on the simulated camera, end to end.

    .venv/bin/python benchmarks/camera_watch.py [--seconds 10] [--cell CELL]

Starts ``armcal camera check --cell CELL --watch`` (default the shipped sim-edv6007) as a
subprocess, counts its per-frame status lines over ``--seconds`` after the first one (the
start-up, which renders the scene once and builds the per-camera tables, is not counted;
the window closes with the first line after it), then stops it with Ctrl-C (SIGINT) and
checks it ended cleanly. Prints the checked frames per second, the CPU time the process used
per checked frame and the load average: the figure is wall-clock, so on a shared machine it
is a lower bound of a quiet machine's.
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cell", default="cell_config/cells/sim-edv6007.yaml")
    args = ap.parse_args(argv)
    armcal = Path(sys.executable).with_name("armcal")
    load0 = os.getloadavg()[0]
    proc = subprocess.Popen([str(armcal), "camera", "check", "--cell", args.cell, "--watch"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    stamps: list[float] = []
    lines: list[str] = []
    first_status = threading.Event()
    window_closed = threading.Event()     # a status line came after the measuring window

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith("["):
                now = time.perf_counter()
                stamps.append(now)
                first_status.set()
                if now > stamps[0] + args.seconds:
                    window_closed.set()
        first_status.set()            # the process ended: stop waiting
        window_closed.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t_start = time.perf_counter()
    first_status.wait(timeout=120)
    first = stamps[0] if stamps else float("nan")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the window closes with the first status line after it, so every line inside it has been read
    window_closed.wait(timeout=args.seconds + 120)
    n = sum(1 for t in stamps if first < t <= first + args.seconds)
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=60)
    reader.join(timeout=5)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    print(f"armcal camera check --cell {args.cell} --watch: load {load0:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end; {os.cpu_count()} cpus")
    print(f"  start-up to the first status line: {first - t_start:.1f} s")
    print(f"  {n} frames checked in {args.seconds:g} s: {n / args.seconds:.1f} frames/s "
          f"(process CPU, whole run: {cpu:.1f} s); exit status {rc} after Ctrl-C")
    if lines:
        print(f"  last status line: {[x for x in lines if x.startswith('[')][-1][:140] if stamps else lines[-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
