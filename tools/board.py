"""``armcal board generate``: the printable target and its layout file; ``armcal board marks``:
a loose scale bar's two marks.

    armcal board generate [--spec BOARD.yaml] --out DIR [--px-per-mm N]
    armcal board marks --ids 3 7 --out DIR [--marker-mm 20] [--cross-mm 8] [--offset-mm 20] [--px-per-mm 20]

Writes DIR/board.png, DIR/board.svg, DIR/board.pdf (vector, true scale, with rulers) and
DIR/layout.yaml (everything a detector needs), for the coded board (no ``type`` or
``type: coded``) and for the standard targets (``type: chessboard | charuco | circles``).
Formats: docs/board.md.
"""

from __future__ import annotations

from armcal.tools.common import command, run_command

DEFAULT_SPEC = "boards/default.yaml"
MAX_PNG_SIDE_PX = 30000
OUTPUTS = ("board.png", "board.svg", "board.pdf", "layout.yaml")


def _parser():
    p = command("board")
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    g = sub.add_parser("generate", help="write board.png, board.svg, board.pdf and layout.yaml",
                       description="Generate the target of a spec (the coded board: prove every "
                                   "window unique) and write the print files and layout.yaml.")
    g.add_argument("--spec", default=DEFAULT_SPEC,
                   help=f"board spec YAML (path or shipped name; default {DEFAULT_SPEC})")
    g.add_argument("--out", required=True, help="output directory (created if missing)")
    g.add_argument("--px-per-mm", type=float, default=None,
                   help="board.png resolution in pixels per mm (default: the spec's px_per_mm)")
    m = sub.add_parser("marks", help="write a scale bar's marks, mark-ID.png each (docs/board.md, "
                                     "\"A loose scale bar\")",
                       description="Write the coded marks of a loose scale bar: a cross with an ArUco "
                                   "DICT_4X4_50 marker beside it, one PNG per id, to print at 100 %.")
    m.add_argument("--ids", type=int, nargs=2, required=True, metavar="ID", help="the two marks' ArUco ids (0..49)")
    m.add_argument("--out", required=True, help="output directory (created if missing)")
    from armcal.calibration.vision.marks import MarkGeometry

    d = MarkGeometry()
    m.add_argument("--marker-mm", type=float, default=d.marker_mm, help=f"the marker's side (default {d.marker_mm:g})")
    m.add_argument("--cross-mm", type=float, default=d.cross_mm, help=f"a square of the cross (default {d.cross_mm:g})")
    m.add_argument("--offset-mm", type=float, default=d.offset_mm,
                   help=f"the cross's centre from the marker's (default {d.offset_mm:g})")
    m.add_argument("--px-per-mm", type=float, default=20.0, help="resolution (default 20)")
    return p


def _output_dir(path: str):
    """The output directory ``path`` (a Path), created if missing; InputDataError if it cannot be."""
    from pathlib import Path

    from armcal.cell_config.errors import InputDataError

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputDataError(f"{out}: cannot create the output directory: {exc.strerror}") from None
    return out


def _run_marks(args) -> int:
    """``armcal board marks``: mark-ID.png for each id."""

    import cv2

    from armcal.calibration.vision.marks import MarkGeometry, mark_image
    from armcal.cell_config import write_file_atomic
    from armcal.cell_config.errors import InputDataError

    a, b = args.ids
    if not (0 <= a <= 49 and 0 <= b <= 49) or a == b:
        raise InputDataError(f"--ids: expected two different ArUco ids 0..49 (DICT_4X4_50), got {a} {b}")
    from armcal.cell_config.scale_references import MARK_BOUNDS_MM, mark_overlap

    bounds = {**{f"--{key.replace('_', '-')}": b for key, b in MARK_BOUNDS_MM.items()}, "--px-per-mm": (1, 100)}
    values = {"--marker-mm": args.marker_mm, "--cross-mm": args.cross_mm, "--offset-mm": args.offset_mm,
              "--px-per-mm": args.px_per_mm}
    for name, (lo, hi) in bounds.items():
        if not lo <= values[name] <= hi:
            raise InputDataError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {values[name]:g}")
    geometry = MarkGeometry(args.marker_mm, args.cross_mm, args.offset_mm)
    overlap = mark_overlap(geometry)
    if overlap:
        raise InputDataError(f"--offset-mm: {overlap}")
    out = _output_dir(args.out)
    images = {i: cv2.imencode(".png", mark_image(i, geometry, args.px_per_mm))[1].tobytes() for i in (a, b)}
    for i, blob in images.items():
        write_file_atomic(out / f"mark-{i}.png", blob)
    h, w = mark_image(a, geometry, args.px_per_mm).shape
    print(f"armcal board: scale bar marks {a} and {b}: a cross of {args.cross_mm:g} mm squares, an ArUco "
          f"DICT_4X4_50 marker of {args.marker_mm:g} mm beside it, "
          f"{w / args.px_per_mm:g} x {h / args.px_per_mm:g} mm each")
    print(f"  written   {out}/mark-{a}.png, mark-{b}.png at {args.px_per_mm:g} px/mm: print at 100 %")
    print(f"  then      stick them on the bar, have it certified between the crosses' centres, and give "
          f"routine.joint.scale_references: {{kind: scale_bar, marks: [{a}, {b}], distance_mm: ..., sigma_mm: ...}}")
    return 0


def _run(args) -> int:
    if args.action == "marks":
        return _run_marks(args)
    import dataclasses

    import cv2
    import yaml

    from armcal.calibration.vision import mseq
    from armcal.calibration.vision.board import BoardSpec, build_layout, prove_windows
    from armcal.calibration.vision.board_files import board_pdf, board_png, board_svg
    from armcal.cell_config import load_yaml, resolve
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import armcal_version, check_output_dir

    path = resolve(args.spec)
    check_output_dir("--out", args.out, {"--spec": path}, writes=OUTPUTS)
    data = load_yaml(path)
    if isinstance(data, dict) and data.get("type", "coded") != "coded":
        return _run_target(args, path, data)
    spec = BoardSpec.from_dict(data, str(path))
    if args.px_per_mm is not None:
        if not 0.1 <= args.px_per_mm <= 100:
            raise InputDataError(f"--px-per-mm: expected a number in [0.1, 100], got {args.px_per_mm:g}")
        spec = dataclasses.replace(spec, px_per_mm=float(args.px_per_mm))
    layout = build_layout(spec)
    pw, ph = layout.page_mm
    side = max(pw, ph) * layout.px_per_mm
    if side > MAX_PNG_SIDE_PX:
        raise InputDataError(f"--px-per-mm {layout.px_per_mm:g} makes board.png {side:.0f} px wide "
                             f"(at most {MAX_PNG_SIDE_PX}); use a lower resolution, the PDF and SVG "
                             f"are vector")

    out = _output_dir(args.out)

    from armcal.cell_config import write_file_atomic

    # everything is built before the first file is written: a failure leaves none of them
    ok, png = cv2.imencode(".png", board_png(layout))
    if not ok:
        raise InputDataError(f"{out / 'board.png'}: OpenCV could not encode the image")
    header = (f"# armcal board layout (format: docs/board.md), generated by armcal "
              f"{armcal_version()} from {path}\n")
    body = yaml.safe_dump(layout.to_dict(), sort_keys=False, default_flow_style=None, width=1000)
    files = dict(zip(OUTPUTS, (png.tobytes(), board_svg(layout).encode("utf-8"), board_pdf(layout),
                               (header + body).encode("utf-8")), strict=True))
    for name, data in files.items():
        write_file_atomic(out / name, data)

    proof = layout.proof if layout.proof is not None else prove_windows(layout.bits, layout.window)
    m, n = layout.window
    w, h = layout.size_mm
    print(f"armcal board: {layout.rows} x {layout.cols} squares of {layout.square_mm:g} mm "
          f"({w:g} x {h:g} mm, page {pw:g} x {ph:g} mm)")
    print(f"  code      window {m} x {n}, {mseq.poly_str(mseq.poly_from_exponents(layout.polynomial))} "
          f"(verified primitive)")
    print(f"  proof     {proof.windows} windows, all codes distinct; every window has >= "
          f"{proof.min_marks} marks (>= {proof.min_marks_per_row} per row), so its orientation "
          f"is visible; min Hamming distance {proof.min_hamming}")
    print(f"  png       {round(pw * layout.px_per_mm)} x {round(ph * layout.px_per_mm)} px at "
          f"{layout.px_per_mm:g} px/mm, board origin at {list(layout.origin_px)} px")
    print(f"  written   {out}/board.png, board.svg, board.pdf, layout.yaml")
    print(f"  measure   print at 100 %, mount it flat, then measure the squares area (outer edges "
          f"of the outer squares, nominally {w:g} x {h:g} mm) along the middle of the board and "
          f"give it as --board-measured-mm W,H (docs/board.md)")
    from armcal.calibration.vision.scale_marks import caliper_marks

    crosses = caliper_marks(layout)
    if crosses:
        a, b, c = crosses["A"], crosses["B"], crosses["C"]
        s = layout.square_mm
        print(f"  caliper   crosses A {list(a)}, B {list(b)}, C {list(c)} (inner corners [row, col]): "
              f"measure A-B ({(b[1] - a[1]) * s:g} mm) and A-C ({(c[0] - a[0]) * s:g} mm) corner to "
              f"corner and give them as routine.joint.scale_references (docs/board.md)")
    return 0


def _run_target(args, path, data: dict) -> int:
    """``generate`` for a standard target (chessboard, ChArUco, circle grid)."""
    import dataclasses

    import cv2
    import yaml

    from armcal.calibration.vision.target_files import pattern_extent, target_pdf, target_png, target_svg
    from armcal.calibration.vision.targets import CharucoTarget, ChessboardTarget, CirclesTarget, target_from_dict
    from armcal.cell_config import write_file_atomic
    from armcal.cell_config.errors import InputDataError
    from armcal.tools.common import armcal_version

    target = target_from_dict(data, str(path))
    if not isinstance(target, (ChessboardTarget, CharucoTarget, CirclesTarget)):   # "type: coded" went the other way
        raise InputDataError(f"{path}: not a standard target")
    if args.px_per_mm is not None:
        if not 0.1 <= args.px_per_mm <= 100:
            raise InputDataError(f"--px-per-mm: expected a number in [0.1, 100], got {args.px_per_mm:g}")
        target = dataclasses.replace(target, px_per_mm=float(args.px_per_mm))
    _, _, w, h = pattern_extent(target)
    pw, ph = w + 2 * target.margin_mm, h + 2 * target.margin_mm
    side = max(pw, ph) * target.px_per_mm
    if side > MAX_PNG_SIDE_PX:
        raise InputDataError(f"--px-per-mm {target.px_per_mm:g} makes board.png {side:.0f} px wide "
                             f"(at most {MAX_PNG_SIDE_PX}); use a lower resolution, the PDF and SVG "
                             f"are vector")
    out = _output_dir(args.out)
    png, origin_px, ppm = target_png(target)
    ok, encoded = cv2.imencode(".png", png)
    if not ok:
        raise InputDataError(f"{out / 'board.png'}: OpenCV could not encode the image")
    layout = {**target.to_dict(), "px_per_mm": ppm, "origin_px": [float(v) for v in origin_px],
              "page_mm": [pw, ph], "size_mm": [float(v) for v in target.size_mm]}
    header = (f"# armcal {target.kind} target layout (format: docs/board.md), generated by armcal "
              f"{armcal_version()} from {path}\n# True scale: board.png has px_per_mm pixels per mm, the target "
              f"origin at origin_px (continuous px); board.pdf / board.svg are page_mm, print at 100 %.\n")
    body = yaml.safe_dump(layout, sort_keys=False, default_flow_style=None, width=1000)
    files = dict(zip(OUTPUTS, (encoded.tobytes(), target_svg(target).encode("utf-8"), target_pdf(target),
                               (header + body).encode("utf-8")), strict=True))
    for name, blob in files.items():
        write_file_atomic(out / name, blob)
    if isinstance(target, ChessboardTarget):
        what = f"{target.cols} x {target.rows} inner corners, squares of {target.square_mm:g} mm"
        orient = ("orientation from the colours (cols + rows odd)" if target.colour_oriented else
                  "cols + rows even: looks the same turned by 180 deg, ids ordered with +y down the image")
    elif isinstance(target, CharucoTarget):
        what = (f"{target.squares_x} x {target.squares_y} squares of {target.square_mm:g} mm, markers "
                f"{target.marker_mm:g} mm {target.dictionary}{' (legacy layout)' if target.legacy_pattern else ''}")
        orient = f"{target.n_markers} markers give every corner its id; partial views detect"
    else:
        what = f"{target.cols} x {target.rows} discs of {target.diameter_mm:g} mm, {target.spacing_mm:g} mm apart"
        orient = "looks the same turned by 180 deg: ids ordered with +y down the image"
        if target.origin_diameter_mm is not None:
            what += f", the origin disc {target.origin_diameter_mm:g} mm"
            orient = "the larger origin disc is id 0 and orients the grid at any roll"
    sw, sh = target.size_mm
    print(f"armcal board: {target.kind} {what} (points area {sw:g} x {sh:g} mm, page {pw:g} x {ph:g} mm)")
    print(f"  points    {target.n_points}, ids 0..{target.n_points - 1} row by row; {orient}")
    print(f"  png       {png.shape[1]} x {png.shape[0]} px at {ppm:g} px/mm, target origin at "
          f"{[round(v, 6) for v in origin_px]} px")
    print(f"  written   {out}/board.png, board.svg, board.pdf, layout.yaml")
    print("  measure   print board.pdf or board.svg at 100 %, check both rulers with a steel rule, mount it flat")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
