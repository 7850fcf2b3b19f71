"""Line of sight from the stops through the truth walls, for the report (evaluation, quality).

The definition (docs/mapper.md, "Map quality"; mapper/evaluation.py): a point is *visible
from an origin* when it lies within ``max_cm`` of it (``np.hypot(px - ox, py - oy) <= max_cm``)
and no wall segment ``a + u (b - a)`` crosses the sight line ``o + t (p - o)`` before it::

    den = dx * ey - dy * ex                      # d = p - o, e = b - a
    t = ((ax - ox) * ey - (ay - oy) * ex) / den  # along the sight line
    u = ((ax - ox) * dy - (ay - oy) * dx) / den  # along the wall
    hit = |den| > 1e-9 and 1e-9 < t < 1 - 1e-6 and 0 <= u <= 1

(a point on a wall sees past its own wall). A point is *visible* when it is visible from some
stop. Every point is judged on its own, so the order in which points, origins and segments
are visited cannot change a verdict: the code below evaluates exactly these float
operations, in this order, per (point, origin, segment) pair, and only decides which pairs
it still needs (issue 14; the report was dominated by this at 1 cm cells):

- per origin, the points already visible from an earlier stop and those out of range are
  not asked again;
- segments are visited one at a time over all the points still open (long numpy arrays, no
  (points x segments) temporaries, written into buffers made once), the wall that hides the
  most likely first (the largest angle seen from the origin), and a point hidden by one wall
  is dropped: most cells in range of a stop lie outside the arena, and its outer wall hides
  them at once; once the open points times the walls left are at most ``BATCH`` pairs they
  are evaluated at once (a visit's numpy calls cost more than a few hundred points), and
  points come in blocks of ``CHUNK`` (at 1 cm a stop has a million cells in range: arrays
  that size fall out of the cache at every visit);
- the range test is `within`: the squared length decides far from the circle, hypot near it;
- the cell centres' verdicts are computed once per truth (`visible_cells`, cached): the
  accuracy's free-space truth and coverage and the quality's region look them up.

tests/test_mapper_visibility.py keeps the straightforward (points x segments) evaluation as
its reference and asserts equal verdicts (Hypothesis), on ties and degenerate walls too;
tests/test_mapper_postprocess.py runs it through every path (``BATCH``, ``CHUNK`` shrunk) and
`within` against hypot.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from mapper.mapping import Canvas

T_MIN = 1e-9  # the crossing must lie past the origin ...
T_MAX = 1.0 - 1e-6  # ... and before the point (a point on a wall sees past its own wall)
DEN_MIN = 1e-9  # sight line and wall (nearly) parallel: no crossing
SLACK = 1e-9  # `within`'s relative band around the circle where hypot decides
CHUNK = 1 << 16  # points `unblocked` takes at a time
BATCH = 1 << 14  # (point, segment) pairs left that `unblocked` evaluates at once


def within(dx, dy, radius_cm: float) -> np.ndarray:
    """``np.hypot(dx, dy) <= radius_cm`` (arrays broadcast), with hypot asked only near the
    circle: a squared length below ``radius**2 * (1 - SLACK)`` is inside, above ``radius**2 *
    (1 + SLACK)`` outside, whatever hypot and the square's rounding (each off by a few 1e-16
    relative) would say; the rest, and NaN, go through hypot itself. Radii outside
    [1e-100, 1e100] (where squares can underflow or overflow to a wrong side) take hypot
    everywhere. Why: hypot was a third of the line-of-sight raster (issue 14)."""
    r = float(radius_cm)
    if not 1e-100 <= r <= 1e100:
        return np.hypot(dx, dy) <= r
    dx, dy = np.asarray(dx, dtype=float), np.asarray(dy, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        sq = dx * dx + dy * dy  # overflow: inf, outside (hypot >= |dx| > 1e154 > radius)
        inside = np.asarray(sq <= r * r * (1.0 - SLACK))  # an array even for scalars: written below
        unsure = ~inside & ~(sq >= r * r * (1.0 + SLACK))
    if unsure.any():
        shape = inside.shape
        inside[unsure] = np.hypot(np.broadcast_to(dx, shape)[unsure], np.broadcast_to(dy, shape)[unsure]) <= r
    return inside


def discs(canvas: Canvas, centres: Sequence[tuple[float, float]], radius_cm: float):
    """Per centre: its window of the canvas, the window's cell-centre coordinates (x[1, w],
    y[h, 1]) and which of its cells lie within ``radius_cm`` (``np.hypot(x - cx, y - cy)``,
    by `within`)."""
    for cx, cy in centres:
        win = canvas.window(cx - radius_cm, cx + radius_cm, cy - radius_cm, cy + radius_cm)
        if win is not None:
            x, y = canvas.grid_xy(*win)
            yield (cx, cy), win, x, y, within(x - cx, y - cy, radius_cm)


def disc_map(canvas: Canvas, centres: Sequence[tuple[float, float]], radius_cm: float) -> np.ndarray:
    """The cells within ``radius_cm`` of any centre (the stops' sensing reach, the
    `stop_discs` baseline)."""
    free = np.zeros(canvas.shape, dtype=bool)
    for _, win, _, _, inside in discs(canvas, centres, radius_cm):
        free[win] |= inside
    return free


def _wall_order(ox: float, oy: float, seg: np.ndarray) -> np.ndarray:
    """Segment indices, the largest angle seen from (ox, oy) first: the likeliest to hide a
    point. Only an order of visits; it decides no verdict."""
    ax, ay = seg[:, 0] - ox, seg[:, 1] - oy
    bx, by = seg[:, 2] - ox, seg[:, 3] - oy
    angle = np.abs(np.arctan2(ax * by - ay * bx, ax * bx + ay * by))
    return np.argsort(-angle, kind="stable")


def unblocked(ox: float, oy: float, px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """For each point, whether no segment crosses its sight line from (ox, oy) (range not
    checked): the module docstring's test, one segment at a time, hidden points dropped; once
    the open points times the segments left are at most ``BATCH`` pairs, those pairs at once
    (`_crossed`: a visit's dozen numpy calls cost more than its few points). Each visit's
    arrays are written into buffers made once (``out=``); the operations are the docstring's."""
    n = px.size
    if n > CHUNK:  # a block at a time, its arrays small enough to stay in cache
        blocks = range(0, n, CHUNK)
        return np.concatenate([unblocked(ox, oy, px[i : i + CHUNK], py[i : i + CHUNK], seg) for i in blocks])
    clear = np.ones(n, dtype=bool)
    if n == 0 or seg.size == 0:
        return clear
    dx, dy = px - ox, py - oy
    open_ = np.arange(n)
    order = _wall_order(ox, oy, seg)
    walls = seg.tolist()  # the segments' coordinates as Python floats, as float(v) gives them
    den_b, t_b, u_b, w_b = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    hit_b, ok_b = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for i, s in enumerate(order):
            k = open_.size
            if k * (order.size - i) <= BATCH:
                clear[open_[_crossed(ox, oy, dx, dy, seg[order[i:]])]] = False
                break
            ax, ay, bx, by = walls[s]
            ex, ey = bx - ax, by - ay
            den, t, u, w, hit, ok = den_b[:k], t_b[:k], u_b[:k], w_b[:k], hit_b[:k], ok_b[:k]
            np.subtract(np.multiply(dx, ey, out=den), np.multiply(dy, ex, out=w), out=den)  # den
            np.divide((ax - ox) * ey - (ay - oy) * ex, den, out=t)  # t
            np.subtract(np.multiply(ax - ox, dy, out=u), np.multiply(ay - oy, dx, out=w), out=u)
            np.divide(u, den, out=u)  # u
            np.greater(np.abs(den, out=w), DEN_MIN, out=hit)
            hit &= np.greater(t, T_MIN, out=ok)
            hit &= np.less(t, T_MAX, out=ok)
            hit &= np.greater_equal(u, 0.0, out=ok)
            hit &= np.less_equal(u, 1.0, out=ok)
            if not hit.any():
                continue
            clear[open_[hit]] = False
            keep = np.logical_not(hit, out=ok)
            open_, dx, dy = open_[keep], dx[keep], dy[keep]
            if open_.size == 0:
                break
    return clear


def _crossed(ox: float, oy: float, dx: np.ndarray, dy: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """For each sight line ``(dx, dy)`` from (ox, oy), whether one of the segments crosses it:
    the module docstring's operations for every (point, segment) pair at once."""
    ax, ay, bx, by = (seg[:, j][None, :] for j in range(4))
    ex, ey = bx - ax, by - ay
    dx, dy = dx[:, None], dy[:, None]
    den = dx * ey - dy * ex
    t = ((ax - ox) * ey - (ay - oy) * ex) / den
    u = ((ax - ox) * dy - (ay - oy) * dx) / den
    hit = (np.abs(den) > DEN_MIN) & (t > T_MIN) & (t < T_MAX) & (u >= 0.0) & (u <= 1.0)
    return hit.any(axis=1)


def visible_from(ox: float, oy: float, px, py, seg: np.ndarray, max_cm: float) -> np.ndarray:
    """Which points are within ``max_cm`` of (ox, oy) with no segment crossing the sight line
    before them (a point on a wall sees past its own wall)."""
    px = np.asarray(px, dtype=float).ravel()
    py = np.asarray(py, dtype=float).ravel()
    vis = within(px - ox, py - oy, max_cm)
    idx = np.flatnonzero(vis)
    vis[idx] = unblocked(ox, oy, px[idx], py[idx], np.asarray(seg, dtype=float).reshape(-1, 4))
    return vis


def visible_any(origins: Sequence[tuple[float, float]], px, py, seg: np.ndarray, max_cm: float) -> np.ndarray:
    """Which points are visible from at least one origin; a point seen once is not asked again."""
    px = np.asarray(px, dtype=float).ravel()
    py = np.asarray(py, dtype=float).ravel()
    vis = np.zeros(px.size, dtype=bool)
    for ox, oy in origins:
        todo = np.flatnonzero(~vis)
        if todo.size == 0:
            break
        vis[todo] = visible_from(ox, oy, px[todo], py[todo], seg, max_cm)
    return vis


def visible_cells(canvas: Canvas, origins: Sequence[tuple[float, float]], seg: np.ndarray, max_cm: float) -> np.ndarray:
    """The canvas cells whose centre is visible from some origin (a read-only bool array).
    It depends on the truth alone, so it is computed once: a run scores two maps and the
    baselines against one truth."""
    seg = np.ascontiguousarray(seg, dtype=float).reshape(-1, 4)
    key = tuple((float(x), float(y)) for x, y in origins)
    return _visible_cells(canvas, key, seg.tobytes(), float(max_cm))


@functools.lru_cache(maxsize=4)
def _visible_cells(canvas: Canvas, origins: tuple, seg_bytes: bytes, max_cm: float) -> np.ndarray:
    """Stop by stop over its own window (the cells in range lie inside it), the cells not yet
    seen from an earlier stop: each cell's verdict is `visible_any`'s, as the same hypot and
    `unblocked` operations on the same cell-centre coordinates decide it."""
    seg = np.frombuffer(seg_bytes, dtype=float).reshape(-1, 4)
    out = np.zeros(canvas.shape, dtype=bool)
    for (ox, oy), win, x, y, in_range in discs(canvas, origins, max_cm):
        view = out[win]
        ask = in_range & ~view
        if ask.any():  # the cells in row-major order, by mask (cheaper than nonzero and gathers)
            view[ask] = unblocked(ox, oy, np.broadcast_to(x, ask.shape)[ask], np.broadcast_to(y, ask.shape)[ask], seg)
    out.flags.writeable = False
    return out
