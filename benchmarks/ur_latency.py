"""Link latency of the ``ur`` backend against the simulated UR controller on loopback.

    .venv/bin/python benchmarks/ur_latency.py [--n 2000] [--moves 300] [--frequency-hz 500]
                                              [--server process|thread]

Figures (real sockets on 127.0.0.1). ``--server process`` (default): the simulated UR runs as
``armcal sim-controller --ur`` in its own process, as a real controller is its own machine;
``thread``: in the client's process, sharing its interpreter lock (the earlier condition):

- ``read_joints()``: one public call: the chokepoint, the RTDE packages already queued drained,
  and the wait for the next one (so the reading is never older than the call);
- ``status()``: the same RTDE wait plus the dashboard's ``is in remote control`` round trip;
- movej accepted: from sending the program on the script interface to the RTDE package that
  shows its started register at the move's sequence number (``_send_program``), in ms and in
  RTDE cycles; and the whole public ``move_joints()`` (its checks, the status poll before the
  move, the program, the acknowledgement).

Targets (issue 22): a status read at most 4 ms (one RTDE cycle at 250 Hz or better) and a
movej accepted within one cycle. This measures armcal's software stack and the simulator,
not a real controller: a UR adds its own network and scheduling latency, and its RTDE rate is
fixed at the controller's cycle (500 Hz e-Series, 125 Hz CB3).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import platform
import sys
import time

import numpy as np


def stats(samples_s, cycle_s: float | None = None) -> str:
    ms = np.asarray(samples_s) * 1e3
    text = (f"median {np.median(ms):.3f} ms  p95 {np.percentile(ms, 95):.3f} ms  p99 {np.percentile(ms, 99):.3f} ms"
            f"  max {ms.max():.3f} ms  N {len(ms)}")
    if cycle_s:
        cycles = np.asarray(samples_s) / cycle_s
        text += f"  (cycles: median {np.median(cycles):.2f}, p95 {np.percentile(cycles, 95):.2f}, " \
                f"within one {100.0 * np.mean(cycles <= 1.0):.1f} %)"
    return text


def timed(fn, n: int, warmup: int = 20) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for i in range(n):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="status and joint reads (default 2000)")
    ap.add_argument("--moves", type=int, default=300, help="moves (default 300)")
    ap.add_argument("--frequency-hz", type=float, default=500.0, help="RTDE output rate (default 500)")
    ap.add_argument("--server", choices=("process", "thread"), default="process",
                    help="the simulated UR in its own process (default) or in this one")
    args = ap.parse_args()

    from armcal.cell_config import load_robot
    from armcal.drivers.controller.base import SafetyLimits
    from armcal.drivers.controller.ur_rtde import URController
    from armcal.drivers.sim.arm import SimulatedArm
    from armcal.drivers.sim.ur_server import URSimServer

    logging.disable(logging.WARNING)
    robot = load_robot("robots/edv6007.yaml")
    limits = SafetyLimits(robot.limits, 30.0, 10.0)
    cycle = 1.0 / args.frequency_hz
    where = ("the simulated UR controller in its own process (armcal sim-controller --ur)"
             if args.server == "process" else "client and simulated UR controller in one process")
    print(f"ur backend link latency ({where})")
    print(f"conditions: Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
          f"{platform.system()} {platform.release()}, load average {os.getloadavg()[0]:.2f}; loopback TCP "
          f"127.0.0.1; RTDE at {args.frequency_hz:g} Hz (one cycle {cycle * 1e3:.2f} ms), protocol 2"
          + ("; client and server share the GIL" if args.server == "thread" else ""))
    if args.server == "process":
        ur10e = load_robot("robots/ur10e.yaml")          # the arm of the cell the process serves
        with _server_process(args.frequency_hz) as ports:
            _measure(URController, ports, args, SafetyLimits(ur10e.limits, 30.0, 10.0), cycle)
    else:
        arm = SimulatedArm(robot.limits, time_scale=1000.0, settle_time_s=0.0)
        with URSimServer(arm) as srv:
            _measure(URController, {f"{name}_port": port for name, (_, port) in srv.addresses.items()},
                     args, limits, cycle)
    return 0


def _measure(URController, ports: dict, args, limits, cycle: float) -> None:
    with URController("127.0.0.1", frequency_hz=args.frequency_hz, limits=limits, timeout_s=1.0, **ports) as c:
        print(f"read_joints:           {stats(timed(c.read_joints, args.n))}")
        print(f"status:                {stats(timed(c.status, args.n))}")
        acks: list[float] = []
        packages: list[int] = []      # data packages received from the send to the acknowledging one
        send = c._send_program

        def timed_send(*a, **kw):
            c._rtde_packages(0.0)                 # what is queued is older than the send
            seen = c._packages
            t = time.perf_counter()
            send(*a, **kw)
            acks.append(time.perf_counter() - t)
            packages.append(c._packages - seen)

        c._send_program = timed_send          # type: ignore[method-assign]
        q0, step = c.read_joints(), np.deg2rad([1.0, 0, 0, 0, 0, 0])
        moves = timed(lambda: c.move_joints(q0 + step if len(acks) % 2 else q0), args.moves, warmup=10)
        print(f"movej accepted:        {stats(acks[10:], cycle)}")
        counts = np.bincount(np.asarray(packages[10:]))
        print("movej accepted in the k-th RTDE package after the send: "
              + ", ".join(f"k={k}: {100.0 * n / counts.sum():.1f} %" for k, n in enumerate(counts) if n))
        print(f"move_joints (public):  {stats(moves)}")


@contextlib.contextmanager
def _server_process(frequency_hz: float):
    """``armcal sim-controller --ur`` on free ports of a shipped UR cell (its simulated arm at a
    large time scale, so moves end at once): yields {rtde_port, script_port, dashboard_port}."""
    import subprocess

    cmd = [sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell", "cells/sim-ur10e-rtde.yaml",
           "--ur-ports", "0,0,0", "--time-scale", "1000"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ports: dict[str, int] = {}
        assert proc.stdout is not None
        while len(ports) < 3:
            line = proc.stdout.readline()
            if not line:
                raise SystemExit(f"sim-controller ended before serving: {proc.wait()}")
            name, _, address = line.strip().partition(" ")
            if name in ("rtde", "script", "dashboard") and ":" in address:
                ports[f"{name}_port"] = int(address.rsplit(":", 1)[1])
        yield ports
    finally:
        proc.terminate()
        proc.wait(timeout=10)


if __name__ == "__main__":
    sys.exit(main())
