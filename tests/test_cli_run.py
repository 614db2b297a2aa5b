"""``armcal run`` options and refusals, ``armcal compensate``, and step 0 (intrinsics)."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from armcal.calibration.kinematics import fk
from armcal.calibration.synthetic import random_error_set
from armcal.cell_config import ROOT, load_robot, load_yaml, save_robot
from armcal.drivers.session.reader import SessionReader
from armcal.tools import compensate, run
from armcal.tools.routine.intrinsics_step import calibrate_intrinsics
from armcal.tools.routine.live import LiveSession
from armcal.tools.routine.progress import Progress

SIM_CELL = ROOT / "cells" / "sim-edv6007-ideal.yaml"   # the tolerances below are the ideal world's


def write_cell(tmp_path: Path, cell: dict, name: str = "cell.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    return path


def test_dry_run_prints_every_target_and_never_moves(tmp_path, capsys):
    session = tmp_path / "s"
    assert run.main(["--cell", str(SIM_CELL), "--session", str(session), "--dry-run"]) == 0
    out = capsys.readouterr().out
    for name in ("hand-eye joint 6", "hand-eye joint 5", "board frame X", "board frame Y", "sphere", "verification"):
        assert f"== {name}:" in out
    assert out.count("q = [") > 94
    assert not session.exists()
    with LiveSession.open(str(SIM_CELL), None, dry_run=True, progress=Progress(quiet=True)) as live:
        live.dry_run()
        assert live.sim.arm.move_count == 0


def test_plans_keep_to_the_cells_joint_limits(tmp_path, capsys):
    """Narrower safety limits than the robot's: every planned target respects them."""
    cell = load_yaml(SIM_CELL)
    cell["safety"]["joint_limits_deg"] = [[-170, 170], [-90, 150], [-150, 150], [-180, 180], [-125, 125], [-50, 50]]
    path = write_cell(tmp_path, cell)
    assert run.main(["--cell", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    q6 = [float(line.split("q = [")[1].split("]")[0].split(",")[5]) for line in out.splitlines() if "q = [" in line]
    assert q6 and max(abs(v) for v in q6) <= 50 - 2 + 1e-9  # limit minus the planning margin
    assert "joint 6 at" in out  # the +-60 deg sweep poses are dropped, with the reason


def test_bad_cell_is_one_line_exit_2(tmp_path, capsys):
    cell = load_yaml(SIM_CELL)
    cell["routine"]["sphere"]["points"] = "many"
    path = write_cell(tmp_path, cell)
    assert run.main(["--cell", str(path), "--session", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "cell.yaml" in err and "routine.sphere.points" in err and "integer" in err


def test_resume_needs_a_session(capsys):
    assert run.main(["--cell", str(SIM_CELL), "--resume"]) == 2
    assert "--session" in capsys.readouterr().err


def test_existing_session_is_not_overwritten(tmp_path, capsys):
    session = tmp_path / "s"
    session.mkdir()
    (session / "manifest.json").write_text("{}")
    assert run.main(["--cell", str(SIM_CELL), "--session", str(session), "--yes"]) == 4
    assert "already holds a session" in capsys.readouterr().err
    assert (session / "manifest.json").read_text() == "{}"


def test_refused_confirmation_moves_nothing(tmp_path, monkeypatch):
    """The confirmation asked on a real cell comes before the first motion; without a terminal
    (and without --yes) it refuses, and the arm never gets a move command."""
    from armcal.cell_config.errors import RoutineError

    monkeypatch.setattr("sys.stdin", open("/dev/null"))
    confirm = run._confirm_real_motion("test cell", assume_yes=False)
    with LiveSession.open(str(SIM_CELL), str(tmp_path / "s"), progress=Progress(quiet=True)) as live:
        asked = []
        with pytest.raises(RoutineError, match="without confirmation") as refused:
            live.run(confirm=lambda summary: (asked.append(summary), confirm(summary)))
        live.aborted(refused.value)  # as armcal run does
        assert "94 poses" in asked[0] and "30 deg/s" in asked[0] and "[-360, 360]" in asked[0]
        assert live.sim.arm.move_count == 0
    events = SessionReader(tmp_path / "s").events
    ops = [e["op"] for e in events if e["kind"] == "controller"]
    assert "move" not in ops and "read_joints" in ops
    assert [e["payload"]["given"] for e in events if e["kind"] == "confirmation"] == [False]
    # Replay refuses where the live run was refused, and matches the recording to its end.
    from armcal.tools.routine.live import ABORTED
    from armcal.tools.routine.replay import replay_session

    assert replay_session(tmp_path / "s", tmp_path / "r").runs == [ABORTED]


class _Terminal:
    """A stdin that is a terminal and answers ``answer``."""

    def __init__(self, answer: str):
        self.answer = answer

    def isatty(self) -> bool:
        return True

    def readline(self) -> str:
        return self.answer + "\n"


def test_confirmation_prompt_shows_what_will_move_and_needs_yes(monkeypatch, capsys):
    from armcal.cell_config.errors import RoutineError

    confirm = run._confirm_real_motion("cell A", assume_yes=False)
    monkeypatch.setattr("sys.stdin", _Terminal("yes"))
    confirm("  sphere: 94 poses")
    assert "cell A" in capsys.readouterr().out
    monkeypatch.setattr("sys.stdin", _Terminal("y"))
    with pytest.raises(RoutineError, match="not confirmed"):
        confirm("  sphere: 94 poses")
    assert "sphere: 94 poses" in capsys.readouterr().out
    run._confirm_real_motion("cell A", assume_yes=True)("anything")  # --yes asks nothing
    assert capsys.readouterr().out == ""


def _targets(robot, q_deg: np.ndarray) -> list[list[float]]:
    R, p = fk(robot.params, np.deg2rad(q_deg))
    rv = Rotation.from_matrix(R).as_rotvec()
    return [[*p[i], *rv[i]] for i in range(len(p))]


def test_compensate_reaches_targets_on_the_identified_arm(tmp_path, edv6007):
    corrected = edv6007.with_params(edv6007.params + random_error_set(edv6007, np.random.default_rng(3), 0.8, 0.1))
    save_robot(corrected, tmp_path / "corrected.yaml")
    q_true = np.array([[0, 0, 0, 0, 0, 0], [10, -5, 8, 3, -12, 20], [-20, 10, -15, -5, 30, -40.0]])
    targets = tmp_path / "targets.csv"
    with open(targets, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["name", "x", "y", "z", "rx_rad", "ry_rad", "rz_rad"])
        for i, t in enumerate(_targets(corrected, q_true)):
            w.writerow([f"t{i}", *t])
    out = tmp_path / "out.csv"
    assert compensate.main(["--robot", str(tmp_path / "corrected.yaml"), "--nominal", "robots/edv6007.yaml",
                            "--targets", str(targets), "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out)))
    assert [r["name"] for r in rows] == ["t0", "t1", "t2"] and all(r["ok"] == "1" for r in rows)
    q = np.array([[float(r[f"q{j}"]) for j in range(1, 7)] for r in rows])
    reached = np.array(_targets(corrected, q))
    np.testing.assert_allclose(reached, _targets(corrected, q_true), atol=1e-6)  # mm and rad
    np.testing.assert_allclose(q, q_true, atol=1e-3)  # the same branch as the seed (home)
    # The corrected target is what the nominal model reaches with those joints.
    cmd = np.array([[float(r[f"{c}_cmd"]) for c in ("x", "y", "z", "rx_rad", "ry_rad", "rz_rad")] for r in rows])
    nominal = load_robot("robots/edv6007.yaml")
    np.testing.assert_allclose(cmd, _targets(nominal, q), atol=1e-9)
    # ... and differs from the wanted target by the arm's error.
    wanted = np.array(_targets(corrected, q_true))
    assert np.all(np.linalg.norm(cmd[:, :3] - wanted[:, :3], axis=1) > 0.05)


def test_compensate_unreachable_target_and_bad_rows(tmp_path, capsys):
    targets = tmp_path / "t.csv"
    targets.write_text("x,y,z,rx_rad,ry_rad,rz_rad\n5000,0,0,0,0,0\n")
    out = tmp_path / "o.csv"
    args = ["--robot", "robots/edv6007.yaml", "--nominal", "robots/edv6007.yaml", "--targets", str(targets),
            "--out", str(out)]
    assert compensate.main(args) == 3
    assert list(csv.DictReader(open(out)))[0]["ok"] == "0"
    assert "unreachable" in capsys.readouterr().err
    targets.write_text("x,y,z,rx_rad,ry_rad\n1,2,3,0,0\n")
    assert compensate.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing column rz" in err
    targets.write_text("x,y,z,rx_rad,ry_rad,rz_rad\n1,2,oops,0,0,0\n")
    assert compensate.main(args) == 2
    assert "row 1" in capsys.readouterr().err


class _StopAfter(Progress):
    """Ctrl-C after ``n`` poses of the current step."""

    def __init__(self, n):
        super().__init__(quiet=True)
        self.n = n

    def pose(self, label, ok, detail, reused):
        super().pose(label, ok, detail, reused)
        if self._done == self.n:
            raise KeyboardInterrupt


@pytest.mark.long_run
def test_intrinsics_step_calibrates_the_simulated_camera_and_resumes(tmp_path):
    """Step 0 on a cell without a camera model: planned views of the board, then calibration;
    interrupted after 4 views, the resumed step takes those over and measures only the rest."""
    from armcal.drivers.session.format import jsonable
    from armcal.tools.routine.run_context import RunContext

    cell = load_yaml(SIM_CELL)
    cell["camera"].pop("model")
    path = write_cell(tmp_path, cell)
    session = tmp_path / "s"
    with LiveSession.open(str(path), str(session), progress=_StopAfter(4)) as live:
        run = RunContext(live.ctx, live.controller, live.camera, recorder=live.recorder,
                         progress=live.progress)
        q0 = live.controller.read_joints()
        with pytest.raises(KeyboardInterrupt):
            calibrate_intrinsics(run, q0, live.ctx.settings.mount_guess_T_flange_cam)
        live.interrupted()
    with LiveSession.open(str(path), str(session), resume=True, progress=Progress(quiet=True)) as live:
        run = RunContext(live.ctx, live.controller, live.camera, recorder=live.recorder,
                         prior=live.prior, progress=live.progress)
        outcome = calibrate_intrinsics(run, q0, live.ctx.settings.mount_guess_T_flange_cam)
        truth = live.camera.camera_model
    result = outcome.calibration
    assert len(outcome.views) >= len(result.views_used)            # every visited view, for the joint estimate
    K, K_true = result.camera.camera_matrix, truth.camera_matrix
    assert result.rms_px < 0.2
    assert len(result.views_used) >= 8
    np.testing.assert_allclose(K[[0, 1, 0, 1], [0, 1, 2, 2]], K_true[[0, 1, 0, 1], [0, 1, 2, 2]], rtol=0, atol=1.5)
    events = SessionReader(session).events
    # the calibrated model is recorded for the session (a resumed run re-derives the same one)
    assert [e["payload"]["camera"] for e in events if e["kind"] == "camera_calibrated"] == [
        jsonable(result.camera.to_dict())]
    frames = Counter(e["meta"]["step"] for e in events if e["kind"] == "frame")
    assert frames and max(frames.values()) == 1, "an intrinsics view was captured twice"
    views = [e for e in SessionReader(session).events if e["kind"] == "intrinsics_view"]
    assert len(views) == len({v["payload"]["label"] for v in views}) >= 8


@pytest.mark.parametrize("name", ["sim-edv6007.yaml", "sim-edv6007-chessboard.yaml", "example-real-modbus.yaml",
                                  "example-serial.yaml"])
def test_shipped_cells_load(name):
    """Every shipped cell parses: robot, board, camera model, routine and safety sections."""
    from armcal.drivers.cell import load_cell
    from armcal.drivers.controller.base import SafetyLimits
    from armcal.tools.routine.runner import CellContext

    cell = load_cell(f"cells/{name}")
    ctx = CellContext.from_cell(cell)
    assert ctx.settings.mount_guess_T_flange_cam is not None
    assert ctx.settings.measurement == "all"
    limits = SafetyLimits.from_section(cell.require_safety(), ctx.robot)
    assert np.all(limits.joint_limits_rad[:, 0] >= ctx.robot.limits[:, 0])
    assert ctx.simulated == (name.startswith("sim-"))
