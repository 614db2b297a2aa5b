"""benchmarks/real_image_sets.py's ViSP loader on files written the way ViSP writes them
(vpPoseVector::saveYAML, vpXmlParserCamera, the app's chessboard-data.txt): metres and
theta-u in, T_base_flange in mm out, and a malformed pose named by its file."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from real_image_sets import load_visp_franka  # noqa: E402

CAMERA_XML = """<?xml version="1.0"?>
<root>
  <camera>
    <name>Camera</name>
    <image_width>640</image_width>
    <image_height>480</image_height>
    <model>
      <type>perspectiveProjWithDistortion</type>
      <px>607.5</px>
      <py>607.25</py>
      <u0>323.5</u0>
      <v0>243.25</v0>
      <kud>-0</kud>
      <kdu>0</kdu>
    </model>
  </camera>
</root>
"""
POSES = [[0.335091, -0.0321497, 0.30857, -3.01226, 0.0236777, -0.451343],
         [0.4, 0.1, 0.25, 0.0, 0.5, 0.0]]


def _pose_yaml(v) -> str:
    return "rows: 6\ncols: 1\ndata: \n" + "".join(f"  - [{x}]\n" for x in v)


def _write_set(folder: Path, poses) -> None:
    (folder / "chessboard-data.txt").write_text("Chessboard\n9 x 6\nsquare size: 0.0236 m\n", encoding="utf-8")
    (folder / "franka_camera.xml").write_text(CAMERA_XML, encoding="utf-8")
    for k, v in enumerate(poses, start=1):
        cv2.imwrite(str(folder / f"franka_image-{k}.png"), np.zeros((480, 640), np.uint8))
        (folder / f"franka_pose_rPe_{k}.yaml").write_text(_pose_yaml(v), encoding="utf-8")


def test_visp_poses_are_metres_and_theta_u_of_the_end_effector_in_the_base(tmp_path):
    _write_set(tmp_path, POSES)
    s = load_visp_franka(tmp_path, "visp-franka-chessboard")
    assert [p.name for p in s.images] == ["franka_image-1.png", "franka_image-2.png"]
    assert s.target == {"type": "chessboard", "cols": 9, "rows": 6, "square_mm": pytest.approx(23.6)}
    assert s.camera is not None and s.camera["fx"] == 607.5 and s.camera["cy"] == 243.25
    assert s.camera["dist"] == [0.0] * 5
    for T, v in zip(s.T_base_flange, POSES, strict=True):
        np.testing.assert_allclose(T[:3, 3], 1000.0 * np.array(v[:3]), atol=1e-9)
        R, _ = cv2.Rodrigues(np.array(v[3:], float).reshape(3, 1))
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    # the second pose: 0.5 rad about y, no more
    np.testing.assert_allclose(np.rad2deg(np.arccos((np.trace(s.T_base_flange[1, :3, :3]) - 1) / 2)),
                               np.rad2deg(0.5), atol=1e-9)


def test_a_pose_file_that_is_not_a_6_vector_is_named(tmp_path):
    _write_set(tmp_path, [POSES[0], POSES[1][:5]])
    (tmp_path / "franka_pose_rPe_2.yaml").write_text(
        "rows: 5\ncols: 1\ndata: \n" + "".join(f"  - [{x}]\n" for x in POSES[1][:5]), encoding="utf-8")
    with pytest.raises(ValueError, match=r"franka_pose_rPe_2\.yaml: expected a 6 x 1 pose vector"):
        load_visp_franka(tmp_path, "visp-franka-chessboard")
