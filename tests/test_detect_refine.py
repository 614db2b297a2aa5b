"""The detector's fast paths against plain, corner-by-corner readings of the same maths.

The sub-pixel refinement runs every corner in one vectorised pass (patches of the largest
radius, each corner's Gaussian weights zero-padded to it, a corner's patch and weighted sums
kept while it stays in the same pixel); the smooth-grid test gathers each corner's
neighbours. Each is checked here against a direct reading (scipy's exact bilinear
interpolation, one corner at a time), and the whole detector's corners against the render's
truth, at the figures benchmarks/vision_corners.py reports.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from armcal.calibration.vision.detect import DetectorParams, _off_grid, detect_board, refine_saddle
from armcal.drivers.sim.render import orbit_view, render_view, visible_corners

CENTRE_MM = (570.0, 370.0, 0.0)


def reference_saddle(gray: np.ndarray, p0: np.ndarray, sigma: float, iters: int = 3):
    """One corner: Newton steps to the zero of the gradient g(p) = sum_o w(o) I(p + o) of the
    smoothed image (I bilinear, o integer offsets within 2.5 sigma, w the Gaussian's
    derivative weights), each step with g's own derivative, sum_o w(o) grad I(p + o), where
    the bilinear image's x derivative at (x, y) is its row difference I(x0 + 1) - I(x0)
    (x0 = floor x) interpolated along y (and the same in y); in float64; the last step only
    if the one before moved at least 0.01 px. Returns (corner, last step, det of the
    derivative, asymmetry at the last samples)."""
    r = int(np.ceil(2.5 * sigma))
    o = np.arange(-r, r + 1, dtype=np.float64)
    X, Y = np.meshgrid(o, o)
    G = np.exp(-(X ** 2 + Y ** 2) / (2 * sigma ** 2))
    G /= G.sum()
    s2 = sigma ** 2
    wx, wy = X / s2 * G, Y / s2 * G
    img = gray.astype(np.float64)
    dx = np.diff(img, axis=1, append=img[:, -1:])       # I(x + 1, y) - I(x, y)
    dy = np.diff(img, axis=0, append=img[-1:])
    p = np.asarray(p0, np.float64).copy()
    step = np.zeros(2)
    for it in range(iters):
        if it == iters - 1 and it > 0 and np.abs(step).max() < 0.01:
            break
        xs, ys = p[0] + X, p[1] + Y
        v = map_coordinates(img, [ys, xs], order=1)
        ix = map_coordinates(dx, [ys, np.floor(xs)], order=1)     # exact at the integer column
        iy = map_coordinates(dy, [np.floor(ys), xs], order=1)
        g = np.array([(wx * v).sum(), (wy * v).sum()])
        J = np.array([[(wx * ix).sum(), (wx * iy).sum()], [(wy * ix).sum(), (wy * iy).sum()]])
        det = float(np.linalg.det(J))
        step = np.clip(-np.linalg.solve(J, g), -1.0, 1.0)
        samples = v.ravel()
        p = p + step
    spread = np.abs(samples - samples.mean()).mean()
    asym = np.abs(samples - samples[::-1]).mean() / (2 * spread)
    return p, step, det, asym


def sharp_x_junction(size: int, corner: np.ndarray, angle_deg: float, shear_deg: float = 8.0,
                     dark: float = 85.0, light: float = 220.0, ss: int = 8) -> np.ndarray:
    """(size, size) uint8: an X-junction at ``corner`` (x, y) px whose edges run at
    ``angle_deg`` and ``angle_deg + 90 + shear_deg``, each pixel the mean of ss x ss samples
    over its area (OpenCV pixel centres): a perfectly sharp print and lens, the grey levels
    of the real chessboard sets (docs/real-datasets.md, rwhe-kuka1)."""
    o = (np.arange(size * ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid(o - corner[0], o - corner[1])
    a, b = np.radians(angle_deg), np.radians(angle_deg + shear_deg)
    u = np.cos(a) * X + np.sin(a) * Y                  # across the first edge
    v = -np.sin(b) * X + np.cos(b) * Y                 # across the second
    img = np.where((u > 0) == (v > 0), dark, light).reshape(size, ss, size, ss).mean((1, 3))
    return np.round(img).astype(np.uint8)


def test_a_sharp_corner_started_half_a_pixel_off_settles_at_one_point():
    """The regression of issue 20's lost corners (docs/vision.md, "Sub-pixel refinement"):
    on sharp edges at sigma 2 px, a corner started 0.4-0.6 px off had not settled after
    its three Newton steps (the Gaussian second-derivative weights, taken for the step's
    derivative, under-measured it, so each step overshot by up to 0.45 of the remaining
    error) and was dropped: here 35 of these 80 starts. With the gradient's own derivative
    each settles, from every direction, at the same point."""
    corner = np.array([30.3, 29.7])
    dirs = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    start = corner + 0.5 * np.c_[np.cos(dirs), np.sin(dirs)]
    for angle in (0.0, 10.0, 20.0, 30.0, 45.0):
        img = sharp_x_junction(61, corner, angle)
        one, _, _ = refine_saddle(img, start, 2.0, iters=1)
        two, _, _ = refine_saddle(img, start, 2.0, iters=2)
        px, ok, _ = refine_saddle(img, start, 2.0, max_asymmetry=0.2)
        assert ok.all(), f"{angle} deg: {int((~ok).sum())} of {len(ok)} starts did not settle"
        # Newton's convergence: the second step is a small fraction of the first
        first, second = np.linalg.norm(one - start, axis=1), np.linalg.norm(two - one, axis=1)
        assert (second < 0.15 * first).all(), f"{angle} deg: second / first step up to {(second / first).max():.2f}"
        assert np.abs(px - px.mean(0)).max() < 1e-3
        assert np.abs(px - corner).max() < 0.03


def test_one_pass_refinement_is_the_corner_by_corner_newton_iteration(layout, camera):
    T = orbit_view(CENTRE_MM, 250, 35, 60, 100)
    img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(4))
    _, uv = visible_corners(layout, camera, T, border_px=30)
    rng = np.random.default_rng(5)
    pick = rng.choice(len(uv), 240, replace=False)
    start = uv[pick] + rng.uniform(-0.7, 0.7, (len(pick), 2))
    sigma = rng.choice([1.0, 1.5, 2.0], len(pick))        # three radii (3, 4, 5 px) in one pass
    px, ok, asym = refine_saddle(img, start, sigma, max_asymmetry=0.2)
    ref = [reference_saddle(img, s, g) for s, g in zip(start, sigma, strict=True)]
    p_ref = np.array([r[0] for r in ref])
    moved = np.linalg.norm(p_ref - start, axis=1)
    ok_ref = np.array([np.abs(r[1]).max() < 0.05 and r[2] < 0 and a < 0.2 and m < 1.5
                       for r, a, m in zip(ref, [r[3] for r in ref], moved, strict=True)])
    assert np.abs(px - p_ref).max() < 1e-4           # float32 products against float64
    assert np.abs(asym - np.array([r[3] for r in ref])).max() < 1e-4
    assert np.array_equal(ok, ok_ref) and ok.mean() > 0.9
    # and the refinement is what it is for: the true corners, to a few hundredths of a pixel
    err = np.linalg.norm(px[ok] - uv[pick][ok], axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.04


def test_detector_corners_against_the_render_truth(layout, camera):
    """The benchmark's frame (benchmarks/vision_speed.py): every corner, with its id, within
    a tenth of a pixel of the true projection, RMS under 0.025 px (0.013 measured)."""
    T = orbit_view(CENTRE_MM, 300, 20, 40, 30)
    img = render_view(layout, camera, T, blur_px=0.6, noise_sigma=2.0, rng=np.random.default_rng(1))
    det = detect_board(img, layout, DetectorParams(), centre=tuple(camera.principal_point))
    assert det.ok, det.reason
    ids, visible = visible_corners(layout, camera, T, border_px=20)
    assert len(det.ids) >= 0.9 * len(visible)
    pts = np.c_[det.ids[:, 1] * layout.square_mm, det.ids[:, 0] * layout.square_mm, np.zeros(len(det.ids))]
    err = np.linalg.norm(det.pixels - camera.project(T, pts), axis=1)
    assert err.max() < 0.1
    assert np.sqrt(np.mean(err ** 2)) < 0.025


def off_grid_reference(grid: np.ndarray, ia: np.ndarray, ib: np.ndarray, max_dev: float) -> np.ndarray:
    """Corner by corner: the largest deviation over the midpoint and parallelogram tests
    whose points all exist."""
    out = []
    for a, b in zip(ia, ib, strict=True):
        def at(da, db, a=a, b=b):
            i, j = a + da, b + db
            ok = 0 <= i < grid.shape[0] and 0 <= j < grid.shape[1]
            return grid[i, j] if ok else np.full(2, np.nan)

        c = at(0, 0)
        dev = []
        for da, db in ((1, 0), (0, 1)):
            n0, n1 = at(da, db), at(-da, -db)
            dev.append(np.linalg.norm(c - (n0 + n1) / 2) / (np.linalg.norm(n0 - n1) / 2))
        for da, db in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            pa, pb, pab = at(da, 0), at(0, db), at(da, db)
            scale = (np.linalg.norm(pa - pab) + np.linalg.norm(pb - pab)) / 2
            dev.append(np.linalg.norm(c - (pa + pb - pab)) / scale)
        dev = [d for d in dev if np.isfinite(d)]
        out.append(bool(dev) and max(dev) > max_dev)
    return np.array(out)


def test_off_grid_is_the_corner_by_corner_test():
    rng = np.random.default_rng(2)
    flagged = 0
    for _ in range(40):
        A, B = rng.integers(3, 10, 2)
        grid = np.stack(np.meshgrid(np.arange(B) * 12.0, np.arange(A) * 12.0), -1)
        grid = grid + rng.normal(0, rng.choice([0.3, 1.5, 3.0]), grid.shape)
        grid[rng.random((A, B)) < 0.2] = np.nan
        ia, ib = np.nonzero(np.ones((A, B), bool))
        got = _off_grid(grid, ia, ib, 0.25)
        assert np.array_equal(got, off_grid_reference(grid, ia, ib, 0.25))
        flagged += got.sum()
    assert flagged > 50          # the test has cases on both sides
