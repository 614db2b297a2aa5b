"""Printable content of a board: PNG pixels, SVG text and PDF bytes, all at true scale.

Everything is drawn from one list of shapes in page millimetres (:func:`print_items`), so the
three files agree: page = board + ``margin_mm`` on every side, y down, the board origin at
(margin_mm, margin_mm). The margin carries two 100 mm rulers (mm ticks, longer every 5 and 10
mm, labelled every 10 mm) along the bottom and left edges of the board, and one line of text saying what the board
is and how to check the print's scale. Writing the files is the caller's job (armcal.tools)::

    png = board_png(layout)            # (H, W) uint8, H = round(page_h_mm * px_per_mm)
    svg = board_svg(layout)            # str
    pdf = board_pdf(layout)            # bytes, one page, MediaBox = page size in points
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import mseq
from .board import BLACK, BoardLayout
from .scale_marks import caliper_marks

MM_TO_PT = 72.0 / 25.4
RULER_MM = 100
RULER_GAP_MM = 3.0
TICK_WIDTH_MM = 0.2
TICK_MM = {1: 2.0, 5: 3.5, 10: 5.0}
LABEL_MM = 2.0
TITLE_MM = 3.0
CROSS_FROM, CROSS_TO, CROSS_BAR = 0.2, 0.35, 0.015
"""Caliper cross: L bars from 0.2 to 0.35 square sides off the corner, 0.015 s wide (0.3 mm on
20 mm squares, at least a ruler tick)."""
_KAPPA = 0.5522847498307936   # cubic Bezier control distance of a quarter circle


@dataclass(frozen=True)
class PrintItems:
    """Shapes in page mm (y down). rects: (x, y, w, h) black; marks: (cx, cy, r, white)
    upper half-discs; texts: (x, y_baseline, size_mm, text)."""

    page_mm: tuple[float, float]
    squares: list[tuple[float, float, float, float]]
    marks: list[tuple[float, float, float, bool]]
    ruler: list[tuple[float, float, float, float]]
    texts: list[tuple[float, float, float, str]]


def title(layout: BoardLayout) -> str:
    m, n = layout.window
    name = f"{layout.name}: " if layout.name else ""
    return (f"armcal coded board {name}{layout.rows} x {layout.cols} squares of "
            f"{layout.square_mm:g} mm, window {m} x {n}, {mseq.poly_str(mseq.poly_from_exponents(layout.polynomial))}. "
            f"Print at 100 %: each ruler must measure exactly {_ruler_len(layout.size_mm[0])} mm "
            f"/ {_ruler_len(layout.size_mm[1])} mm.")


def _ruler_len(extent_mm: float) -> int:
    return int(min(RULER_MM, 10 * (extent_mm // 10)))


def print_items(layout: BoardLayout) -> PrintItems:
    s, mg = layout.square_mm, layout.margin_mm
    w, h = layout.size_mm
    squares, marks = [], []
    for r in range(layout.rows):
        for c in range(layout.cols):
            black = (r + c) % 2 == 0
            if black:
                squares.append((mg + c * s, mg + r * s, s, s))
            if layout.bits[r, c]:
                marks.append((mg + (c + 0.5) * s, mg + (r + 0.5) * s, layout.mark_radius * s, black))
    ruler, texts = ruler_items(mg, mg, w, h)
    texts.append((mg, mg - 0.4 * mg, TITLE_MM, title(layout)))
    crosses = caliper_marks(layout)
    for i, j in crosses.values():
        ruler += cross_items(layout, i, j)
    if crosses:
        texts.append((mg, mg - 0.4 * mg - TITLE_MM - 1.0, LABEL_MM, caliper_line(layout, crosses)))
    return PrintItems(layout.page_mm, squares, marks, ruler, texts)


def cross_items(layout: BoardLayout, i: int, j: int) -> list[tuple[float, float, float, float]]:
    """The caliper cross at inner corner (i, j): in each of the two white squares that meet
    there, a thin black L (two bars from ``CROSS_FROM`` to ``CROSS_TO`` square sides off the
    corner) pointing at it. Page mm rects (x, y, w, h). The corner itself and the
    saddle-refinement window around it stay clean (0.2 s: 4 mm on 20 mm squares); the bars
    stay 0.33 s from a half-disc's centre, clear of the default 0.3 s marks (a board with
    mark_radius above 0.33 has them touch), and hold under 1 % of a half-square's area."""
    s, mg = layout.square_mm, layout.margin_mm
    cx, cy = mg + j * s, mg + i * s
    bar = max(TICK_WIDTH_MM, CROSS_BAR * s)
    near, far = CROSS_FROM * s, CROSS_TO * s
    rects = []
    for r, c in ((i - 1, j - 1), (i - 1, j), (i, j - 1), (i, j)):
        if (r + c) % 2 == 0:                   # black square: no ink on it
            continue
        dx = 1.0 if c == j else -1.0
        dy = 1.0 if r == i else -1.0
        x0, x1 = sorted((cx + dx * near, cx + dx * far))
        y0, y1 = sorted((cy + dy * near, cy + dy * far))
        yb = cy + dy * near - bar / 2
        xb = cx + dx * near - bar / 2
        rects.append((x0, yb, x1 - x0, bar))
        rects.append((xb, y0, bar, y1 - y0))
    return rects


def caliper_line(layout: BoardLayout, crosses: dict) -> str:
    """The margin's line naming the caliper crosses and their nominal spans."""
    s = layout.square_mm
    a, b, c = crosses["A"], crosses["B"], crosses["C"]
    return (f"Caliper crosses (L marks): A = corner row {a[0]} col {a[1]}, B = row {b[0]} col {b[1]}, "
            f"C = row {c[0]} col {c[1]}. Measure A-B (nominal {(b[1] - a[1]) * s:g} mm, along x) and "
            f"A-C (nominal {(c[0] - a[0]) * s:g} mm, along y) corner to corner; docs/board.md.")


def ruler_items(left_mm: float, top_mm: float, w: float, h: float):
    """The two rulers of a print whose pattern (w x h mm) has its top-left corner at
    (left_mm, top_mm) on the page: one along the bottom edge from its left end, one along the
    left edge from its top end. Returns (rects (x, y, w, h) black, texts (x, y_baseline,
    size_mm, text)), page mm, y down."""
    ruler: list[tuple[float, float, float, float]] = []
    texts: list[tuple[float, float, float, str]] = []
    half = TICK_WIDTH_MM / 2
    # horizontal ruler below the board, ticks hanging down from a base line
    length = _ruler_len(w)
    y0 = top_mm + h + RULER_GAP_MM
    ruler.append((left_mm - half, y0, length + TICK_WIDTH_MM, TICK_WIDTH_MM))
    for k in range(length + 1):
        tick = TICK_MM[10 if k % 10 == 0 else 5 if k % 5 == 0 else 1]
        ruler.append((left_mm + k - half, y0, TICK_WIDTH_MM, tick))
        if k % 10 == 0:
            label = f"{k} mm" if k == length else str(k)
            texts.append((left_mm + k - 0.3 * LABEL_MM * len(str(k)) / 2, y0 + TICK_MM[10] + 0.5 + LABEL_MM,
                          LABEL_MM, label))
    # vertical ruler left of the board, ticks pointing left from a base line
    length = _ruler_len(h)
    x0 = left_mm - RULER_GAP_MM
    ruler.append((x0 - TICK_WIDTH_MM, top_mm - half, TICK_WIDTH_MM, length + TICK_WIDTH_MM))
    for k in range(length + 1):
        tick = TICK_MM[10 if k % 10 == 0 else 5 if k % 5 == 0 else 1]
        ruler.append((x0 - tick, top_mm + k - half, tick, TICK_WIDTH_MM))
        if k % 10 == 0:
            label = str(k)
            width = 0.6 * LABEL_MM * len(label)
            texts.append((x0 - TICK_MM[10] - 0.5 - width, top_mm + k + 0.35 * LABEL_MM, LABEL_MM, label))
    return ruler, texts


# --- PNG --------------------------------------------------------------------------------------

def board_png(layout: BoardLayout, px_per_mm: float | None = None, supersample: int = 4) -> np.ndarray:
    """The page as a (H, W) uint8 image, 0 black and 255 white, pixel (0, 0)'s top-left corner
    at the page's top-left; the board origin at ``origin_px = margin_mm * px_per_mm``.

    Squares and marks are area sampled (supersample^2 samples in pixels that straddle an
    edge); rulers are exact box coverage; text is OpenCV's Hershey font (for reading only).
    """
    ppm = float(px_per_mm or layout.px_per_mm)
    pw, ph = layout.page_mm
    W, H = int(round(pw * ppm)), int(round(ph * ppm))
    mg = layout.margin_mm
    out = np.empty((H, W), dtype=np.float32)
    xs = np.arange(W + 1) / ppm - mg                  # pixel-corner board coordinates
    t = (np.arange(supersample) + 0.5) / supersample
    strip = max(1, (1 << 21) // (W + 1))
    for v0 in range(0, H, strip):
        v1 = min(H, v0 + strip)
        ys = np.arange(v0, v1 + 1) / ppm - mg
        X, Y = np.meshgrid(xs, ys)
        cls = layout.pattern.classes(X, Y)
        c00 = cls[:-1, :-1]
        val = np.where(c00 == BLACK, 0.0, 1.0).astype(np.float32)
        mixed = (c00 != cls[:-1, 1:]) | (c00 != cls[1:, :-1]) | (c00 != cls[1:, 1:])
        iy, ix = np.nonzero(mixed)
        if iy.size:
            sx = xs[ix][:, None, None] + t[None, None, :] / ppm
            sy = ys[iy][:, None, None] + t[None, :, None] / ppm
            sx, sy = np.broadcast_arrays(sx, sy)
            sub = layout.pattern.classes(sx.reshape(iy.size, -1), sy.reshape(iy.size, -1))
            val[iy, ix] = (sub != BLACK).mean(axis=1)
        out[v0:v1] = val
    items = print_items(layout)
    return finish_png(out, items.ruler, items.texts, ppm)


def finish_png(out: np.ndarray, ruler, texts, ppm: float) -> np.ndarray:
    """Paint the ruler rects (page mm, exact box coverage) into ``out`` (H, W) float32, 1 =
    white (changed in place), quantise to uint8 (0 black, 255 white) and set ``texts`` in
    OpenCV's Hershey font; ``ppm`` px per page mm."""
    import cv2

    for x, y, w, h in ruler:
        paint_rect(out, x * ppm, y * ppm, w * ppm, h * ppm)
    img = np.clip(np.rint(out * 255.0), 0, 255).astype(np.uint8)
    for x, y, size, text in texts:
        scale = size * ppm / 22.0                    # Hershey simplex caps are ~22 px at scale 1
        thick = max(1, int(round(scale * 1.5)))
        cv2.putText(img, text, (int(round(x * ppm)), int(round(y * ppm))), cv2.FONT_HERSHEY_SIMPLEX,
                    scale, 0, thick, cv2.LINE_AA)
    return img


def _coverage(lo: float, hi: float, n: int) -> tuple[int, np.ndarray]:
    """First pixel index and the fraction of each pixel [i, i+1] covered by [lo, hi]."""
    i0 = max(0, int(np.floor(lo)))
    i1 = min(n, int(np.ceil(hi)))
    if i1 <= i0:
        return i0, np.zeros(0)
    edges = np.arange(i0, i1 + 1, dtype=np.float64)
    cov = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, 1.0)
    return i0, cov


def paint_rect(img: np.ndarray, x: float, y: float, w: float, h: float) -> None:
    """Darken img (1 = white) by the exact area coverage of a black axis-aligned rectangle."""
    u0, cu = _coverage(x, x + w, img.shape[1])
    v0, cv = _coverage(y, y + h, img.shape[0])
    if cu.size and cv.size:
        region = img[v0:v0 + cv.size, u0:u0 + cu.size]
        region *= 1.0 - np.outer(cv, cu).astype(np.float32)


# --- SVG --------------------------------------------------------------------------------------

def board_svg(layout: BoardLayout) -> str:
    """A vector SVG of the page in millimetres (width/height in mm, viewBox in mm)."""
    items = print_items(layout)
    pw, ph = items.page_mm
    f = _fmt
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{f(pw)}mm" height="{f(ph)}mm" '
        f'viewBox="0 0 {f(pw)} {f(ph)}">',
        f'<title>{_xml(title(layout))}</title>',
        f'<rect x="0" y="0" width="{f(pw)}" height="{f(ph)}" fill="#ffffff"/>',
        '<g fill="#000000" shape-rendering="crispEdges">',
    ]
    out += [f'<rect x="{f(x)}" y="{f(y)}" width="{f(w)}" height="{f(h)}"/>' for x, y, w, h in items.squares]
    out.append('</g>')
    for white in (True, False):
        out.append(f'<g fill="{"#ffffff" if white else "#000000"}">')
        for cx, cy, r, on_black in items.marks:
            if on_black == white:
                # from the left end of the diameter, clockwise on screen through the top
                out.append(f'<path d="M{f(cx - r)} {f(cy)}A{f(r)} {f(r)} 0 0 1 {f(cx + r)} {f(cy)}Z"/>')
        out.append('</g>')
    out.append('<g fill="#000000">')
    out += [f'<rect x="{f(x)}" y="{f(y)}" width="{f(w)}" height="{f(h)}"/>' for x, y, w, h in items.ruler]
    out += [f'<text x="{f(x)}" y="{f(y)}" font-family="Helvetica, Arial, sans-serif" '
            f'font-size="{f(size)}">{_xml(text)}</text>' for x, y, size, text in items.texts]
    out += ['</g>', '</svg>', '']
    return "\n".join(out)


def _fmt(v: float) -> str:
    text = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _xml(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# --- PDF --------------------------------------------------------------------------------------

def board_pdf(layout: BoardLayout) -> bytes:
    """A one-page PDF 1.4 at true scale: MediaBox = page size in points (72 pt = 25.4 mm).

    The content stream maps millimetres with y down onto PDF space (``cm``), fills the black
    squares, the marks (white on black squares, black on white squares; each half-disc is two
    cubic Bezier quarter circles closed by its diameter), the rulers, and sets the text in
    the standard Helvetica font. Uncompressed, so it can be inspected.
    """
    items = print_items(layout)
    f = _fmt
    ops = ["0 g"]
    ops += [f"{f(x)} {f(y)} {f(w)} {f(h)} re" for x, y, w, h in items.squares]
    ops.append("f")
    for white in (True, False):
        ops.append("1 g" if white else "0 g")
        for cx, cy, r, on_black in items.marks:
            if on_black == white:
                k = _KAPPA * r
                ops.append(f"{f(cx - r)} {f(cy)} m "
                           f"{f(cx - r)} {f(cy - k)} {f(cx - k)} {f(cy - r)} {f(cx)} {f(cy - r)} c "
                           f"{f(cx + k)} {f(cy - r)} {f(cx + r)} {f(cy - k)} {f(cx + r)} {f(cy)} c h")
        ops.append("f")
    ops.append("0 g")
    ops += [f"{f(x)} {f(y)} {f(w)} {f(h)} re" for x, y, w, h in items.ruler]
    ops.append("f")
    ops += pdf_text_ops(items.texts)
    return pdf_document(ops, items.page_mm)


def pdf_text_ops(texts) -> list[str]:
    """Content-stream lines setting ``texts`` (x, y_baseline, size_mm, text) in Helvetica."""
    f = _fmt
    return [f"BT /F1 {f(size)} Tf 1 0 0 -1 {f(x)} {f(y)} Tm ({_pdf_string(text)}) Tj ET" for x, y, size, text in texts]


def pdf_document(ops: list[str], page_mm: tuple[float, float]) -> bytes:
    """A one-page PDF 1.4 of content-stream lines ``ops`` drawn in page millimetres (y down):
    the page is ``page_mm`` in points (72 pt = 25.4 mm), one ``cm`` maps mm onto PDF space,
    the font F1 is the standard Helvetica; uncompressed, with its xref table."""
    pw, ph = page_mm
    wpt, hpt = pw * MM_TO_PT, ph * MM_TO_PT
    ops = [f"q {MM_TO_PT:.9f} 0 0 {-MM_TO_PT:.9f} 0 {hpt:.6f} cm", *ops, "Q"]
    stream = ("\n".join(ops) + "\n").encode("ascii")
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {wpt:.4f} {hpt:.4f}] "
         f"/Resources << /Font << /F1 5 0 R >> >> /Contents 4 0 R >>").encode("ascii"),
        b"<< /Length " + str(len(stream)).encode("ascii") + b" >>\nstream\n" + stream + b"endstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{number} 0 obj\n".encode("ascii") + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n".encode("ascii")
    out += b"0000000000 65535 f \n"
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode("ascii")
    out += (f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n"
            ).encode("ascii")
    return bytes(out)


def _pdf_string(text: str) -> str:
    ascii_text = text.encode("ascii", "replace").decode("ascii")
    return ascii_text.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")
