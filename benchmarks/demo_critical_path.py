"""Where the wall time of a simulated `armcal run` goes, thread by thread.

    .venv/bin/python benchmarks/demo_critical_path.py [CELL]   # default: the shipped sim-edv6007

Runs the routine in-process on CELL (a fresh session in a temporary folder) and reports the
wall time, the main thread's CPU time (the routine's own critical path, independent of other
load on the machine), the whole process's CPU time (main thread, render threads, the
simulated controller's server), and per part of the critical path its wall time and the main
thread's CPU time in it: the camera's grab (its own render, or the wait for the frame
rendered ahead while the arm moved), detection + PnP, recording frames, controller round
trips. On a shared machine compare CPU times; the wall time depends on the load.
"""

from __future__ import annotations

import collections
import os
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    from armcal.drivers.camera.simulated import SimulatedCamera
    from armcal.drivers.controller.base import RobotController
    from armcal.drivers.session.recorder import SessionRecorder
    from armcal.tools.routine import runner
    from armcal.tools.routine.live import LiveSession
    from armcal.tools.routine.progress import Progress

    cell = sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parents[1]
                                                     / "cell_config/cells/sim-edv6007.yaml")
    acc: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0])

    def timed(cls, name: str, key: str) -> None:
        f = getattr(cls, name)

        def g(*a, **k):
            t, c = time.perf_counter(), time.thread_time()
            try:
                return f(*a, **k)
            finally:
                acc[key][0] += time.perf_counter() - t
                acc[key][1] += time.thread_time() - c

        setattr(cls, name, g)

    timed(SimulatedCamera, "_grab", "camera grab (render, or wait for the frame rendered ahead)")
    timed(runner.Routine, "_measure", "detection + PnP")
    timed(SessionRecorder, "record_frame", "recording frames (PNG encoding, fsync)")
    timed(RobotController, "_transact", "controller round trips (loopback Modbus/TCP)")
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        w0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
        with LiveSession.open(cell, str(Path(tmp) / "session"), progress=Progress(quiet=True)) as live:
            live.run()
            threads = _thread_cpu()
        w1, c1, p1 = time.perf_counter(), time.thread_time(), time.process_time()
    print(f"cell {Path(cell).name}; load {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; "
          f"{os.cpu_count()} cpus")
    print(f"wall {w1 - w0:.1f} s, main-thread CPU {c1 - c0:.1f} s, process CPU {p1 - p0:.1f} s")
    for key, (wall, cpu) in acc.items():
        print(f"  {key}: wall {wall:.1f} s, main-thread CPU {cpu:.1f} s")
    print("CPU of the threads alive at the end (the render threads have ended by then):")
    for name, cpu in threads:
        print(f"  {name}: {cpu:.1f} s")


def _thread_cpu() -> list[tuple[str, float]]:
    """(name, user + system CPU seconds) of every live Python thread, from /proc (Linux)."""
    import threading

    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for t in threading.enumerate():
        try:
            fields = Path(f"/proc/self/task/{t.native_id}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        out.append((t.name, (int(fields[11]) + int(fields[12])) / tick))
    return out


if __name__ == "__main__":
    main()
