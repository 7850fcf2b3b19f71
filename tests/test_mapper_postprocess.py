"""The report's and the figure's post-processing, made faster (issue 14), against references
written from the definitions they must keep: equal values and verdicts, not close ones.

- ``within``: ``np.hypot(dx, dy) <= r`` (docs/mapper.md's range test), decided by the squared
  length away from the circle: on Pythagorean points exactly on it, just inside and outside,
  NaN and infinities, radii from 0 to beyond the squares' range.
- ``unblocked`` in all its paths (a segment at a time, the last pairs at once, in blocks):
  tests/test_mapper_visibility.py's definition with ``BATCH`` and ``CHUNK`` shrunk so every
  path runs on small inputs.
- ``Canvas.read``: ``raster[row, col]`` on the canvas, the outside value off it.
- ``resample_grey``: map.png's raster as the meshgrid and mask it was built with (quarter-turn
  frames, whose cells it finds from a row and a column, included).
- ``near_walls``: ``distance_to_segments(centre, walls) <= within`` for every cell, uncapped.
- ``skeleton_cells``: ``np.nonzero(skeleton(mask))``.
- the truth-only baselines scored once: the same blocks as scored afresh, and independent.
- ``poll_array`` and the dead reckoning: ``np.asarray(polls, dtype=float)``, and the corrected
  dead reckoning's pose bit for bit as with the filled polls handed over as tuples (before).
"""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import mapper.visibility as visibility
from examples_budget import examples
from mapper.evaluation import distance_to_segments, near_walls
from mapper.localization import MouseMount, poll_array
from mapper.localization_corrected import CorrectedReckoning
from mapper.mapping import Canvas
from mapper.quality import QualityTruth, baselines, skeleton, skeleton_cells
from mapper.render import UNKNOWN, resample_grey, to_map
from mapper.visibility import within
from test_mapper_visibility import reference_visible_any, segment

# ------------------------------------------------------------------ range: within


def reference_within(dx, dy, r):
    return np.hypot(dx, dy) <= r


triple = st.sampled_from([(3, 4, 5), (5, 12, 13), (8, 15, 17), (20, 21, 29), (0, 7, 7)])
scale = st.sampled_from([1.0, 0.5, 2.5, 5.0, 1e-3, 37.0, 1e6])
finite = st.floats(-1e4, 1e4, allow_nan=False)
odd = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-200, 1e200, 5e-324])


@settings(max_examples=examples(300), deadline=None)
@given(
    points=st.lists(st.tuples(st.one_of(finite, odd), st.one_of(finite, odd)), min_size=1, max_size=40),
    on_circle=st.lists(st.tuples(triple, scale, st.sampled_from([-1, 1]), st.integers(-2, 2)), max_size=10),
    radius=st.one_of(
        st.floats(0.0, 2e4),
        st.sampled_from([0.0, 5.0, 600.0, 1e-100, 1e-101, 1e100, 1e101, math.inf, -1.0, math.nan]),
    ),
)
def test_within_is_the_hypot_test(points, on_circle, radius):
    dx = [p[0] for p in points]
    dy = [p[1] for p in points]
    for (a, b, c), k, sign, ulps in on_circle:  # on the circle of radius c*k, and a few ulps off it
        x = float(np.nextafter(a * k, math.inf)) if ulps > 0 else a * k
        dx.append(sign * x)
        dy.append(b * k)
        if ulps == 0:
            radius_here = c * k
            assert within(np.array([a * k]), np.array([b * k]), radius_here)[0] == (math.hypot(a * k, b * k) <= c * k)
    dx_a, dy_a = np.array(dx), np.array(dy)
    with np.errstate(all="ignore"):
        want = reference_within(dx_a, dy_a, radius)
    assert np.array_equal(within(dx_a, dy_a, radius), want)
    # broadcast: a row of x against a column of y, as the cell raster asks
    with np.errstate(all="ignore"):
        want2 = reference_within(dx_a[None, :], dy_a[:, None], radius)
    assert np.array_equal(within(dx_a[None, :], dy_a[:, None], radius), want2)


def test_within_on_the_boundary_of_the_report_radii():
    """Cell-centre offsets at 5 cm and 1 cm cells, exactly on and around 600 cm and 100 cm."""
    for cell in (5.0, 1.0, 2.5):
        k = np.arange(-130, 131) * cell
        for r in (600.0, 100.0, 5.0, 4.999999999999999, 600.0000000000001):
            assert np.array_equal(within(k[None, :], k[:, None], r), reference_within(k[None, :], k[:, None], r))


# ------------------------------------------------------------------ line of sight: every path


@settings(max_examples=examples(120), deadline=None)
@given(
    segs=st.lists(segment, min_size=1, max_size=8),
    origins=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=1, max_size=3),
    points=st.lists(st.tuples(st.floats(-120, 120), st.floats(-120, 120)), min_size=1, max_size=50),
    batch=st.sampled_from([0, 1, 7, 40, 1 << 14]),
    chunk=st.sampled_from([1, 3, 16, 1 << 16]),
    max_cm=st.sampled_from([30.0, 80.0, 600.0]),
)
def test_unblocked_paths_give_the_definitions_verdicts(segs, origins, points, batch, chunk, max_cm):
    seg = np.asarray(segs, dtype=float).reshape(-1, 4)
    px, py = (np.array(v, dtype=float) for v in zip(*points))
    px = np.concatenate([px, seg[:, 0], seg[:, 2]])  # wall ends too
    py = np.concatenate([py, seg[:, 1], seg[:, 3]])
    with mock.patch.object(visibility, "BATCH", batch), mock.patch.object(visibility, "CHUNK", chunk):
        got = visibility.visible_any(origins, px, py, seg, max_cm)
    assert np.array_equal(got, reference_visible_any(origins, px, py, seg, max_cm))


# ------------------------------------------------------------------ raster reads and map.png


def reference_read(canvas, raster, row, col, outside):
    ok = canvas.inside(row, col)
    out = np.full(np.shape(row), outside, dtype=raster.dtype)
    out[ok] = raster[row[ok], col[ok]]
    return out


@settings(max_examples=examples(100), deadline=None)
@given(
    cells=st.integers(1, 9),
    idx=st.lists(st.tuples(st.integers(-30, 30), st.integers(-30, 30)), min_size=1, max_size=40),
    far=st.sampled_from([0, 2**40, -(2**40), 2**62]),
    seed=st.integers(0, 2**16),
)
def test_canvas_read_is_the_masked_lookup(cells, idx, far, seed):
    canvas = Canvas(cells * 10.0, 5.0)
    raster = np.random.default_rng(seed).integers(0, 256, canvas.shape, dtype=np.uint8)
    row = np.array([i for i, _ in idx] + [far], dtype=np.int64)
    col = np.array([j for _, j in idx] + [0], dtype=np.int64)
    got = canvas.read(raster, row, col, UNKNOWN)
    assert np.array_equal(got, reference_read(canvas, raster, row, col, UNKNOWN))
    mask = raster > 128
    assert np.array_equal(canvas.read(mask, row, col, False), reference_read(canvas, mask, row, col, False))


def reference_resample(grey, canvas, frame, box, scale, size):
    """map.png's raster as first built: a meshgrid of pixel centres through to_map, cell_of,
    and the cells on the canvas gathered through a mask."""
    w, h = size
    xmin, _, _, ymax = box
    xs = xmin + (np.arange(w) + 0.5) / scale
    ys = ymax - (np.arange(h) + 0.5) / scale
    gx, gy = np.meshgrid(xs, ys)
    mx, my = to_map(frame, gx, gy)
    row, col = canvas.cell_of(mx, my)
    return reference_read(canvas, grey, row, col, UNKNOWN)


heading = st.one_of(st.floats(-720, 720), st.sampled_from([0, 90, -90, 180, 270, 450.0]))  # quarter turns too


@settings(max_examples=examples(60), deadline=None)
@given(
    frame=st.tuples(st.floats(-300, 300), st.floats(-300, 300), heading),
    cell=st.sampled_from([1.0, 2.5, 5.0, 7.0]),
    box=st.tuples(st.floats(-500, 0), st.floats(0, 500)),
    scale=st.floats(0.05, 3.0),
    size=st.tuples(st.integers(1, 60), st.integers(1, 60)),
    seed=st.integers(0, 2**16),
)
def test_resample_is_the_meshgrid_lookup(frame, cell, box, scale, size, seed):
    canvas = Canvas(400.0, cell)
    grey = np.random.default_rng(seed).integers(0, 256, canvas.shape, dtype=np.uint8)
    b = (box[0], box[1], box[0], box[1])
    want = reference_resample(grey, canvas, frame, b, scale, size)
    assert np.array_equal(resample_grey(grey, canvas, frame, b, scale, size), want)


# ------------------------------------------------------------------ truth wall bands


@settings(max_examples=examples(60), deadline=None)
@given(
    segs=st.lists(st.tuples(*[st.floats(-260.0, 260.0)] * 4), max_size=6),
    cell=st.sampled_from([1.0, 2.5, 5.0, 10.0, 20.0]),
    within_cm=st.sampled_from([0.7071, 3.5355, 5.0, 14.142]),
    extra=st.sampled_from([0.0, 0.5, 10.0]),
)
def test_near_walls_is_the_distance_test_on_every_cell(segs, cell, within_cm, extra):
    canvas = Canvas(400.0, cell)
    seg = np.asarray(segs, dtype=float).reshape(-1, 4)
    gx, gy = np.broadcast_arrays(*canvas.grid_xy(slice(0, canvas.n), slice(0, canvas.n)))
    want = (distance_to_segments(gx, gy, seg) <= within_cm).reshape(canvas.shape)
    got = near_walls(canvas, seg, within_cm, within_cm + extra)
    assert np.array_equal(got, want)
    assert not got.flags.writeable


# ------------------------------------------------------------------ skeletons and baselines


@settings(max_examples=examples(80), deadline=None)
@given(
    shape=st.tuples(st.integers(1, 30), st.integers(1, 30)),
    density=st.sampled_from([0.0, 0.05, 0.3, 0.7, 1.0]),
    seed=st.integers(0, 2**16),
)
def test_skeleton_cells_are_the_skeletons_nonzero(shape, density, seed):
    mask = np.random.default_rng(seed).random(shape) < density
    want = np.nonzero(skeleton(mask))
    got = skeleton_cells(mask)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_truth_only_baselines_are_scored_once_and_handed_out_as_copies():
    canvas = Canvas(600.0, 5.0)
    walls = np.array([[0, 0, 400, 0], [400, 0, 400, 300], [400, 300, 0, 300], [0, 300, 0, 0], [200, 0, 200, 150]])
    origins = [(100.0, 150.0), (300.0, 150.0)]

    def fresh():
        return QualityTruth.build(canvas, walls, origins, 600.0)

    qt = fresh()
    first = baselines(qt, [(100.0, 150.0)])
    second = baselines(qt, [(300.0, 100.0), (50.0, 50.0)])
    assert first == baselines(fresh(), [(100.0, 150.0)])
    assert second == baselines(fresh(), [(300.0, 100.0), (50.0, 50.0)])
    assert list(first) == ["empty", "all_free", "stop_discs", "shoebox"]
    assert first["stop_discs"] != second["stop_discs"]
    second["shoebox"]["agreement"]["g_wall"] = "changed"
    assert baselines(qt, [(1.0, 1.0)])["shoebox"] == first["shoebox"]


# ------------------------------------------------------------------ dead reckoning


poll = st.tuples(st.integers(0, 10**12), st.integers(-127, 127), st.integers(-127, 127))


@settings(max_examples=examples(100), deadline=None)
@given(polls=st.lists(poll, max_size=60))
def test_poll_array_is_numpys_conversion(polls):
    want = np.asarray(polls, dtype=float).reshape(-1, 3)
    got = poll_array(polls)
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert np.array_equal(poll_array(want), want)


def _numpys_verdict(polls):
    try:
        return np.asarray(polls, dtype=float).reshape(-1, 3)
    except (ValueError, TypeError) as exc:
        return type(exc)


@settings(max_examples=examples(100), deadline=None)
@given(polls=st.lists(st.lists(st.integers(-(2**40), 2**40), max_size=5).map(tuple), min_size=1, max_size=8))
def test_poll_array_gives_numpys_verdict_on_polls_that_are_not_triples(polls):
    """Ragged polls, pairs, quadruples: the array numpy makes of them or its error. A total that
    happens to be three times the count (a 4-tuple beside a pair) must not pass as triples."""
    want = _numpys_verdict(polls)
    try:
        got = poll_array(polls)
    except (ValueError, TypeError) as exc:
        got = type(exc)
    if isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray) and np.array_equal(got, want)
    else:
        assert got is want


def test_poll_array_refuses_a_quadruple_beside_a_pair():
    assert _numpys_verdict([(1, 2, 3, 4), (5, 6)]) is ValueError
    try:
        got = poll_array([(1, 2, 3, 4), (5, 6)])
    except ValueError:
        return
    raise AssertionError(f"poll_array took a 4-tuple and a pair as two polls: {got.tolist()}")


def test_poll_array_takes_a_flat_triple_as_numpy_does():
    assert np.array_equal(poll_array([1, 2, 3]), [[1.0, 2.0, 3.0]])


class TupleFilled(CorrectedReckoning):
    """The corrected dead reckoning as before: the filled polls handed on as (int t, float dx,
    float dy) tuples (the times went through int)."""

    def _filled(self, polls, squals):
        if squals is None or not len(polls):
            return polls
        arr = np.asarray(polls, dtype=float).reshape(-1, 3)
        from mapper.localization_corrected import fill_low_squal

        counts, n = fill_low_squal(arr[:, 1:], squals, self.config.fill_polls)
        self.filled_polls += n
        return [(int(t), float(dx), float(dy)) for t, (dx, dy) in zip(arr[:, 0], counts)]


@settings(max_examples=examples(80), deadline=None)
@given(
    moves=st.lists(
        st.tuples(
            st.lists(st.tuples(st.integers(1, 5_000_000), st.integers(-60, 60), st.integers(-60, 60)), max_size=40),
            st.lists(st.integers(0, 60), min_size=40, max_size=40),
            st.lists(st.floats(0.0, 359.9), max_size=4),
            st.floats(0.0, 359.9),
        ),
        min_size=1,
        max_size=4,
    ),
    mount_x=st.sampled_from([0.0, 1.0, 8.0, -6.5]),
)
def test_dead_reckoning_poses_are_bit_for_bit_the_tuple_path(moves, mount_x):
    mount = MouseMount(x_cm=mount_x, y_cm=1.5, yaw_deg=90.0)
    new, old = CorrectedReckoning(mount), TupleFilled(mount)
    for dr in (new, old):
        dr.start(10.0)
    t = 0
    for gaps, squals, bearings, stop in moves:
        polls = []
        for gap, dx, dy in gaps:
            t += gap
            polls.append((t, dx, dy))
        compass = [(t - 1000 * i, b) for i, b in enumerate(bearings)][::-1]
        a = new.move(0, polls, compass, stop, squals=squals[: len(polls)])
        b = old.move(0, polls, compass, stop, squals=squals[: len(polls)])
        assert a == b
        assert new.total_counts == old.total_counts and new.filled_polls == old.filled_polls
        assert new.var_deg2 == old.var_deg2 and new.rejected == old.rejected
