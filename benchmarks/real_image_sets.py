"""Loaders for public REAL hand-eye datasets: real cameras on real arms, images + flange poses.

    .venv/bin/python benchmarks/real_image_sets.py [--data DIR]   # lists what is there

The data are NOT in this repository (their licences, and a workplace rule: fetched data are never
committed). docs/real-datasets.md names each set's source repository, commit, path and licence
and gives the commands that extract it into ``<data>/<set-name>/``, the folder this module reads.

``load(name, data_dir)`` converts each set's own pose convention (metres, quaternions, row-major
matrices, ...) into one: ``T_base_flange``, (V, 4, 4) in mm, mapping points in the robot's
flange (tool) frame to the robot base frame. "Flange" is the frame the set's robot reported,
which may sit at a fixed offset from the mechanical flange (a TCP); a hand-eye calibration
absorbs that offset, so it changes nothing here. The conversions were checked by hand-eye
consistency (benchmarks/real_images.py: OpenCV's closed forms agree and the held-out views'
corners are predicted from their flange poses to a few pixels; with the inverse pose they are
not).

The target dict is the board spec armcal's benchmarks read:
``{"type": "charuco", "squares_x", "squares_y", "square_mm", "marker_mm", "dictionary",
"legacy_pattern"}``, ``{"type": "chessboard", "cols", "rows", "square_mm"}`` (INNER corners,
cols along the board's long side) or ``{"type": "circles", "cols", "rows", "spacing_mm",
"diameter_mm", "origin_diameter_mm", "symmetric", "origin"}``.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

DEFAULT_DATA = Path(os.environ.get("ARMCAL_REAL_DATA", Path(__file__).resolve().parent.parent / ".cache" / "real-data"))
"""Where the extracted sets live: $ARMCAL_REAL_DATA, else .cache/real-data in the repository
(ignored by git)."""


@dataclass
class RealSet:
    name: str
    setup: str                 # "eye-in-hand" | "eye-to-hand"
    images: list[Path]
    T_base_flange: np.ndarray  # (V, 4, 4), mm, maps flange-frame points to base-frame points
    target: dict
    camera: dict | None        # {"width", "height", "fx", "fy", "cx", "cy", "dist": [...]} if given
    source: dict               # repo, commit, path, licence
    notes: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# pose conversions

def quat_xyzw_to_matrix(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """Rotation matrix of a Hamilton unit quaternion given scalar-last (ROS, Eigen's coeffs())."""
    q = np.array([qw, qx, qy, qz], dtype=float)
    n = np.linalg.norm(q)
    if not 0.9 < n < 1.1:
        raise ValueError(f"quaternion norm {n:.4f} is far from 1")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rigid(R: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t_mm
    return T


def orthonormalised(T: np.ndarray, what: str) -> np.ndarray:
    """Check a 4x4 is a rigid transform to file precision and return it with an exact rotation."""
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-4 or abs(np.linalg.det(R) - 1) > 1e-4 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{what}: not a rigid transform (|R^T R - I| = {err:.2e})")
    U, _, Vt = np.linalg.svd(R)
    out = T.copy()
    out[:3, :3] = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return out


def _yaml(path: Path):
    with open(path, encoding="utf-8") as f:
        return yaml.safe_load(f)


def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if im is None:
        raise ValueError(f"{path}: not a readable image")
    return int(im.shape[1]), int(im.shape[0])


# ---------------------------------------------------------------------------------------------
# ROS-Industrial robot_cal_tools (rct_examples/data): one YAML per pose, x y z (m) + qx qy qz qw

RCT_SOURCE = {"repo": "Jmeyer1292/robot_cal_tools (ROS-Industrial's robot_cal_tools under its author's name)",
              "commit": "2089a06d11b13323cf6c358a89524231801e5b06", "licence": "Apache-2.0 (LICENSE)"}
RCT_DICTIONARIES = {0: "DICT_4X4_50", 1: "DICT_4X4_100", 2: "DICT_4X4_250", 3: "DICT_4X4_1000",
                    4: "DICT_5X5_50", 5: "DICT_5X5_100", 6: "DICT_5X5_250", 7: "DICT_5X5_1000",
                    8: "DICT_6X6_50", 9: "DICT_6X6_100", 10: "DICT_6X6_250", 11: "DICT_6X6_1000"}


def _rct_views(folder: Path) -> tuple[list[Path], np.ndarray]:
    """cal_data.yaml lists {image, pose} pairs; a pose is the tool0 frame in base_link (ROS TF
    'base_link -> tool0': x, y, z in metres, Hamilton quaternion qx qy qz qw), i.e. T_base_tool0."""
    images, poses = [], []
    entries = _yaml(folder / "cal_data.yaml")
    entries = sorted(entries, key=lambda e: int(Path(e["image"]).stem))
    for e in entries:
        p = _yaml(folder / e["pose"])
        R = quat_xyzw_to_matrix(p["qx"], p["qy"], p["qz"], p["qw"])
        poses.append(rigid(R, 1000.0 * np.array([p["x"], p["y"], p["z"]], dtype=float)))
        images.append(folder / e["image"])
    return images, np.array(poses)


def _rct_camera(folder: Path, image: Path) -> dict:
    intr = _yaml(folder / "camera_intr_calibrated.yaml")["intrinsics"]
    w, h = _image_size(image)
    # rct's camera model is a pinhole with no distortion (it expects undistorted images).
    return {"width": w, "height": h, "fx": float(intr["fx"]), "fy": float(intr["fy"]),
            "cx": float(intr["cx"]), "cy": float(intr["cy"]), "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}


def load_rct_charuco(folder: Path, name: str) -> RealSet:
    images, T = _rct_views(folder)
    tf = _yaml(folder / "target.yaml")["target_finder"]
    # rct builds cv::aruco::CharucoBoard::create(cols, rows, ...): squaresX = cols, squaresY = rows,
    # with the OpenCV of its day (before 4.6), i.e. the legacy layout; with 7 rows (odd) the legacy
    # and the current layouts are the same board.
    target = {"type": "charuco", "squares_x": int(tf["cols"]), "squares_y": int(tf["rows"]),
              "square_mm": 1000.0 * float(tf["chessboard_dim"]), "marker_mm": 1000.0 * float(tf["aruco_marker_dim"]),
              "dictionary": RCT_DICTIONARIES[int(tf["dictionary"])], "legacy_pattern": True}
    return RealSet(
        name=name, setup="eye-to-hand", images=images, T_base_flange=T, target=target,
        camera=_rct_camera(folder, images[0]),
        source=dict(RCT_SOURCE, path="rct_examples/data/test_set_charuco"),
        notes=["ABB arm holding the ChArUco board, camera fixed in the cell (static_camera_example.launch)",
               "intrinsics: camera_intr_calibrated.yaml, pinhole without distortion"])


def load_rct_circles(folder: Path, name: str) -> RealSet:
    images, T = _rct_views(folder)
    tf = _yaml(folder / "target.yaml")["target_finder"]
    # target.yaml says 0.0254 m between dot centres; the print itself reads "20 mm between dots".
    # The robot's translations decide for 25.4 mm, or rather ~24.9 (benchmarks/real_images.py
    # --check-conventions, --scale-sweep; docs/real-datasets.md). The stated 25.4 mm is kept.
    # The print's own legend: dots of 10 mm, 20 mm apart, the origin dot 20 mm (in the 15 views
    # the dots' blobs measure 0.45-0.55 x their spacing, the origin dot's 1.8-2.35 x theirs),
    # scaled to the stated spacing: only the ratios matter to a detector.
    spacing_mm = 1000.0 * float(tf["spacing"])
    target = {"type": "circles", "cols": int(tf["cols"]), "rows": int(tf["rows"]),
              "spacing_mm": spacing_mm, "diameter_mm": 0.5 * spacing_mm, "origin_diameter_mm": spacing_mm,
              "symmetric": True, "origin": "large dot = (0, 0); x along its row, y along its column"}
    return RealSet(
        name=name, setup="eye-in-hand", images=images, T_base_flange=T, target=target,
        camera=_rct_camera(folder, images[0]),
        source=dict(RCT_SOURCE, path="rct_examples/data/test_set_10x10"),
        notes=["640x480 camera on the wrist looking down at a 10x10 dot grid with one large dot",
               "intrinsics: camera_intr_calibrated.yaml, pinhole without distortion"])


# ---------------------------------------------------------------------------------------------
# kvasios/franka-handeye: data/captured-data/pose_NN/{image.png, data.json}

FRANKA_SOURCE = {"repo": "kvasios/franka-handeye", "commit": "0b9fe295adc20d3a147957f7d496f707aef46a32",
                 "path": "data/captured-data, config/calibration_board_parameters.yaml",
                 "licence": "MIT (declared in pyproject.toml; the repository has no LICENSE file)"}


def load_franka(folder: Path, name: str) -> RealSet:
    images, poses, cams = [], [], []
    for d in sorted((folder / "data" / "captured-data").glob("pose_*")):
        meta = json.loads((d / "data.json").read_text(encoding="utf-8"))
        # O_T_EE: libfranka's end-effector pose in the base frame. libfranka stores it column-major;
        # this file holds it ROW-major (translation at [3], [7], [11], last row 0 0 0 1), metres.
        M = np.array(meta["O_T_EE"], dtype=float).reshape(4, 4)
        M[:3, 3] *= 1000.0
        poses.append(orthonormalised(M, str(d / "data.json")))
        images.append(d / "image.png")
        K = np.array(meta["camera_intrinsics"], dtype=float)
        cams.append((K[0, 0], K[1, 1], K[0, 2], K[1, 2], *meta["dist_coeffs"]))
    if len(set(cams)) != 1:
        raise ValueError(f"{folder}: the views disagree on the camera intrinsics")
    fx, fy, cx, cy, *dist = cams[0]
    w, h = _image_size(images[0])
    board = _yaml(folder / "config" / "calibration_board_parameters.yaml")
    sx, sy = board["board_size"]
    # franka_handeye/detector.py: cv2.aruco.CharucoBoard((5, 7), ...) with DICT_6X6_250 and the
    # OpenCV >= 4.8 API (current layout; 7 rows: the same as the legacy one).
    target = {"type": "charuco", "squares_x": int(sx), "squares_y": int(sy),
              "square_mm": 1000.0 * float(board["square_length"]), "marker_mm": 1000.0 * float(board["marker_length"]),
              "dictionary": "DICT_6X6_250", "legacy_pattern": False}
    return RealSet(
        name=name, setup="eye-in-hand", images=images, T_base_flange=np.array(poses), target=target,
        camera={"width": w, "height": h, "fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": list(dist)},
        source=FRANKA_SOURCE,
        notes=["Franka arm with a RealSense colour camera on the hand; intrinsics are the RealSense's "
               "factory values stored with each view",
               "the saved images carry the capture tool's drawn pose axes over the board's origin corner",
               "poses are O_T_EE (the configured end-effector frame), a fixed offset from the flange"])


# ---------------------------------------------------------------------------------------------
# ihtishamaliktk/RWHE-Calib (Ali et al., Sensors 2019): Datasets/kuka_N/, RobotPosesVec.txt

RWHE_SOURCE = {"repo": "ihtishamaliktk/RWHE-Calib", "commit": "610a412fdfe32850cc619359f121a2b063563a3e",
               "licence": "NONE: the repository has no licence file (README: 'open-access data', cite the "
                          "paper); not redistributable, use locally only"}
RWHE_TARGETS = {
    # inner corners found by findChessboardCornersSBWithMeta; square sizes from squaresize.txt
    "kuka_1": {"type": "chessboard", "cols": 28, "rows": 17, "square_mm": 20.0},
    "kuka_2": {"type": "chessboard", "cols": 24, "rows": 17, "square_mm": 15.0},
    # a ChArUco print (12 x 9 squares, 54 markers of DICT_5X5_100, ids 0-53), 60 mm squares per
    # sqauresize.txt; the marker side is not given: 45.8 +- 0.6 mm in the images (the marker
    # outlines mapped through each view's corner homography), taken as 45 mm, 0.75 of a square.
    # It only guides ChArUco's corner interpolation; the corners themselves are refined in the image.
    "kuka_3": {"type": "charuco", "squares_x": 12, "squares_y": 9, "square_mm": 60.0, "marker_mm": 45.0,
               "dictionary": "DICT_5X5_100", "legacy_pattern": False},
}


def load_rwhe(folder: Path, name: str, which: str) -> RealSet:
    """RobotPosesVec.txt: one pose per line, 16 numbers, a row-major 4x4 T_base_tcp in metres (the
    repository's main.m reads it as tcpPoseInBaseCoords); line k pairs with the k-th image."""
    rows = np.loadtxt(folder / "RobotPosesVec.txt", ndmin=2)
    poses = []
    for k, r in enumerate(rows):
        M = r.reshape(4, 4).copy()
        M[:3, 3] *= 1000.0
        poses.append(orthonormalised(M, f"{folder / 'RobotPosesVec.txt'} line {k + 1}"))
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".png", ".bmp"))
    if len(images) != len(poses):
        raise ValueError(f"{folder}: {len(images)} images but {len(poses)} poses")
    return RealSet(
        name=name, setup="eye-in-hand", images=images, T_base_flange=np.array(poses), target=RWHE_TARGETS[which],
        camera=None, source=dict(RWHE_SOURCE, path=f"Datasets/{which}"),
        notes=["KUKA arm, camera on the flange; no intrinsics given (the paper calibrates them from the same images)"])


# ---------------------------------------------------------------------------------------------
# lagadic/visp (ViSP): apps/calibration/hand-eye/data-eye-in-hand, franka_image-N.png +
# franka_pose_rPe_N.yaml

VISP_SOURCE = {"repo": "lagadic/visp", "commit": "efb30f05ad48e06db9bfd9537203edbe79fcadc3",
               "path": "apps/calibration/hand-eye/data-eye-in-hand",
               "licence": "GPL-2.0-or-later (the repository's LICENSE.txt; ViSP is also sold under a "
                          "professional licence)"}


def _visp_pose_vector(path: Path) -> np.ndarray:
    """A vpPoseVector saved by vpPoseVector::saveYAML: rows 6, cols 1, data [tx ty tz tux tuy tuz],
    the translation in metres and the rotation as theta-u (a rotation vector) in radians. ViSP's
    rPe is the end-effector frame e expressed in the robot's reference frame r (the Franka's base,
    vpRobot::END_EFFECTOR_FRAME): T_r_e as it is, no inverse. Returns the 4x4 in mm."""
    import cv2

    doc = _yaml(path)
    v = np.array([float(np.ravel(x)[0]) for x in doc["data"]], dtype=float)
    if (int(doc["rows"]), int(doc["cols"])) != (6, 1) or v.shape != (6,):
        raise ValueError(f"{path}: expected a 6 x 1 pose vector, got rows {doc['rows']} cols {doc['cols']}")
    R, _ = cv2.Rodrigues(v[3:].reshape(3, 1))
    return rigid(R, 1000.0 * v[:3])


def _visp_camera(path: Path) -> dict:
    """vpXmlParserCamera's XML: px py u0 v0 and kud/kdu of the one-term radial model (0 here)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    cam = root.find("camera")
    if cam is None:
        raise ValueError(f"{path}: no <camera> element")
    model = cam.find("model")
    if model is None:
        raise ValueError(f"{path}: no <camera><model> element")

    def num(node: ET.Element, tag: str) -> float:
        el = node.find(tag)
        if el is None or el.text is None:
            raise ValueError(f"{path}: <{tag}> is missing")
        return float(el.text)

    if num(model, "kud") != 0.0 or num(model, "kdu") != 0.0:
        raise ValueError(f"{path}: a non-zero kud/kdu (ViSP's radial model) is not converted")
    return {"width": int(num(cam, "image_width")), "height": int(num(cam, "image_height")),
            "fx": num(model, "px"), "fy": num(model, "py"), "cx": num(model, "u0"), "cy": num(model, "v0"),
            "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}


def load_visp_franka(folder: Path, name: str) -> RealSet:
    """ViSP's eye-in-hand sample, recorded by its visp-acquire-franka-calib-data app: a Franka
    with a camera on the hand over a 9 x 6 (inner corners) chessboard of 23.6 mm squares
    (chessboard-data.txt); view N is franka_image-N.png with franka_pose_rPe_N.yaml."""
    images = sorted(folder.glob("franka_image-*.png"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    poses = []
    for im in images:
        k = im.stem.rsplit("-", 1)[1]
        pose_file = folder / f"franka_pose_rPe_{k}.yaml"
        if not pose_file.exists():
            raise FileNotFoundError(f"{pose_file}: missing, the pose of {im.name}")
        poses.append(_visp_pose_vector(pose_file))
    spec = (folder / "chessboard-data.txt").read_text(encoding="utf-8").split("\n")
    # "Chessboard" / "9 x 6" / "square size: 0.0236 m"
    cols, rows = (int(x) for x in spec[1].split("x"))
    square_m = float(spec[2].split(":")[1].split()[0])
    target = {"type": "chessboard", "cols": cols, "rows": rows, "square_mm": 1000.0 * square_m}
    return RealSet(
        name=name, setup="eye-in-hand", images=images, T_base_flange=np.array(poses), target=target,
        camera=_visp_camera(folder / "franka_camera.xml"), source=VISP_SOURCE,
        notes=["Franka arm with a 640 x 480 grey camera on the hand (ViSP's hand-eye tutorial data)",
               "intrinsics: franka_camera.xml, a pinhole without distortion (kud = kdu = 0)",
               "poses are rPe, the end-effector frame in the base frame, x y z (m) + theta-u (rad)"])


# ---------------------------------------------------------------------------------------------
# the registry

SETS: dict[str, tuple[str, Callable[[Path, str], RealSet]]] = {
    # name: (file that must exist in <data>/<name>/, loader)
    "rct-charuco-abb": ("cal_data.yaml", load_rct_charuco),
    "rct-circles-10x10": ("cal_data.yaml", load_rct_circles),
    "franka-charuco": ("config/calibration_board_parameters.yaml", load_franka),
    "rwhe-kuka1": ("RobotPosesVec.txt", lambda f, n: load_rwhe(f, n, "kuka_1")),
    "rwhe-kuka2": ("RobotPosesVec.txt", lambda f, n: load_rwhe(f, n, "kuka_2")),
    "rwhe-kuka3": ("RobotPosesVec.txt", lambda f, n: load_rwhe(f, n, "kuka_3")),
    "visp-franka-chessboard": ("chessboard-data.txt", load_visp_franka),
}


def available(data_dir: str | Path = DEFAULT_DATA) -> list[str]:
    """The registered sets whose folder under data_dir has been extracted."""
    data_dir = Path(data_dir)
    return [name for name, (marker, _) in SETS.items() if (data_dir / name / marker).exists()]


def load(name: str, data_dir: str | Path = DEFAULT_DATA) -> RealSet:
    if name not in SETS:
        raise KeyError(f"unknown set {name!r}; known: {', '.join(SETS)}")
    marker, loader = SETS[name]
    folder = Path(data_dir) / name
    if not (folder / marker).exists():
        raise FileNotFoundError(f"{folder / marker} is missing: extract the set first (docs/real-datasets.md)")
    s = loader(folder, name)
    missing = [p for p in s.images if not p.exists()]
    if missing:
        raise FileNotFoundError(f"{name}: {len(missing)} images missing, e.g. {missing[0]}")
    if s.T_base_flange.shape != (len(s.images), 4, 4):
        raise ValueError(f"{name}: {len(s.images)} images but poses of shape {s.T_base_flange.shape}")
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    args = ap.parse_args()
    names = available(args.data)
    print(f"# real hand-eye sets under {args.data}: {len(names)} of {len(SETS)} extracted")
    for name in SETS:
        if name not in names:
            print(f"{name}: not extracted (docs/real-datasets.md)")
            continue
        s = load(name, args.data)
        t = s.T_base_flange[:, :3, 3]
        spread = np.ptp(t, axis=0)
        print(f"{name}: {s.setup}, {len(s.images)} views, target {s.target['type']}, "
              f"intrinsics {'given' if s.camera else 'not given'}, flange travel "
              f"{spread[0]:.0f} x {spread[1]:.0f} x {spread[2]:.0f} mm; licence: {s.source['licence']}")


if __name__ == "__main__":
    main()
