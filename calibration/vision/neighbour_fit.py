"""How well a grid point fits the grid of its neighbours: the homography of the points around
it, fitted without it, predicts it. Arrays in, arrays out.

A chessboard's corners lie on the image of a square grid; over a few squares that image is a
homography (lens distortion bends it little there), so the distance between a corner and the
prediction of its neighbours' homography measures the corner's error plus theirs. Used to
judge a second estimate of a corner against the corners the saddle refinement accepted in the
same view (targets.ChessboardTarget).
"""

from __future__ import annotations

import numpy as np

NEIGHBOUR_RADIUS = 2
"""The neighbours: grid points at most this many steps away along each axis (up to 24)."""
MIN_NEIGHBOURS = 6
"""Fewer neighbours give no residual (a homography needs 4; 6 leave it checked)."""


def neighbour_residuals(rc: np.ndarray, px: np.ndarray, which: np.ndarray, fit_from: np.ndarray,
                        scale_px: np.ndarray) -> np.ndarray:
    """(Q,) px: for each grid point ``which`` (Q,) int (indices into the K points), its
    distance from the homography fitted to its neighbours among ``fit_from`` (K,) bool (itself
    left out), evaluated at its grid position. NaN where it has fewer than MIN_NEIGHBOURS.

    ``rc`` (K, 2) int grid (row, column) of every point, ``px`` (K, 2) their image positions;
    ``scale_px`` (Q,) a length near one grid step at each queried point (normalises the fit).
    Every point's fit is one direct linear transform, all of them in one batched eigensolve.
    """
    which = np.asarray(which, np.int64)
    rad = NEIGHBOUR_RADIUS
    off = np.array([(dr, dc) for dr in range(-rad, rad + 1) for dc in range(-rad, rad + 1) if (dr, dc) != (0, 0)])
    Q, M = len(which), len(off)
    # each fitting point's index at its grid cell (-1: none), padded by the radius
    rc = np.asarray(rc, np.int64) - np.asarray(rc, np.int64).min(0) + rad
    cell = np.full(tuple(rc.max(0) + rad + 1), -1, np.int64)
    cell[rc[fit_from, 0], rc[fit_from, 1]] = np.flatnonzero(fit_from)
    nb = cell[rc[which, 0][:, None] + off[:, 0], rc[which, 1][:, None] + off[:, 1]]      # (Q, M)
    have = nb >= 0
    # normalised coordinates: grid offsets (the neighbours' own), image offsets in steps
    x, y = off[None, :, 1].astype(np.float64), off[None, :, 0].astype(np.float64)
    x, y = np.broadcast_to(x, (Q, M)), np.broadcast_to(y, (Q, M))
    origin, s = px[which], np.asarray(scale_px, np.float64)[:, None]
    u = (px[np.maximum(nb, 0), 0] - origin[:, :1]) / s
    v = (px[np.maximum(nb, 0), 1] - origin[:, 1:]) / s
    one, zero = np.ones((Q, M)), np.zeros((Q, M))
    rows_u = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u], -1)
    rows_v = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y, -v], -1)
    A = np.concatenate([rows_u, rows_v], 1) * np.concatenate([have, have], 1)[..., None]   # missing: zero rows
    # the DLT's solution: the eigenvector of A^T A of the smallest eigenvalue (the coordinates
    # are a few units each, so the normal equations lose nothing that matters here)
    h = np.linalg.eigh(np.einsum("qmi,qmj->qij", A, A))[1][:, :, 0] if Q else np.zeros((0, 9))
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = np.column_stack([h[:, 2], h[:, 5]]) / h[:, 8:9]           # the homography at offset (0, 0)
    out = np.linalg.norm(pred, axis=1) * s[:, 0]
    return np.where(have.sum(1) >= MIN_NEIGHBOURS, out, np.nan)
