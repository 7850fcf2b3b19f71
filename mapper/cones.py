"""The grid's cone update for one sweep: only the cells a cone can touch, all readings at once.

The model (mapper/mapping.py, ``grid``): for each reading, in order, every cell of the cone's
window gets ``inc`` added to its float32 log-odds and is clipped, where (float64, per cell)::

    dx, dy = x - ox, y - oy            # cell centre minus sonar; x = (col - N//2) * cell
    d = sqrt(dx * dx + dy * dy)
    cosang = (dx * ux + dy * uy) / d   # 1.0 on the sonar's own cell centre
    w = min((cosang - ch) / (1 - ch), 1),  cone = cosang > ch
    inc = l_free * w       if cone and d < free_lim      (free_lim: r - tol, or radius with no echo)
        = l_occ * w ** p   elif cone and |d - r| <= tol and d <= radius
        = 0

Cells with ``inc == 0`` do not change (0 is added, and every log-odds is already within the
clip bounds), so only the cells that can have ``inc != 0`` are visited, which changes no bit:

- Per (reading, row) one column span that holds every such cell: the row's chord of the disc
  ``radius + MARGIN_CELLS`` cut by the cone's two edge half-planes moved out by
  ``MARGIN_CELLS`` (the cone is the intersection of the half-planes: half-angle <= 60
  degrees), rounded outwards to whole columns and clipped to the reading's window. The float
  tests above err by ~1e-13 cm; the margin is half a cell.
- All spans of all readings are evaluated in one pass of numpy operations (one sonar origin
  per sweep): the same float64 operations per cell as above, in the same order; each span's
  *inner* part first, then the rest (its arc part).
- The occupied arc is evaluated only off the inner part: the columns at least one cell inside
  the chord of ``free_lim`` (exact distance < free_lim - cell^2 / (2 free_lim), so the free
  test holds and free wins there whatever the arc says).
- The increments are then added reading by reading, in the readings' order, with the clip after
  each: a cell two cones cover (neighbouring readings overlap by 24 degrees) is summed in the
  same order as before, so the float32 log-odds are bit-identical.

This numpy path costs ~25 passes over every touched cell (1.5-2 ms a sweep at 1 cm); the same
loop compiled (mapper/cones_native.py, the span per row computed alike) is used when it is
available, and gives the same bits. With an ``occ_power`` other than 2 both take this path,
where numpy's power is applied to the arc cells only: equal to the whole window's as long as
numpy's float64 power gives an element the same result wherever it sits in the array.

tests/test_mapper_grid_cones.py holds the whole-window update as the reference (Hypothesis:
equal bits; a cone edge or a range bound exactly on a cell centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mapper.cones_native import library

MARGIN_CELLS = 0.5  # how far (in cells) the spans reach beyond the cone's disc and edges


@dataclass(frozen=True)
class Cone:
    """One reading's cone, prepared by the grid: its window and the scalars of the model."""

    rows: slice  # the reading's window (the cone's box, as before)
    cols: slice
    ux: float  # the axis
    uy: float
    n1: tuple[float, float]  # inward normals of the two edges
    n2: tuple[float, float]
    radius: float  # no mark beyond
    free_lim: float  # free when d < free_lim
    r_occ: float  # the arc's centre (nan: no echo, no arc)


def _spans(cones: list[Cone], canvas_n: int, cell: float, ox: float, oy: float, ys: np.ndarray):
    """Per (cone, row): row index, dy, first and end column of the span, end of the
    inner span's left part and start of its right part (the arc's columns are the span
    minus [inner_lo, inner_hi))."""
    h = np.array([c.rows.stop - c.rows.start for c in cones], dtype=np.int64)
    k = np.repeat(np.arange(len(cones)), h)
    first = np.array([c.rows.start for c in cones], dtype=np.int64)
    row = np.arange(h.sum()) - np.repeat(np.cumsum(h) - h, h) + first[k]
    dy = ys[row] - oy
    par = np.array(
        [
            (c.radius + MARGIN_CELLS * cell, c.n1[0], c.n1[1], c.n2[0], c.n2[1], c.cols.start, c.cols.stop, c.free_lim)
            for c in cones
        ]
    )[k]
    ro, wc0, wc1, flim = par[:, 0], par[:, 5], par[:, 6], par[:, 7]
    dy2 = dy * dy
    hc = np.sqrt(np.maximum(ro * ro - dy2, 0.0))
    lo, hi = -hc, hc.copy()
    m = MARGIN_CELLS * cell
    with np.errstate(divide="ignore", invalid="ignore"):
        for nx, ny in ((par[:, 1], par[:, 2]), (par[:, 3], par[:, 4])):
            bound = (-m - ny * dy) / nx  # nx * dx >= -m - ny * dy
            lo = np.where(nx > 1e-9, np.maximum(lo, bound), lo)
            hi = np.where(nx < -1e-9, np.minimum(hi, bound), hi)
    centre = canvas_n // 2
    c0 = np.maximum(np.floor((ox + lo) / cell) + centre, wc0)
    c1 = np.minimum(np.ceil((ox + hi) / cell) + centre + 1, wc1)
    c1 = np.where((dy2 > ro * ro) | (c1 < c0), c0, c1)
    # inner span: a column inside the chord of free_lim on each side
    hi_in = np.sqrt(np.maximum(flim * flim - dy2, 0.0))
    i0 = np.ceil((ox - hi_in) / cell) + centre + 1
    i1 = np.floor((ox + hi_in) / cell) + centre
    ok = (flim > 0) & (flim * flim > dy2) & (i1 > i0)
    i0 = np.where(ok, np.clip(i0, c0, c1), c0)
    i1 = np.where(ok, np.clip(i1, i0, c1), c0)
    return k, row, dy, c0.astype(np.int64), c1.astype(np.int64), i0.astype(np.int64), i1.astype(np.int64)


def _ranges(start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """The concatenation of arange(start[i], start[i] + length[i])."""
    total = int(length.sum())
    offs = np.cumsum(length) - length
    return np.arange(total) + np.repeat(start - offs, length)


def apply_cones(
    logodds: np.ndarray,
    cones: list[Cone],
    ox: float,
    oy: float,
    cell: float,
    cos_half: float,
    l_free: float,
    l_occ: float,
    occ_power: float,
    tol: float,
    l_min: float,
    l_max: float,
    *,
    native: bool = True,
) -> None:
    """Add the cones' increments to ``logodds`` (float32, C order), in the cones' order; with
    ``native`` through the compiled kernel when it is available (mapper/cones_native.py)."""
    if not cones:
        return
    lib = library() if native and occ_power == 2.0 else None
    if lib is not None and logodds.dtype == np.float32 and logodds.flags.c_contiguous:
        par = np.array([(c.ux, c.uy, *c.n1, *c.n2, c.radius, c.free_lim, c.r_occ) for c in cones], dtype=np.float64)
        win = np.array([(c.rows.start, c.rows.stop, c.cols.start, c.cols.stop) for c in cones], dtype=np.int64)
        lib.sonarhil_cones(
            logodds, logodds.shape[1], cell, ox, oy, len(cones), par, win, cos_half, 1.0 - cos_half,
            l_free, l_occ, tol, l_min, l_max, MARGIN_CELLS * cell,
        )  # fmt: skip
        return
    n = logodds.shape[1]
    centre = n // 2
    idx = np.arange(n)
    dxt = (idx - centre) * cell - ox  # x - ox per column, x as Canvas.grid_xy computes it
    ys = (centre - idx) * cell
    k, row, dy_r, c0, c1, i0, i1 = _spans(cones, n, cell, ox, oy, ys)
    # the pieces: every span's inner part first (reading order), then the arcs (span minus inner)
    n_sp = len(k)
    k = np.concatenate([k, np.repeat(k, 2)])
    row = np.concatenate([row, np.repeat(row, 2)])
    dy_r = np.concatenate([dy_r, np.repeat(dy_r, 2)])
    col0 = np.concatenate([i0, np.stack([c0, i1], axis=1).ravel()])
    length = np.concatenate([i1 - i0, np.stack([i0 - c0, c1 - i1], axis=1).ravel()])
    n_in = int((i1 - i0).sum())
    m = int(length.sum())
    if m == 0:
        return
    # per-cone column tables over each window: dx * dx and dx * ux, looked up per cell
    wc0 = np.array([c.cols.start for c in cones], dtype=np.int64)
    width = np.array([c.cols.stop - c.cols.start for c in cones], dtype=np.int64)
    dx_t = dxt[_ranges(wc0, width)]
    ux_c, uy_c = np.array([c.ux for c in cones]), np.array([c.uy for c in cones])
    dxux_t = dx_t * np.repeat(ux_c, width)
    dx2_t = dx_t * dx_t
    ar = np.arange(m)
    start = np.cumsum(length) - length
    tcol = ar + np.repeat(col0 - wc0[k] + (np.cumsum(width) - width)[k] - start, length)
    d = np.sqrt(dx2_t[tcol] + np.repeat(dy_r * dy_r, length))  # sqrt(dx * dx + dy * dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = (dxux_t[tcol] + np.repeat(dy_r * uy_c[k], length)) / d  # (dx * ux + dy * uy) / d
    if _on_centre(ox, oy, cell, dxt, ys):  # the sonar sits on a cell's centre: on the axis by convention
        cosang[(dx_t[tcol] == 0) & (np.repeat(dy_r, length) == 0)] = 1.0
    w = np.minimum((cosang - cos_half) / (1.0 - cos_half), 1.0)  # only read inside the cone (> 0)
    cone = cosang > cos_half
    inc = np.where(cone, l_free * w, 0.0)  # the inner cells: d < free_lim, so free when in the cone
    if m > n_in:  # the arcs: free, else occupied, else nothing
        pa = slice(n_in, m)
        par = np.array([(c.free_lim, c.r_occ, c.radius) for c in cones])[k[n_sp:]]
        la = length[n_sp:]
        da, wa = d[pa], w[pa]
        free = cone[pa] & (da < np.repeat(par[:, 0], la))
        occ = cone[pa] & (np.abs(da - np.repeat(par[:, 1], la)) <= tol) & (da <= np.repeat(par[:, 2], la))
        with np.errstate(invalid="ignore"):  # a power of a negative w (outside the cone) is not used
            inc[pa] = np.where(free, inc[pa], np.where(occ, l_occ * wa**occ_power, 0.0))
    inc32 = inc.astype(np.float32)
    flat = logodds.reshape(-1)
    pos = ar + np.repeat(row * n + col0 - start, length)
    # reading by reading, in order (a cell under two cones is summed as before): its inner cells
    # and its arc cells are two slices, and no cell is in both
    nc = len(cones)
    per_in = np.bincount(k[:n_sp], weights=length[:n_sp], minlength=nc)
    per_arc = np.bincount(k[n_sp:], weights=length[n_sp:], minlength=nc)
    ends = np.cumsum(np.concatenate([per_in, per_arc])).astype(np.int64).tolist()
    bounds = list(zip([0, *ends[: 2 * nc - 1]], ends))
    for j in range(nc):
        for a, b in (bounds[j], bounds[nc + j]):
            if a < b:
                p = pos[a:b]
                v = flat[p]
                v += inc32[a:b]
                np.clip(v, l_min, l_max, out=v)
                flat[p] = v


def _on_centre(ox: float, oy: float, cell: float, dxt: np.ndarray, ys: np.ndarray) -> bool:
    """Whether (ox, oy) may be exactly some cell's centre (then that cell's cosang is set to 1):
    a cheap scalar test so the (dx == 0) & (dy == 0) search runs only then."""
    if not (math.isfinite(ox) and math.isfinite(oy)):
        return False
    centre = dxt.size // 2
    cols = [centre + round(ox / cell) + e for e in (-1, 0, 1)]
    rows = [centre - round(oy / cell) + e for e in (-1, 0, 1)]
    return any(0 <= i < dxt.size and dxt[i] == 0 for i in cols) and any(0 <= j < ys.size and ys[j] == oy for j in rows)
