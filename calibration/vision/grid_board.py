"""A standard square-grid target (ChArUco, chessboard) seen through the coded board's grid
interface: the seam through which the routine measures with any of them.

The routine's measuring steps (pose, intrinsics, camera check, the joint estimate, the
simulated world's truth) speak of inner corners (i, j) at board point (j s, i s, 0) mm and of
a squares area ``size_mm`` with its origin at the outer top-left corner of square (0, 0):
:class:`~.board.BoardLayout`'s grid. ChArUco and chessboard targets have exactly that frame
(targets.py: corner (r, c) at ((c + 1) s, (r + 1) s, 0)), so corner (r, c) is inner corner
(i, j) = (r + 1, c + 1) of a grid of ``rows`` x ``cols`` squares, and its target id
r * (cols - 1) + c is the coded board's inner-corner id of (i, j). :class:`GridBoard` is that
grid; :meth:`GridBoard.detect` runs the target's own detector (:meth:`.Target.detect`) and
returns a :class:`~.detect.Detection` with (i, j) ids, so :func:`~.pose.measure_pose`,
:func:`~.intrinsics.calibrate_intrinsics` and the joint estimate take it unchanged::

    board = routine_board(load_yaml(path), str(path))   # BoardLayout (coded) or GridBoard
    det = detect_grid(gray, board, centre=(cx, cy))      # Detection: ids (K, 2) = (i, j)

:func:`routine_board` takes a chessboard too: it detects only when wholly in view, and says so
through :attr:`GridBoard.view_outline_mm` (the board points every planned view must keep in the
image; None for the boards a partial view detects), which the routine passes to every plan
(docs/targets.md). It refuses a circle grid with a ConfigError naming the file and ``type``: its
origin is a disc centre and it has no squares, so no grid of inner corners; and a chessboard
whose cols + rows is even, which looks the same turned by 180 degrees (its ids would flip
between the routine's rolled views).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from armcal.cell_config.errors import ConfigError

from .board import BoardLayout, SquaresGrid, board_from_dict
from .detect import Detection, DetectorParams, detect_board
from .targets import CharucoTarget, ChessboardTarget, target_from_dict

ROUTINE_KINDS = ("coded", "charuco", "chessboard")
"""Target kinds ``armcal run`` measures with (docs/targets.md): the square grids."""
WHOLE_VIEW_MARGIN_SQUARES = 0.5
"""How far (in squares) beyond its squares area a whole-view-only board must stay in view."""
DEFAULT_WINDOW = (4, 4)
"""The centre window (squares) of a standard target's ``measurement: window`` and of the camera
check's picture: the coded board's decoding window has no meaning here."""


@dataclass(frozen=True)
class GridBoard(SquaresGrid):
    """A ChArUco or chessboard target as a grid of ``rows`` x ``cols`` squares of ``square_mm``.

    Inner corner (i, j), 1 <= i <= rows - 1, 1 <= j <= cols - 1, is the target's corner
    (r, c) = (i - 1, j - 1), board point (j s, i s, 0) mm; its id (i - 1) (cols - 1) + (j - 1)
    is the target's point id. ``partial_views``: a view of part of the target detects;
    otherwise :attr:`view_outline_mm` is what every view must keep in the image.
    """

    target: ChessboardTarget | CharucoTarget
    square_mm: float
    rows: int
    cols: int
    name: str
    window: tuple[int, int]

    @classmethod
    def of(cls, target: ChessboardTarget | CharucoTarget) -> GridBoard:
        if isinstance(target, CharucoTarget):
            rows, cols = target.squares_y, target.squares_x
        else:
            rows, cols = target.rows + 1, target.cols + 1
        window = (min(DEFAULT_WINDOW[0], rows - 2), min(DEFAULT_WINDOW[1], cols - 2))
        return cls(target, float(target.square_mm), int(rows), int(cols), target.name or target.kind, window)

    @property
    def kind(self) -> str:
        return self.target.kind

    @property
    def partial_views(self) -> bool:
        return self.target.partial_views

    @property
    def view_outline_mm(self) -> np.ndarray | None:
        """(4, 3) board points (mm, z = 0) that must all be in the image for the target to
        detect, or None when a partial view detects (ChArUco).

        A chessboard detects only whole: the corners of its squares area pushed out by
        :data:`WHOLE_VIEW_MARGIN_SQUARES` of a square, so each outer square's outer edge is
        seen against the print's white margin."""
        if self.partial_views:
            return None
        m = WHOLE_VIEW_MARGIN_SQUARES * self.square_mm
        w, h = self.size_mm
        return np.array([[-m, -m, 0.0], [w + m, -m, 0.0], [w + m, h + m, 0.0], [-m, h + m, 0.0]])

    def detect(self, gray: np.ndarray, centre=None) -> Detection:
        """The target's own detector, its ids as (i, j): a :class:`~.detect.Detection`."""
        det = self.target.detect(gray, centre)
        if not det.ok:
            return Detection(False, np.zeros((0, 2), int), np.zeros((0, 2)), det.reason, det.diagnostics)
        i, j = self.inner_corner_ij(det.ids)
        diag = {**det.diagnostics, "grid_corners": int(len(det.ids))}
        return Detection(True, np.column_stack([i, j]).astype(int), det.pixels, "", diag, det.step_px)

    def to_dict(self) -> dict[str, Any]:
        return self.target.to_dict()


Board = BoardLayout | GridBoard
"""What the routine measures with."""


def detect_grid(gray: np.ndarray, board: Board, params: DetectorParams | None = None, centre=None) -> Detection:
    """Inner corners (i, j) and their pixels in ``gray`` ((h, w) uint8): :func:`~.detect.detect_board`
    for the coded board (``params``, ``centre`` as there), the target's detector for a GridBoard."""
    if isinstance(board, GridBoard):
        return board.detect(gray, centre)
    return detect_board(gray, board, params, centre)


def routine_board(data: Any, source: str = "board") -> Board:
    """The board of a cell's ``board`` file: a BoardLayout for a coded board (exactly
    :func:`~.board.board_from_dict`), a GridBoard for a ChArUco or chessboard target.
    ConfigError (one line, naming ``source`` and ``type``) for a circle grid (module docstring)."""
    kind = data.get("type", "coded") if isinstance(data, dict) else "coded"
    if kind == "coded":
        return board_from_dict(data, source)
    target = target_from_dict(data, source)
    if not isinstance(target, CharucoTarget | ChessboardTarget):
        raise ConfigError(f"{source}: type: {target.kind!r} targets have no squares grid and are detected only "
                          f"when wholly in view: armcal run measures with {', '.join(ROUTINE_KINDS[:-1])} or "
                          f"{ROUTINE_KINDS[-1]} boards (armcal solve --poses takes every kind)")
    if isinstance(target, ChessboardTarget) and not target.colour_oriented:
        raise ConfigError(f"{source}: cols + rows: {target.cols} + {target.rows} is even, so the chessboard looks the "
                          f"same turned by 180 degrees and its ids would flip between the routine's rolled views: "
                          f"armcal run needs cols + rows odd (e.g. cols: {target.cols + 1})")
    return GridBoard.of(target)
