"""Which chessboard stays wholly in view in the routine's plans: planned poses kept per step.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/chessboard_fit.py [--cell CELL] [--reduced]
        [--boards COLSxROWSxSQUARE ...]

For each candidate chessboard (inner corners cols x rows, squares of SQUARE mm), the cell
(default cells/sim-edv6007-chessboard.yaml) is given that board and its camera's
``simulated_model`` as the planning model, and every plan of the routine is made as
``armcal run --dry-run`` makes it (from the start pose and ``routine.mount_guess``; nothing
moves), with the whole-board check of docs/targets.md: the board's squares area and half a
square around it inside the image with ``routine.margin_px`` to spare. Step 0's views are
planned as a run without a camera model plans them (a pinhole guess from
``routine.intrinsics``). Printed per board and step: poses kept of poses wanted, and the
steps that would refuse the run (too few poses). ``--reduced``: the end-to-end tests' reduced
routine (tests/conftest.py ``small_cell``: 5 + 5 hand-eye angles, 5 + 5 board-frame moves,
36 sphere and 8 verification poses).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from armcal.calibration import pose_design as design  # noqa: E402
from armcal.calibration.kinematics import fk_matrix  # noqa: E402
from armcal.cell_config import ROOT as CELL_CONFIG_ROOT  # noqa: E402
from armcal.cell_config import load_yaml  # noqa: E402
from armcal.cell_config.errors import KinematicsError  # noqa: E402
from armcal.tools.routine.live import LiveSession  # noqa: E402
from armcal.tools.routine.planning import dry_run_plans, mount_guess  # noqa: E402
from armcal.tools.routine.run_context import RunContext  # noqa: E402

REDUCED = {"hand_eye": {"joint6_deg": [-60, -30, 0, 30, 60], "joint5_deg": [-20, -10, 0, 10, 20]},
           "board_frame": {"travel_mm": 100, "steps": 5}, "verification_points": 8}
MINIMUM = {"hand-eye joint 6": 4, "hand-eye joint 5": 4, "board frame X": 3, "board frame Y": 3,
           "sphere centre": 1, "intrinsics": 8}
"""What the routine's plans require (pose_design, intrinsics_step.MIN_VIEWS)."""


def _no_require(self, minimum, what):
    return self


def plan_counts(cell_path: Path) -> dict[str, tuple[int, int]]:
    """{step: (kept, wanted)} of every plan of the cell, as the dry run makes them."""
    design.Plan.require = _no_require                 # count instead of refusing
    with LiveSession.open(str(cell_path), None, dry_run=True) as live:
        controller, camera = live._devices()
        run = RunContext(live.ctx, controller, camera)
        plans = dry_run_plans(run)
        q0 = controller.read_joints()
        layout, s = live.ctx.layout, live.ctx.settings
        aim = np.array([0.5 * layout.size_mm[0], 0.5 * layout.size_mm[1], 0.0])
        mount = mount_guess(live.ctx)
        T_base_board = (fk_matrix(live.ctx.robot.params, q0)[0] @ mount
                        @ np.linalg.inv(design.centre_pose(aim, s.intrinsics_distance_mm)))
        guess = design.guess_camera(live.ctx.camera_model.image_size, s.intrinsics_fov_deg)
        plans["intrinsics"] = run.planner(None).intrinsics(T_base_board, mount, guess, aim, q0, min_views=0)
    return {name: (len(p), len(p) + len(p.dropped)) for name, p in plans.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", default=str(CELL_CONFIG_ROOT / "cells" / "sim-edv6007-chessboard.yaml"))
    ap.add_argument("--reduced", action="store_true")
    ap.add_argument("--boards", nargs="+", default=["9x6x25", "11x8x20", "13x9x20", "11x7x25", "15x10x15"])
    args = ap.parse_args(argv)
    base = load_yaml(args.cell)
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.boards:
            cols, rows, square = (float(v) for v in spec.split("x"))
            board = {"type": "chessboard", "name": f"chessboard-{spec}", "cols": int(cols), "rows": int(rows),
                     "square_mm": square, "margin_mm": 15}
            board_path = Path(tmp) / f"board-{spec}.yaml"
            board_path.write_text(yaml.safe_dump(board))
            cell = {**base, "board": str(board_path),
                    "camera": {**base["camera"], "model": base["camera"]["simulated_model"]}}
            if args.reduced:
                cell["routine"] = {**base["routine"], **REDUCED,
                                   "sphere": {**base["routine"]["sphere"], "points": 36}}
            cell_path = Path(tmp) / "cell.yaml"
            cell_path.write_text(yaml.safe_dump(cell, sort_keys=False))
            try:
                counts = plan_counts(cell_path)
            except KinematicsError as exc:
                print(f"{spec}: {exc}")
                continue
            kept = sum(k for k, _ in counts.values())
            wanted = sum(w for _, w in counts.values())
            short = [n for n, (k, _) in counts.items() if k < MINIMUM.get(n, 1)]
            w, h = (cols + 1) * square, (rows + 1) * square
            print(f"{spec}: {int(cols * rows)} corners, {w:g} x {h:g} mm: {kept}/{wanted} poses kept; "
                  + ", ".join(f"{n} {k}/{t}" for n, (k, t) in counts.items())
                  + (f"; TOO FEW: {', '.join(short)}" if short else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
