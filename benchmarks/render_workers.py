"""One simulated-camera frame rendered on band threads against worker processes.

    .venv/bin/python benchmarks/render_workers.py [--frames 15] [--processes 2]

The realistic cell's frame (1920x1080, the bent print of sim-edv6007.yaml, blur 0.6 px,
vignetting 0.15, noise 2 grey levels, exposure 1.03) at 300 mm: the scene and the sensor
image, as the simulated camera makes them, (a) on this process's band threads (one per core,
at most four) and (b) in ``--processes`` worker processes (drivers/camera/render_workers.py),
frame by frame alternately so both see the same machine. Per frame, median over the frames:
wall time (median), CPU time of this process and of the workers (from /proc; the mean, as
/proc counts whole clock ticks), and this process's voluntary context switches (mean: the
band threads waiting for the interpreter lock). Checks that
both give the same image bit for bit. No MJPG round trip (the same in both).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

import numpy as np


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process, from /proc (Linux)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import cv2

    from armcal.calibration.vision.board import BoardSpec, build_layout
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.calibration.vision.print_shape import PrintShape
    from armcal.cell_config import ROOT, load_yaml
    from armcal.drivers.camera.render_workers import RenderWorkers
    from armcal.drivers.sim import render

    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=15)
    p.add_argument("--processes", type=int, default=2)
    args = p.parse_args()
    layout = build_layout(BoardSpec.from_dict(load_yaml(ROOT / "boards/default.yaml"), "default.yaml"))
    camera = CameraModel.from_dict(load_yaml(ROOT / "cameras/sim-1080p-120.yaml"), "sim-1080p-120.yaml")
    shape = PrintShape(layout.size_mm, 0.0025, -0.0015, 0.3, -0.2, 0.25, 0.03, 250.0, (0.4, 1.3))
    centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0.0])
    T = render.look_at(centre + [30.0, -20.0, -300.0], centre)

    def frame(k, workers):
        scene = render.render_scene(layout, camera, T, blur_px=0.6, vignetting=0.15, print_shape=shape,
                                    workers=workers)
        return render.sensor_image(scene, noise_sigma=2.0, exposure=1.03, rng=np.random.default_rng(k),
                                   workers=workers)

    print(f"conditions: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, python "
          f"{platform.python_version()}, numpy {np.__version__}, opencv {cv2.__version__}, "
          f"load {os.getloadavg()[0]:.1f}; band threads: {render._workers()}, worker processes: {args.processes}")
    frame(0, None)                                   # the camera's tables, first calls
    with RenderWorkers(layout, camera, processes=args.processes, print_shape=shape) as workers:
        if not workers.wait_ready(60.0):
            raise SystemExit("benchmarks/render_workers.py: the render workers did not start (see the log)")
        frame(0, workers)                            # the workers' first calls
        pids = [proc.pid for proc in workers._procs]
        rows: dict[str, list] = {"band threads": [], "worker processes": []}
        for k in range(args.frames):
            for name, w in (("band threads", None), ("worker processes", workers)):
                r0, c0 = resource.getrusage(resource.RUSAGE_SELF), sum(proc_cpu_s(p) for p in pids)
                t0 = time.perf_counter()
                image = frame(k, w)
                wall = time.perf_counter() - t0
                r1, c1 = resource.getrusage(resource.RUSAGE_SELF), sum(proc_cpu_s(p) for p in pids)
                own = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
                rows[name].append((wall, own, c1 - c0, r1.ru_nvcsw - r0.ru_nvcsw, image))
        same = all(np.array_equal(a[4], b[4]) for a, b in zip(rows["band threads"], rows["worker processes"],
                                                              strict=True))
    print(f"{'':18} {'wall':>8} {'CPU here':>9} {'CPU workers':>12} {'CPU total':>10} {'switches':>9}")
    for name, r in rows.items():
        # CPU: the mean over the frames (/proc counts whole clock ticks), wall: the median
        wall = np.median([x[0] for x in r])
        own, theirs, switches = (np.mean([x[i] for x in r]) for i in (1, 2, 3))
        print(f"{name:18} {wall * 1e3:6.1f} ms {own * 1e3:6.1f} ms {theirs * 1e3:9.1f} ms "
              f"{(own + theirs) * 1e3:7.1f} ms {switches:9.0f}")
    print(f"the same images bit for bit: {same} ({args.frames} frames each)")


if __name__ == "__main__":
    main()
