"""The routine as typed stages (docs/architecture.md, "One `armcal run`, stage by stage"): every
stage returns a frozen result, no module of tools/routine sets attributes on another object or
reads one with a fallback, and the joint estimate's views come from explicit inputs.

Behaviour (byte-identical results, resume, replay) is the end-to-end tests' (test_routine_e2e.py,
test_replay.py); these are the structural rules the stages keep."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import armcal.tools.routine as routine_package
from armcal.tools.routine.board_frame_step import BoardFrameStage
from armcal.tools.routine.hand_eye_step import HandEyeStage
from armcal.tools.routine.identification_step import IdentificationStage
from armcal.tools.routine.intrinsics_step import IntrinsicsOutcome
from armcal.tools.routine.joint_step import JointStage, fitted_views
from armcal.tools.routine.observe import Observation
from armcal.tools.routine.replay import ReplayOutcome
from armcal.tools.routine.sphere_step import SphereStage
from armcal.tools.routine.state import RoutineState
from armcal.tools.routine.verify_step import VerificationStage

ROUTINE_DIR = Path(routine_package.__file__).parent
STAGE_RESULTS = (RoutineState, IntrinsicsOutcome, HandEyeStage, BoardFrameStage, SphereStage,
                 IdentificationStage, JointStage, VerificationStage, ReplayOutcome)


def _hidden_state(path: Path) -> list[str]:
    """Where ``path`` assigns an attribute of anything but ``self`` (``routine.camera_model =``,
    ``best.source +=``, ``self.plan_robot.limits =``), calls ``setattr``, or reads an attribute
    with a fallback (``getattr(x, "name", default)``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        for target in targets:
            for sub in ast.walk(target):
                if (isinstance(sub, ast.Attribute) and isinstance(sub.ctx, ast.Store)
                        and not (isinstance(sub.value, ast.Name) and sub.value.id == "self")):
                    out.append(f"{path.name}:{node.lineno}: sets {ast.unparse(sub)}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id == "setattr" or (node.func.id == "getattr" and len(node.args) == 3):
                out.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return out


def test_no_routine_module_sets_or_guesses_another_objects_attributes():
    modules = sorted(ROUTINE_DIR.glob("*.py"))
    assert len(modules) >= 20          # the stage modules are there to be checked
    found = [hit for path in modules for hit in _hidden_state(path)]
    assert not found, found


def test_the_rule_catches_what_it_is_for(tmp_path):
    source = tmp_path / "step.py"
    source.write_text("def step(routine, best):\n"
                      "    routine.camera_model = 1\n"
                      "    best.source += 'x'\n"
                      "    self.plan_robot.limits = 2\n"
                      "    views = getattr(routine, 'intrinsics_views', [])\n"
                      "    self.fine = views\n")
    assert [hit.split(": ", 1)[1] for hit in _hidden_state(source)] == [
        "sets routine.camera_model", "sets best.source", "sets self.plan_robot.limits",
        "getattr(routine, 'intrinsics_views', [])"]


@pytest.mark.parametrize("cls", STAGE_RESULTS, ids=lambda c: c.__name__)
def test_every_stage_result_is_frozen(cls):
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen    # type: ignore[attr-defined]


def test_a_frozen_state_refuses_a_stage_that_would_change_it():
    obs = _observation("start", "start", ok=True, corners=8)
    state = RoutineState(np.zeros(6), obs, camera_model=None, measure=lambda gray: None,
                         mount_guess_T_flange_cam=np.eye(4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.camera_model = "another"      # type: ignore[misc]


def _observation(step: str, label: str, *, ok: bool, corners: int, q0_deg: float = 0.0) -> Observation:
    ids = np.array([[1 + k // 5, 1 + k % 5] for k in range(corners)], int).reshape(-1, 2)
    return Observation(step, label, np.full(6, q0_deg), np.full(6, q0_deg), ok,
                       np.eye(4) if ok else None, 0.1, corners, "" if ok else "not decoded", [0],
                       ids, np.full((corners, 2), 100.0))


class _Detection:
    def __init__(self, ok: bool, corners: int):
        self.ok = ok
        self.ids = np.array([[1, 1 + k] for k in range(corners)], int).reshape(-1, 2)
        self.pixels = np.full((corners, 2), 50.0)


def test_the_joint_estimate_fits_the_views_it_is_given_in_the_order_made():
    """Step 0's views first, then the fitted steps' observations in order; a view without
    enough corners, a verification view and a pose taken over twice (resume) stay out."""
    intrinsics = [("v0", np.full(6, 0.1), _Detection(True, 8)),
                  ("v1", np.full(6, 0.2), _Detection(False, 0)),
                  ("v2", np.full(6, 0.3), _Detection(True, 3))]
    observations = [_observation("start", "start", ok=True, corners=8, q0_deg=1.0),
                    _observation("hand_eye_joint6", "a", ok=True, corners=8, q0_deg=2.0),
                    _observation("hand_eye_joint6", "a", ok=True, corners=8, q0_deg=2.0),
                    _observation("sphere", "s1", ok=False, corners=0),
                    _observation("verify", "f1", ok=True, corners=8),
                    _observation("sphere", "s2", ok=True, corners=7, q0_deg=3.0)]
    data, labels = fitted_views(intrinsics, observations)
    assert labels == ["intrinsics/v0", "start/start", "hand_eye_joint6/a", "sphere/s2"]
    np.testing.assert_allclose(data.q[:, 0], [0.1, *np.deg2rad([1.0, 2.0, 3.0])])
    assert np.bincount(data.view).tolist() == [8, 8, 8, 7]
