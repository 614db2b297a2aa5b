"""Coded-checkerboard detector: X-corners, grid topology, bits, absolute corner ids.

Synopsis::

    det = detect_board(gray, layout)             # gray: uint8 (h, w)
    if det.ok:
        det.ids        # (N, 2) int, inner-corner ids (i, j): board point (j*s, i*s, 0) mm
        det.pixels     # (N, 2) float64, sub-pixel image coordinates (OpenCV: pixel centres
                       #  at integers)

Algorithm (docs/vision.md has the full story):

1. Saddle response on a half-size copy (:func:`find_candidates`): ``Ixy^2 - Ixx*Iyy`` of a
   Gaussian-smoothed image is positive only at saddles (X-junctions), rotation invariant and
   cheap (cv2 filters, in cache-sized strips). Local maxima above a relative threshold, and
   strong against the best saddle nearby, that are also point-symmetric about their own
   saddle (:func:`_point_symmetric`: the L-shaped ends of the marks are not) are candidates;
   each keeps its "bright diagonal" direction (principal curvature axis), whose 90-degree
   alternation between neighbouring corners is the polarity check, and its strength.
2. Links (:func:`link_grid`, :func:`link_candidates`): nearest opposite-polarity, similar-strength neighbour in
   each edge direction, mutual, opposite links antiparallel, every link a side of a closed
   square of links (:func:`prune_to_quads`).
3. Grid coordinates (:func:`grow_grid`): breadth-first trees from the linked candidates
   nearest the image centre (the largest grid is kept), slot rotations and (a, b) accumulated by pointer jumping;
   links that do not close their cycles remove their nodes. Conflicts are dropped, never
   guessed.
4. Sub-pixel refinement at full resolution (:func:`refine_grid`, :func:`refine_saddle`: Newton steps to the
   saddle of the smoothed image; or cv2.cornerSubPix), then point-symmetry and
   smooth-grid checks.
5. Bits (:func:`read_bit_map`, :func:`read_squares`): each square is sampled (bilinear in its four corners) at
   four "half" points and four base points. A mark is a half point of the opposite colour;
   its direction (majority vote) fixes which grid direction is the board's "up", so the
   rotation about the optical axis is known before any code is read.
6. Decoding (:func:`decode_offset`, then :func:`board_corners`): complete m x n windows vote through the board's code
   table, and the whole bit map is compared with the board at every offset; the offset is
   accepted only when both agree and the runner-up is clearly worse. Bits that disagree
   at the accepted offset are reported (``diagnostics['bit_errors']``), never used to move
   the grid.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.spatial import cKDTree

from .board import pack_windows

# The four grid directions in (a, b) index space, in the order used for mark directions.
_DIRS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])


@dataclass
class DetectorParams:
    """Tuning of :func:`detect_board`. Defaults suit 1920x1080 images with squares >= 12 px."""

    downscale: int = 2               # candidate search on an image this many times smaller
    sigma_px: float = 1.2            # Gaussian smoothing (downscaled px) before the Hessian
    rel_threshold: float = 0.02      # saddle response threshold, fraction of the 99.9th pct
    wide_max_px: int = 31            # candidates must reach wide_max_ratio of the strongest
    wide_max_ratio: float = 0.4      # saddle within this window (downscaled px)
    symmetry_radius_px: float = 2.0  # ring radius (downscaled px) of the point-symmetry test ...
    max_candidate_asymmetry: float = 0.75   # ... candidates less symmetric are not linked
    max_step_ratio: float = 1.6      # opposite links of a corner may differ by this factor
    neighbours: int = 10             # nearest candidates examined for the four edge links
    link_angle_tol: float = 30.0     # deg between a link and the expected edge direction
    strength_ratio: float = 0.65     # linked corners' saddle strengths (over contrast^2) within this ratio
    contrast_ratio: float = 0.5      # linked corners' local grey ranges within this ratio
    max_grid_deviation: float = 0.25  # corner vs midpoint of its neighbours, fraction of step
    min_step_px: float = 5.0         # squares smaller than this (downscaled px) are not linked
    polarity_cos: float = -0.5       # cos(2*angle between bright diagonals) must be below
    min_corners: int = 12            # fewer grid corners than this: no board
    refine: str = "saddle"           # sub-pixel method: "saddle" (refine_saddle) or "subpix"
    saddle_fraction: float = 0.08    # smoothing sigma, fraction of the local step ...
    saddle_max_sigma: float = 2.0    # ... at most this (full-resolution px)
    max_asymmetry: float = 0.2       # corners less point-symmetric than this are dropped
    subpix_fraction: float = 0.2     # cornerSubPix half window, fraction of the local step
    subpix_max_half: int = 12        # ... capped (full-resolution px)
    mark_threshold: float = 0.5      # normalised mark contrast deciding a 1
    min_windows: int = 2             # decoded windows that must agree on the offset
    max_bit_errors: int = 2          # observed bits allowed to disagree at the accepted offset,
    bit_error_fraction: float = 0.01  # ... or this fraction of the bits read if more
    mark_margin: float = 0.15        # |score - mark_threshold| below this: bit unknown
    min_margin: int = 3              # runner-up offset must have this many more disagreements
    max_radius: int | None = None    # grow at most this many squares from the seed (None: all)


@dataclass
class Detection:
    """What :func:`detect_board` found in one image.

    ``ids`` (N, 2) int are inner-corner ids (i, j) -- corner (i, j) is the board point
    (j*s, i*s, 0) mm; ``pixels`` (N, 2) float64 are their image coordinates (OpenCV
    convention, pixel centres at integers). Both are empty when ``ok`` is False, and
    ``reason`` says why. ``diagnostics`` carries counts and timings: ``candidates``,
    ``grid_corners``, ``squares``, ``marks``, ``windows``, ``windows_agree``,
    ``bit_errors`` (list of board (row, col) whose observed bit disagrees), ``margin``,
    ``rotation_quarter_turns``.
    """

    ok: bool
    ids: np.ndarray
    pixels: np.ndarray
    reason: str = ""
    diagnostics: dict[str, Any] = field(default_factory=dict)
    step_px: np.ndarray | None = None   # (N,) local square size in px, for callers' weighting


def _fail(reason: str, diag: dict) -> Detection:
    return Detection(False, np.zeros((0, 2), int), np.zeros((0, 2)), reason, diag)


# --------------------------------------------------------------------------------------
# 1. candidates


def saddle_candidates(small: np.ndarray, params: DetectorParams):
    """Saddle points of a (downscaled) gray image that look like X-junctions.

    Returns ``pts`` (K, 2) float32 pixel coordinates in ``small`` (the saddle of the
    smoothed image), ``angle`` (K,) float32 radians of the bright-diagonal axis (mod pi) and
    ``strength`` (K,) float32: the saddle response over the square of the local contrast,
    a measure of the junction's shape that does not depend on how far its light squares
    stand from its dark ones, and ``contrast`` (K,) float32, that contrast
    (:func:`_point_symmetric`'s grey range around the saddle, smoothed grey levels).

    The response ``gxy^2 - gxx*gyy`` grows with the square of the contrast, so where glare
    lifts the dark squares (a glossy print's specular reflection; docs/vision.md, "Glare")
    the corners there answer at a fraction of their neighbours' response; the two tests that
    compare strengths (the wide maximum below and the neighbours' strength ratio in
    :func:`link_candidates`) compare the normalised strength, which glare does not change;
    the contrast itself is compared between neighbours only loosely (``contrast_ratio``).
    """
    g, resp = _saddle_response(small, params.sigma_px)
    xs, ys = _response_peaks(resp, params)
    sym = _point_symmetric(g, xs, ys, params)
    raw = resp[ys, xs]
    strength = raw / np.maximum(sym.contrast, 1e-3) ** 2
    keep = sym.ok & _wide_maxima(xs, ys, strength, resp.shape, params)
    return sym.saddle[keep], sym.angle[keep], strength[keep].astype(np.float32), sym.contrast[keep]


_STRIP = 32     # rows per strip of the response: a strip's temporaries stay in the L2 cache


def _saddle_response(small: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-smoothed image ``g`` and the saddle response ``gxy^2 - gxx*gyy`` (positive
    only at saddles; second derivatives by cv2.Sobel on ``g``), both (h, w) float32.

    ``g`` is one whole-image pass; the derivatives and their products are computed in strips
    of rows with the one-row halo the 3x3 Sobels need, so the result is the whole-image one
    (OpenCV's default border at the image edges) while the four derivative images never
    leave the cache (the whole-image version is memory-bound). A halo as wide as the
    Gaussian, recomputed per strip, cost a quarter more work for the same numbers.
    """
    # cv2.GaussianBlur's kernel for a float image (4 sigma each side), applied straight to
    # the uint8 image: the same result without a float copy first
    ksize = int(np.floor(sigma * 8 + 1.5)) | 1
    kern = cv2.getGaussianKernel(ksize, sigma, cv2.CV_32F)
    h, w = small.shape
    g = cv2.sepFilter2D(small, cv2.CV_32F, kern, kern)
    resp = np.empty((h, w), np.float32)
    for y0 in range(0, h, _STRIP):
        y1 = min(h, y0 + _STRIP)
        a, b = max(0, y0 - 1), min(h, y1 + 1)       # the 3x3 Sobels need one row more
        gs = g[a:b]
        gxx = cv2.Sobel(gs, cv2.CV_32F, 2, 0, ksize=3)[y0 - a:y1 - a]
        gyy = cv2.Sobel(gs, cv2.CV_32F, 0, 2, ksize=3)[y0 - a:y1 - a]
        gxy = cv2.Sobel(gs, cv2.CV_32F, 1, 1, ksize=3)[y0 - a:y1 - a]
        cv2.multiply(gxy, gxy, dst=gxy)
        cv2.multiply(gxx, gyy, dst=gxx)
        cv2.subtract(gxy, gxx, dst=resp[y0:y1])
    return g, resp


def _response_peaks(resp: np.ndarray, params: DetectorParams) -> tuple[np.ndarray, np.ndarray]:
    """Integer (x, y) of the 5x5 local maxima of ``resp`` above the relative threshold
    (``resp`` is not changed).

    The maxima of the raw response above the threshold are those of the response clipped
    at it (the maximum of a neighbourhood holding a value above the threshold is that of
    the clipped one), so nothing is clipped. Worked in strips of rows that stay in the cache.
    """
    empty = np.zeros(0, np.int32)
    sample = resp[::4, ::4].ravel()
    k = int(0.999 * (len(sample) - 1))
    high = float(np.partition(sample, k)[k])          # the 99.9th percentile
    if high <= 0:
        return empty, empty
    thr = params.rel_threshold * high
    h, w = resp.shape
    found = []
    kernel = np.ones((5, 5), np.uint8)
    for y0 in range(0, h, _STRIP):
        y1 = min(h, y0 + _STRIP)
        a, b = max(0, y0 - 2), min(h, y1 + 2)
        dil = cv2.dilate(resp[a:b], kernel)[y0 - a:y1 - a]
        # local maxima above the threshold: resp >= max(dil, thr)
        mask = cv2.compare(resp[y0:y1], cv2.max(dil, thr), cv2.CMP_GE)
        mask[:, :3] = mask[:, -3:] = 0
        if y0 < 3:
            mask[:3 - y0] = 0
        if y1 > h - 3:
            mask[max(0, h - 3 - y0):] = 0
        nz = cv2.findNonZero(mask)
        if nz is not None:
            nz = nz.reshape(-1, 2)
            nz[:, 1] += y0
            found.append(nz)
    if not found:
        return empty, empty
    xs, ys = np.concatenate(found).T
    return xs, ys


def _wide_maxima(xs: np.ndarray, ys: np.ndarray, strength: np.ndarray, shape: tuple[int, int],
                 params: DetectorParams) -> np.ndarray:
    """(K,) bool: the peaks at integer (xs, ys) whose ``strength`` reaches
    ``wide_max_ratio`` of the strongest peak within about ``wide_max_px`` (a window of
    4-px cells, so the test costs a dilation of an image 16x smaller).

    The L-shaped ends of a mark's diameter answer at a third of a nearby X-corner or less:
    this removes most of them before any neighbour search.
    """
    if not len(xs):
        return np.zeros(0, bool)
    q = 4
    h, w = shape
    coarse = np.zeros(((h + q - 1) // q, (w + q - 1) // q), np.float32)
    np.maximum.at(coarse, (ys // q, xs // q), strength.astype(np.float32))
    k = max(1, params.wide_max_px // q)
    wide = cv2.dilate(coarse, np.ones((k, k), np.uint8))
    return strength >= params.wide_max_ratio * wide[ys // q, xs // q]


@dataclass
class _Symmetry:
    ok: np.ndarray          # (K,) bool: point-symmetric about its saddle
    saddle: np.ndarray      # (K, 2) float32 saddle position (one Newton step)
    angle: np.ndarray       # (K,) float32 bright-diagonal axis (principal curvature), rad
    asymmetry: np.ndarray   # (K,) float32
    contrast: np.ndarray    # (K,) float32 grey range (max - min) around the saddle, smoothed grey levels


# 16 directions on the ring sampled by _point_symmetric; k and k + 8 are opposite
_RING = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], 1)


def _point_symmetric(g: np.ndarray, xs: np.ndarray, ys: np.ndarray, params: DetectorParams) -> _Symmetry:
    """Which response peaks are X-junctions: point-symmetric about their own saddle.

    An X-junction, under any affine view, is point-symmetric about its corner; the L-shaped
    end of a mark's diameter (one quadrant of the other colour) is not, and where the
    squares are sheared or small it is as strong a saddle response as a corner. The peak of
    the response is not the saddle of ``g`` itself (for a sheared X it lies off centre), so
    each peak first takes one Newton step to the saddle of ``g`` (central differences).
    There, the ring of radius ``symmetry_radius_px`` is sampled in 16 directions
    (bilinear); the asymmetry is mean |g(p+o) - g(p-o)| over the mean absolute deviation of
    the ring: near 0 for an X-junction, about 1.3 for an ideal L. Peaks above
    ``max_candidate_asymmetry``, or whose step is larger than 1.5 px (no saddle there), are
    dropped before any linking.
    """
    if not len(xs):
        return _Symmetry(np.zeros(0, bool), np.zeros((0, 2), np.float32), np.zeros(0, np.float32),
                         np.zeros(0, np.float32), np.zeros(0, np.float32))
    w = g.shape[1]
    gf = g.ravel()
    at = ys * w + xs                # flat gathers (np.take) are much faster than g[ys, xs]
    c = np.take(gf, at)
    ex, wx, sy_, ny = np.take(gf, at + 1), np.take(gf, at - 1), np.take(gf, at + w), np.take(gf, at - w)
    gx, gy = 0.5 * (ex - wx), 0.5 * (sy_ - ny)
    hxx, hyy = ex + wx - 2 * c, sy_ + ny - 2 * c
    hxy = 0.25 * (np.take(gf, at + w + 1) + np.take(gf, at - w - 1) - np.take(gf, at + w - 1) - np.take(gf, at - w + 1))
    det = hxx * hyy - hxy * hxy
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.nan_to_num(-(hyy * gx - hxy * gy) / det, nan=9.0, posinf=9.0, neginf=9.0)
        dy = np.nan_to_num(-(hxx * gy - hxy * gx) / det, nan=9.0, posinf=9.0, neginf=9.0)
    settled = (np.abs(dx) <= 1.5) & (np.abs(dy) <= 1.5) & (det < 0)
    sx = (xs + np.clip(dx, -1.5, 1.5)).astype(np.float32)
    sy = (ys + np.clip(dy, -1.5, 1.5)).astype(np.float32)
    ring = (params.symmetry_radius_px * _RING).astype(np.float32)
    v = cv2.remap(g, sx[:, None] + ring[:, 0], sy[:, None] + ring[:, 1], cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE)                                      # (K, 16)
    spread = np.abs(v - v.mean(1, keepdims=True)).mean(1)
    asym = np.abs(v[:, :8] - v[:, 8:]).mean(1) / np.maximum(spread, 1e-6)
    angle = (0.5 * np.arctan2(2 * hxy, hxx - hyy)).astype(np.float32)
    saddle = np.stack([sx, sy], 1)
    # the local contrast: the grey range on this ring and on one of 2.5 sigma, where the
    # smoothed squares reach their own grey (nearer, the range still depends on the
    # junction's sharpness and shape, and a soft or imperfectly printed X would read as a
    # weak one)
    outer = (2.5 * params.sigma_px * _RING).astype(np.float32)
    vo = cv2.remap(g, sx[:, None] + outer[:, 0], sy[:, None] + outer[:, 1], cv2.INTER_LINEAR,
                   borderMode=cv2.BORDER_REPLICATE)
    contrast = np.maximum(v.max(1), vo.max(1)) - np.minimum(v.min(1), vo.min(1))
    return _Symmetry(settled & (asym < params.max_candidate_asymmetry), saddle, angle, asym, contrast)


# --------------------------------------------------------------------------------------
# 2. grid growing


_UNIT = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])     # global link labels: +a, +b, -a, -b


def link_candidates(pts: np.ndarray, angle: np.ndarray, strength: np.ndarray, tree: cKDTree,
                    params: DetectorParams, quads: bool = True, contrast: np.ndarray | None = None):
    """Edge links of every candidate to its nearest opposite-polarity neighbour in each of
    its four edge directions (the bright diagonal +-45 deg), of similar ``strength`` (and,
    when given, of ``contrast`` (K,) within ``contrast_ratio``), kept only when mutual.

    Returns ``links`` (K, 4) int (candidate index or -1), slot k holding the link whose
    angle is nearest ``angle + 45 deg + k * 90 deg`` (so slots run counter-clockwise in
    image coordinates, u right and v down).
    """
    K = len(pts)
    # mark ends that survive the candidate filter can lie nearer than a corner's edge
    # neighbours: look at the 16 nearest
    k = min(K, params.neighbours + 1)
    dist, idx = tree.query(pts, k=k)
    dist, idx = dist[:, 1:], np.ascontiguousarray(idx[:, 1:])
    x, y = np.ascontiguousarray(pts.T)
    phi = np.arctan2(y[idx] - y[:, None], x[idx] - x[:, None]) - angle[:, None] - np.pi / 4
    slot_f = phi / (np.pi / 2)
    slot = np.round(slot_f)
    dev = np.abs(slot_f - slot)                             # in quarter turns
    slot = slot.astype(np.int64) & 3                    # & 3 is mod 4, also below 0
    ok = (dev < params.link_angle_tol / 90.0) & (np.cos(2 * (angle[idx] - angle[:, None])) < params.polarity_cos)
    # neighbouring X-corners have similar saddle strength; the L-shaped ends of a mark's
    # diameter (half as strong or less) otherwise steal links, being nearer than a corner
    ratio = strength[idx] / np.maximum(strength[:, None], 1e-12)
    ok &= (dist > 0) & (ratio > params.strength_ratio) & (ratio * params.strength_ratio < 1)
    if contrast is not None:
        # neighbours share two of their four squares, so their contrasts differ little even
        # under glare (0.53 at least between neighbours on a real glared set, docs/vision.md,
        # "Glare"); a feature beside the board (a ruler tick, the print's edge) can be as
        # X-shaped as a corner but seldom of the board's contrast
        c_ratio = contrast[idx] / np.maximum(contrast[:, None], 1e-6)
        ok &= (c_ratio > params.contrast_ratio) & (c_ratio * params.contrast_ratio < 1)
    rows = np.arange(K)
    # The neighbours come sorted by distance, so "nearest in slot s" is the first usable
    # column of that slot. A stable sort by slot (unusable ones last) lists each slot's
    # columns nearest first: rank[:, s, r] is the r-th nearest usable column of slot s.
    nc = k - 1
    key = np.where(ok, slot, 4)
    order = np.argsort(key, axis=1, kind="stable")
    count = np.bincount((5 * rows[:, None] + key).ravel(), minlength=5 * K).reshape(K, 5)[:, :4]
    start = np.cumsum(count, 1) - count
    tries = 3
    at_row = (nc * rows)[:, None, None]             # flat indexing of the (K, nc) arrays
    rank = order.ravel()[at_row + np.minimum(start[:, :, None] + np.arange(tries), nc - 1)]
    cand = np.where(np.arange(tries) < count[:, :, None], idx.ravel()[at_row + rank], -1).ravel()
    # Nearest in each slot, kept only if mutual; a non-mutual pick (usually a mark end in
    # front of the true neighbour) is struck out and the next nearest tried, twice.
    at_slot = tries * (4 * rows[:, None] + np.arange(4))
    ptr = np.zeros((K, 4), np.int64)
    for t in range(tries):
        links = cand[at_slot + ptr]
        tgt = np.maximum(links, 0)
        back = _points_back(links, tgt)
        lonely = (links >= 0) & ~back
        if t == tries - 1 or not lonely.any():
            break
        ptr += lonely
    links[~back] = -1
    # a node's opposite links must be nearly antiparallel and of comparable length. Bent
    # (over 25 deg): one of them is false, and the two cannot tell which -- a false candidate
    # (a mark end) in front of the true neighbour shortens one and bends it, while where the
    # true neighbour is missing the nearest corner of the right polarity in its slot can be
    # the one a row over and two columns on (a knight's move: opposite polarity, 1.5 steps
    # away and 25-30 deg off in a sheared view), which lengthens the other and bends it. A
    # kept knight's move grows a patch of the grid shifted by a row and a column (wrong ids),
    # so both are dropped. Straight but uneven (over max_step_ratio): the next-but-one corner
    # on the line has the same polarity and cannot be the longer, so the shorter (a mark end
    # on the line) is the suspect and is dropped.
    has = links >= 0
    vx = np.where(has, x[tgt] - x[:, None], np.nan)
    vy = np.where(has, y[tgt] - y[:, None], np.nan)
    ln = np.sqrt(vx * vx + vy * vy)
    links[ln < params.min_step_px] = -1
    cos_max = np.cos(np.radians(25))
    for s in range(2):
        a, b = ln[:, s], ln[:, s + 2]
        cosang = -(vx[:, s] * vx[:, s + 2] + vy[:, s] * vy[:, s + 2]) / (a * b)
        bent = cosang < cos_max
        uneven = np.maximum(a, b) > params.max_step_ratio * np.minimum(a, b)
        links[bent | (uneven & (a <= b)), s] = -1
        links[bent | (uneven & (b <= a)), s + 2] = -1
    tgt = np.maximum(links, 0)
    links[~_points_back(links, tgt)] = -1
    return prune_to_quads(links) if quads else links


def _points_back(links: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """(K, 4) bool: the node ``tgt[p, s]`` has a link back to p (``links`` (K, 4));
    False where ``links`` is -1 (``tgt`` is then any valid index)."""
    at_tgt = np.take(links, tgt, axis=0)                                    # (K, 4, 4)
    me = np.arange(len(links))[:, None]
    return ((at_tgt[..., 0] == me) | (at_tgt[..., 1] == me) | (at_tgt[..., 2] == me)
            | (at_tgt[..., 3] == me)) & (links >= 0)


def prune_to_quads(links: np.ndarray, rounds: int = 2) -> np.ndarray:
    """Keep only links that are a side of a closed 4-cycle of links (a grid square).

    A false link that bridges to a mislabelled patch (a "slip" near the board edge, a mark
    end taken for a corner) closes no square with its neighbours, so after this the grid
    grown from the seed cannot reach across it. Works in each node's own slot frame: the
    rotation between the frames of p and its neighbour q along slot s is
    (s + 2 - back slot at q) mod 4.
    """
    me = np.arange(len(links))[:, None]
    s = np.arange(4)[None, :]
    for _ in range(rounds):
        has = links >= 0
        tgt = np.where(has, links, 0)
        at_tgt = np.take(links, tgt, axis=0)                                # (K, 4, 4) links of q
        # slot at q of the link back to p (a node appears in at most one slot of another)
        back = (at_tgt[..., 1] == me) + 2 * (at_tgt[..., 2] == me) + 3 * (at_tgt[..., 3] == me)
        dr = (s + 2 - back) & 3
        keep = np.zeros_like(has)
        flat = links.ravel()                    # links[q, k] is flat[4 q + k]
        for turn in (1, 3):
            side = (np.arange(4) + turn) & 3
            r = links[:, side]                                              # p's side neighbour
            r0 = np.maximum(r, 0)
            # q's neighbour in p's direction s+turn, and r's neighbour in p's direction s
            t1 = np.take(flat, 4 * tgt + ((side - dr) & 3))
            t2 = np.take(flat, 4 * r0 + ((s - dr[:, side]) & 3))
            keep |= has & (r >= 0) & (t1 >= 0) & (t1 == t2)
        new = np.where(keep, links, -1)
        # symmetric: both ends must keep the link
        tgt = np.maximum(new, 0)
        new[~_points_back(new, tgt)] = -1
        if np.array_equal(new, links):
            break
        links = new
    return links


def grow_grid(seed: int, links: np.ndarray, passes: int = 3):
    """Grid coordinates of every candidate linked (directly or not) to ``seed``.

    Breadth-first tree of the mutual links (scipy csgraph), then each node's rotation of
    its link slots against the seed's and its (a, b) coordinate accumulated along the tree
    by pointer jumping. A link that disagrees with the coordinates (a cycle that does not
    close: some link on it is false) removes both its nodes, and the tree is rebuilt
    without them, up to ``passes`` times; cells claimed twice are dropped.

    Returns ``(cells, index, removed)``: ``cells`` (M, 2) int grid coordinates relative to
    the seed, with a x b > 0 in image coordinates (the board's handedness), ``index`` (M,)
    the candidate each holds, ``removed`` how many nodes the closure check took out.
    """
    links = links.copy()
    removed = 0
    for _ in range(passes):
        nodes, cells, strike, pinned = _assign(seed, links)
        bad = nodes[strike > 0]
        if not len(bad) or seed in bad:
            break
        removed += len(bad)
        links[bad] = -1
        links[np.isin(links, bad)] = -1
    good = (strike == 0) & pinned
    nodes, cells = nodes[good], cells[good]
    key = (cells[:, 0] + 100000) * 200001 + cells[:, 1]
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    single = cnt[inv] == 1
    return cells[single], nodes[single], removed


def _assign(seed: int, links: np.ndarray):
    """One pass of :func:`grow_grid`: (reached nodes, their cells, their strike counts)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order

    K = len(links)
    src, slot = np.nonzero(links >= 0)
    dst = links[src, slot]
    # CSR built directly (each row's neighbours sorted, duplicates merged, as the COO route
    # would give them, so the search order is the same)
    nb = np.sort(np.where(links >= 0, links, K), axis=1)
    nb[:, 1:][nb[:, 1:] == nb[:, :-1]] = K
    nb = np.sort(nb, axis=1)
    use = nb < K
    indptr = np.concatenate([[0], np.cumsum(use.sum(1))])
    g = csr_matrix((np.ones(int(indptr[-1]), np.int8), nb[use], indptr), shape=(K, K))
    order, pred = breadth_first_order(g, seed, directed=True, return_predecessors=True)
    nodes = order[1:]
    p = pred[nodes]
    # slot at p of the link to the node, and slot at the node of the link back to p
    kp = np.argmax(np.take(links, p, axis=0) == nodes[:, None], axis=1)
    kq = np.argmax(np.take(links, nodes, axis=0) == p[:, None], axis=1)
    parent = np.arange(K)
    parent[nodes] = p
    drot = np.zeros(K, np.int64)
    drot[nodes] = (kp + 2 - kq) & 3
    rot = drot.copy()
    anc = parent.copy()
    # breadth-first order ends with a deepest node: 2^steps >= its depth collapses every path
    depth, v = 0, int(order[-1])
    while v != seed:
        v, depth = int(pred[v]), depth + 1
    depth_steps = max(1, int(np.ceil(np.log2(max(depth, 1)))))
    for _ in range(depth_steps):
        rot = (rot + np.take(rot, anc)) & 3
        anc = np.take(anc, anc)
    # the global direction of the tree edge p -> node uses p's rotation (rot of the root is 0)
    step = np.zeros((K, 2), np.int64)
    step[nodes] = _UNIT[(kp + rot[p]) & 3]
    coord = step.copy()
    anc = parent.copy()
    for _ in range(depth_steps):
        coord = coord + np.take(coord, anc, axis=0)
        anc = np.take(anc, anc)
    reached = order
    # consistency of every link between reached nodes
    inr = np.zeros(K, bool)
    inr[reached] = True
    use = inr[src] & inr[dst]
    s_, d_, k_ = src[use], dst[use], slot[use]
    expect = _UNIT[(k_ + np.take(rot, s_)) & 3]
    diff = np.take(coord, d_, axis=0) - np.take(coord, s_, axis=0) - expect
    bad = (diff[:, 0] != 0) | (diff[:, 1] != 0)
    strike = np.bincount(s_[bad], minlength=K) + np.bincount(d_[bad], minlength=K)
    # links along each grid axis per node: a node needs both to be pinned down (a node held
    # by a single link has no cycle to check it)
    axis_of = (k_ + np.take(rot, s_)) & 1
    has_a = np.bincount(s_[axis_of == 0], minlength=K) > 0
    has_b = np.bincount(s_[axis_of == 1], minlength=K) > 0
    return reached, coord[reached], strike[reached], (has_a & has_b)[reached]


# --------------------------------------------------------------------------------------
# 3. sub-pixel refinement


def refine_corners(gray: np.ndarray, px: np.ndarray, step_len: np.ndarray,
                   params: DetectorParams) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel corners: px (N, 2) initial guesses, step_len (N,) local square size (px).

    Returns refined (N, 2) float64 and ``ok`` (N,) bool (False: too near the image border,
    or the refinement did not settle). ``params.refine`` picks the method (see
    :func:`refine_saddle` and cv2.cornerSubPix).
    """
    h, w = gray.shape
    out = px.astype(np.float64).copy()
    ok = np.zeros(len(px), bool)
    if params.refine == "subpix":
        half = np.clip(np.round(params.subpix_fraction * step_len), 2, params.subpix_max_half).astype(int)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.001)
        for hw in np.unique(half):
            sel = np.flatnonzero(half == hw)
            reach = hw + 2
            sel = sel[(px[sel, 0] > reach) & (px[sel, 0] < w - 1 - reach)
                      & (px[sel, 1] > reach) & (px[sel, 1] < h - 1 - reach)]
            if not len(sel):
                continue
            r = cv2.cornerSubPix(gray, px[sel].astype(np.float32).reshape(-1, 1, 2),
                                 (int(hw), int(hw)), (-1, -1), crit).reshape(-1, 2)
            out[sel], ok[sel] = r, np.linalg.norm(r - px[sel], axis=1) < 0.4 * step_len[sel]
        return out, ok
    sig = np.clip(np.round(params.saddle_fraction * step_len * 2) / 2, 1.0, params.saddle_max_sigma)
    reach = np.ceil(2.5 * sig) + 2
    sel = np.flatnonzero((px[:, 0] > reach) & (px[:, 0] < w - 1 - reach)
                         & (px[:, 1] > reach) & (px[:, 1] < h - 1 - reach))
    if len(sel):
        r, good, _ = refine_saddle(gray, px[sel], sig[sel], max_asymmetry=params.max_asymmetry)
        out[sel], ok[sel] = r, good
    return out, ok


_KERNELS: dict[tuple[float, int], tuple[int, np.ndarray]] = {}


def _saddle_kernels(sigma: float, r_patch: int | None = None):
    """Radius r and the Gaussian-derivative weights (gx, gy) of a (2r+1)^2 patch, each
    placed at the four bilinear shifts of a (2R+2)^2 patch with the same centre
    (R = ``r_patch`` >= r, default r; zeros around): ((2R+2)^2, 4 shifts x 2) float32, shift
    order (0,0), (+x), (+y), (+x,+y). Applied to a patch whose pixel (R, R) is the integer
    point b, column 2j + k is the gradient component k of the smoothed image at b + shift j."""
    r = int(np.ceil(2.5 * sigma))
    R = r if r_patch is None else int(r_patch)
    hit = _KERNELS.get((sigma, R))
    if hit is None:
        o = np.arange(-r, r + 1, dtype=np.float64)
        X, Y = np.meshgrid(o, o)
        G = np.exp(-(X ** 2 + Y ** 2) / (2 * sigma ** 2))
        G /= G.sum()
        s2 = sigma ** 2
        # the gradient of S(p) = sum_q I(q) G(q - p) with respect to p
        F = np.stack([X / s2 * G, Y / s2 * G], -1)                        # (2r+1, 2r+1, 2)
        n, m = 2 * R + 2, 2 * r + 1
        bank = np.zeros((n, n, 4, 2))
        for j, (sy, sx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            y0, x0 = R - r + sy, R - r + sx
            bank[y0:y0 + m, x0:x0 + m, j] = F
        hit = (r, bank.reshape(n * n, 8).astype(np.float32))
        _KERNELS[(sigma, R)] = hit
    return hit


def _patches(gray: np.ndarray, base: np.ndarray, r: int) -> np.ndarray:
    """(N, (2r+2)^2) float32 pixels of the square patches whose pixel (r, r) is ``base``
    (N, 2) int (x, y); outside the image the border pixel is repeated."""
    h, w = gray.shape
    n = 2 * r + 2
    x0, y0 = base[:, 0] - r, base[:, 1] - r
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + n <= w) & (y0 + n <= h)
    if inside.all():        # the usual case: a strided view, no index arrays
        return sliding_window_view(gray, (n, n))[y0, x0].reshape(len(base), -1).astype(np.float32)
    o = np.arange(n)
    xs = np.clip(x0[:, None] + o, 0, w - 1)
    ys = np.clip(y0[:, None] + o, 0, h - 1)
    idx = (ys * w)[:, :, None] + xs[:, None, :]
    return np.take(gray.ravel(), idx.reshape(len(base), -1)).astype(np.float32)


_RESTEP_PX = 0.01


def refine_saddle(gray: np.ndarray, px: np.ndarray, sigma: float | np.ndarray, iters: int = 3,
                  max_asymmetry: float = 0.25):
    """Newton steps to the saddle point of the Gaussian-smoothed (``sigma`` px) image.

    An X-junction is point-symmetric about its corner, so the smoothed image has a saddle
    exactly there whatever the angle between the edges. The gradient at p is the Gaussian's
    derivative weights applied to the bilinearly interpolated image around p, which is the
    same as four shifted copies of those weights, mixed by p's fractional part, applied to
    the integer pixel patch: one gather and one small matrix product per step, and neither
    for a step that stays in the same pixel (the products are kept; only the mix changes).
    Each step's derivative is that mix's own (:func:`_gradient_and_jacobian`), so the steps
    converge like Newton's, in two from half a pixel off. About twice as accurate as
    cv2.cornerSubPix on renders (benchmarks/vision_corners.py).

    ``sigma`` is one value or (N,) per corner (a few distinct values: the corners are
    refined in one pass, all on patches of the largest radius, each group of one sigma
    through its own weights, which are zero outside its radius).

    Returns (N, 2) float64 corners, (N,) bool ok (last step < 0.05 px, total move < 1.5 px,
    a true saddle: the gradient's derivative has det < 0, and point-symmetric:
    ``asymmetry`` < ``max_asymmetry``) and (N,) asymmetry: mean |I(p+o) - I(p-o)| /
    (2 mean |I - mean I|) over the sample patch of the corner's own radius, near 0 for a
    clean corner.
    """
    N = len(px)
    levels, group = np.unique(np.broadcast_to(np.asarray(sigma, np.float64), (N,)), return_inverse=True)
    # corners sorted by sigma, so each sigma's corners are one block of rows
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(len(levels) + 1))
    radii = [int(np.ceil(2.5 * s)) for s in levels]
    R = max(radii) if N else 1
    banks = [_saddle_kernels(float(s), R)[1] for s in levels]
    n = 2 * R + 2
    p = px[order].astype(np.float64)
    start = p.copy()
    step = np.zeros_like(p)
    det = np.zeros(N)
    fx, fy = np.zeros(N), np.zeros(N)
    # Each corner's integer patch and its weighted sums (before the bilinear mix) are kept:
    # a step that leaves the corner in the same pixel (most after the first) needs neither
    # a new gather nor a new product, only the new mix.
    patch = np.zeros((N, n * n), np.float32)
    raw = np.zeros((N, 8), np.float32)
    base_at = np.full((N, 2), np.iinfo(np.int64).min)
    act = np.arange(N)
    for it in range(iters):
        if it == iters - 1 and it > 0:
            # the last step only where the one before still moved (most have settled: a step
            # under _RESTEP_PX leaves the next one orders of magnitude smaller)
            act = np.flatnonzero((np.abs(step[:, 0]) >= _RESTEP_PX) | (np.abs(step[:, 1]) >= _RESTEP_PX))
            if not len(act):
                break
        q = p[act]
        base = np.floor(q).astype(np.int64)
        was = base_at[act]
        moved = np.flatnonzero((base[:, 0] != was[:, 0]) | (base[:, 1] != was[:, 1]))
        if len(moved):
            re = act[moved]                     # ascending, so each sigma is one block
            pt = _patches(gray, base[moved], R)
            cuts = np.searchsorted(re, bounds)
            for g, bank in enumerate(banks):
                if cuts[g + 1] > cuts[g]:
                    # cv2.gemm, not numpy's matmul: OpenBLAS's worker threads stall a live check on a busy machine
                    raw[re[cuts[g]:cuts[g + 1]]] = cv2.gemm(pt[cuts[g]:cuts[g + 1]], bank, 1.0, None, 0.0)
            patch[re], base_at[re] = pt, base[moved]
        fxt, fyt = (q - base).T
        gx, gy, jxx, jxy, jyx, jyy = _gradient_and_jacobian(raw[act], fxt, fyt)
        dt = jxx * jyy - jxy * jyx
        with np.errstate(divide="ignore", invalid="ignore"):
            st = np.stack([(jxy * gy - jyy * gx) / dt, (jyx * gx - jxx * gy) / dt], -1)
        st[np.isnan(st)] = 0.0
        np.clip(st, -1.0, 1.0, out=st)                  # and +-inf to +-1
        fx[act], fy[act], det[act], step[act] = fxt, fyt, dt, st
        p[act] += st
    # an X-junction is point-symmetric about its corner; an occluder's edge or a wrong
    # candidate is not (offsets k and M-1-k are mirror images through the centre). The
    # last step's samples are used: they were taken < 0.05 px from the final corner.
    asym = np.zeros(N, np.float32)
    for g, r in enumerate(radii):
        a, b = bounds[g], bounds[g + 1]
        if b > a:
            asym[a:b] = _asymmetry(patch[a:b], n, R - r, fx[a:b], fy[a:b])
    went = p - start
    ok = ((np.abs(step[:, 0]) < 0.05) & (np.abs(step[:, 1]) < 0.05) & (det < 0) & (asym < max_asymmetry)
          & (np.sqrt(went[:, 0] ** 2 + went[:, 1] ** 2) < 1.5))
    inv = np.empty(N, np.int64)
    inv[order] = np.arange(N)
    return p[inv], ok[inv], asym[inv]


def _gradient_and_jacobian(raw: np.ndarray, fx: np.ndarray, fy: np.ndarray):
    """The smoothed image's gradient (gx, gy) at fractional position (fx, fy) (N,) of each
    corner's pixel, and its exact derivative with respect to the position, (jxx, jxy, jyx,
    jyy) = (dgx/dx, dgx/dy, dgy/dx, dgy/dy), from ``raw`` (N, 8) (the gradients at the
    pixel's four corners, :func:`_saddle_kernels`' order). All (N,) float64.

    The gradient the refinement sets to zero is the bilinear mix of the four, so its
    derivative is the mix's: a Newton step with it goes to the zero of the same function.
    The Gaussian second-derivative weights are not that derivative: truncated at 2.5 sigma
    they measure 0.76 of a quadratic's curvature at sigma = 2 px (against 0.95 of its
    slope) and respond to a uniform grey level, so each step overshot (by up to 0.45 of the
    remaining error on sharp edges) and a corner started 0.4 px off had not settled after
    three (docs/vision.md, "The step's derivative").
    """
    R = raw.reshape(-1, 4, 2).astype(np.float64)
    g00, g10, g01, g11 = R[:, 0], R[:, 1], R[:, 2], R[:, 3]          # (N, 2) each
    ax, ay = fx[:, None], fy[:, None]
    g = (1 - ax) * (1 - ay) * g00 + ax * (1 - ay) * g10 + (1 - ax) * ay * g01 + ax * ay * g11
    d_dx = (1 - ay) * (g10 - g00) + ay * (g11 - g01)
    d_dy = (1 - ax) * (g01 - g00) + ax * (g11 - g10)
    return g[:, 0], g[:, 1], d_dx[:, 0], d_dy[:, 0], d_dx[:, 1], d_dy[:, 1]


def _asymmetry(patch: np.ndarray, n: int, c: int, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """(N,) mean |v(o) - v(-o)| / (2 mean |v - mean v|) of the bilinear samples v at
    fractional offset (fx, fy) (N,) of the centred (n - 2c)^2 block of ``patch`` (N, n*n)
    float32 (n x n pixels, row-major). Worked on the flat rows: a shift by one pixel in x
    is one column, in y n columns; the samples that wrap across a row end are not used."""
    N = len(patch)
    k = n - 2 * c - 1                                   # samples per side
    ax = fx.astype(np.float32)[:, None]
    ay = fy.astype(np.float32)[:, None]
    row = patch[:, :-1] + ax * (patch[:, 1:] - patch[:, :-1])              # along x ...
    full = row[:, :-n] + ay * (row[:, n:] - row[:, :-n])                   # ... then along y
    v = full[:, _block_index(n, c)]                                         # (N, k * k)
    spread = np.abs(v - v.mean(1, keepdims=True)).sum(1)
    h = k * k // 2                                      # o and -o: columns j and k*k-1-j
    return np.abs(v[:, :h] - v[:, :k * k - h - 1:-1]).sum(1) / np.maximum(spread, 1e-6) if N else np.zeros(0)


_BLOCKS: dict[tuple[int, int], np.ndarray] = {}


def _block_index(n: int, c: int) -> np.ndarray:
    """Flat indices (row-major, row length n) of the (n - 2c - 1)^2 block starting at (c, c)."""
    hit = _BLOCKS.get((n, c))
    if hit is None:
        k = n - 2 * c - 1
        hit = _BLOCKS[(n, c)] = ((c + np.arange(k))[:, None] * n + c + np.arange(k)).ravel()
    return hit


# --------------------------------------------------------------------------------------
# 4. bits


# local (u, v) sample points of a square; u along +a, v along +b
_HALF_UV = np.array([[0.64, 0.5], [0.36, 0.5], [0.5, 0.64], [0.5, 0.36]])    # +a, -a, +b, -b
_HALF_SPREAD = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, -0.1]])                # along the diameter
_BASE_UV = np.array([[0.22, 0.22], [0.78, 0.22], [0.22, 0.78], [0.78, 0.78]])


def _sample_weights() -> np.ndarray:
    """(16, 4) bilinear weights of a square's sample points on its corners (a, b), (a+1, b),
    (a, b+1), (a+1, b+1): 12 half points (4 directions x 3 along the mark's diameter), then
    the 4 base points."""
    spread = np.concatenate([_HALF_SPREAD[:, ::-1]] * 2 + [_HALF_SPREAD] * 2)   # (12, 2)
    uv = np.concatenate([np.repeat(_HALF_UV, len(_HALF_SPREAD), 0) + spread, _BASE_UV])
    u, v = uv.T
    return np.stack([(1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v], 1)


_SAMPLE_WEIGHTS = _sample_weights()


def read_squares(gray: np.ndarray, grid_px: np.ndarray, present: np.ndarray, params: DetectorParams):
    """Read every square whose four corners are known.

    ``grid_px`` (A, B, 2) corner pixels on the grid array, ``present`` (A, B) bool.
    Returns ``sq`` (S, 2) square cells (a, b) (top-left corner in grid coords), ``score``
    (S, 4) normalised contrast of the four half points (+a, -a, +b, -b: 1 = mark, 0 = base),
    ``valid`` (S,) bool where the square's contrast could be measured.
    """
    full = present[:-1, :-1] & present[1:, :-1] & present[:-1, 1:] & present[1:, 1:]
    sa, sb = np.nonzero(full)
    if not len(sa):
        return np.zeros((0, 2), int), np.zeros((0, 4)), np.zeros(0, bool)
    S = len(sa)
    # the four corners' x then y, (2S, 4); every sample point is bilinear in them: (2S, 16)
    cxy = np.stack([grid_px[sa, sb], grid_px[sa + 1, sb], grid_px[sa, sb + 1], grid_px[sa + 1, sb + 1]],
                   -1).transpose(1, 0, 2).reshape(2 * S, 4)
    sxy = cv2.gemm(cxy, _SAMPLE_WEIGHTS, 1.0, None, 0.0, flags=cv2.GEMM_2_T).astype(np.float32)
    vals = cv2.remap(gray, sxy[:S], sxy[S:], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float32)       # (S, 16)
    h3 = vals[:, :12].reshape(-1, 4, 3)
    half = (h3[..., 0] + h3[..., 1] + h3[..., 2]) / np.float32(3)
    b4 = np.sort(vals[:, 12:], axis=1)
    base = (b4[:, 1] + b4[:, 2]) / np.float32(2)          # the median of the four
    # the opposite colour level: the 4-neighbour squares' base values
    nbase = np.full(full.shape, np.nan, np.float32)
    nbase[sa, sb] = base
    padded = np.pad(nbase, 1, constant_values=np.nan)
    neigh = np.stack([padded[sa + 2, sb + 1], padded[sa, sb + 1], padded[sa + 1, sb + 2],
                      padded[sa + 1, sb]], 1)
    cnt = (~np.isnan(neigh)).sum(1)
    with np.errstate(all="ignore"):
        other = np.nansum(neigh, axis=1) / cnt
    # when no neighbour is read, the square's own brightest/darkest half point stands in
    hi, lo = half.max(1), half.min(1)
    alt = np.where(np.abs(hi - base) > np.abs(lo - base), hi, lo)
    other = np.where(np.isnan(other), alt, other)
    contrast = other - base
    valid = np.abs(contrast) > 8.0
    score = (half - base[:, None]) / np.where(valid, contrast, 1.0)[:, None]
    return np.stack([sa, sb], 1), score, valid


# --------------------------------------------------------------------------------------
# 5. decoding


def decode_offset(bits: np.ndarray, known: np.ndarray, layout, params: DetectorParams, diag: dict):
    """Absolute (row, col) of local square (0, 0), from local bits (R, C) with mask ``known``.

    Two independent readings must agree: (1) every complete m x n window is looked up in the
    board's code table and votes for an offset; (2) the whole observed bit map is compared
    with the board at EVERY offset (cv2.matchTemplate, squared difference under the mask =
    number of disagreeing bits). The offset is accepted when the best offset of (2) has at
    most ``max_bit_errors`` (or 1 %) disagreements, every other offset at least ``min_margin``
    (and twice the best's count) more,
    and either ``min_windows`` windows of (1) voted for it or, with no window voting for
    another offset (holes from occlusion, or a view too small for two complete windows), at
    least 3 m n bits were read and the margin is twice as large.

    Returns the offset or None (``diag['decode']`` says why).
    """
    idx = layout.window_index
    m, n = idx.m, idx.n
    board = idx.bits
    BR, BC = board.shape
    R, C = bits.shape
    lr, lc = np.nonzero(known)
    diag["bits_read"] = int(len(lr))
    if R < m or C < n or R > BR or C > BC:
        diag["decode"] = "observed squares do not fit the board's window"
        return None
    # (1) windows
    kc = np.cumsum(np.cumsum(np.pad(known.astype(np.int32), ((1, 0), (1, 0))), 0), 1)
    full = (kc[m:, n:] - kc[:-m, n:] - kc[m:, :-n] + kc[:-m, :-n]) == m * n
    wr, wc = np.nonzero(full)
    diag["windows"] = int(len(wr))
    votes: dict[tuple[int, int], int] = {}
    if len(wr):
        codes = pack_windows(np.where(known, bits, 0), m, n)[wr, wc]
        rc = idx.locate(codes)
        hit = rc[:, 0] >= 0
        diag["windows_valid"] = int(hit.sum())
        offs = rc[hit] - np.stack([wr[hit], wc[hit]], 1)
        if len(offs):
            # offsets are within +-(BR, BC): one integer key each (np.unique on rows is slow)
            key, count = np.unique((offs[:, 0] + BR) * (2 * BC + 1) + offs[:, 1] + BC, return_counts=True)
            a, b = np.divmod(key, 2 * BC + 1)
            votes = {(int(x) - BR, int(y) - BC): int(c) for x, y, c in zip(a, b, count, strict=True)}
    # (2) every offset
    score = cv2.matchTemplate(board.astype(np.float32), bits.astype(np.float32), cv2.TM_SQDIFF,
                              mask=known.astype(np.float32))
    score = np.rint(score).astype(np.int64)
    flat = np.argsort(score, axis=None)
    br, bc = np.unravel_index(flat[0], score.shape)
    best_err = int(score[br, bc])
    margin = int(score.flat[flat[1]] - best_err) if score.size > 1 else len(lr)
    agree = votes.get((int(br), int(bc)), 0)
    diag.update(windows_agree=agree, offsets_seen=len(votes), margin=margin, best_bit_errors=best_err)
    bad = board[lr + br, lc + bc] != bits[lr, lc]
    diag["bit_errors"] = [(int(a), int(b)) for a, b in zip(lr[bad] + br, lc[bad] + bc, strict=True)]
    allowed = max(params.max_bit_errors, int(params.bit_error_fraction * len(lr)))
    if best_err > allowed:
        diag["decode"] = f"{best_err} observed bits disagree with the board at the best offset"
        return None
    if margin < max(params.min_margin, 2 * best_err):
        diag["decode"] = f"ambiguous offset (runner-up only {margin} bit(s) worse)"
        return None
    if agree < params.min_windows:
        # one window that agrees is more evidence than none, not less: only a window that
        # votes for another offset stops the bit map from deciding alone
        contradicted = sum(votes.values()) > agree
        if contradicted or len(lr) < 3 * m * n or margin < 2 * params.min_margin:
            diag["decode"] = f"only {agree} window(s) agree with the best offset (need {params.min_windows})"
            return None
        diag["decoded_by"] = f"bit map ({agree} complete window(s), none against it)"
    return int(br), int(bc)


def _reach(pts, angle, strength, contrast, c_small, params: DetectorParams,
           max_radius: int) -> float | None:
    """Radius (downscaled px) around ``c_small`` holding ``max_radius`` squares in
    every direction, judged from the square size of a probe grid there; None when the
    probe finds no grid."""
    d = np.linalg.norm(pts - c_small, axis=1)
    probe = np.argsort(d)[:min(len(pts), 300)]
    sub_links = link_candidates(pts[probe], angle[probe], strength[probe], cKDTree(pts[probe]), params,
                                quads=False, contrast=contrast[probe])
    full = (sub_links >= 0).sum(1) == 4
    if full.sum() < 4:
        return None
    nodes = np.flatnonzero(full)
    nodes = nodes[np.argsort(d[probe][nodes])[:8]]
    lens = np.linalg.norm(pts[probe][sub_links[nodes]] - pts[probe][nodes][:, None], axis=2)
    step = float(np.max(lens))
    return float(d[probe][nodes[0]] + (max_radius + 0.5) * step * 1.25)


# --------------------------------------------------------------------------------------
# the detector: named stages, each raising _NotFound with the reason the detection fails


class _NotFound(Exception):
    """A stage found no board; the message is :attr:`Detection.reason`."""


@dataclass
class _Candidates:
    pts: np.ndarray          # (K, 2) float32, downscaled px
    angle: np.ndarray        # (K,) bright-diagonal angle, rad
    strength: np.ndarray     # (K,) saddle response over the local contrast squared
    centre: np.ndarray       # (2,) seed position, downscaled px
    scale: int               # downscale factor
    reach: float | None      # search radius (downscaled px) with params.max_radius, else None
    contrast: np.ndarray | None = None   # (K,) local grey range (smoothed); None: not compared

    def full_res(self, index: np.ndarray) -> np.ndarray:
        """(M, 2) float64 full-resolution px of candidates ``index`` (INTER_AREA centres)."""
        f = self.scale
        return self.pts[index].astype(np.float64) * f + (f - 1) / 2.0


@dataclass
class _Corners:
    cells: np.ndarray        # (N, 2) int grid cells (a, b), shifted so the minimum is (0, 0)
    px: np.ndarray           # (N, 2) float64 refined corners, NaN where dropped
    ok: np.ndarray           # (N,) bool refined and on the smooth grid
    step_len: np.ndarray     # (N,) local square size, px
    grid_px: np.ndarray      # (A + 2, B + 2, 2) px on the grid array (cell + 1), NaN: none


@dataclass
class _BitMap:
    bits: np.ndarray         # (R, C) uint8 local board rows/cols
    known: np.ndarray        # (R, C) bool
    ydir: np.ndarray         # (2,) grid direction of board +y (rows)
    xdir: np.ndarray         # (2,) grid direction of board +x (cols)
    rc0: np.ndarray          # (2,) local (row, col) of bit map entry (0, 0)

    def corner_rc(self, cells: np.ndarray) -> np.ndarray:
        """(N, 2) local board (row, col) of corner cells (N, 2), relative to the bit map."""
        return np.stack([cells @ self.ydir, cells @ self.xdir], -1) - self.rc0


def find_candidates(gray: np.ndarray, params: DetectorParams, centre: tuple[float, float] | None,
                    diag: dict) -> _Candidates:
    """Stage 1: saddle candidates on the downscaled image, in the whole image or, with
    ``params.max_radius``, only in the box the squares around ``centre`` can reach."""
    h, w = gray.shape
    f = params.downscale
    small = cv2.resize(gray, (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
    sh, sw = small.shape
    cu, cv = centre if centre is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
    c_small = np.array([(cu - (f - 1) / 2.0) / f, (cv - (f - 1) / 2.0) / f])
    found = None
    reach = None
    if params.max_radius:
        # Only the squares near the centre are wanted: probe the square size in a small box
        # at the centre, then search only the box those squares can reach.
        def box(rx, ry):
            x0, y0 = int(max(0, c_small[0] - rx)), int(max(0, c_small[1] - ry))
            x1, y1 = int(min(sw, c_small[0] + rx + 1)), int(min(sh, c_small[1] + ry + 1))
            p_, a_, s_, k_ = saddle_candidates(small[y0:y1, x0:x1], params)
            return p_ + np.array([x0, y0], np.float32), a_, s_, k_

        p_, a_, s_, k_ = box(sw / 6, sh / 6)
        reach = (_reach(p_, a_, s_, k_, c_small, params, params.max_radius)
                 if len(p_) >= params.min_corners else None)
        if reach is not None:
            found = box(reach + 4, reach + 4)
            diag["search"] = f"centre box, radius {reach:.0f} px (downscaled)"
    if found is None:
        found = saddle_candidates(small, params)
        diag["search"] = "whole image"
    pts, angle, strength, contrast = found
    diag["candidates"] = int(len(pts))
    if len(pts) < params.min_corners:
        raise _NotFound("no checkerboard corners found")
    if reach is not None:
        keep = np.linalg.norm(pts - c_small, axis=1) <= reach
        pts, angle, strength, contrast = pts[keep], angle[keep], strength[keep], contrast[keep]
        diag["candidates_used"] = int(len(pts))
    return _Candidates(pts, angle, strength, c_small, f, reach, contrast)


def link_grid(cands: _Candidates, params: DetectorParams, diag: dict) -> tuple[np.ndarray, np.ndarray]:
    """Stage 2: links between candidates and the grid grown on their largest piece, from
    its fully linked candidate nearest the centre (:func:`_largest_grid`).

    Returns ``cells`` (M, 2) int grid coordinates and ``index`` (M,) the candidate of each
    (within ``params.max_radius`` squares of the seed when that is set).
    """
    pts = cands.pts
    # an unbalanced tree (sliding midpoint) builds in half the time and answers the same
    tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
    links = link_candidates(pts, cands.angle, cands.strength, tree, params, contrast=cands.contrast)
    full_nodes = np.flatnonzero((links >= 0).sum(1) == 4)
    diag["linked"] = int(len(full_nodes))
    if len(full_nodes) < 4:
        raise _NotFound("no checkerboard grid found")
    cells, index, removed = _largest_grid(links, full_nodes, pts, cands.centre)
    if len(cells) < params.min_corners:
        raise _NotFound("no checkerboard grid around the image centre")
    diag["closure_removed"] = removed
    if params.max_radius:
        sel = np.abs(cells).max(1) <= params.max_radius
        cells, index = cells[sel], index[sel]
    diag["grid_corners"] = int(len(cells))
    return cells, index


def _largest_grid(links: np.ndarray, full_nodes: np.ndarray, pts: np.ndarray,
                  centre: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The largest grid :func:`grow_grid` finds among the link graph's pieces, each seeded
    at its fully linked candidate nearest ``centre`` (downscaled px): ``(cells, index,
    removed)`` as grow_grid returns them (empty when no piece has a fully linked node).

    The links can leave the board in pieces that no link joins: where the squares shrink
    across a steep view, a column of corners too weak or too small to link cuts the far
    part off. Seeding only at the fully linked candidate nearest the centre then grows
    whichever piece lies there, which can be a strip of a few squares, too small for one
    code window, beside the board's bulk. Pieces are grown largest first, until no
    remaining piece has more nodes than the best grid (a grid never exceeds its piece).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    K = len(links)
    src, slot = np.nonzero(links >= 0)
    graph = csr_matrix((np.ones(len(src), np.int8), (src, links[src, slot])), shape=(K, K))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label)
    by_distance = full_nodes[np.argsort(np.linalg.norm(pts[full_nodes] - centre, axis=1), kind="stable")]
    # each piece's fully linked node nearest the centre (np.unique keeps the first)
    pieces, first = np.unique(label[by_distance], return_index=True)
    seeds = by_distance[first][np.argsort(-size[pieces], kind="stable")]
    best: tuple[np.ndarray, np.ndarray, int] = (np.zeros((0, 2), int), np.zeros(0, int), 0)
    for seed in seeds:
        if size[label[seed]] <= len(best[0]):
            break
        grown = grow_grid(int(seed), links)
        if len(grown[0]) > len(best[0]):
            best = grown
    return best


def refine_grid(gray: np.ndarray, cells: np.ndarray, px: np.ndarray, params: DetectorParams,
                diag: dict) -> _Corners:
    """Stage 3: sub-pixel corners at full resolution (``px`` (N, 2) first guesses at grid
    ``cells``), then the smooth-grid checks that drop wrong candidates."""
    cells = cells - cells.min(0)
    A, B = cells.max(0) + 1
    ga, gb = cells.T
    grid_px = np.full((A + 2, B + 2, 2), np.nan)
    grid_px[ga + 1, gb + 1] = px
    # local step: distance to the nearest present 4-neighbour
    at = ((ga + 1) * (B + 2) + gb + 1)[:, None] + _DIRS[:, 0] * (B + 2) + _DIRS[:, 1]   # (N, 4)
    dx = np.take(grid_px[..., 0].ravel(), at) - px[:, :1]
    dy = np.take(grid_px[..., 1].ravel(), at) - px[:, 1:]
    step_len = np.fmin.reduce(np.sqrt(dx * dx + dy * dy), axis=1)      # NaN: no neighbour
    step_len[np.isnan(step_len)] = np.inf
    step_len = np.where(np.isfinite(step_len), step_len, np.median(step_len[np.isfinite(step_len)]))
    px, ok = refine_corners(gray, px, step_len, params)
    diag["not_refined"] = int((~ok).sum())
    px[~ok] = np.nan
    grid_px[ga + 1, gb + 1] = px
    off_grid = _off_grid(grid_px, ga + 1, gb + 1, params.max_grid_deviation)
    grid_px[ga[off_grid] + 1, gb[off_grid] + 1] = np.nan
    off_grid |= _unsupported(grid_px, ga + 1, gb + 1)
    diag["off_grid"] = int(off_grid.sum())
    px[off_grid] = np.nan
    ok &= ~off_grid
    grid_px[ga + 1, gb + 1] = px
    return _Corners(cells, px, ok, step_len, grid_px)


# grid offsets read by _off_grid, in blocks: the opposite pairs (+a, +b | -a, -b), then
# for the four diagonals (da, db) the parallelogram's (da, 0) | (0, db) | (da, db)
_NB_OFF = np.array([[1, 0], [0, 1], [-1, 0], [0, -1],
                    [1, 0], [1, 0], [-1, 0], [-1, 0], [0, 1], [0, -1], [0, 1], [0, -1],
                    [1, 1], [1, -1], [-1, 1], [-1, -1]])


def _off_grid(grid_px: np.ndarray, ia: np.ndarray, ib: np.ndarray, max_dev: float) -> np.ndarray:
    """(N,) bool: the corner at grid index (ia, ib) lies more than ``max_dev`` squares from
    the midpoint of its opposite neighbours or from the parallelogram of three neighbours
    (a wrong candidate in a cell). Tests that lack a neighbour (NaN) do not count."""
    W = grid_px.shape[1] + 2
    at = (ia + 1) * W + ib + 1
    idx = at[:, None] + _NB_OFF[:, 0] * W + _NB_OFF[:, 1]
    planes = []
    for k in range(2):                                  # x then y, each (N, 1) and (N, 16)
        pad = np.pad(grid_px[..., k], 1, constant_values=np.nan).ravel()
        planes.append((np.take(pad, at)[:, None], np.take(pad, idx)))
    (cx, nx), (cy, ny) = planes

    def norm(ax, ay):
        return np.sqrt(ax * ax + ay * ay)

    with np.errstate(invalid="ignore"):
        # midpoint of opposite neighbours (columns 0:2 and 2:4), along a and along b
        mid = (norm(cx - 0.5 * (nx[:, 0:2] + nx[:, 2:4]), cy - 0.5 * (ny[:, 0:2] + ny[:, 2:4]))
               / (0.5 * norm(nx[:, 0:2] - nx[:, 2:4], ny[:, 0:2] - ny[:, 2:4])))
        # parallelogram completion: (da, 0), (0, db), (da, db) in columns 4:8, 8:12, 12:16
        ax_, bx, abx = nx[:, 4:8], nx[:, 8:12], nx[:, 12:16]
        ay_, by, aby = ny[:, 4:8], ny[:, 8:12], ny[:, 12:16]
        scale = 0.5 * (norm(ax_ - abx, ay_ - aby) + norm(bx - abx, by - aby))
        par = norm(cx - (ax_ + bx - abx), cy - (ay_ + by - aby)) / scale
        dev = np.fmax(np.fmax.reduce(mid, axis=1), np.fmax.reduce(par, axis=1))
    return dev > max_dev       # NaN (no test possible) is not off the grid


def _unsupported(grid_px: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """(N,) bool: corners at grid index (ia, ib) left without a present neighbour along
    each grid axis, once every such corner is removed (to a fixed point: removing one can
    strand another). Such a corner has no neighbour pair that could check it.
    ``grid_px`` is updated in place (NaN at the removed corners)."""
    out = np.zeros(len(ia), bool)
    for _ in range(len(ia)):
        pres = np.pad(~np.isnan(grid_px[..., 0]), 1)
        sup = ((pres[ia + 2, ib + 1] | pres[ia, ib + 1]) & (pres[ia + 1, ib + 2] | pres[ia + 1, ib]))
        new = pres[ia + 1, ib + 1] & ~sup
        if not new.any():
            break
        out |= new
        grid_px[ia[new], ib[new]] = np.nan
    return out


def read_bit_map(gray: np.ndarray, corners: _Corners, params: DetectorParams, diag: dict) -> _BitMap:
    """Stage 4: read every square with four corners, find the board's "up" from the mark
    direction (majority), and lay the bits out in local board (row, col) order."""
    present = ~np.isnan(corners.grid_px[..., 0])
    sq, score, valid = read_squares(gray, corners.grid_px, present, params)
    diag["squares"] = int(len(sq))
    if not len(sq):
        raise _NotFound("no complete square in the grid")
    sq = sq - 1                                   # grid array index -> cell coordinates
    best = np.argmax(score, axis=1)
    top = score[np.arange(len(sq)), best]
    marked = valid & (top > params.mark_threshold)
    diag["marks"] = int(marked.sum())
    if not marked.any():
        raise _NotFound("no coding marks readable")
    votes = np.bincount(best[marked], minlength=4)
    up = int(np.argmax(votes))
    diag["mark_direction_votes"] = votes.tolist()
    # Board "up" (-y) is grid direction _DIRS[up]; board +y is its negative and board +x is
    # +y turned by -90 degrees in the right-handed (a, b) frame: (p, q) -> (q, -p).
    ydir = -_DIRS[up]
    xdir = np.array([ydir[1], -ydir[0]])
    diag["rotation_quarter_turns"] = int({(1, 0): 0, (0, 1): 1, (-1, 0): 2, (0, -1): 3}[tuple(xdir)])
    # squares: local board (row, col) of the square's top-left corner = min over its corners
    m0 = _BitMap(np.zeros((0, 0), np.uint8), np.zeros((0, 0), bool), ydir, xdir, np.zeros(2, int))
    sq_rc = np.stack([m0.corner_rc(sq + o) for o in ([0, 0], [1, 0], [0, 1], [1, 1])], 0).min(0)
    wrong_dir = marked & (best != up)
    rc0 = sq_rc.min(0)
    sq_rc = sq_rc - rc0
    R, C = sq_rc.max(0) + 1
    bits = np.zeros((R, C), np.uint8)
    known = np.zeros((R, C), bool)
    use = valid & ~wrong_dir & (np.abs(top - params.mark_threshold) > params.mark_margin)
    bits[sq_rc[use, 0], sq_rc[use, 1]] = marked[use]
    known[sq_rc[use, 0], sq_rc[use, 1]] = True
    diag["marks_wrong_direction"] = int(wrong_dir.sum())
    return _BitMap(bits, known, ydir, xdir, rc0)


def board_corners(corners: _Corners, bit_map: _BitMap, offset: tuple[int, int], layout,
                  params: DetectorParams, diag: dict) -> Detection:
    """Stage 6: absolute inner-corner ids of the refined corners from the decoded offset,
    sorted by id; corners outside the inner corners are dropped."""
    ids = bit_map.corner_rc(corners.cells) + np.array(offset)
    inner = (ids[:, 0] >= 1) & (ids[:, 0] <= layout.rows - 1) & (ids[:, 1] >= 1) & (ids[:, 1] <= layout.cols - 1)
    diag["corners_outside_board"] = int((~inner).sum())
    inner &= corners.ok
    order = np.lexsort((ids[inner, 1], ids[inner, 0]))
    ids = ids[inner][order]
    if len(ids) < params.min_corners:
        raise _NotFound("too few corners on the board")
    return Detection(True, ids.astype(int), corners.px[inner][order], "", diag,
                     corners.step_len[inner][order])


def detect_board(gray: np.ndarray, layout, params: DetectorParams | None = None,
                 centre: tuple[float, float] | None = None) -> Detection:
    """Find the coded board in a gray uint8 image (h, w); see the module docstring.

    ``layout`` is a :class:`~armcal.calibration.vision.board.BoardLayout` (``rows``,
    ``cols``, ``window_index``). ``centre`` (u, v) px is where the grid is seeded (default
    the image centre); with ``params.max_radius`` only squares that close to the seed are
    read, which is all the centre-window measurement needs.
    """
    params = params or DetectorParams()
    t0 = time.perf_counter()
    diag: dict[str, Any] = {}
    if gray is None or gray.ndim != 2 or gray.dtype != np.uint8:
        return _fail("image is not a 2-D uint8 gray image", diag)
    try:
        cands = find_candidates(gray, params, centre, diag)
        cells, index = link_grid(cands, params, diag)
        diag["t_grid_ms"] = 1e3 * (time.perf_counter() - t0)
        corners = refine_grid(gray, cells, cands.full_res(index), params, diag)
        diag["t_refine_ms"] = 1e3 * (time.perf_counter() - t0)
        bit_map = read_bit_map(gray, corners, params, diag)
        offset = decode_offset(bit_map.bits, bit_map.known, layout, params, diag)
        diag["t_decode_ms"] = 1e3 * (time.perf_counter() - t0)
        if offset is None:
            raise _NotFound(f"board not decoded: {diag.get('decode', '?')}")
        return board_corners(corners, bit_map, offset, layout, params, diag)
    except _NotFound as exc:
        return _fail(str(exc), diag)
