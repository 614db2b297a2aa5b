"""Coded-board detector on rendered views: ids are right, or the detector says it failed.

Every check compares the detected corners with the renderer's ground truth (cv2.projectPoints
of the true pose): a corner given the wrong id lands a whole square away, so "all corners
within 0.25 px of their id's true projection" means no wrong id anywhere.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from armcal.calibration.vision.board import pack_windows
from armcal.calibration.vision.detect import DetectorParams, detect_board
from armcal.drivers.sim.render import orbit_view, render_view

CENTRE_MM = (570.0, 370.0, 0.0)   # middle of the default 57 x 37 board of 20 mm squares


def view(dist_mm, tilt_deg, azimuth_deg, roll_deg, target=CENTRE_MM):
    return orbit_view(target, dist_mm, tilt_deg, azimuth_deg, roll_deg)


def id_errors(det, layout, camera, T):
    """(N,) px distance of each detected corner from the true projection of its id."""
    pts = np.c_[det.ids[:, 1] * layout.square_mm, det.ids[:, 0] * layout.square_mm, np.zeros(len(det.ids))]
    return np.linalg.norm(det.pixels - camera.project(T, pts), axis=1)


# distance mm, tilt deg, azimuth deg, roll deg: rolls cover the full turn, tilts up to 45
POSES = [(300, 0, 0, 0), (250, 30, 40, 70), (400, 45, 200, 200), (200, 20, 120, 135),
         (450, 10, 0, 300), (350, 40, 300, 250), (220, 45, 60, 20), (300, 15, 160, 160)]


@pytest.fixture(scope="module")
def views(layout, camera):
    out = []
    for k, p in enumerate(POSES):
        T = view(*p)
        img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, vignetting=0.15,
                          rng=np.random.default_rng(k))
        out.append((p, T, img))
    return out


def test_window_codes_match_the_board_table(layout):
    m, n = layout.window
    codes = pack_windows(layout.bits, m, n)
    table = layout.window_table()
    for (r, c), code in np.ndenumerate(codes):
        assert table[int(code)] == (r, c)


@pytest.mark.parametrize("k", range(len(POSES)))
def test_decodes_every_pose_and_roll(views, layout, camera, k):
    pose, T, img = views[k]
    det = detect_board(img, layout)
    assert det.ok, (pose, det.reason)
    err = id_errors(det, layout, camera, T)
    assert err.max() < 0.25, (pose, err.max())
    assert np.median(err) < 0.06
    assert len(det.ids) >= 250
    assert det.diagnostics["bit_errors"] == []
    # the corners near the image centre are all there (the centre window needs them)
    c = camera.principal_point
    near = np.linalg.norm(det.pixels - c, axis=1) < 150
    assert near.sum() >= 20


def test_blur_noise_and_uneven_light(layout, camera):
    T = view(300, 25, 30, 45)
    img = render_view(layout, camera, T, blur_px=1.5, noise_sigma=5.0, vignetting=0.5,
                      exposure=0.7, rng=np.random.default_rng(7)).astype(np.float32)
    h, w = img.shape
    ramp = np.linspace(0.45, 1.0, w, dtype=np.float32)[None, :]     # light from one side
    img = np.clip(img * ramp, 0, 255).astype(np.uint8)
    det = detect_board(img, layout)
    assert det.ok, det.reason
    assert id_errors(det, layout, camera, T).max() < 0.35
    assert len(det.ids) > 300


def test_partial_occlusion(layout, camera):
    T = view(280, 20, 250, 110)
    img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(3))
    mask = np.zeros_like(img)
    cv2.circle(mask, (1060, 470), 130, 255, -1)                 # next to the centre
    cv2.rectangle(mask, (0, 700), (1919, 820), 255, -1)         # a cable across the view
    cv2.fillConvexPoly(mask, np.array([[1500, 0], [1919, 0], [1919, 500]]), 255)
    occluded = img.copy()
    occluded[mask > 0] = 90
    det = detect_board(occluded, layout)
    assert det.ok, det.reason
    assert id_errors(det, layout, camera, T).max() < 0.25
    grown = cv2.dilate(mask, np.ones((7, 7), np.uint8))
    u, v = np.round(det.pixels).astype(int).T
    assert not np.any(grown[v, u]), "a corner reported under the occluder"


def _flipped(layout, cells):
    bits = layout.bits.copy()
    for r, c in cells:
        bits[r, c] ^= 1
    return dataclasses.replace(layout, bits=bits)


def test_one_flipped_bit_is_reported_not_followed(layout, camera):
    """The print has a wrong bit near the centre: position still right, the bit reported."""
    T = view(300, 10, 0, 30)
    img = render_view(_flipped(layout, [(18, 28)]), camera, T, blur_px=0.6, noise_sigma=2.0,
                      rng=np.random.default_rng(5))
    det = detect_board(img, layout)
    assert det.ok, det.reason
    assert id_errors(det, layout, camera, T).max() < 0.25
    assert (18, 28) in det.diagnostics["bit_errors"]


@pytest.mark.parametrize("flips", [[(18, 28)], [(18, 28), (17, 25)], [(18, 27), (18, 29), (19, 30)]])
def test_small_view_with_wrong_bits_never_gives_a_wrong_position(layout, camera, flips):
    """Only about two windows visible and misread bits: either right or refused."""
    T = view(300, 0, 0, 0)
    img = render_view(_flipped(layout, flips), camera, T, noise_sigma=2.0, rng=np.random.default_rng(9))
    keep = np.zeros_like(img, bool)
    keep[400:680, 700:1230] = True                    # about 6 x 13 squares around the centre
    img[~keep] = 128
    det = detect_board(img, layout)
    if det.ok:
        assert id_errors(det, layout, camera, T).max() < 0.25
        assert set(map(tuple, det.diagnostics["bit_errors"])) <= set(flips)
    else:
        assert det.reason.startswith("board not decoded")


def test_mirror_image_is_refused(views, layout):
    """A mirrored board (wrong handedness) must not decode to some position."""
    _, _, img = views[1]
    det = detect_board(np.ascontiguousarray(img[:, ::-1]), layout)
    assert not det.ok
    assert det.ids.shape == (0, 2)


@pytest.mark.parametrize("fill", ["black", "white", "noise"])
def test_blank_images(layout, fill):
    rng = np.random.default_rng(0)
    img = {"black": np.zeros((1080, 1920), np.uint8), "white": np.full((1080, 1920), 255, np.uint8),
           "noise": rng.integers(0, 256, (1080, 1920)).astype(np.uint8)}[fill]
    det = detect_board(img, layout)
    assert not det.ok
    assert det.reason


def test_not_a_gray_image(layout):
    det = detect_board(np.zeros((10, 10, 3), np.uint8), layout)
    assert not det.ok and "gray" in det.reason


def test_centre_crop_reads_only_the_centre(views, layout, camera):
    """max_radius limits the grid (the centre-window measurement reads no more)."""
    _, T, img = views[0]
    full = detect_board(img, layout)
    near = detect_board(img, layout, DetectorParams(max_radius=8))
    assert near.ok
    assert len(near.ids) < len(full.ids) / 3
    assert id_errors(near, layout, camera, T).max() < 0.25


def test_two_layouts_of_one_shape_decode_as_themselves(layout, camera):
    """The window index belongs to its layout: a board of the same shape with other bits (its
    sequence from another primitive polynomial) never decodes against the first one's codes,
    also when a new layout object takes the place (and id) of one just freed."""
    import gc

    from armcal.calibration.vision.board import board_from_dict
    from armcal.cell_config import ROOT, load_yaml

    spec = load_yaml(ROOT / "boards" / "default.yaml")
    other = board_from_dict({**spec, "polynomial": [9, 5, 0]}, "other.yaml")
    assert other.bits.shape == layout.bits.shape and not np.array_equal(other.bits, layout.bits)
    T = view(300, 10, 30, 20)
    img_a = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(1))
    img_b = render_view(other, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(2))
    for _ in range(3):
        for board, img in ((layout, img_a), (other, img_b)):
            fresh = dataclasses.replace(board)          # a new object, often at a freed address
            det = detect_board(img, fresh)
            assert det.ok, det.reason
            assert id_errors(det, fresh, camera, T).max() < 0.25
            assert fresh.window_table() == {int(c): rc for rc, c in np.ndenumerate(pack_windows(board.bits, 4, 9))}
            del fresh, det
            gc.collect()
    assert not detect_board(img_b, layout).ok
    assert not detect_board(img_a, other).ok


def test_stranded_corners_are_removed_to_a_fixed_point():
    """A corner whose only support is itself unsupported goes too (one pass kept such a
    corner, and with it a wrong id)."""
    from armcal.calibration.vision.detect import _unsupported

    grid = np.full((7, 7, 2), np.nan)
    full = [(a, b) for a in range(1, 4) for b in range(1, 4)]          # a 3 x 3 block: supported
    chain = [(4, 3), (5, 3), (5, 4)]                                   # hangs off the block
    for a, b in full + chain:
        grid[a, b] = (10.0 * b, 10.0 * a)
    cells = np.array(full + chain)
    gone = _unsupported(grid, cells[:, 0], cells[:, 1])
    assert gone.tolist() == [False] * 9 + [True] * 3
    assert np.isnan(grid[5, 4, 0]) and not np.isnan(grid[3, 3, 0])


def sheared_lattice_candidates():
    """Candidates (detect._Candidates, downscaled px) of a strongly sheared view (the steps
    along j and i and the bright-diagonal angles of the tilted routine view where the coded
    board gave 4 wrong ids) and (N, 2) their (i, j): every corner of columns 0..11 of rows
    0..13, and an island of columns 13..16 in rows 4..9 beyond a column (12) with no
    candidate (the island's other sides out of the frame)."""
    from armcal.calibration.vision.detect import _Candidates

    v_j, v_i = np.array([11.45, -6.55]), np.array([11.3, 3.75])
    ij = np.array([(i, j) for i in range(14) for j in range(17) if j < 12 or (j > 12 and 4 <= i <= 9)])
    pts = (ij[:, 1:] * v_j + ij[:, :1] * v_i + [100.0, 250.0]).astype(np.float32)
    angle = np.where(ij.sum(1) % 2 == 0, np.radians(84.7), np.radians(-6.0)).astype(np.float32)
    strength = np.full(len(ij), 7000.0, np.float32)
    centre = pts[np.argmin(np.linalg.norm(ij - [7, 5], axis=1))].astype(np.float64)
    return _Candidates(pts, angle, strength, centre, 2, None), ij


def test_a_missing_column_gives_no_link_to_a_corner_that_is_not_a_neighbour():
    """Issue 20's 4 coded corners with a wrong id (docs/targets.md): where a column of
    corners has no candidate, the nearest corner of the right polarity in a corner's slot
    beyond it is the one a row over and two columns on (a knight's move), 25-30 deg off the
    corner's opposite link in a sheared view. The opposite-link test used to drop the
    shorter of two bent links -- the true one -- and keep the knight's move, and the grid
    could grow across it shifted by a row and a column. Now a bent pair loses both: every
    link joins two grid neighbours, and the grid's cells are one translation of (i, j)."""
    from scipy.spatial import cKDTree

    from armcal.calibration.vision.detect import link_candidates, link_grid

    cands, ij = sheared_lattice_candidates()
    params = DetectorParams()
    links = link_candidates(cands.pts, cands.angle, cands.strength, cKDTree(cands.pts), params)
    p, slot = np.nonzero(links >= 0)
    step = np.abs(ij[links[p, slot]] - ij[p]).sum(1)
    assert (step == 1).all(), f"{int((step != 1).sum() // 2)} links join corners that are not neighbours"
    present = {tuple(x) for x in ij.tolist()}
    pairs = sum((i, j + 1) in present for i, j in present) + sum((i + 1, j) in present for i, j in present)
    assert len(p) // 2 >= 0.9 * pairs                # and the true links are kept
    cells, index = link_grid(cands, params, {})
    assert len(cells) >= 12 * 12                     # the seed's side of the gap, at least
    got = ij[index]
    for T in (cells, cells[:, ::-1]):                # (a, b) is (j, i) or (i, j), up to signs
        for sign in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            d = got[:, ::-1] - sign * T
            if (d == d[0]).all():
                return
    raise AssertionError("the grid's cells are not one translation of the corners' (i, j)")


def test_the_grid_is_the_largest_piece_not_the_one_nearest_the_centre():
    """Where squares shrink across a steep view, a column of corners too weak or too small
    to link can cut the board's far part off, and the image centre can lie on that strip.
    The fault-injection cell's hand-eye view at joint 5 +45 deg (768 x 432) lost its board
    so: the contrast-normalised strength kept the small squares' corners there, the grid
    was grown from the fully linked corner nearest the centre, which was in a strip of
    3 x 7 squares, less than one code window, and decoding refused it ("observed squares
    do not fit the board's window") while 300 corners of the board lay beside it. The
    grid is the largest piece of the links, each seeded nearest the centre."""
    from armcal.calibration.vision.detect import link_grid

    cands, ij = sheared_lattice_candidates()
    island = ij[:, 1] > 12                            # columns 13..16 of rows 4..9, 24 corners
    cands.centre = cands.pts[np.argmin(np.linalg.norm(ij - [6, 14], axis=1))].astype(np.float64)
    nearest = np.argsort(np.linalg.norm(cands.pts - cands.centre, axis=1))[:8]
    assert island[nearest].all()                      # the centre is on the island
    cells, index = link_grid(cands, DetectorParams(), {})
    assert not island[index].any()
    assert len(cells) >= 12 * 12                      # the bulk: 14 rows x 12 columns


def test_a_steep_low_resolution_view_decodes_beside_a_fragment_at_the_centre(layout, camera):
    """The same cause on a rendered view (benchmarks/coded_low_res_sweep.py, 768 x 432, view
    112 of seed 0): the shipped camera scaled by 0.4 as the fault cell scales it, 30 deg
    tilt. The links leave a 15-corner piece at the image centre; grown from there, the grid
    was refused ("observed squares do not fit the board's window"). The largest piece is
    the board, decoded with every id right."""
    from armcal.calibration.vision.camera_model import CameraModel

    w, h, f = 768, 432, 554.26 * 0.4
    small_camera = CameraModel(image_size=(w, h), dist_coeffs=camera.dist_coeffs,
                               camera_matrix=np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0, 0, 1.0]]))
    T = orbit_view((735.41, 312.07, 0.0), 552.26, 29.54, 133.56, 16.57)
    img = render_view(layout, small_camera, T, blur_px=0.77, noise_sigma=0.0)
    det = detect_board(img, layout)
    assert det.ok, det.reason
    assert len(det.ids) > 200
    assert id_errors(det, layout, small_camera, T).max() < 0.5


def test_a_candidates_strength_does_not_depend_on_its_contrast(layout, camera):
    """The saddle response grows with the square of the contrast; glare on a glossy print
    lifts the dark squares of a patch and left its corners at a fifth of their neighbours'
    response, so the strength tests (the wide maximum, the neighbours' ratio) cut them off
    (docs/vision.md, "Glare"). A candidate's strength is the response over its local contrast
    squared: the same view at 0.4 of the contrast gives the same strengths (the raw response
    would be 0.16 of it)."""
    from scipy.spatial import cKDTree

    from armcal.calibration.vision.detect import saddle_candidates

    img = render_view(layout, camera, view(300, 25, 30, 45), blur_px=0.8, noise_sigma=0.0,
                      rng=np.random.default_rng(2))
    small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    flat = np.round(0.4 * small.astype(np.float64) + 90.0).astype(np.uint8)
    params = DetectorParams()
    pts, _, strength, contrast = saddle_candidates(small, params)
    pts_f, _, strength_f, contrast_f = saddle_candidates(flat, params)
    dist, at = cKDTree(pts_f).query(pts)
    same = dist < 0.2
    assert same.sum() > 0.95 * len(pts) > 500
    assert np.median(contrast_f[at[same]] / contrast[same]) == pytest.approx(0.4, abs=0.02)
    ratio = strength_f[at[same]] / strength[same]
    assert np.percentile(ratio, [2, 98]) == pytest.approx([1.0, 1.0], abs=0.1), np.percentile(ratio, [2, 98])


def test_one_agreeing_window_does_not_stop_the_bit_map_decoding(layout):
    """With no complete window the bit map decides alone (3 m n bits, twice the margin); a
    view with exactly one complete window, which agrees, used to be refused ("only 1
    window(s) agree"): the contrast-normalised strength let a tilted far view keep one more
    window's corners and it lost a board it had decoded. One window that agrees is more
    evidence, not less."""
    from armcal.calibration.vision.detect import decode_offset

    idx = layout.window_index
    m, n = idx.m, idx.n
    r0, c0, R, C = 10, 12, 3 * m, 2 * n + 4
    bits = idx.bits[r0:r0 + R, c0:c0 + C].copy()
    known = np.ones((R, C), bool)
    i, j = np.indices((R, C))
    known[(i % 3 == 1) & (j % 4 == 2)] = False      # a hole in every m x n window ...
    known[:m, :n] = True                             # ... but this one,
    known[:m, n] = known[m, :n] = False              # and none overlapping it complete
    diag: dict = {}
    assert decode_offset(bits, known, layout, DetectorParams(), diag) == (r0, c0), diag.get("decode")
    assert diag["windows"] == 1 and diag["windows_agree"] == 1 and diag["best_bit_errors"] == 0
    assert diag["decoded_by"].startswith("bit map")
