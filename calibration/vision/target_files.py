"""Printable content of the standard targets (chessboard, ChArUco, circle grid): PNG pixels,
SVG text and PDF bytes at true scale. (The coded board's are in board_files.py.)

One list of shapes in page millimetres (:func:`target_print_items`, y down) gives the SVG and
the PDF; the page is the pattern's extent plus ``margin_mm`` on every side, with the coded
board's two 100 mm rulers along the pattern's bottom and left edges and one title line.
Extents (target frame, mm): the squares area of a chessboard ((cols + 1) x (rows + 1)
squares) and of a ChArUco board; for a circle grid the disc centres' area grown by half a
spacing on every side (an origin disc is at most one spacing across, so it stays inside).
Writing the files is the caller's job (armcal.tools)::

    png, origin_px, ppm = target_png(target)     # (H, W) uint8; origin in continuous px
    svg = target_svg(target)                     # str
    pdf = target_pdf(target)                     # bytes, one page, MediaBox = page in points

board.png: a chessboard's squares are exact box coverage, a circle grid's discs area-sampled
(8 x 8 samples in the pixels an outline crosses), a ChArUco board is OpenCV's
``CharucoBoard.generateImage`` at a whole number of pixels per square (so ``ppm`` can differ
slightly from the target's ``px_per_mm``: it is returned and written to layout.yaml). In every
case the pattern's top-left corner falls on a pixel boundary. SVG and PDF draw the same
geometry as vectors: ChArUco markers cell by cell from ``cv2.aruco.generateImageMarker``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .board_files import (
    _KAPPA,
    TITLE_MM,
    _fmt,
    _ruler_len,
    _xml,
    finish_png,
    paint_rect,
    pdf_document,
    pdf_text_ops,
    ruler_items,
)
from .targets import CharucoTarget, ChessboardTarget, CirclesTarget, StandardTarget, aruco_dictionary

Rect = tuple[float, float, float, float]


@dataclass(frozen=True)
class TargetPrint:
    """Shapes of one print in page mm (y down): ``black`` rects, then ``white`` rects over
    them (ChArUco marker cells), black ``discs`` (cx, cy, r), the ``ruler`` rects and
    ``texts`` (x, y_baseline, size_mm, text). ``origin_mm``: the target frame's origin on
    the page."""

    page_mm: tuple[float, float]
    origin_mm: tuple[float, float]
    black: list[Rect]
    white: list[Rect]
    discs: list[tuple[float, float, float]]
    ruler: list[Rect]
    texts: list[tuple[float, float, float, str]]


def pattern_extent(target: StandardTarget) -> Rect:
    """(x0, y0, w, h) mm in the target frame: the area the print's pattern covers."""
    if isinstance(target, CirclesTarget):
        p = target.spacing_mm
        return -0.5 * p, -0.5 * p, target.cols * p, target.rows * p
    if isinstance(target, (ChessboardTarget, CharucoTarget)):
        w, h = target.size_mm
        return 0.0, 0.0, w, h
    raise TypeError(f"no standard print for a {target.kind} target (board_files.py prints the coded board)")


def target_title(target: StandardTarget) -> str:
    """The print's title line: what the target is and how to check the scale."""
    name = f" {target.name}" if target.name else ""
    if isinstance(target, ChessboardTarget):
        what = (f"armcal chessboard{name}: {target.cols} x {target.rows} inner corners, squares of "
                f"{target.square_mm:g} mm")
    elif isinstance(target, CharucoTarget):
        what = (f"armcal ChArUco{name}: {target.squares_x} x {target.squares_y} squares of {target.square_mm:g} mm, "
                f"markers {target.marker_mm:g} mm {target.dictionary}"
                f"{' (legacy layout)' if target.legacy_pattern else ''}")
    elif isinstance(target, CirclesTarget):
        origin = ("" if target.origin_diameter_mm is None else
                  f", the origin disc {target.origin_diameter_mm:g} mm")
        what = (f"armcal circle grid{name}: {target.cols} x {target.rows} discs of {target.diameter_mm:g} mm, "
                f"{target.spacing_mm:g} mm apart{origin}")
    else:
        raise TypeError(f"no standard print for a {target.kind} target")
    _, _, w, h = pattern_extent(target)
    return f"{what}. Print at 100 %: rulers {_ruler_len(w)} mm / {_ruler_len(h)} mm."


def target_print_items(target: StandardTarget, margin_mm: float | None = None) -> TargetPrint:
    """Every shape of the print (``margin_mm`` default: the target's)."""
    mg = float(target.margin_mm if margin_mm is None else margin_mm)
    x0, y0, w, h = pattern_extent(target)
    ox, oy = mg - x0, mg - y0                      # target origin on the page
    black: list[Rect] = []
    white: list[Rect] = []
    discs: list[tuple[float, float, float]] = []
    if isinstance(target, ChessboardTarget):
        s = target.square_mm
        black = [(ox + c * s, oy + r * s, s, s) for r in range(target.rows + 1)
                 for c in range(target.cols + 1) if (r + c) % 2 == 0]
    elif isinstance(target, CharucoTarget):
        black, white = _charuco_rects(target, ox, oy)
    elif isinstance(target, CirclesTarget):
        p, rad = target.spacing_mm, 0.5 * target.diameters_mm()          # (P,) each disc's own radius
        discs = [(ox + c * p, oy + r * p, float(rad[r * target.cols + c]))
                 for r in range(target.rows) for c in range(target.cols)]
    ruler, texts = ruler_items(mg, mg, w, h)
    page = (w + 2 * mg, h + 2 * mg)
    text = target_title(target)
    # one line across the page: OpenCV's Hershey font, the widest used, is ~0.9 em per character
    size = max(1.0, min(TITLE_MM, (page[0] - mg - 2.0) / (0.9 * len(text))))
    texts.append((mg, mg - 0.4 * mg, size, text))
    return TargetPrint(page, (ox, oy), black, white, discs, ruler, texts)


def _charuco_rects(target: CharucoTarget, ox: float, oy: float) -> tuple[list[Rect], list[Rect]]:
    """Black rects (the squares without a marker, each marker's square) and the white rects
    of the markers' white cells (runs along each row), page mm; placement and ids from
    OpenCV's board (``getObjPoints``, ``getIds``), cells from ``generateImageMarker``."""
    import cv2

    board = target.opencv_board()
    s, m = target.square_mm, target.marker_mm
    dictionary = aruco_dictionary(target.dictionary)
    cells = int(dictionary.markerSize) + 2
    cell = m / cells
    black: list[Rect] = []
    white: list[Rect] = []
    with_marker = set()
    for corners, mid in zip(np.asarray(board.getObjPoints()), np.asarray(board.getIds()).ravel(), strict=True):
        x, y = float(corners[0][0]), float(corners[0][1])           # the marker's top-left corner
        with_marker.add((int(y // s), int(x // s)))
        black.append((ox + x, oy + y, m, m))
        bits = cv2.aruco.generateImageMarker(dictionary, int(mid), cells, borderBits=1) > 127
        for i in range(cells):
            j = 0
            while j < cells:
                if bits[i, j]:
                    k = j
                    while k < cells and bits[i, k]:
                        k += 1
                    white.append((ox + x + j * cell, oy + y + i * cell, (k - j) * cell, cell))
                    j = k
                else:
                    j += 1
    squares = [(ox + c * s, oy + r * s, s, s) for r in range(target.squares_y) for c in range(target.squares_x)
               if (r, c) not in with_marker]
    return squares + black, white


# --- PNG ----------------------------------------------------------------------------------------

def target_png(target: StandardTarget, px_per_mm: float | None = None) -> tuple[np.ndarray, tuple[float, float], float]:
    """The page as an (H, W) uint8 image, 0 black and 255 white; returns it, the target
    origin ``(u, v)`` in continuous px ((0, 0) = top-left corner of pixel (0, 0)) and the
    px per mm used. The margin is rounded to whole pixels (and, for ChArUco, the square)."""
    ppm = float(px_per_mm or target.px_per_mm)
    if isinstance(target, CharucoTarget):
        q = max(1, int(round(target.square_mm * ppm)))                   # px per square
        ppm = q / target.square_mm
    margin_px = int(round(target.margin_mm * ppm))
    items = target_print_items(target, margin_px / ppm)
    W, H = int(round(items.page_mm[0] * ppm)), int(round(items.page_mm[1] * ppm))
    out = np.ones((H, W), np.float32)
    if isinstance(target, CharucoTarget):
        img = target.opencv_board().generateImage((target.squares_x * q, target.squares_y * q),
                                                  marginSize=0, borderBits=1)
        out[margin_px:margin_px + img.shape[0], margin_px:margin_px + img.shape[1]] = img / np.float32(255)
    else:
        for x, y, rw, rh in items.black:
            paint_rect(out, x * ppm, y * ppm, rw * ppm, rh * ppm)
    for cx, cy, r in items.discs:
        _paint_disc(out, cx * ppm, cy * ppm, r * ppm)
    png = finish_png(out, items.ruler, items.texts, ppm)
    return png, (items.origin_mm[0] * ppm, items.origin_mm[1] * ppm), ppm


def _paint_disc(img: np.ndarray, cx: float, cy: float, r: float, n: int = 8) -> None:
    """Darken img (1 = white) by a black disc's area coverage, px in the continuous
    convention: pixels wholly inside or outside exactly, the others by n x n samples."""
    H, W = img.shape
    u0, u1 = max(0, int(np.floor(cx - r)) - 1), min(W, int(np.ceil(cx + r)) + 1)
    v0, v1 = max(0, int(np.floor(cy - r)) - 1), min(H, int(np.ceil(cy + r)) + 1)
    if u1 <= u0 or v1 <= v0:
        return
    uc = np.arange(u0, u1) + 0.5 - cx
    vc = np.arange(v0, v1) + 0.5 - cy
    d = np.sqrt(vc[:, None] ** 2 + uc[None, :] ** 2)
    cover = (d <= r - 0.7072).astype(np.float32)
    edge = np.abs(d - r) < 0.7072
    iy, ix = np.nonzero(edge)
    if len(iy):
        t = (np.arange(n) + 0.5) / n - 0.5
        su = uc[ix][:, None, None] + t[None, None, :]
        sv = vc[iy][:, None, None] + t[None, :, None]
        cover[iy, ix] = ((su * su + sv * sv) <= r * r).reshape(len(iy), -1).mean(1)
    img[v0:v1, u0:u1] *= 1.0 - cover


# --- SVG ----------------------------------------------------------------------------------------

def target_svg(target: StandardTarget) -> str:
    """A vector SVG of the page in millimetres (width/height in mm, viewBox in mm)."""
    items = target_print_items(target)
    pw, ph = items.page_mm
    f = _fmt

    def rects(rs):
        return [f'<rect x="{f(x)}" y="{f(y)}" width="{f(w)}" height="{f(h)}"/>' for x, y, w, h in rs]

    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{f(pw)}mm" height="{f(ph)}mm" '
        f'viewBox="0 0 {f(pw)} {f(ph)}">',
        f'<title>{_xml(target_title(target))}</title>',
        f'<rect x="0" y="0" width="{f(pw)}" height="{f(ph)}" fill="#ffffff"/>',
        '<g fill="#000000" shape-rendering="crispEdges">', *rects(items.black), '</g>',
        '<g fill="#ffffff" shape-rendering="crispEdges">', *rects(items.white), '</g>',
        '<g fill="#000000">',
    ]
    out += [f'<circle cx="{f(cx)}" cy="{f(cy)}" r="{f(r)}"/>' for cx, cy, r in items.discs]
    out += rects(items.ruler)
    out += [f'<text x="{f(x)}" y="{f(y)}" font-family="Helvetica, Arial, sans-serif" '
            f'font-size="{f(size)}">{_xml(text)}</text>' for x, y, size, text in items.texts]
    out += ['</g>', '</svg>', '']
    return "\n".join(out)


# --- PDF ----------------------------------------------------------------------------------------

def target_pdf(target: StandardTarget) -> bytes:
    """A one-page PDF 1.4 at true scale (board_files.pdf_document): the black rects, the
    white marker cells, the discs (four cubic Bezier quarter circles each), the rulers and
    the title in Helvetica."""
    items = target_print_items(target)
    f = _fmt
    ops = ["0 g", *(f"{f(x)} {f(y)} {f(w)} {f(h)} re" for x, y, w, h in items.black), "f"]
    if items.white:
        ops += ["1 g", *(f"{f(x)} {f(y)} {f(w)} {f(h)} re" for x, y, w, h in items.white), "f", "0 g"]
    for cx, cy, r in items.discs:
        k = _KAPPA * r
        ops.append(f"{f(cx + r)} {f(cy)} m "
                   f"{f(cx + r)} {f(cy + k)} {f(cx + k)} {f(cy + r)} {f(cx)} {f(cy + r)} c "
                   f"{f(cx - k)} {f(cy + r)} {f(cx - r)} {f(cy + k)} {f(cx - r)} {f(cy)} c "
                   f"{f(cx - r)} {f(cy - k)} {f(cx - k)} {f(cy - r)} {f(cx)} {f(cy - r)} c "
                   f"{f(cx + k)} {f(cy - r)} {f(cx + r)} {f(cy - k)} {f(cx + r)} {f(cy)} c h")
    if items.discs:
        ops.append("f")
    ops += [*(f"{f(x)} {f(y)} {f(w)} {f(h)} re" for x, y, w, h in items.ruler), "f"]
    ops += pdf_text_ops(items.texts)
    return pdf_document(ops, items.page_mm)
