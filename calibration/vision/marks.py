"""A scale bar's coded marks in an image: which mark, and its point to a few hundredths of a pixel.

A mark is a cross (a 2 x 2 checker of ``cross_mm`` squares; its saddle is the mark's point)
with an ArUco marker of OpenCV's ``DICT_4X4_50`` beside it that names it: the marker's
centre lies ``offset_mm`` from the cross along the marker's -x (the cross to the marker's
right as it is printed)::

    geometry = MarkGeometry(marker_mm=20, cross_mm=8, offset_mm=20)
    found = detect_marks(gray, (3, 7), geometry)     # {3: (u, v) px, 7: ...} the marks seen

OpenCV finds and decodes the markers (``cv2.aruco.ArucoDetector``); their corners, good to
about a pixel, place the cross through the marker's homography, and the saddle refinement of
the board's corners (:func:`~.detect.refine_saddle`) finds the cross's point: 0.022 px RMS
on the simulated camera's rendered, blurred, noisy MJPG frames at 300 mm, against about
1 px for the marker's own corners (tests/test_scale_bar.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DICTIONARY = "DICT_4X4_50"
"""The ArUco dictionary of the marks' markers."""
MAX_REFINE_MOVE_PX = 3.0
"""A cross refined further than this from where its marker puts it is not taken."""


@dataclass(frozen=True)
class MarkGeometry:
    """A mark as printed (mm): the marker's side, a square of the cross, and the cross's
    centre from the marker's centre along the marker's +x."""

    marker_mm: float = 20.0
    cross_mm: float = 8.0
    offset_mm: float = 20.0


def mark_image(marker_id: int, geometry: MarkGeometry = MarkGeometry(), px_per_mm: float = 20.0) -> np.ndarray:
    """(h, w) uint8 image of one mark for printing at ``px_per_mm``: the marker of
    ``marker_id`` with its cross on its +x side, a white margin of one and a half marker cells
    round both. Image rows are the mark's +y, so the cross's black squares are the top left and
    bottom right ones (as :func:`detect_marks` and the simulated bar expect)."""
    import cv2

    s, c, off = geometry.marker_mm, geometry.cross_mm, geometry.offset_mm
    quiet = 1.5 * s / 6
    x0, x1 = min(-off - s / 2, -c) - quiet, max(-off + s / 2, c) + quiet
    y1 = max(s / 2, c) + quiet
    w, h = int(round((x1 - x0) * px_per_mm)), int(round(2 * y1 * px_per_mm))
    img = np.full((h, w), 255, np.uint8)
    col = (np.arange(w) + 0.5) / px_per_mm + x0          # pixel centres, mm
    row = (np.arange(h) + 0.5) / px_per_mm - y1
    u, v = np.meshgrid(col, row)
    img[(np.abs(u) < c) & (np.abs(v) < c) & (u * v > 0)] = 0
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))
    cells = cv2.aruco.generateImageMarker(d, int(marker_id), 6, borderBits=1)
    inside = (np.abs(u + off) < s / 2) & (np.abs(v) < s / 2)
    i = np.clip(((v + s / 2) / s * 6).astype(int), 0, 5)
    j = np.clip(((u + off + s / 2) / s * 6).astype(int), 0, 5)
    img[inside] = cells[i[inside], j[inside]]
    return img


def detect_marks(gray: np.ndarray, ids, geometry: MarkGeometry = MarkGeometry()) -> dict[int, np.ndarray]:
    """The marks of ``ids`` that ``gray`` ((h, w) uint8) shows: {id: (2,) pixel of the cross's
    saddle}. A marker seen twice, or whose cross does not refine to a clean saddle near where
    the marker puts it, is left out."""
    import cv2

    from .detect import refine_saddle

    wanted = {int(i) for i in ids}
    params = cv2.aruco.DetectorParameters()
    # thresholding windows of 13 and 23 px, not OpenCV's 3, 13 and 23: the 3 px pass only finds
    # markers whose cells are under 2 px, whose cross is too small to refine, and it took 60 %
    # of the time (59 -> 22 ms a 1080p frame, the same marks found; benchmarks/scale_bar_marks.py)
    params.adaptiveThreshWinSizeMin, params.adaptiveThreshWinSizeMax = 13, 23
    params.adaptiveThreshWinSizeStep = 10
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY)), params)
    corners, found, _ = detector.detectMarkers(gray)
    if found is None:
        return {}
    seen: dict[int, list[np.ndarray]] = {}
    for c, i in zip(corners, np.asarray(found).ravel(), strict=True):
        if int(i) in wanted:
            seen.setdefault(int(i), []).append(np.asarray(c, np.float64).reshape(4, 2))
    s = geometry.marker_mm / 2
    square = np.array([[-s, -s], [s, -s], [s, s], [-s, s]], np.float32)
    out = {}
    for i, cs in seen.items():
        if len(cs) != 1:
            continue
        H = cv2.getPerspectiveTransform(square, cs[0].astype(np.float32))
        guess = cv2.perspectiveTransform(np.array([[[geometry.offset_mm, 0.0]]], np.float32), H)
        guess = guess.reshape(1, 2).astype(np.float64)
        cross_px = np.linalg.norm(cs[0][1] - cs[0][0]) / geometry.marker_mm * geometry.cross_mm
        sigma = max(cross_px / 4, 1.0)
        p, ok = guess, np.array([True])
        for _ in range(2):          # the marker's corners can be a pixel off: a second pass settles
            p, ok, _asym = refine_saddle(gray, p, sigma)
        if ok[0] and np.linalg.norm(p[0] - guess[0]) <= MAX_REFINE_MOVE_PX:
            out[i] = p[0]
    return out
