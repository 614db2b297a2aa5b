"""How much a 1080p render slows down beside other threads of the same process, and what the
interpreter's switch interval does about it.

    .venv/bin/python benchmarks/render_contention.py

Renders the default board (bent print, blur, vignetting; one band thread) at 300 mm, 12 times,
in three situations, each at CPython's default switch interval (5 ms) and at the 1 ms the
``armcal`` CLI sets (tools/cli.py), twice over in turn (the machine's speed drifts):

- alone;
- beside a thread detecting the board in a loop (numpy and OpenCV with Python in between,
  like the routine's measurement worker);
- beside a thread running pure Python (like a controller link or a simulator's server);

and prints the best and median render wall time of each, with the load. A numeric thread
releases the interpreter lock around every numpy or OpenCV call; getting it back waits until
the thread holding it lets go, which a thread running Python does only when the switch
interval runs out. Each situation runs in a fresh interpreter (the switch interval is set
before anything starts).
"""

from __future__ import annotations

import os
import subprocess
import sys

_CHILD = r"""
import os, sys, threading, time
os.environ["OPENBLAS_NUM_THREADS"] = "1"
sys.setswitchinterval(float(sys.argv[2]))
import numpy as np
from armcal.drivers.sim import render
from armcal.calibration.vision.board import BoardSpec, build_layout
from armcal.calibration.vision.camera_model import CameraModel
from armcal.calibration.vision.detect import detect_board
from armcal.calibration.vision.print_shape import PrintShape
from armcal.cell_config import ROOT, load_yaml

render._workers = lambda: 1
layout = build_layout(BoardSpec.from_dict(load_yaml(ROOT / "boards/default.yaml"), "default.yaml"))
camera = CameraModel.from_dict(load_yaml(ROOT / "cameras/sim-1080p-120.yaml"), "sim-1080p-120.yaml")
shape = PrintShape(layout.size_mm, 0.0025, -0.0015, 0.3, -0.2, 0.25, 0.03, 250.0, (0.4, 1.3))
centre = np.array([layout.size_mm[0] / 2, layout.size_mm[1] / 2, 0.0])
T = render.look_at(centre + [30.0, -20.0, -300.0], centre)
img = render.render_view(layout, camera, T, print_shape=shape, blur_px=0.6, noise_sigma=2.0,
                         rng=np.random.default_rng(0))
stop, running = threading.Event(), threading.Event()

def detecting():
    while not stop.is_set():
        detect_board(img, layout)
        running.set()

def python():
    while not stop.is_set():
        total = 0
        for i in range(10000):
            total += i
        running.set()

beside = {"alone": None, "detection": detecting, "python": python}[sys.argv[1]]
worker = None if beside is None else threading.Thread(target=beside)
if worker is not None:
    worker.start()
    running.wait(60.0)               # the competing thread is under way before the first render
times = []
for _ in range(12):
    t = time.perf_counter()
    render.render_scene(layout, camera, T, print_shape=shape, blur_px=0.6, vignetting=0.15)
    times.append(time.perf_counter() - t)
stop.set()
if worker is not None:
    worker.join()
print(f"{min(times) * 1e3:.0f} {np.median(times) * 1e3:.0f}")
"""


def main() -> None:
    print(f"conditions: {os.cpu_count()} cpus, python {sys.version.split()[0]}, load {os.getloadavg()[0]:.1f}")
    print(f"{'beside the render':>18} {'switch interval':>16} {'best':>8} {'median':>8}")
    for _ in range(2):
        for beside in ("alone", "detection", "python"):
            for interval in (0.005, 0.001):
                out = subprocess.run([sys.executable, "-c", _CHILD, beside, str(interval)], capture_output=True,
                                     text=True, check=True).stdout.split()
                print(f"{beside:>18} {interval * 1e3:>13.0f} ms {out[0]:>5} ms {out[1]:>5} ms")
    print(f"load at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
