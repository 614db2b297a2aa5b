"""The mrcal half of benchmarks/mrcal_peer.py: a board calibration of one camera with mrcal.

    /usr/bin/python3 benchmarks/mrcal_side.py IN.npz OUT.npz

Runs under the Python that has mrcal (Debian's python3-mrcal) and imports nothing from
armcal. IN.npz (written by mrcal_peer.py) holds the detected corners as mrcal's
observations array and the seeds; OUT.npz gets mrcal's estimate and mrcal's own
projection_diff of every model in IN.npz's ``compare_*`` entries against the true one.

IN.npz keys:
    observations (F, H, W, 3): x, y px and weight (1 observed, -1 missing) of every inner
        corner of the board (H rows, W columns) in each frame.
    intrinsics_seed (9,): fx, fy, cx, cy, k1, k2, p1, p2, k3 (LENSMODEL_OPENCV5).
    frames_rt_toref_seed (F, 6): board -> camera (rotation vector rad, translation mm)
        from per-view PnP with the seed model.
    imagersize (2,): width, height. spacing_mm (): the board's square.
    intrinsics_true (9,): the camera the images were rendered with.
    compare_names (K,) str, compare_intrinsics (K, 9): other estimates to diff with mrcal's
        projection_diff against the truth.
    diff_range_mm (): range of the projection differences.
OUT.npz keys:
    intrinsics (9,), calobject_warp (2,) mm, frames_rt_toref (F, 6), rms_px () (RMS of
    the inlier corners' residual lengths), rms_reproj_error_px () (mrcal's own figure),
    outliers (), solve_time_s () (CPU), diff_names (K + 1,), diff_rms_px, diff_max_px (K + 1,),
    mrcal_version.

mrcal setup: the camera at the reference frame, the board moving (frames_rt_toref seeded
from PnP), then mrcal-calibrate-cameras' order: first the intrinsics core and the frames with
the distortion held at the seed, then everything with the board warp
(``do_optimize_calobject_warp=True``); mrcal's default regularisation in both, its outlier
rejection in the second only (in the first the seed's distortion would reject good corners).
"""

from __future__ import annotations

import sys
import time

import numpy as np


def _model(mrcal, intrinsics, imagersize):
    return mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV5", np.asarray(intrinsics, float)),
                             imagersize=np.asarray(imagersize, int))


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("mrcal")
    except Exception:                                                    # noqa: BLE001
        import subprocess

        p = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "python3-mrcal"],
                           capture_output=True, text=True)
        return p.stdout.strip() or "unknown"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: mrcal_side.py IN.npz OUT.npz", file=sys.stderr)
        return 2
    import mrcal

    src = np.load(argv[0], allow_pickle=False)
    obs = np.ascontiguousarray(src["observations"], dtype=float)
    F = obs.shape[0]
    intrinsics = np.ascontiguousarray(src["intrinsics_seed"], dtype=float).reshape(1, -1)
    frames = np.ascontiguousarray(src["frames_rt_toref_seed"], dtype=float)
    imagersize = np.asarray(src["imagersize"], dtype=np.int32).reshape(1, 2)
    spacing = float(src["spacing_mm"])
    indices = np.zeros((F, 3), dtype=np.int32)
    indices[:, 0] = np.arange(F)
    indices[:, 2] = -1
    warp = np.zeros(2)
    common = dict(extrinsics_rt_fromref=np.zeros((0, 6)), frames_rt_toref=frames,
                  points=None, observations_board=obs,
                  indices_frame_camintrinsics_camextrinsics=indices,
                  observations_point=None, indices_point_camintrinsics_camextrinsics=None,
                  lensmodel="LENSMODEL_OPENCV5", imagersizes=imagersize,
                  calibration_object_spacing=spacing, do_apply_regularization=True,
                  verbose=False)
    t0 = time.process_time()
    mrcal.optimize(intrinsics, calobject_warp=None, do_optimize_intrinsics_core=True,
                   do_optimize_intrinsics_distortions=False, do_optimize_extrinsics=False,
                   do_optimize_frames=True, do_optimize_calobject_warp=False,
                   do_apply_outlier_rejection=False, **common)
    stats = mrcal.optimize(intrinsics, calobject_warp=warp, do_optimize_intrinsics_core=True,
                           do_optimize_intrinsics_distortions=True, do_optimize_extrinsics=False,
                           do_optimize_frames=True, do_optimize_calobject_warp=True,
                           do_apply_outlier_rejection=True, **common)
    solve_time = time.process_time() - t0
    outliers = int(np.sum(obs[..., 2] < 0) - np.sum(src["observations"][..., 2] < 0))
    # RMS of the corner residual's length over the inliers (mrcal's own
    # rms_reproj_error__pixels is per coordinate and includes its regularisation terms)
    Hn, Wn = obs.shape[1:3]
    board = mrcal.ref_calibration_object(Wn, Hn, spacing, calobject_warp=warp)
    q = mrcal.project(mrcal.transform_point_rt(frames[:, None, None, :], board),
                      "LENSMODEL_OPENCV5", intrinsics[0])
    used = obs[..., 2] > 0
    e = q[used] - obs[..., :2][used]
    rms = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))

    r_range = float(src["diff_range_mm"])
    true = _model(mrcal, src["intrinsics_true"], imagersize[0])
    names = ["mrcal"] + [str(n) for n in src["compare_names"]]
    models = [intrinsics[0]] + [np.asarray(k, float) for k in src["compare_intrinsics"]]
    d_rms, d_max = [], []
    W, H = (int(v) for v in imagersize[0])
    for k in models:
        # the implied rotation fitted over the whole image (focus_radius larger than it)
        difflen, *_ = mrcal.projection_diff((true, _model(mrcal, k, imagersize[0])),
                                            gridn_width=64, gridn_height=36, distance=r_range,
                                            use_uncertainties=False, focus_radius=2 * max(W, H))
        d = np.asarray(difflen).ravel()
        d = d[np.isfinite(d)]
        d_rms.append(float(np.sqrt(np.mean(d * d))))
        d_max.append(float(d.max()))
    np.savez(argv[1], intrinsics=intrinsics[0], calobject_warp=warp, frames_rt_toref=frames,
             rms_px=rms,
             rms_reproj_error_px=float(stats["rms_reproj_error__pixels"]), outliers=outliers,
             solve_time_s=solve_time, diff_names=np.array(names),
             diff_rms_px=np.array(d_rms), diff_max_px=np.array(d_max),
             mrcal_version=_version())
    return 0


if __name__ == "__main__":
    sys.exit(main())
