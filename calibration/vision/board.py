"""The coded checkerboard: its spec, its bit pattern (paper Sec. 2.1) and the proof it decodes.

Frame and geometry (the contract every vision module codes against)::

    board frame: origin at the outer top-left corner of square (row 0, col 0)
                 x along the columns (+u of the printed PNG), y along the rows (+v),
                 z = x cross y, into the board (away from a camera that looks at it)
    square (r, c) covers x in [c*s, (c+1)*s], y in [r*s, (r+1)*s]      (s = square_mm)
    colour: (r + c) even = black, odd = white
    inner corner (i, j), 1 <= i <= rows-1, 1 <= j <= cols-1, is at (j*s, i*s, 0) mm,
    id = (i - 1) * (cols - 1) + (j - 1)
    bit 1: a half-disc of the opposite colour in the UPPER half (smaller y) of the square,
           diameter on the square's horizontal mid-line, radius mark_radius * s; bit 0: plain

Code (the paper's construction): an m-sequence of a primitive polynomial of degree n is cut
into slices of N = cols bits overlapping by n - 1; slice k fills rows k*m .. k*m + m - 1. A
window is m x n squares; its code is its bits read row by row, (0, 0) the most significant::

    spec = BoardSpec.from_dict(load_yaml(path), str(path))
    layout = build_layout(spec)              # refuses (VisionError) if not provably unique
    table = layout.window_table()            # code -> (row, col) of the window's top-left square
    ids, pts = layout.inner_corners()        # (K,), (K, 3) mm
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from armcal.cell_config.errors import ConfigError, VisionError
from armcal.cell_config.fields import Fields
from armcal.cell_config.numbers import plain_number

from . import mseq

DEFAULT_MARK_RADIUS = 0.3
DEFAULT_MARGIN_MM = 25.0
DEFAULT_PX_PER_MM = 4.0
MIN_MARGIN_MM = 12.0
"""The printed rulers need this much white margin."""
MARK_RADIUS_RANGE = (0.1, 0.45)
# Upper bounds of the board files' numbers (docs/inputs.md): a square of a metre, a margin of a
# metre, 500 squares a side (a 30000 px wide print stays the limit that binds), a px offset
# of a million.
MAX_SQUARE_MM = 1000.0
MAX_MARGIN_MM = 1000.0
MAX_CODED_GRID = 500
MAX_ORIGIN_PX = 1e6

_SPEC_KEYS = {"name", "description", "square_mm", "rows", "cols", "window", "polynomial",
              "mark_radius", "margin_mm", "px_per_mm", "type"}
_LAYOUT_KEYS = {"square_mm", "rows", "cols", "window", "bits", "polynomial", "mark_radius",
                "margin_mm", "px_per_mm", "origin_px", "name", "proof", "type", "caliper_marks"}


def _coded_type(f: Fields) -> None:
    """A coded board's file may say ``type: coded`` (calibration/vision/targets.py reads the
    other target types); any other type is refused here, where only a coded board will do."""
    kind = f.raw("type", "coded")
    if kind != "coded":
        shown = kind if isinstance(kind, str) else repr(kind)
        raise f.error("type", f"{shown[:40]} is not the coded board: this needs the coded board "
                              "(type: coded, or no type)")


# --- spec -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class BoardSpec:
    """What the user asks for (cell_config/boards/*.yaml, see docs/board.md).

    Attributes:
        square_mm: square side s in mm.
        rows, cols: number of squares (M x N).
        window: (m, n) squares, m < n; n is also the polynomial degree.
        polynomial: exponents of the primitive polynomial, highest first ((9, 4, 0) is
            x^9 + x^4 + 1), or None to pick one of degree n (verified primitive).
        mark_radius: half-disc radius as a fraction of s.
        margin_mm: white margin around the board on the print (holds the rulers).
        px_per_mm: resolution of board.png.
    """

    square_mm: float
    rows: int
    cols: int
    window: tuple[int, int]
    polynomial: tuple[int, ...] | None = None
    mark_radius: float = DEFAULT_MARK_RADIUS
    margin_mm: float = DEFAULT_MARGIN_MM
    px_per_mm: float = DEFAULT_PX_PER_MM
    name: str = ""

    @classmethod
    def from_dict(cls, data: Any, source: str = "board spec") -> BoardSpec:
        """Validate a parsed board spec YAML; errors name ``source`` and the key."""
        f = Fields(data, source)
        _coded_type(f)
        f.unknown_keys(_SPEC_KEYS)
        square = f.number("square_mm", min=0.1, max=MAX_SQUARE_MM)
        if square <= 0:
            raise f.error("square_mm", "expected a positive number")
        rows = f.integer("rows", min=2, max=MAX_CODED_GRID)
        cols = f.integer("cols", min=2, max=MAX_CODED_GRID)
        m, n = _window(f, rows, cols)
        poly = None
        raw = f.raw("polynomial", None)
        if raw is not None and raw != "auto":
            poly = _exponents(f, "polynomial")
            p = mseq.poly_from_exponents(poly)
            if mseq.degree(p) != n:
                raise f.error("polynomial", f"degree {mseq.degree(p)} but the window is "
                                            f"[{m}, {n}]: the degree must equal n = {n}")
            if not mseq.is_primitive(p):
                raise f.error("polynomial", f"{mseq.poly_str(p)} is not primitive over GF(2)")
        radius = f.number("mark_radius", DEFAULT_MARK_RADIUS, min=MARK_RADIUS_RANGE[0],
                          max=MARK_RADIUS_RANGE[1])
        margin = f.number("margin_mm", DEFAULT_MARGIN_MM, min=MIN_MARGIN_MM, max=MAX_MARGIN_MM)
        ppm = f.number("px_per_mm", DEFAULT_PX_PER_MM, min=0.1, max=100.0)
        return cls(square, rows, cols, (m, n), poly, radius, margin, ppm, f.text("name", ""))

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        if self.name:
            out["name"] = self.name
        out.update(square_mm=plain_number(self.square_mm), rows=self.rows, cols=self.cols,
                   window=list(self.window),
                   polynomial=list(self.polynomial) if self.polynomial else "auto",
                   mark_radius=plain_number(self.mark_radius), margin_mm=plain_number(self.margin_mm),
                   px_per_mm=plain_number(self.px_per_mm))
        return out


def _window(f: Fields, rows: int, cols: int) -> tuple[int, int]:
    w = f.items("window", length=2)
    if any(isinstance(v, bool) or not isinstance(v, int) for v in w):
        raise f.error("window", f"expected two integers [m, n], got {w!r}")
    m, n = w
    if not 1 <= m < n:
        raise f.error("window", f"expected [m, n] with 1 <= m < n, got [{m}, {n}]")
    if n > cols or m > rows:
        raise f.error("window", f"window [{m}, {n}] does not fit a board of {rows} x {cols} squares")
    if n > 32:
        raise f.error("window", f"n = {n} is too large (at most 32)")
    return m, n


def _exponents(f: Fields, key: str) -> tuple[int, ...]:
    raw = f.items(key)
    if not raw or any(isinstance(e, bool) or not isinstance(e, int) or e < 0 for e in raw):
        raise f.error(key, f"expected a list of non-negative integer exponents like [9, 4, 0], got {raw!r}")
    if len(set(raw)) != len(raw):
        raise f.error(key, f"repeated exponent in {raw!r}")
    return tuple(sorted(raw, reverse=True))


# --- code generation ------------------------------------------------------------------------

def slices_needed(rows: int, m: int) -> int:
    """K: how many sequence slices fill ``rows`` rows in blocks of ``m`` (last block may be cut)."""
    return -(-rows // m)


def fits(rows: int, cols: int, m: int, n: int) -> bool:
    """Whether the paper's construction gives every window start a distinct sequence position:
    K * (N - n + 1) distinct n-bit words are needed, a period of degree n holds 2^n - 1."""
    return slices_needed(rows, m) * (cols - n + 1) <= (1 << n) - 1


def _suggestions(rows: int, cols: int, m: int, n: int) -> str:
    ideas = []
    for n2 in range(n + 1, min(cols, 32) + 1):
        if fits(rows, cols, m, n2):
            ideas.append(f"window [{m}, {n2}]")
            break
    for m2 in range(m + 1, min(n, rows + 1)):
        if fits(rows, cols, m2, n):
            ideas.append(f"window [{m2}, {n}]")
            break
    return " or ".join(ideas) if ideas else "a smaller board"


def generate_bits(rows: int, cols: int, window: tuple[int, int], polynomial: int) -> np.ndarray:
    """The paper's bit pattern, (rows, cols) uint8, row 0 at the top.

    Raises VisionError when the sequence is too short to give every window a distinct word.
    """
    m, n = window
    if mseq.degree(polynomial) != n:
        raise VisionError(f"polynomial degree {mseq.degree(polynomial)} != window width n = {n}")
    if not mseq.is_primitive(polynomial):
        raise VisionError(f"{mseq.poly_str(polynomial)} is not primitive over GF(2)")
    k_slices = slices_needed(rows, m)
    stride = cols - n + 1
    if not fits(rows, cols, m, n):
        raise VisionError(
            f"a {rows} x {cols} board with window [{m}, {n}] cannot be coded uniquely: it needs "
            f"{k_slices} slices x {stride} window positions = {k_slices * stride} distinct {n}-bit "
            f"words, but a degree-{n} m-sequence has only {(1 << n) - 1}; use "
            f"{_suggestions(rows, cols, m, n)}")
    seq = mseq.m_sequence(polynomial, (k_slices - 1) * stride + cols)
    bits = np.zeros((rows, cols), dtype=np.uint8)
    for k in range(k_slices):
        bits[k * m:(k + 1) * m] = seq[k * stride:k * stride + cols]
    return bits


# --- proofs ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class WindowProof:
    """What was verified about every m x n window placement of a bit pattern.

    Attributes:
        windows: number of placements checked (every one fully inside the board).
        min_marks: fewest 1-bits (half-discs) in any window; >= 1 means every window shows
            at least one mark, whose half (upper vs lower, left vs right) fixes orientation.
        min_marks_per_row: fewest 1-bits in any single row of any window.
        min_hamming: smallest Hamming distance between the codes of two placements (None when
            not computed). 1 means a single misread bit can turn one valid code into another:
            the decoder must cross-check overlapping windows.
        rot180_binary_collisions: placements whose 180-deg rotated bit pattern (rows and bit
            order reversed), read with the mark half ignored, equals some valid window's code.
            Harmless for a decoder that reads the mark half (see docs/board.md), reported so
            nobody builds one that ignores it.
    """

    windows: int
    min_marks: int
    min_marks_per_row: int
    min_hamming: int | None
    rot180_binary_collisions: int

    def to_dict(self) -> dict:
        return {"windows_unique": self.windows, "min_marks_per_window": self.min_marks,
                "min_marks_per_window_row": self.min_marks_per_row,
                "min_hamming_distance": self.min_hamming,
                "rot180_binary_collisions": self.rot180_binary_collisions}


def pack_windows(bits: np.ndarray, m: int, n: int) -> np.ndarray:
    """Codes of every m x n window of a 0/1 array (R, C): (R-m+1, C-n+1), entry (r, c) the
    window whose top-left square is (r, c), its bits read row by row with (0, 0) the most
    significant. int64 when m*n <= 63 bits, Python ints (object array) beyond."""
    b = np.asarray(bits, dtype=np.uint8)
    R, C = b.shape
    dtype = np.int64 if m * n <= 63 else object
    code = np.zeros((R - m + 1, C - n + 1), dtype)
    for u in range(m):
        for v in range(n):
            code = (code << 1) | b[u:R - m + 1 + u, v:C - n + 1 + v].astype(dtype)
    return code


def window_code(window_bits: np.ndarray) -> int:
    """Code of one (m, n) window of bits: row by row, bit (0, 0) most significant."""
    wb = np.asarray(window_bits, dtype=np.uint8)
    return int(pack_windows(wb, *wb.shape)[0, 0])


class WindowIndex:
    """Every window code of one bit pattern and where it sits: ``table`` code -> (row, col)
    of its top-left square, and :meth:`locate` for arrays of codes. Built once per layout
    (:attr:`BoardLayout.window_index`); VisionError if two windows share a code."""

    def __init__(self, bits: np.ndarray, window: tuple[int, int]):
        self.bits = np.asarray(bits, dtype=np.uint8)
        self.m, self.n = int(window[0]), int(window[1])
        codes = pack_windows(self.bits, self.m, self.n)
        n_c = codes.shape[1]
        flat = codes.ravel()
        order = np.argsort(flat, kind="stable")
        self.sorted_codes = flat[order]
        same = np.flatnonzero(self.sorted_codes[1:] == self.sorted_codes[:-1])
        if len(same):
            first, second = sorted((int(order[same[0]]), int(order[same[0] + 1])))
            raise VisionError(f"windows at (row, col) {divmod(first, n_c)} and {divmod(second, n_c)} "
                              "have the same code: this board cannot be decoded uniquely")
        self.sorted_rc = np.stack(np.unravel_index(order, codes.shape), 1)
        self.table = {int(c): (int(r), int(k)) for c, (r, k) in zip(self.sorted_codes, self.sorted_rc, strict=True)}

    def locate(self, codes: np.ndarray) -> np.ndarray:
        """(K,) codes -> (K, 2) (row, col) of their windows, -1 where no window has it."""
        codes = np.asarray(codes, dtype=self.sorted_codes.dtype)
        k = np.clip(np.searchsorted(self.sorted_codes, codes), 0, len(self.sorted_codes) - 1)
        hit = self.sorted_codes[k] == codes
        out = np.full((len(codes), 2), -1, int)
        out[hit] = self.sorted_rc[k[hit]]
        return out


def _all_windows(bits: np.ndarray, m: int, n: int) -> np.ndarray:
    """(R', C', m, n) view of every placement, R' = rows - m + 1, C' = cols - n + 1."""
    return np.lib.stride_tricks.sliding_window_view(bits, (m, n))


def prove_windows(bits: np.ndarray, window: tuple[int, int], *, hamming: bool = True) -> WindowProof:
    """Check every m x n placement; raise VisionError unless all codes are distinct and every
    window carries at least one mark.

    Orientation argument (docs/board.md): a bit-1 square seen upside down shows its half-disc in
    the LOWER half of the square, seen at +-90 deg in the left or right half, never in the upper
    half. Every valid window has >= ``min_marks`` >= 1 upper-half marks and no other marks, so
    a rotated window can never read as a valid upright one; the decoder learns the rotation
    from where the marks sit before it reads any code. This function proves min_marks >= 1.
    """
    bits = np.asarray(bits, dtype=np.uint8)
    m, n = window
    rows, cols = bits.shape
    if m > rows or n > cols:
        raise VisionError(f"window [{m}, {n}] larger than the {rows} x {cols} board")
    view = _all_windows(bits, m, n)
    n_r, n_c = view.shape[:2]
    flat = view.reshape(n_r * n_c, m * n)
    marks = flat.sum(axis=1)
    row_marks = view.sum(axis=3)
    if marks.min() < 1:
        where = divmod(int(np.argmin(marks)), n_c)
        raise VisionError(f"window at (row, col) {where} has no mark: its orientation is undecidable")
    seen = WindowIndex(bits, (m, n)).table      # VisionError if two windows share a code
    # the window at (r, c) turned by 180 deg is the window at (R'-1-r, C'-1-c) of the board
    # turned by 180 deg: the set of rotated codes is that board's set of codes
    rotated = pack_windows(bits[::-1, ::-1], m, n).ravel().tolist()
    collisions = sum(1 for c in rotated if c in seen)
    return WindowProof(n_r * n_c, int(marks.min()), int(row_marks.min()),
                       _min_hamming(flat) if hamming else None, collisions)


def _min_hamming(flat: np.ndarray, chunk: int = 2048) -> int:
    """Smallest Hamming distance between distinct rows of (W, L) 0/1 (chunked matrix products)."""
    a = flat.astype(np.float32)
    w, length = a.shape
    if w < 2:
        return length
    ones = a.sum(axis=1)
    best = length
    for start in range(0, w, chunk):
        block = a[start:start + chunk]
        # |x xor y| = |x| + |y| - 2 x.y
        dist = ones[start:start + chunk, None] + ones[None, :] - 2.0 * (block @ a.T)
        idx = np.arange(start, start + block.shape[0])
        dist[np.arange(block.shape[0]), idx] = length + 1
        best = min(best, int(round(float(dist.min()))))
    return best


# --- layout ---------------------------------------------------------------------------------

class SquaresGrid:
    """The inner-corner grid of a board of ``rows`` x ``cols`` squares of ``square_mm`` (the
    attributes a subclass has): inner corner (i, j), 1 <= i <= rows - 1, 1 <= j <= cols - 1, at
    board point (j s, i s, 0) mm, id (i - 1) (cols - 1) + (j - 1). Shared by the coded
    :class:`BoardLayout` and the standard targets' ``GridBoard`` (grid_board.py)."""

    rows: int
    cols: int
    square_mm: float

    @property
    def size_mm(self) -> tuple[float, float]:
        """(width, height) of the squares area in mm."""
        return self.cols * self.square_mm, self.rows * self.square_mm

    @property
    def n_inner_corners(self) -> int:
        return (self.rows - 1) * (self.cols - 1)

    def inner_corner_id(self, i, j):
        """Id of inner corner (i, j) (1 <= i <= rows-1, 1 <= j <= cols-1); arrays broadcast."""
        return (np.asarray(i) - 1) * (self.cols - 1) + (np.asarray(j) - 1)

    def inner_corner_ij(self, ids) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`inner_corner_id`: ids -> (i, j)."""
        ids = np.asarray(ids)
        return ids // (self.cols - 1) + 1, ids % (self.cols - 1) + 1

    def inner_corner_points(self, ids=None) -> np.ndarray:
        """(K, 3) float64 board points (mm) of inner corners ``ids`` (default all, in id order)."""
        ids = np.arange(self.n_inner_corners) if ids is None else np.asarray(ids)
        i, j = self.inner_corner_ij(ids)
        return np.column_stack([np.ravel(j) * self.square_mm, np.ravel(i) * self.square_mm,
                                np.zeros(ids.size)])

    def inner_corners(self) -> tuple[np.ndarray, np.ndarray]:
        """All inner corners: ids (K,) int and board points (K, 3) mm."""
        ids = np.arange(self.n_inner_corners)
        return ids, self.inner_corner_points(ids)


@dataclass
class BoardLayout(SquaresGrid):
    """A generated board: everything a detector, renderer or printer needs (= layout.yaml).

    Attributes:
        square_mm: square side s (mm).
        rows, cols: squares.
        window: (m, n) decoding window in squares.
        bits: (rows, cols) uint8 0/1, row 0 at the top.
        polynomial: exponents of the primitive polynomial, highest first.
        mark_radius: half-disc radius / s.
        margin_mm: white margin of the print around the board (mm).
        px_per_mm: resolution of board.png.
        origin_px: (u, v) continuous pixel coordinates of the board origin in board.png, (0, 0)
            being the top-left corner of its top-left pixel.
        proof: what :func:`prove_windows` verified (filled by build_layout / from_dict).
    """

    square_mm: float
    rows: int
    cols: int
    window: tuple[int, int]
    bits: np.ndarray
    polynomial: tuple[int, ...]
    mark_radius: float = DEFAULT_MARK_RADIUS
    margin_mm: float = DEFAULT_MARGIN_MM
    px_per_mm: float = DEFAULT_PX_PER_MM
    origin_px: tuple[float, float] = (0.0, 0.0)
    name: str = ""
    proof: WindowProof | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        self.bits = np.asarray(self.bits, dtype=np.uint8)
        self.window = (int(self.window[0]), int(self.window[1]))
        self.polynomial = tuple(int(e) for e in self.polynomial)
        self.origin_px = (float(self.origin_px[0]), float(self.origin_px[1]))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BoardLayout):
            return NotImplemented
        same = ("square_mm", "rows", "cols", "window", "polynomial", "mark_radius", "margin_mm",
                "px_per_mm", "origin_px", "name")
        return (all(getattr(self, k) == getattr(other, k) for k in same)
                and np.array_equal(self.bits, other.bits))

    __hash__ = None  # type: ignore[assignment]

    # geometry (the squares grid: SquaresGrid)
    @property
    def page_mm(self) -> tuple[float, float]:
        """(width, height) of the print: board plus margins, mm."""
        w, h = self.size_mm
        return w + 2 * self.margin_mm, h + 2 * self.margin_mm

    @property
    def view_outline_mm(self) -> None:
        """None: any ``window`` of the coded board's squares decodes, so no view must hold all of it
        (the routine's plans read this; grid_board.GridBoard's is a chessboard's outline)."""
        return None

    def window_corner_ids(self, row: int, col: int) -> np.ndarray:
        """Ids of the inner corners on or inside the m x n window whose top-left square is
        (row, col): corners (i, j), row <= i <= row+m, col <= j <= col+n, kept if inner."""
        m, n = self.window
        i = np.arange(max(row, 1), min(row + m, self.rows - 1) + 1)
        j = np.arange(max(col, 1), min(col + n, self.cols - 1) + 1)
        ii, jj = np.meshgrid(i, j, indexing="ij")
        return self.inner_corner_id(ii.ravel(), jj.ravel())

    # codes
    def window_bits(self, row: int, col: int) -> np.ndarray:
        m, n = self.window
        return self.bits[row:row + m, col:col + n]

    @cached_property
    def window_index(self) -> WindowIndex:
        """The code of every window and where it sits (built once per layout; a property of
        this object, so another layout of the same shape never shares it; bits must not
        change)."""
        return WindowIndex(self.bits, self.window)

    def window_table(self) -> dict[int, tuple[int, int]]:
        """code (see :func:`window_code`) -> (row, col) of the window's top-left square."""
        return self.window_index.table

    # pattern
    @cached_property
    def pattern(self) -> PatternTables:
        """Fast evaluator of the printed pattern (built once per layout; bits must not change)."""
        return PatternTables(self)

    def reflectance(self, x_mm, y_mm, marks: bool = True) -> np.ndarray:
        """The printed pattern at board points: 0 black, 1 white (squares, marks, white
        margin), NaN outside the page. Same shape as the inputs, float32."""
        return _REFLECTANCE[self.pattern.classes(x_mm, y_mm, marks)]

    # YAML
    def to_dict(self) -> dict:
        """The mapping written as layout.yaml."""
        out: dict[str, Any] = {}
        if self.name:
            out["name"] = self.name
        out.update(square_mm=plain_number(self.square_mm), rows=self.rows, cols=self.cols,
                   window=list(self.window), polynomial=list(self.polynomial),
                   mark_radius=plain_number(self.mark_radius), margin_mm=plain_number(self.margin_mm),
                   px_per_mm=plain_number(self.px_per_mm), origin_px=[plain_number(v) for v in self.origin_px],
                   bits=[[int(b) for b in row] for row in self.bits])
        if self.proof is not None:
            out["proof"] = self.proof.to_dict()
        from .scale_marks import marks_to_dict

        marks = marks_to_dict(self)
        if marks:
            out["caliper_marks"] = marks
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str = "layout") -> BoardLayout:
        """Validate a parsed layout.yaml and re-prove window uniqueness (VisionError if not)."""
        f = Fields(data, source)
        _coded_type(f)
        f.unknown_keys(_LAYOUT_KEYS)
        square = f.number("square_mm", min=0.1, max=MAX_SQUARE_MM)
        rows = f.integer("rows", min=2, max=MAX_CODED_GRID)
        cols = f.integer("cols", min=2, max=MAX_CODED_GRID)
        m, n = _window(f, rows, cols)
        raw_bits = f.items("bits", length=rows)
        bits = np.zeros((rows, cols), dtype=np.uint8)
        for r, row in enumerate(raw_bits):
            if not isinstance(row, list) or len(row) != cols:
                raise ConfigError(f"{source}: bits[{r}]: expected a list of {cols} bits")
            if any(v not in (0, 1) or isinstance(v, bool) for v in row):
                raise ConfigError(f"{source}: bits[{r}]: expected only 0 and 1")
            bits[r] = row
        poly = _exponents(f, "polynomial")
        radius = f.number("mark_radius", DEFAULT_MARK_RADIUS, min=MARK_RADIUS_RANGE[0],
                          max=MARK_RADIUS_RANGE[1])
        margin = f.number("margin_mm", DEFAULT_MARGIN_MM, min=0.0, max=MAX_MARGIN_MM)
        ppm = f.number("px_per_mm", DEFAULT_PX_PER_MM, min=0.1, max=100.0)
        origin = f.numbers("origin_px", [margin * ppm, margin * ppm], length=2, min=0.0, max=MAX_ORIGIN_PX)
        try:
            proof = prove_windows(bits, (m, n))
        except VisionError as exc:
            raise VisionError(f"{source}: {exc}") from None
        return cls(square, rows, cols, (m, n), bits, poly, radius, margin, ppm, (origin[0], origin[1]),
                   f.text("name", ""), proof)


BLACK, WHITE, OFF_PAGE = 0, 1, 2
"""Classes returned by :meth:`PatternTables.classes`."""
_REFLECTANCE = np.array([0.0, 1.0, np.nan], dtype=np.float32)


class PatternTables:
    """Lookup tables that evaluate a layout's print at many board points quickly (float32).

    ``classes(X, Y, marks)`` -> uint8 array, BLACK, WHITE or OFF_PAGE (beyond the margin).
    Non-finite coordinates are OFF_PAGE.
    """

    def __init__(self, layout: BoardLayout):
        rows, cols = layout.rows, layout.cols
        self.rows, self.cols = rows, cols
        self.inv_s = np.float32(1.0 / layout.square_mm)
        self.margin_sq = np.float32(layout.margin_mm / layout.square_mm)
        self.r2 = np.float32(layout.mark_radius ** 2)
        rr, cc = np.mgrid[0:rows, 0:cols]
        white = np.ones((rows + 2, cols + 2), dtype=np.uint8)        # ring: white margin
        white[1:-1, 1:-1] = (rr + cc) & 1
        mark = np.zeros((rows + 2, cols + 2), dtype=bool)
        mark[1:-1, 1:-1] = layout.bits == 1
        self.white = white.ravel()
        self.mark = mark.ravel()

    def classes(self, X, Y, marks: bool = True) -> np.ndarray:
        fc = np.multiply(X, self.inv_s, dtype=np.float32)
        fr = np.multiply(Y, self.inv_s, dtype=np.float32)
        fc = np.atleast_1d(fc)
        fr = np.atleast_1d(fr)
        mg = self.margin_sq
        with np.errstate(invalid="ignore"):
            on_page = (fc >= -mg) & (fc < self.cols + mg) & (fr >= -mg) & (fr < self.rows + mg)
        np.clip(fc, -1.0, self.cols, out=fc)
        np.clip(fr, -1.0, self.rows, out=fr)
        fc[~on_page] = -1.0          # also clears NaN
        fr[~on_page] = -1.0
        ci = np.floor(fc)
        ri = np.floor(fr)
        idx = (ri.astype(np.int32) + 1) * (self.cols + 2) + (ci.astype(np.int32) + 1)
        white = self.white[idx]
        if marks:
            dx = fc - ci
            dx -= 0.5
            dy = fr - ri
            dy -= 0.5
            in_mark = self.mark[idx] & (dy <= 0)
            dx *= dx
            dy *= dy
            dx += dy
            in_mark &= dx <= self.r2
            white ^= in_mark
        white[~on_page] = OFF_PAGE
        return white.reshape(np.shape(X)) if np.ndim(X) else white[0]


def build_layout(spec: BoardSpec) -> BoardLayout:
    """Generate the bits for ``spec``, prove them, and place the board on the PNG page."""
    m, n = spec.window
    p = (mseq.poly_from_exponents(spec.polynomial) if spec.polynomial
         else mseq.find_primitive(n))
    bits = generate_bits(spec.rows, spec.cols, spec.window, p)
    proof = prove_windows(bits, spec.window)
    origin = spec.margin_mm * spec.px_per_mm
    return BoardLayout(spec.square_mm, spec.rows, spec.cols, (m, n), bits,
                       tuple(mseq.poly_exponents(p)), spec.mark_radius, spec.margin_mm,
                       spec.px_per_mm, (origin, origin), spec.name, proof)


def board_from_dict(data: Any, source: str = "board") -> BoardLayout:
    """A layout from either a layout.yaml mapping (has ``bits``) or a board spec mapping."""
    if isinstance(data, dict) and "bits" in data:
        return BoardLayout.from_dict(data, source)
    return build_layout(BoardSpec.from_dict(data, source))
