"""The map score (mapper/quality.py) from its definition: a perfect map scores 1, an empty one 0,
free marked on a wall costs more than leaving it unknown, thickening walls earns nothing, and
the sensorless baselines score low; plus the Zhang-Suen skeleton and the shoebox baseline.

The world here is two rooms (a 400 x 300 cm box split by a wall with a doorway) seen from
three stops, on a small canvas: the score's parts are checked against cell counts written
from the docstring's rules, not against the code's own intermediate arrays.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.mapping import Canvas
from mapper.quality import (
    COST_FREE_ON_WALL,
    QualityTruth,
    baselines,
    quality,
    quality_block,
    score_of,
    shoebox_map,
    skeleton,
)

CANVAS = Canvas(size_cm=1000.0, cell_cm=5.0)
# outer box (0,0)-(400,300) and the split wall x = 200 with a doorway between y = 120 and 200
WALLS = np.array(
    [
        [0, 0, 400, 0],
        [400, 0, 400, 300],
        [400, 300, 0, 300],
        [0, 300, 0, 0],
        [200, 0, 200, 120],
        [200, 200, 200, 300],
    ],
    dtype=float,
)
STOPS = [(100.0, 150.0), (300.0, 80.0), (300.0, 230.0)]


@pytest.fixture(scope="module")
def qt():
    return QualityTruth.build(CANVAS, WALLS, STOPS, 600.0)


def perfect(qt):
    """The map a perfect sensor would make: every truth wall cell occupied, every other cell of
    the region free."""
    occ = np.zeros(CANVAS.shape, dtype=bool)
    free = np.zeros(CANVAS.shape, dtype=bool)
    occ[qt.window] = qt.wall
    free[qt.window] = qt.region & ~qt.wall
    return occ, free


def test_a_perfect_map_scores_one(qt):
    q = quality(qt, *perfect(qt))
    assert q["wall_accuracy"]["within_5cm"] == 1.0 and q["wall_completeness"]["within_5cm"] == 1.0
    assert q["agreement"]["g_wall"] == 1.0 and q["agreement"]["g_free"] == 1.0
    assert q["score"] == 1.0


def test_an_empty_map_scores_zero_and_its_distances_are_the_cap(qt):
    none = np.zeros(CANVAS.shape, dtype=bool)
    q = quality(qt, none, none)
    assert q["score"] == 0.0
    assert q["wall_completeness"]["mean_cm"] == 100.0 and q["wall_accuracy"]["cells"] == 0


def test_free_on_a_wall_costs_more_than_unknown_and_both_less_than_the_wall(qt):
    occ, free = perfect(qt)
    # the lower part of the split wall: as unknown, and as free (a robot would drive into it)
    x, y = CANVAS.centre_xy(*np.indices(CANVAS.shape))
    stretch = (np.abs(x - 200) <= 2.5) & (y >= 10) & (y <= 110)
    unknown_occ = occ & ~stretch
    q_unknown = quality(qt, unknown_occ, free)
    q_free = quality(qt, unknown_occ, free | stretch)
    assert q_free["score"] < q_unknown["score"] < 1.0
    # against the definition: each wall cell marked free moves g_wall by COST_FREE_ON_WALL / wall cells
    n = int(np.sum(stretch[qt.window] & qt.wall))
    a_unknown, a_free = q_unknown["agreement"], q_free["agreement"]
    assert a_unknown["g_wall"] == pytest.approx(1.0 - n / a_unknown["wall_cells"], abs=1e-4)
    assert a_free["g_wall"] == pytest.approx(
        1.0 - n / a_free["wall_cells"] + COST_FREE_ON_WALL * n / a_free["wall_cells"], abs=1e-4
    )


def test_free_beyond_what_could_be_seen_counts_against_the_map(qt):
    occ, free = perfect(qt)
    beyond = np.zeros(CANVAS.shape, dtype=bool)
    beyond[:10, :10] = True  # far outside the building
    q = quality(qt, occ, free | beyond)
    assert q["agreement"]["free_unseen_cells"] == 100
    assert q["agreement"]["g_free"] == pytest.approx(1.0 - 100 / q["agreement"]["free_cells"], abs=1e-4)


def _raster(offset_cm: float, walls=WALLS) -> np.ndarray:
    """The walls shifted by ``offset_cm`` along x and y, drawn one cell thick."""
    occ = np.zeros(CANVAS.shape, dtype=bool)
    for x0, y0, x1, y1 in walls + offset_cm:
        n = math.ceil(math.hypot(x1 - x0, y1 - y0) / 2.5)
        t = np.linspace(0, 1, n + 1)
        r, c = CANVAS.cell_of(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
        occ[r, c] = True
    return occ


def _dilate(m: np.ndarray, k: int) -> np.ndarray:
    out = m.copy()
    for _ in range(k):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


@settings(max_examples=examples(10), deadline=None)
@given(st.integers(0, 4).map(lambda k: 2.5 * k), st.integers(1, 3))
def test_thickening_walls_does_not_raise_accuracy(qt, offset, k):
    """The old precision counted cells within 5 cm of a wall, so a thicker wall scored higher;
    skeletons of a wall and of its dilation lie on the same centre line."""
    thin = _raster(offset)
    none = np.zeros(CANVAS.shape, dtype=bool)
    a_thin = quality(qt, thin, none)["wall_accuracy"]
    a_thick = quality(qt, _dilate(thin, k), none)["wall_accuracy"]
    assert a_thick["within_5cm"] <= a_thin["within_5cm"] + 0.02
    assert a_thick["within_10cm"] <= a_thin["within_10cm"] + 0.02


def test_the_skeleton_of_a_thick_bar_is_one_cell_wide_on_its_centre_line():
    m = np.zeros((20, 40), dtype=bool)
    m[7:12, 5:35] = True  # five cells thick
    s = skeleton(m)
    assert s[9, 8:32].all()  # the centre row, away from the ends
    assert s.sum(axis=0).max() == 1  # one cell per column
    single = np.zeros((5, 5), dtype=bool)
    single[2, 2] = True
    assert np.array_equal(skeleton(single), single)


def test_the_shoebox_is_the_outer_shell_with_the_inside_free():
    occ, free = shoebox_map(CANVAS, WALLS)
    x, y = CANVAS.centre_xy(*np.nonzero(occ))
    on_outer = (np.abs(x) <= 2.5) | (np.abs(x - 400) <= 2.5) | (np.abs(y) <= 2.5) | (np.abs(y - 300) <= 2.5)
    assert on_outer.all() and occ.sum() > 2 * (400 + 300) / 5 - 10
    fx, fy = CANVAS.centre_xy(*np.nonzero(free))
    assert (fx > 0).all() and (fx < 400).all() and (fy > 0).all() and (fy < 300).all()
    r, c = CANVAS.cell_of(200.0, 50.0)  # the split wall is free in the shoebox
    assert free[r, c]


def test_sensorless_baselines_score_low_and_the_shoebox_misses_the_interior_wall(qt):
    base = baselines(qt, STOPS)
    assert base["empty"]["score"] == 0.0 and base["all_free"]["score"] == 0.0
    assert base["stop_discs"]["score"] < 0.2
    assert base["shoebox"]["agreement"]["wall_cells_free"] > 0  # free across the split wall
    assert 0.3 < base["shoebox"]["score"] < quality(qt, *perfect(qt))["score"]


def test_the_block_reports_margins_against_the_baselines(qt):
    block = quality_block(qt, *perfect(qt), STOPS)
    assert set(block["baselines"]) == {"empty", "all_free", "stop_discs", "shoebox"}
    worst = max(block["baselines"][k]["score"] for k in ("empty", "all_free", "stop_discs"))
    assert block["margin_over_sensorless"] == pytest.approx(1.0 - worst, abs=1e-4)


def test_the_headline_is_the_mean_of_the_three_parts():
    assert score_of(1.0, 1.0, 1.0) == 1.0 and score_of(0.0, 0.0, 0.0) == 0.0
    assert score_of(0.3, 0.6, 0.9) == pytest.approx(0.6)
