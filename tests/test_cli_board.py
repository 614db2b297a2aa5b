"""``armcal board generate``: the four files, PDF structure and scale, layout round trip, errors."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import yaml

from armcal.calibration.vision.board import BoardLayout, BoardSpec, build_layout
from armcal.calibration.vision.board_files import MM_TO_PT, board_pdf, board_png, print_items
from armcal.tools.board import main

SPEC = {"name": "test", "square_mm": 15, "rows": 12, "cols": 20, "window": [3, 6],
        "polynomial": [6, 1, 0], "margin_mm": 20, "px_per_mm": 2}


@pytest.fixture
def spec_file(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(SPEC))
    return path


def test_generate_writes_four_files_at_true_scale(tmp_path, spec_file, capsys):
    out = tmp_path / "out"
    assert main(["generate", "--spec", str(spec_file), "--out", str(out), "--px-per-mm", "3"]) == 0
    assert "all codes distinct" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["board.pdf", "board.png", "board.svg", "layout.yaml"]
    page_w, page_h = 20 * 15 + 40, 12 * 15 + 40                   # mm

    # layout.yaml round-trips into the same layout, with the PNG's resolution and origin
    layout = BoardLayout.from_dict(yaml.safe_load((out / "layout.yaml").read_text()), "layout.yaml")
    expected = build_layout(BoardSpec.from_dict(dict(SPEC, px_per_mm=3), "spec"))
    assert layout == expected
    assert layout.px_per_mm == 3 and layout.origin_px == (60.0, 60.0)
    assert layout.to_dict()["bits"] == expected.to_dict()["bits"]

    # PNG: page size, origin, and the pattern where the layout says it is
    png = cv2.imread(str(out / "board.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == (page_h * 3, page_w * 3) and png.dtype == np.uint8
    u0, v0 = layout.origin_px
    s_px = 15 * 3
    for r, c in [(0, 0), (0, 1), (5, 7), (11, 19)]:
        # a point in the lower half of square (r, c): never covered by a mark
        u, v = int(u0 + (c + 0.5) * s_px), int(v0 + (r + 0.8) * s_px)
        assert png[v, u] == (0 if (r + c) % 2 == 0 else 255)
    r, c = np.argwhere(layout.bits == 1)[0]
    u, v = int(u0 + (c + 0.5) * s_px), int(v0 + (r + 0.35) * s_px)
    assert png[v, u] == (255 if (r + c) % 2 == 0 else 0)        # the half-disc, upper half
    assert png[int(v0) - 1, int(u0) + 5] == 255 and png[int(v0), int(u0) + 5] == 0   # edge on a pixel boundary

    # SVG: mm-sized, one rect per black square (plus background and ruler), one path per mark
    svg = ET.fromstring((out / "board.svg").read_text())
    assert svg.get("width") == f"{page_w}mm" and svg.get("height") == f"{page_h}mm"
    assert svg.get("viewBox") == f"0 0 {page_w} {page_h}"
    ns = "{http://www.w3.org/2000/svg}"
    items = print_items(layout)
    assert len(svg.findall(f".//{ns}path")) == int(layout.bits.sum())
    assert len(svg.findall(f".//{ns}rect")) == 1 + len(items.squares) + len(items.ruler)

    # PDF: header, MediaBox in points
    pdf = (out / "board.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-1.4\n")
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", pdf).group(1).split()]
    assert box[:2] == [0, 0]
    assert box[2] == pytest.approx(page_w * 72 / 25.4, abs=1e-3)
    assert box[3] == pytest.approx(page_h * 72 / 25.4, abs=1e-3)


def _check_pdf_structure(pdf: bytes) -> bytes:
    """Verify xref offsets, object numbering, stream Length and trailer; return the stream."""
    assert pdf.rstrip().endswith(b"%%EOF")
    startxref = int(re.search(rb"startxref\n(\d+)\n%%EOF", pdf).group(1))
    assert pdf[startxref:startxref + 5] == b"xref\n"
    head = re.match(rb"xref\n0 (\d+)\n", pdf[startxref:])
    count = int(head.group(1))
    table = pdf[startxref + head.end():startxref + head.end() + 20 * count]
    entries = [table[20 * i:20 * (i + 1)] for i in range(count)]
    assert entries[0] == b"0000000000 65535 f \n"
    for number, entry in enumerate(entries[1:], start=1):
        assert re.fullmatch(rb"\d{10} 00000 n \n", entry)
        offset = int(entry[:10])
        assert pdf[offset:].startswith(f"{number} 0 obj\n".encode())
    assert re.search(rb"trailer\n<< /Size %d /Root 1 0 R >>" % count, pdf)
    m = re.search(rb"<< /Length (\d+) >>\nstream\n", pdf)
    length = int(m.group(1))
    stream = pdf[m.end():m.end() + length]
    assert pdf[m.end() + length:].startswith(b"endstream\nendobj\n")
    return stream


def _rasterise_pdf(stream: bytes, page_pt: tuple[float, float], px_per_mm: float) -> np.ndarray:
    """A tiny interpreter for the operators board_pdf uses (cm, g, re, m, c, h, f, BT..ET),
    independent of board_png, rendering the filled paths to an image in page mm."""
    text = re.sub(rb"BT.*?ET", b"", stream, flags=re.S).decode()
    tokens = text.split()
    W, H = int(round(page_pt[0] / MM_TO_PT * px_per_mm)), int(round(page_pt[1] / MM_TO_PT * px_per_mm))
    img = np.full((H, W), 255, np.uint8)
    stack, paths, current, grey, ctm = [], [], [], 0, None
    for tok in tokens:
        if re.fullmatch(r"-?[\d.]+", tok):
            stack.append(float(tok))
            continue
        if tok == "cm":
            a, b, c, d, e, f = stack[-6:]
            ctm = np.array([[a, c, e], [b, d, f]])
        elif tok == "g":
            grey = int(stack[-1] * 255)
        elif tok == "re":
            x, y, w, h = stack[-4:]
            paths.append([(x, y), (x + w, y), (x + w, y + h), (x, y + h)])
        elif tok == "m":
            current = [tuple(stack[-2:])]
        elif tok == "c":
            p0 = np.array(current[-1])
            p1, p2, p3 = np.array(stack[-6:-4]), np.array(stack[-4:-2]), np.array(stack[-2:])
            for t in np.linspace(0, 1, 17)[1:]:
                current.append(tuple((1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1
                                     + 3 * (1 - t) * t * t * p2 + t ** 3 * p3))
        elif tok == "h":
            paths.append(current)
            current = []
        elif tok == "f":
            # user space (mm, y down) -> PDF points (ctm) -> page mm with y down -> pixels
            polys = []
            for path in paths:
                pts = np.array(path)
                pdf_pts = pts @ ctm[:, :2].T + ctm[:, 2]
                mm = np.stack([pdf_pts[:, 0], page_pt[1] - pdf_pts[:, 1]], 1) / MM_TO_PT
                polys.append(np.round(mm * px_per_mm * 16).astype(np.int32))
            cv2.fillPoly(img, polys, grey, lineType=cv2.LINE_8, shift=4)
            paths = []
        stack = []
    return img


def test_pdf_is_well_formed_and_draws_the_same_board_as_the_png():
    layout = build_layout(BoardSpec.from_dict(SPEC, "spec"))
    pdf = board_pdf(layout)
    stream = _check_pdf_structure(pdf)
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", pdf).group(1).split()]
    ppm = 4.0
    from_pdf = _rasterise_pdf(stream, (box[2], box[3]), ppm).astype(float)
    png = board_png(layout, px_per_mm=ppm).astype(float)
    assert from_pdf.shape == png.shape
    # on the board (and a little margin) the two agree except within a pixel of an outline;
    # the 0.2 mm ruler ticks are sub-pixel here, so they are compared as rectangles below
    lo = int((layout.margin_mm - 2) * ppm)
    region = (slice(lo, int((layout.margin_mm + layout.size_mm[1] + 2) * ppm)),
              slice(lo, int((layout.margin_mm + layout.size_mm[0] + 2) * ppm)))
    diff = np.abs(from_pdf[region] - png[region]) > 128
    dark = (png[region] < 128).astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    outline = cv2.dilate(dark, kernel) != cv2.erode(dark, kernel)
    # the caliper crosses' 0.2-0.3 mm bars are sub-pixel too: compared as rectangles below
    from armcal.calibration.vision.scale_marks import caliper_marks

    crosses = caliper_marks(layout)
    assert len(crosses) == 3
    for i, j in crosses.values():
        u = int((layout.margin_mm + j * layout.square_mm) * ppm) - lo
        v = int((layout.margin_mm + i * layout.square_mm) * ppm) - lo
        half = int(0.5 * layout.square_mm * ppm)
        outline[max(0, v - half):v + half, max(0, u - half):u + half] = True
    assert diff.mean() < 0.03 and (diff & ~outline).mean() < 1e-4
    assert dark.mean() > 0.3                                         # a real pattern was compared
    assert b"(armcal coded board test: 12 x 20 squares" in stream
    items = print_items(layout)
    rects = re.findall(rb"([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+) re", stream)
    assert len(rects) == len(items.squares) + len(items.ruler)
    ticks = np.array(rects[len(items.squares):], dtype=float)
    assert np.allclose(ticks, items.ruler, atol=1e-4)
    long_ticks = ticks[(np.abs(ticks[:, 3] - 5.0) < 1e-9) & (ticks[:, 2] < 1)]
    assert np.allclose(np.diff(long_ticks[:, 0]), 10.0)          # horizontal ruler: every 10 mm
    assert long_ticks[-1, 0] - long_ticks[0, 0] == pytest.approx(100.0)


def test_bad_spec_and_options_give_one_line_errors(tmp_path, spec_file, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(dict(SPEC, rows=40, cols=40, window=[2, 6])))
    assert main(["generate", "--spec", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot be coded uniquely" in err and err.count("\n") == 1
    assert main(["generate", "--spec", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["generate", "--spec", str(spec_file), "--out", str(tmp_path), "--px-per-mm", "500"]) == 2
    assert "--px-per-mm" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["generate", "--spec", str(spec_file), "--out", str(blocker / "sub")]) == 2
    assert "cannot create the output directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["generate"])                                           # --out is required
