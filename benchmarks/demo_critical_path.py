"""Where the wall time of a simulated `armcal run` (`make demo`) goes: steps, threads, frames.

    .venv/bin/python benchmarks/demo_critical_path.py [CELL]   # default: the shipped sim-edv6007

Runs the routine in-process on CELL (a fresh session in a temporary folder) and reports:

- the wall time, the main thread's CPU time (the routine's own critical path, independent of
  other load on the machine) and the whole process's CPU time (main thread, render threads,
  the simulated controller's server, the recorder's writer);
- per step of the routine (pre-flight camera check, start pose and camera calibration, hand-eye,
  board frame, centre, sphere, verification, identification, joint estimate...) its wall time
  and the main thread's CPU time in it;
- per part of the critical path its wall time and the main thread's CPU time in it: the
  camera's grab (its own render, or the wait for the frame rendered ahead while the arm
  moved), detection + PnP, recording frames, controller round trips;
- the simulated arm's travel + settle per move (wall time: what a frame rendered ahead can
  hide under);
- the simulated camera's frames: how many, and per frame the CPU time of rendering (each
  stage in the thread that ran it: band threads, render-ahead thread) split into the
  renderer's stages (board points + pixel levels, blur + vignetting, sensor: summed over the
  bands), the MJPG encoding and decoding, and the wall time of each (band rows: the sum over
  the bands, which run two at a time on two cores). With render worker processes
  (``simulation.render_processes``, docs/simulation.md) the band stages run there and are
  not in these rows: their CPU is printed as the worker processes' in all.

On a shared machine compare CPU times; the wall time depends on the load (printed at start
and end). The run has `armcal run`'s conditions (tools/cli.py ``tune_for("run")``): one
OpenBLAS thread (unless the environment sets another) and its interpreter switch interval.
"""

from __future__ import annotations

import collections
import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path


def main() -> None:
    # what `armcal run` sets before numpy is imported (tools/cli.py)
    from armcal.tools.cli import tune_for

    tune_for("run")
    from armcal.calibration.vision import pose
    from armcal.drivers.camera import simulated
    from armcal.drivers.camera.simulated import SimulatedCamera
    from armcal.drivers.controller.base import RobotController
    from armcal.drivers.session.recorder import SessionRecorder
    from armcal.drivers.sim import render
    from armcal.tools.routine import intrinsics_step, joint_step, run_context, runner, start_step
    from armcal.tools.routine.live import LiveSession
    from armcal.tools.routine.progress import Progress

    cell = sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parents[1]
                                                     / "cell_config/cells/sim-edv6007.yaml")
    acc: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0])
    steps: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0])
    lock = threading.Lock()

    def timed(owner, name: str, key: str, table=acc, label=None) -> None:
        f = getattr(owner, name)

        def g(*a, **k):
            t, c = time.perf_counter(), time.thread_time()
            try:
                return f(*a, **k)
            finally:
                row = table[label(a) if label else key]
                with lock:
                    row[0] += time.perf_counter() - t
                    row[1] += time.thread_time() - c
                    row[2] += 1

        setattr(owner, name, g)

    timed(SimulatedCamera, "_grab", "camera grab (render, or wait for the frame rendered ahead)")
    timed(pose, "measure_pose", "detection + PnP")
    timed(SessionRecorder, "record_frame", "recording frames (record_frame call)")
    timed(RobotController, "_transact", "controller round trips (loopback Modbus/TCP)")
    # the routine's steps (main thread)
    # (the stages as runner.py and start_step.py call them: their module attributes)
    timed(runner, "preflight", "", steps, lambda a: "preflight (controller, limits)")
    timed(runner, "preflight_camera_check", "", steps, lambda a: "pre-flight camera check")
    timed(start_step, "_board_decodes_here", "", steps, lambda a: "start: board decodes")
    timed(intrinsics_step, "calibrate_intrinsics", "", steps, lambda a: "camera calibration (step 0)")
    timed(start_step, "_measure_start", "", steps, lambda a: "start pose measurement")
    timed(runner, "measure_hand_eye", "", steps, lambda a: "hand-eye (incl. its poses)")
    timed(runner, "measure_board_frame", "", steps, lambda a: "board frame (incl. its poses)")
    timed(run_context.RunContext, "observe_plan", "", steps, lambda a: f"observe plan: {a[1]}")
    timed(joint_step, "joint_estimate", "", steps, lambda a: "joint estimate")
    # the renderer's stages, in whichever thread runs them
    # the band work runs on the renderer's band threads: time every band in its own thread
    names = {"_band_levels": "render: board points + pixel levels (bands)",
             "_optics.<locals>.<lambda>": "render: blur, vignetting (bands)",
             "sensor_image.<locals>.<lambda>": "render: exposure, noise, 8 bit (bands)"}
    in_bands = render._in_bands

    def timed_bands(fn, work):
        key = names.get(fn.__qualname__, f"render: {fn.__qualname__}")

        def g(w):
            t, c = time.perf_counter(), time.thread_time()
            try:
                return fn(w)
            finally:
                with lock:
                    row = acc[key]
                    row[0] += time.perf_counter() - t
                    row[1] += time.thread_time() - c
                    row[2] += 1

        g.__qualname__ = fn.__qualname__
        return in_bands(g, work)

    render._in_bands = timed_bands
    timed(render, "render_scene", "", acc, lambda a: "render: render_scene (calling thread)")
    timed(simulated, "jpeg_encode", "", acc, lambda a: "render: MJPG encode")
    timed(simulated, "jpeg_decode", "", acc, lambda a: "render: MJPG decode")
    timed(SimulatedCamera, "_render", "", acc, lambda a: "render: one frame (calling thread)")
    # where each frame's render ran: ahead of the arm (the camera's own guess of the move a
    # frame follows) or in the capture (no render ahead for this pose, or not this pose's)
    where_rendered = collections.Counter()
    render_frame = SimulatedCamera._render

    def counted_render(self, T, k, cancelled=None):
        where_rendered["ahead" if threading.current_thread().name == "sim-camera-ahead" else "capture"] += 1
        return render_frame(self, T, k, cancelled)

    SimulatedCamera._render = counted_render
    # the simulated arm's travel + settle per accepted move, in wall seconds (its clock runs
    # time_scale times faster than the wall): the time a render ahead can hide under
    from armcal.drivers.cell import load_cell
    from armcal.drivers.sim.arm import SimulatedArm

    simulation = load_cell(cell).simulation
    time_scale = simulation.time_scale if simulation is not None else 1.0
    travel: list[float] = []
    command_move = SimulatedArm.command_move

    def traced_move(self, q_deg, speed_deg_s):
        result = command_move(self, q_deg, speed_deg_s)
        if result.name == "OK" and self._motion is not None:
            travel.append((self._motion.duration_s + self.settle_time_s) / time_scale)
        return result

    SimulatedArm.command_move = traced_move
    load = os.getloadavg()[0]
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        w0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
        with LiveSession.open(cell, str(Path(tmp) / "session"), progress=Progress(quiet=True)) as live:
            result, _ = live.run()
            threads = _thread_cpu()
            timings = dict(result.timings)
        w1, c1, p1 = time.perf_counter(), time.thread_time(), time.process_time()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    worker_cpu = (after.ru_utime - children.ru_utime) + (after.ru_stime - children.ru_stime)
    renders = acc["render: one frame (calling thread)"][2]
    frames = acc["camera grab (render, or wait for the frame rendered ahead)"][2]
    print(f"cell {Path(cell).name}; load {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; "
          f"{os.cpu_count()} cpus")
    print(f"wall {w1 - w0:.1f} s, main-thread CPU {c1 - c0:.1f} s, process CPU {p1 - p0:.1f} s, "
          f"render worker processes' CPU {worker_cpu:.1f} s")
    print("steps of the routine (wall, main-thread CPU):")
    for key, (wall, cpu, n) in steps.items():
        print(f"  {key}: wall {wall:.1f} s, CPU {cpu:.1f} s" + (f" ({n} calls)" if n > 1 else ""))
    print("  routine timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    print("critical-path parts (wall, main-thread CPU):")
    for key, (wall, cpu, n) in acc.items():
        if not key.startswith("render:"):
            print(f"  {key}: wall {wall:.1f} s, main-thread CPU {cpu:.1f} s ({n} calls)")
    if travel:
        print(f"simulated arm: {len(travel)} moves, travel + settle {sum(travel):.1f} s wall in all, "
              f"median {1e3 * sorted(travel)[len(travel) // 2]:.0f} ms per move")
    print(f"simulated camera: renders started ahead of the arm {where_rendered['ahead']}, "
          f"in the capture {where_rendered['capture']}")
    print(f"simulated camera: {frames} frames captured, {renders} renders started (those for a pose the arm "
          f"only passed through stop early); per captured frame (CPU of the thread that ran each stage):")
    for key, (wall, cpu, n) in acc.items():
        if key.startswith("render:") and frames:
            print(f"  {key}: {1e3 * cpu / frames:.0f} ms CPU, {1e3 * wall / frames:.0f} ms wall "
                  f"({n} calls; total CPU {cpu:.1f} s)")
    print("CPU of the threads alive at the end (the render threads have ended by then):")
    for name, cpu in threads:
        print(f"  {name}: {cpu:.1f} s")


def _thread_cpu() -> list[tuple[str, float]]:
    """(name, user + system CPU seconds) of every live Python thread, from /proc (Linux)."""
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
