"""Record a run on the simulated cell, replay it: identical results; divergence and cuts detected."""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest
import yaml

from armcal.cell_config.errors import ControllerFault, DriverTimeoutError, LimitViolation, ReplayDivergence
from armcal.drivers.cell import open_camera, open_controller, parse_cell, read_cell_data
from armcal.drivers.controller.base import RobotController
from armcal.drivers.session import SessionReader, SessionRecorder
from armcal.drivers.session import format as fmt
from armcal.drivers.session.replay import ReplayCamera, ReplayController, SessionReplayer
from armcal.drivers.sim.world import SimulatedWorld

POSES_DEG = [[0, 0, 0, 0, 0, 0], [4, -3, 2, 0, 5, -6], [-5, 2, -2, 3, -4, 8], [2, 4, 0, -3, 2, 10]]


class ArmController(RobotController):
    """Test controller: the simulator's SimulatedArm behind the RobotController chokepoint, no wire."""

    backend = "test-arm"

    def __init__(self, *, arm, **kw):
        super().__init__(**kw)
        self.arm = arm
        self.fail_next_read = False

    def _handshake(self):
        return {"arm": "simulated"}

    def _raw_read_joints(self, request):
        if self.fail_next_read:
            self.fail_next_read = False
            raise DriverTimeoutError("test-arm: no reply to read_joints within 0.2 s")
        return {"joints_deg": [float(v) for v in self.arm.read_joints_deg()]}

    def _raw_status(self, request):
        return self.arm.status().to_dict()

    def _raw_move(self, request):
        r = self.arm.command_move(request["joints_deg"], request["speed_deg_s"])
        return {"accepted": int(r) == 0, "result": int(r), "seq": self.arm.move_count}

    def _raw_stop(self, request):
        r = self.arm.command_stop()
        return {"accepted": True, "result": int(r)}


@pytest.fixture(scope="module")
def small_cell(tmp_path_factory):
    """The shipped simulated cell with a 320x180 camera (fast renders) and fast arm time."""
    data, source = read_cell_data("cells/sim-edv6007.yaml")
    cell = copy.deepcopy(data)
    d = tmp_path_factory.mktemp("cell")
    model = {"image_size": [320, 180], "camera_matrix": [[92.4, 0, 159.5], [0, 92.4, 89.5], [0, 0, 1]],
             "dist_coeffs": [-0.035, 0.0045, 0.0002, -0.0001, 0.0]}
    (d / "small.yaml").write_text(yaml.safe_dump(model))
    cell["camera"]["simulated_model"] = str(d / "small.yaml")
    cell["camera"]["settings"] = {"width": 320, "height": 180, "pixel_format": "GREY", "fps": 30,
                                  "exposure": None}
    cell["simulation"]["time_scale"] = 200.0
    cell["simulation"]["joint_noise_deg"] = 0.002
    cell = parse_cell(cell, source)
    world = SimulatedWorld.from_cell(cell)
    return cell, source, world.layout


def _live(cell, source, layout, recorder):
    world = SimulatedWorld.from_cell(cell, layout=layout)
    cam = open_camera(cell, world=world, recorder=recorder)
    ctrl = ArmController.from_cell(cell, robot=world.robot, recorder=recorder, arm=world.arm,
                                   poll_period_s=0.0005)
    return world, cam, ctrl


def _replay(cell, source, path, run=None):
    replayer = SessionReplayer(SessionReader(path), run=run)
    cam = open_camera(cell, replayer=replayer)
    ctrl = open_controller(cell, replayer=replayer, connect=False)
    return replayer, cam, ctrl


def routine(cam, ctrl, poses=POSES_DEG, recorder=None, out=None):
    """A miniature measurement sweep: what the real routine does per pose. Results are
    appended to ``out`` as they come, so a partial result survives an exception."""
    out = [] if out is None else out
    ctrl.connect()
    out.append(("q0", ctrl.read_joints().tolist()))
    for k, q in enumerate(poses):
        ctrl.move_joints(np.deg2rad(q), speed_fraction=1.0)
        st = ctrl.wait_in_position()
        settle = time.monotonic()
        frame = cam.capture(after_s=settle, step=f"pose/{k}")
        out.append(("status", st.to_dict()))
        out.append(("q", ctrl.read_joints().tolist()))
        out.append(("frame", frame.frame_number, frame.timestamp_s, frame.image.copy(), frame.settings))
        if recorder is not None:
            recorder.record_event("pose_done", {"pose": k})
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x[0] == y[0]
        if x[0] == "frame":
            assert x[1:3] == y[1:3] and x[4] == y[4]
            assert x[3].dtype == y[3].dtype and np.array_equal(x[3], y[3])
        else:
            assert x == y  # floats compared exactly


def test_record_then_replay_is_identical(small_cell, tmp_path):
    cell, source, layout = small_cell
    rec = SessionRecorder.create(tmp_path / "s", dict(cell.data), cell_path=source, fsync="never")
    world, cam, ctrl = _live(cell, source, layout, rec)
    live = routine(cam, ctrl, recorder=rec)
    rec.close()
    frames = [x for x in live if x[0] == "frame"]
    assert [f[1] for f in frames] == [0, 1, 2, 3]
    assert all(f[3].shape == (180, 320) for f in frames)
    assert not np.array_equal(frames[0][3], frames[1][3])  # the views differ as the arm moves

    replayer, rcam, rctrl = _replay(cell, source, tmp_path / "s")
    assert isinstance(rcam, ReplayCamera) and isinstance(rctrl, ReplayController)
    again = routine(rcam, rctrl)
    _same(live, again)
    assert replayer.at_end


def test_live_simulated_run_is_reproducible(small_cell, tmp_path):
    """Same cell, same poses: the simulated camera gives the same pixels in a new world."""
    cell, source, layout = small_cell
    a = routine(*_live(cell, source, layout, None)[1:])
    b = routine(*_live(cell, source, layout, None)[1:])
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if x[0] == "frame":
            assert np.array_equal(x[3], y[3])


@pytest.fixture
def recorded(small_cell, tmp_path):
    cell, source, layout = small_cell
    rec = SessionRecorder.create(tmp_path / "s", dict(cell.data), cell_path=source, fsync="never")
    live = routine(*_live(cell, source, layout, rec)[1:], recorder=rec)
    rec.close()
    return cell, source, tmp_path / "s", live


def test_divergent_target_detected(recorded):
    cell, source, path, _ = recorded
    _, cam, ctrl = _replay(cell, source, path)
    poses = copy.deepcopy(POSES_DEG)
    poses[2][0] += 0.5
    with pytest.raises(ReplayDivergence,
                       match=r"the recording has controller move .* the run asks for controller move") as e:
        routine(cam, ctrl, poses)
    assert e.value.expected["op"] == "move" and e.value.got["request"]["joints_deg"][0] == pytest.approx(-4.5)
    assert isinstance(e.value.seq, int)


def test_tolerance_for_last_bit_differences(recorded):
    cell, source, path, live = recorded
    poses = copy.deepcopy(POSES_DEG)
    poses[2][0] += 1e-9  # what another BLAS might make of the routine's arithmetic
    with pytest.raises(ReplayDivergence):
        routine(*_replay(cell, source, path)[1:], poses)
    replayer = SessionReplayer(SessionReader(path), atol=1e-6)
    cam = open_camera(cell, replayer=replayer)
    ctrl = open_controller(cell, replayer=replayer, connect=False)
    _same(live, routine(cam, ctrl, poses))
    poses[2][0] += 1e-3
    replayer = SessionReplayer(SessionReader(path), atol=1e-6)
    with pytest.raises(ReplayDivergence):
        routine(open_camera(cell, replayer=replayer),
                open_controller(cell, replayer=replayer, connect=False), poses)


def test_divergent_capture_step_and_order_detected(recorded):
    cell, source, path, _ = recorded
    _, cam, ctrl = _replay(cell, source, path)
    ctrl.connect()
    ctrl.read_joints()
    with pytest.raises(ReplayDivergence, match=r"recording has controller status .* asks for a camera frame"):
        cam.capture(step="pose/0")  # captured before moving: out of order
    _, cam, ctrl = _replay(cell, source, path)
    ctrl.connect()
    ctrl.read_joints()
    ctrl.move_joints(np.deg2rad(POSES_DEG[0]), speed_fraction=1.0)
    ctrl.wait_in_position()
    with pytest.raises(ReplayDivergence,
                       match=r"camera frame \(step 'pose/0'\), the run asks for a camera frame \(step 'pose/9'\)"):
        cam.capture(step="pose/9")


def test_safety_checks_still_apply_in_replay(recorded):
    cell, source, path, _ = recorded
    _, cam, ctrl = _replay(cell, source, path)
    ctrl.connect()
    with pytest.raises(LimitViolation):
        ctrl.move_joints(np.deg2rad([0, 0, 0, 0, 0, 400]))


@pytest.mark.parametrize("cut", ["mid_line", "mid_image"])
def test_truncated_session_replays_up_to_its_cut(recorded, cut):
    cell, source, path, live = recorded
    reader = SessionReader(path)
    third_frame = reader.frames()[2]
    epath = path / fmt.EVENTS
    data = epath.read_bytes()
    lines = data.split(b"\n")
    # keep everything before the third frame event
    keep = b"".join(line + b"\n" for line in lines[:third_frame["seq"]])
    if cut == "mid_line":
        epath.write_bytes(keep + lines[third_frame["seq"]][:40])
    else:  # killed while the third PNG was being written: a partial tmp file, no event
        epath.write_bytes(keep)
        img = path / third_frame["image"]
        img.rename(path / fmt.IMAGES / f".{img.name}.tmp")
        tmp = path / fmt.IMAGES / f".{img.name}.tmp"
        tmp.write_bytes(tmp.read_bytes()[:100])
    replayer, cam, ctrl = _replay(cell, source, path)
    out = []
    with pytest.raises(ReplayDivergence, match="the recording ends") as e:
        routine(cam, ctrl, out=out)
    assert e.value.at_end
    frames_live = [x for x in live if x[0] == "frame"]
    frames_replayed = [x for x in out if x[0] == "frame"]
    assert len(frames_replayed) == 2
    for x, y in zip(frames_live[:2], frames_replayed, strict=True):   # the replay is the live run's start
        assert np.array_equal(x[3], y[3])


def test_errors_and_timeouts_replay_exactly(small_cell, tmp_path):
    cell, source, layout = small_cell
    rec = SessionRecorder.create(tmp_path / "s", dict(cell.data), cell_path=source, fsync="never")
    world, cam, ctrl = _live(cell, source, layout, rec)

    def faulty(cam, ctrl, inject):
        results = []
        ctrl.connect()
        ctrl.read_joints()
        if isinstance(ctrl, ArmController):
            ctrl.fail_next_read = True
        try:
            ctrl.read_joints()  # the raw op raises: recorded as an error reply
        except DriverTimeoutError as exc:
            results.append(("read failed", type(exc).__name__, str(exc)))
        # so slow (seconds of wall time even at the cell's 200x time scale) that no stall of a
        # loaded machine between the two calls lets it arrive: the wait always times out
        ctrl.move_joints(np.deg2rad(POSES_DEG[1]), speed_fraction=1e-4)
        try:
            ctrl.wait_in_position(timeout_s=0.0005)  # far too short: times out and stops the arm
        except DriverTimeoutError as exc:
            results.append(("timeout", str(exc)))
        results.append(("q", ctrl.read_joints().tolist()))
        ctrl.move_joints(np.deg2rad(POSES_DEG[2]), speed_fraction=1.0)
        inject()
        try:
            ctrl.wait_in_position()
        except ControllerFault as exc:
            results.append(("fault", str(exc), exc.code))
        return results

    live = faulty(cam, ctrl, lambda: world.arm.sim_inject_fault(42))
    rec.close()
    assert [r[0] for r in live] == ["read failed", "timeout", "q", "fault"] and live[3][2] == 42
    _, rcam, rctrl = _replay(cell, source, tmp_path / "s")
    again = faulty(rcam, rctrl, lambda: None)
    # the messages name the backend ("replay" vs "test-arm"); all else is identical
    assert [tuple(str(v).replace("replay:", "test-arm:") for v in r) for r in again] == \
        [tuple(str(v) for v in r) for r in live]
    assert again[3][2] == 42 and again[0] == live[0]  # same error type and message


def test_resume_appends_and_each_run_replays(small_cell, tmp_path):
    cell, source, layout = small_cell
    path = tmp_path / "s"
    rec = SessionRecorder.create(path, dict(cell.data), cell_path=source, fsync="never")
    first = routine(*_live(cell, source, layout, rec)[1:], poses=POSES_DEG[:2], recorder=rec)
    rec.close()  # interrupted after two poses
    rec = SessionRecorder.resume(path, fsync="never")
    _, cam, ctrl = _live(cell, source, layout, rec)
    assert cam.capture(step="check").frame_number == 2  # numbering continues across the resume
    second = routine(cam, ctrl, poses=POSES_DEG[2:], recorder=rec)
    rec.close()
    s = SessionReader(path)
    assert [r["resumed"] for r in s.runs()] == [False, True]
    assert len(s.of_kind("pose_done")) == 4

    _, rcam, rctrl = _replay(cell, source, path, run=0)
    _same(first, routine(rcam, rctrl, poses=POSES_DEG[:2]))
    replayer, rcam, rctrl = _replay(cell, source, path, run=1)
    rcam.capture(step="check")
    _same(second, routine(rcam, rctrl, poses=POSES_DEG[2:]))
    assert replayer.at_end


def test_modbus_cell_record_then_replay_is_identical(small_cell, tmp_path):
    """The simulated cell as `armcal run` drives it: the modbus_tcp backend over a real
    loopback server, the simulated camera; then the replay, with no server at all."""
    from armcal.drivers.sim.controller import start_sim_controller

    cell, source, layout = small_cell
    rec = SessionRecorder.create(tmp_path / "s", dict(cell.data), cell_path=source, fsync="motion")
    with start_sim_controller(cell, layout=layout, port=0) as sim:
        live_cell = sim.controller_cell(cell)
        cam = open_camera(live_cell, world=sim.world, recorder=rec)
        ctrl = open_controller(live_cell, recorder=rec, connect=False)
        try:
            live = routine(cam, ctrl, recorder=rec)
        finally:
            ctrl.close()
            cam.close()
    rec.close()
    assert ctrl.backend == "modbus_tcp"
    reader = SessionReader(tmp_path / "s")
    recorded_cell = parse_cell(*reader.materialise_cell(tmp_path / "offline"))
    replayer = SessionReplayer(reader)
    rcam = open_camera(recorded_cell, replayer=replayer)
    rctrl = open_controller(recorded_cell, replayer=replayer, connect=False)
    _same(live, routine(rcam, rctrl))
    assert replayer.at_end
