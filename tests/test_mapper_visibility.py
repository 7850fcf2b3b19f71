"""Line of sight for the report (mapper/visibility.py) against the straightforward evaluation.

``reference_visible_any`` is the definition as mapper/visibility.py's docstring (and
docs/mapper.md) states it, evaluated for every (point, origin, segment) at once: within range
of some origin, and no segment with a crossing 1e-9 < t < 1 - 1e-6, 0 <= u <= 1. The fast
version visits the same pairs' float operations in another order and skips pairs whose verdict
is already known, so the verdicts must be equal, not close: on random walls and points, on
points exactly on walls and wall ends, sight lines through wall ends, walls of zero length and
walls collinear with the origin, and on the cell raster the report uses.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.mapping import Canvas
from mapper.visibility import disc_map, visible_any, visible_cells, visible_from


def reference_visible_from(ox, oy, px, py, seg, max_cm):
    px, py = np.asarray(px, dtype=float).ravel(), np.asarray(py, dtype=float).ravel()
    vis = np.hypot(px - ox, py - oy) <= max_cm
    if seg.size == 0:
        return vis
    ax, ay, bx, by = (seg[:, i][None, :] for i in range(4))
    ex, ey = bx - ax, by - ay
    dx, dy = px[:, None] - ox, py[:, None] - oy
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = ((ax - ox) * ey - (ay - oy) * ex) / den
        u = ((ax - ox) * dy - (ay - oy) * dx) / den
    hit = (np.abs(den) > 1e-9) & (t > 1e-9) & (t < 1.0 - 1e-6) & (u >= 0.0) & (u <= 1.0)
    return vis & ~hit.any(axis=1)


def reference_visible_any(origins, px, py, seg, max_cm):
    out = np.zeros(np.asarray(px).size, dtype=bool)
    for ox, oy in origins:
        out |= reference_visible_from(ox, oy, px, py, seg, max_cm)
    return out


grid_coord = st.integers(-40, 40).map(lambda v: v * 2.5)  # on a lattice: ties, collinear walls
any_coord = st.floats(-100.0, 100.0, allow_nan=False)
coord = st.one_of(grid_coord, any_coord)
segment = st.one_of(
    st.tuples(coord, coord, coord, coord),
    coord.flatmap(lambda x: st.tuples(st.just(x), coord, st.just(x), coord)),  # vertical
    st.tuples(coord, coord).map(lambda p: (p[0], p[1], p[0], p[1])),  # zero length
)


@settings(max_examples=examples(150), deadline=None)
@given(
    segs=st.lists(segment, max_size=8),
    origins=st.lists(st.tuples(coord, coord), min_size=1, max_size=4),
    points=st.lists(st.tuples(coord, coord), min_size=1, max_size=60),
    on_walls=st.lists(st.tuples(st.integers(0, 7), st.sampled_from([0.0, 0.25, 0.5, 1.0])), max_size=10),
    max_cm=st.sampled_from([30.0, 80.0, 600.0]),
)
def test_verdicts_equal_the_straightforward_evaluation(segs, origins, points, on_walls, max_cm):
    seg = np.asarray(segs, dtype=float).reshape(-1, 4)
    px, py = (list(v) for v in zip(*points))
    for i, f in on_walls:  # points exactly on a wall or its ends
        if len(segs):
            x0, y0, x1, y1 = segs[i % len(segs)]
            px.append(x0 + f * (x1 - x0))
            py.append(y0 + f * (y1 - y0))
    for s in segs:  # the wall ends themselves, and points just past them seen from the origin
        ox, oy = origins[0]
        px += [s[0], s[2], ox + 2.0 * (s[0] - ox)]
        py += [s[1], s[3], oy + 2.0 * (s[1] - oy)]
    got = visible_any(origins, px, py, seg, max_cm)
    assert np.array_equal(got, reference_visible_any(origins, px, py, seg, max_cm))
    ox, oy = origins[-1]
    assert np.array_equal(
        visible_from(ox, oy, px, py, seg, max_cm), reference_visible_from(ox, oy, px, py, seg, max_cm)
    )


def test_the_cell_raster_equals_the_per_cell_definition():
    """The cached raster the report reads: every cell centre in range of a stop, judged alike;
    an outer box with an interior wall, stops on both sides, one on a wall's line."""
    canvas = Canvas(400.0, 5.0)
    box = [(-150, -100, 150, -100), (150, -100, 150, 100), (150, 100, -150, 100), (-150, 100, -150, -100)]
    seg = np.array([*box, (0, -100, 0, 40), (50, 20, 50, 20)], dtype=float)
    origins = [(-60.0, 0.0), (75.0, -30.0), (0.0, 70.0)]
    got = visible_cells(canvas, origins, seg, 150.0)
    r, c = np.nonzero(disc_map(canvas, origins, 150.0))
    x, y = canvas.centre_xy(r, c)
    want = np.zeros(canvas.shape, dtype=bool)
    want[r, c] = reference_visible_any(origins, x, y, seg, 150.0)
    assert np.array_equal(got, want)
    assert got.any() and not got.all()
    assert visible_cells(canvas, origins, seg, 150.0) is got  # computed once per truth
    assert not got.flags.writeable


# ------------------------------------------------------------------ capped nearest distances


def test_capped_distances_are_exact_up_to_the_cap():
    """distance_to_segments / point_distance with ``cap_cm`` (the report compares with a
    tolerance or caps at 100 cm): every distance up to the cap is the uncapped float, every
    other one stays above the cap; random points in row-major chunks, as the callers pass them."""
    from mapper.evaluation import distance_to_segments
    from mapper.quality import point_distance

    rng = np.random.default_rng(7)
    seg = np.concatenate([rng.uniform(-300, 300, (30, 4)), [[0, 0, 0, 0], [-50, 10, 50, 10]]])
    gx, gy = np.meshgrid(np.arange(-350, 351, 7.0), np.arange(350, -351, -7.0))
    qx, qy = rng.uniform(-300, 300, 400), rng.uniform(-300, 300, 400)
    for cap in (0.5, 5.0, 100.0):
        full = distance_to_segments(gx, gy, seg, chunk=512)
        got = distance_to_segments(gx, gy, seg, chunk=512, cap_cm=cap)
        below = full <= cap
        assert below.any() and (~below).any()
        assert np.array_equal(got[below], full[below]) and np.all(got[~below] > cap)
        full_p = point_distance(gx, gy, qx, qy)
        got_p = point_distance(gx, gy, qx, qy, cap_cm=cap)
        below = full_p <= cap
        assert np.array_equal(got_p[below], full_p[below]) and np.all(got_p[~below] > cap)
