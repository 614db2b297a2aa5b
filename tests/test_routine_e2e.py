"""End to end on the simulated cell: the routine over real loopback Modbus/TCP and the simulated
camera, interrupted and resumed, replayed offline, and stopped by a fault and an e-stop.

A reduced cell (fewer sphere and sweep poses than the shipped one: conftest.py's small_cell) keeps
this to about a minute; everything else (board, camera, error set, noise) is the shipped sim-edv6007-ideal cell, the
world armcal models exactly, whose tolerances these tests assert. The realistic sim-edv6007
cell has its own test at the end: what honestly holds there today.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from armcal.calibration.board_frame import to_base_axes
from armcal.calibration.handeye import end_points_in_board
from armcal.calibration.identification import identify
from armcal.calibration.identify_settings import IdentifySettings
from armcal.calibration.kinematics import fk
from armcal.cell_config import load_yaml
from armcal.cell_config.errors import ControllerFault, EmergencyStop
from armcal.drivers.session.reader import SessionReader
from armcal.tools import replay as replay_cli
from armcal.tools.routine.live import ABORTED, COMPLETED, INTERRUPTED, LiveSession
from armcal.tools.routine.progress import Progress
from armcal.tools.routine.report import RESULTS


class Hook(Progress):
    """Progress that calls ``action(live)`` once, after ``after`` poses of ``step``."""

    def __init__(self, step: str, after: int, action):
        super().__init__(quiet=True)
        self.target, self.after, self.action = step, after, action
        self.live = None
        self.fired = False

    def pose(self, label, ok, detail, reused):
        super().pose(label, ok, detail, reused)
        if not self.fired and self._step == self.target and self._done >= self.after:
            self.fired = True
            self.action(self.live)


def run_live(cell: Path, session: Path, progress: Progress, resume: bool = False):
    live = LiveSession.open(str(cell), str(session), resume=resume, progress=progress)
    if isinstance(progress, Hook):
        progress.live = live
    with live:
        try:
            result, _ = live.run()
            return live, result, None
        except KeyboardInterrupt:
            live.interrupted()
            return live, None, KeyboardInterrupt
        except (ControllerFault, EmergencyStop) as exc:
            live.aborted(exc)
            return live, None, exc


def during_next_move(what):
    """An action that makes ``what(live)`` happen in the wait for the next move, right after the
    wait's first status poll: Ctrl-C or a fault in mid-motion. (Hooked on the poll, not on the
    sleep between polls: a slow machine renders the next frame for so long that the arm is in
    position at the first poll, and no sleep comes.)"""

    def action(live):
        controller = live.controller

        def wait_in_position(*args, **kwargs):
            del controller.wait_in_position              # back to the class's method

            def status(*a, **k):
                del controller.status
                st = controller.status(*a, **k)
                what(live)
                return st

            controller.status = status
            return controller.wait_in_position(*args, **kwargs)

        controller.wait_in_position = wait_in_position

    return action


def ctrl_c(live):
    raise KeyboardInterrupt


def frame_steps(session: Path) -> Counter:
    """How many frames each pose got, over all runs of the session."""
    events = SessionReader(session).events
    return Counter(e["meta"]["step"].rsplit("/", 1)[0] for e in events if e["kind"] == "frame")


# The tests that read ``calibrated`` run on one xdist worker (make test), which records it once.
ON_CALIBRATED = pytest.mark.xdist_group("e2e_calibrated")


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory, small_cell, at_half_resolution):
    """One calibration interrupted during the sphere sweep, then resumed to the end (the ideal
    cell's camera at half resolution)."""
    tmp = tmp_path_factory.mktemp("e2e")
    cell = at_half_resolution(small_cell(tmp))
    sphere_points = load_yaml(cell)["routine"]["sphere"]["points"]
    session = tmp / "session"
    live1, result1, stop1 = run_live(cell, session,
                                     Hook("sphere", sphere_points // 2, during_next_move(ctrl_c)))
    assert stop1 is KeyboardInterrupt and result1 is None
    frames_before = frame_steps(session)
    live2, result2, stop2 = run_live(cell, session, Progress(quiet=True), resume=True)
    assert stop2 is None
    return {"cell": cell, "session": session, "result": result2, "world": live2.sim.world,
            "frames_before": frames_before, "tmp": tmp, "sphere_points": sphere_points}


@ON_CALIBRATED
def test_resume_repeats_no_finished_pose_and_loses_none(calibrated):
    session = calibrated["session"]
    events = SessionReader(session).events
    kinds = [e["kind"] for e in events]
    assert kinds.count("run_start") == 2
    assert INTERRUPTED in kinds and kinds[-1] == COMPLETED
    observations = [e["payload"] for e in events if e["kind"] == "observation"]
    keys = [(o["step"], o["label"]) for o in observations]
    assert len(keys) == len(set(keys)), "a finished pose was measured twice"
    second_run = [i for i, e in enumerate(events) if e["kind"] == "run_start"][1]
    done_in_run1 = {(e["payload"]["step"], e["payload"]["label"]) for e in events[:second_run]
                    if e["kind"] == "observation"}
    assert len(done_in_run1) >= calibrated["sphere_points"] // 2
    # The Ctrl-C came while the arm moved to the next sphere pose: the stop says so, and that
    # pose, never measured, is measured in the resumed run.
    ops = [e for e in events[:second_run] if e["kind"] == "controller"]
    assert ops[-1]["op"] == "stop" and ops[-1]["request"] == {"reason": "interrupt"}
    assert ops[-2]["op"] == "status" and ops[-3]["op"] in ("status", "move")
    before = calibrated["frames_before"]
    after = frame_steps(session)
    for step_label, n in before.items():
        step, label = step_label.split("/", 1)
        if (step, label) in done_in_run1:
            assert after[step_label] == n, f"{step_label} was captured again after resuming"
    interrupted_pose = [k for k in keys if k not in done_in_run1 and k[0] == "sphere"][0]
    assert f"{interrupted_pose[0]}/{interrupted_pose[1]}" not in before
    sphere_obs = [k for k in keys if k[0] == "sphere"]
    data = calibrated["result"].to_dict()
    assert len(sphere_obs) == data["poses"]["sphere_planned"]


@ON_CALIBRATED
def test_hand_eye_and_board_rotation_recovered(calibrated):
    world = calibrated["world"]
    data = calibrated["result"].to_dict()
    T_cam_flange = np.linalg.inv(world.T_flange_cam)
    p_cam_end_true = T_cam_flange[:3, 3]
    p_cam_end = np.array(data["hand_eye"]["p_cam_end_mm"])
    err = world.T_flange_cam[:3, :3] @ (p_cam_end - p_cam_end_true)  # in the flange frame
    # The method takes the last link from the nominal model (d6 along the flange axis, a6 = 0
    # across it), so the simulated errors of those two bound what it can get right; the
    # measured sweeps add sampling error on top.
    d6_error, a6_error = world.error_set[5, 1], world.error_set[5, 2]
    assert abs(err[0]) < abs(a6_error) + 0.1      # a6 lies along x6
    assert abs(err[1]) < 0.1
    assert abs(err[2]) < abs(d6_error) + 0.1      # d6 along z6
    # Board yaw: the level rotation of the board about base Z.
    yaw_true = np.degrees(np.arctan2(world.T_base_board[1, 0], world.T_base_board[0, 0]))
    assert abs(data["board_frame"]["yaw_deg"] - yaw_true) < 0.15


@ON_CALIBRATED
def test_identification_reaches_the_noise_floor(calibrated):
    """Held-out error within 2x of what a fit with the exact error structure reaches from the
    same poses and the same measurement noise."""
    result = calibrated["result"]
    world = calibrated["world"]
    ident = result.identification
    data = result.to_dict()
    session = calibrated["session"]
    obs = {(e["payload"]["step"], e["payload"]["label"]): e["payload"]
           for e in SessionReader(session).events if e["kind"] == "observation"}
    rows = [obs[("centre", "centre")]] + [o for k, o in obs.items() if k[0] == "sphere" and o["ok"]]
    q = np.deg2rad([o["q_read_deg"] for o in rows])
    # The measured points of the run, and the truth at the same poses.
    _, p_true = fk(world.true_robot.params, q)
    p_cam_end = np.array(data["hand_eye"]["p_cam_end_mm"])
    R = np.array(data["board_frame"]["R_base_board"])
    m = to_base_axes(end_points_in_board(np.array([o["T_board_cam"] for o in rows]), p_cam_end), R)
    # Measurement noise of the run: what is left after the best rigid alignment to the truth.
    rot, _ = Rotation.align_vectors(m - m.mean(0), p_true - p_true.mean(0))
    e = m - m.mean(0) - rot.apply(p_true - p_true.mean(0))
    sigma = np.sqrt(np.mean(e**2, axis=0))
    rng = np.random.default_rng(5)
    floors = []
    for _ in range(3):
        m_syn = p_true + rng.normal(0, sigma, p_true.shape)
        syn = identify(world.robot, q, m_syn,
                       IdentifySettings(frame_rotation=data["identification"]["solver"]["frame_rotation"]),
                       centre=0, holdout_index=ident.holdout_index)
        floors.append(syn.stats["after"]["holdout"]["mean"])
    floor = float(np.mean(floors))
    held_out = data["identification"]["statistics_mm"]["after"]["holdout"]["mean"]
    before = data["identification"]["statistics_mm"]["before"]["holdout"]["mean"]
    assert held_out < before, "the identified model must beat the nominal one on held-out points"
    assert held_out <= 2.0 * floor, f"held-out {held_out:.4f} mm vs floor {floor:.4f} mm"
    assert data["verification"]["after_mm"]["mean"] < data["verification"]["before_mm"]["mean"]


@pytest.mark.long_run
@pytest.mark.parametrize("what", ["fault", "estop"])
def test_fault_and_estop_mid_sweep_stop_cleanly(tmp_path, what, small_cell):
    cell = small_cell(tmp_path)
    session = tmp_path / "session"

    def trip(live):
        arm = live.sim.world.arm
        arm.sim_inject_fault(17) if what == "fault" else arm.sim_press_estop()

    # Tripped while the arm moves to the third joint-6 pose: wait_in_position sees it.
    live, result, stop = run_live(cell, session, Hook("hand_eye_joint6", 2, during_next_move(trip)))
    assert result is None
    assert isinstance(stop, ControllerFault if what == "fault" else EmergencyStop)
    events = SessionReader(session).events  # the session reads back whole
    assert events[-1]["kind"] == ABORTED
    assert events[-1]["payload"]["error"] == type(stop).__name__
    ops = [e["op"] for e in events if e["kind"] == "controller"]
    assert ops[-1] == "stop", "the arm must be told to stop after the fault"
    assert ops[-2] in ("status", "stop")  # the fault or e-stop was seen while waiting
    obs = [e["payload"] for e in events if e["kind"] == "observation"]
    assert [o["step"] for o in obs][:3] == ["start", "hand_eye_joint6", "hand_eye_joint6"]
    # The recording of an aborted run replays to the same stop.
    assert replay_cli.main([str(session), "--out", str(tmp_path / "r"), "--quiet"]) == 0


@pytest.mark.xdist_group("realistic_run")
def test_realistic_cell_runs_and_reports_its_true_error(realistic_run, realistic_replay, completed_with_step0):
    """The realistic sim-edv6007 cell (every error source of a real cell at mid values): the
    routine calibrates the intrinsics itself (the cell gives no camera model), completes and
    replays byte for byte, and results.json carries the TRUE error against the simulated arm.
    No accuracy is asserted beyond sanity here (docs/benchmarks.md has the figures). The run
    and its replay are conftest.py's realistic_run and realistic_replay, shared with
    tests/test_run_summary.py."""
    session = realistic_run["session"]
    data = completed_with_step0(realistic_run)
    truth = data["truth"]
    src = truth["sources"]
    assert src["print"]["scale_x_pct"] == 0.25 and src["arm"]["gravity_compliance_deg"][1] == 0.0175
    for region in ("calibrated_region", "twice_region"):
        for model in ("nominal", "corrected"):
            s = truth[region][model]
            assert s["n"] == truth["configurations"] == 200
            assert 0.01 < s["mean_mm"] < 10.0 and s["mean_mm"] <= s["p95_mm"] <= s["max_mm"]
    # the nominal arm's error grows with the region (the geometric errors act through the lever arms)
    assert truth["twice_region"]["nominal"]["mean_mm"] > truth["calibrated_region"]["nominal"]["mean_mm"]
    for region in ("calibrated_region", "twice_region"):
        # approached from below at the mean position: the play and the scatter left out, so any
        # model scores better than from one move in any direction
        for model in ("nominal", "corrected"):
            u = truth[region]["unidirectional"][model]["any_flange_point"]
            assert u["n"] == 200 and u["mean_mm"] < truth[region][model]["any_flange_point"]["mean_mm"]
    # what the intrinsics calibration cannot model (the bent, scaled print, JPEG) shows in every
    # view: far above the 0.02 px of the ideal cell
    obs = [e["payload"] for e in SessionReader(session).events if e["kind"] == "observation"]
    rms = np.array([o["rms_px"] for o in obs if o["ok"]])
    assert np.median(rms) > 0.1
    report = (session / "results" / "report.md").read_text()
    assert "## True error (simulated cell)" in report
    out = realistic_replay["out"]
    assert realistic_replay["code"] == 0
    assert (out / RESULTS).read_bytes() == (session / "results" / RESULTS).read_bytes()


def test_realistic_cell_with_an_earlier_camera_model_is_said_and_goes_on(tmp_path, run_to_confirmation, small_cell):
    """Handed the camera file its images are off from (simulation.camera_error: focal +0.3 %,
    principal point 2 px, k1 -5 %, as after a casual earlier calibration), the realistic cell
    says so at the pre-flight camera check and goes on (its joint estimate refines the model:
    tests/test_routine_joint.py runs such a cell to the end); here it is stopped at the
    confirmation, past the pre-flight, before anything moves."""
    path = small_cell(tmp_path, "sim-edv6007.yaml")
    cell = yaml.safe_load(path.read_text())
    cell["camera"]["model"] = "cameras/sim-1080p-120.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False))
    said, moves = run_to_confirmation(path, tmp_path / "s")
    assert moves == 0
    assert any("camera model does not fit" in line for line in said), said
