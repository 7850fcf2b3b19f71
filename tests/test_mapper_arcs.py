"""The arcs method (mapper/arcs.py) on readings made by a reference sonar written here from the
echo rule in docs/devices/srf02.md (SRF02-DEC-3: the nearest reflector inside the +-27 degree
cone): a wall echoes at its perpendicular distance when its foot is inside the cone, a corner
at its distance when it is inside the cone. No emulator code is involved."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.arcs import ArcMap, ArcsConfig
from mapper.mapping import SHAFT_ANGLES_DEG, Canvas, MapConfigError, Pose, Sweep, make_builder

CANVAS = Canvas(size_cm=1200.0, cell_cm=5.0)
CONE = 27.0


def reference_sweep(x: float, y: float, heading: float, walls=(), corners=(), max_cm: float = 600.0) -> Sweep:
    """12 readings from (x, y): per shaft angle the nearest of the infinite walls (n.p = c,
    unit n) whose foot lies inside the cone, and of the corners inside the cone; 0 if none."""
    out = []
    for a in SHAFT_ANGLES_DEG:
        axis = math.radians(heading + a)
        best = math.inf
        for nx, ny, c in walls:
            d = nx * x + ny * y - c
            if d <= 0:
                continue
            foot = math.atan2(-ny, -nx)
            if abs((foot - axis + math.pi) % (2 * math.pi) - math.pi) <= math.radians(CONE):
                best = min(best, d)
        for cx, cy in corners:
            d = math.hypot(cx - x, cy - y)
            off = abs((math.atan2(cy - y, cx - x) - axis + math.pi) % (2 * math.pi) - math.pi)
            if off <= math.radians(CONE):
                best = min(best, d)
        out.append(round(best, 3) if best <= max_cm else 0.0)
    return Sweep(tuple(out), min_cm=0.0, max_cm=max_cm)


def occupied_xy(m: ArcMap) -> tuple[np.ndarray, np.ndarray]:
    return CANVAS.centre_xy(*np.nonzero(m.occupied()))


def test_a_wall_seen_from_three_stops_is_drawn_on_its_line():
    wall = (0.0, 1.0, -100.0)  # y = -100, seen from above
    m = ArcMap(CANVAS)
    for x in (-80.0, 0.0, 90.0):
        m.integrate(reference_sweep(x, 0.0, 0.0, walls=[wall]), Pose(x, 0.0, 0.0))
    x, y = occupied_xy(m)
    assert x.size > 20
    assert np.all(np.abs(y + 100.0) <= CANVAS.cell_cm)  # a one-cell line on the wall
    assert x.min() <= -80.0 and x.max() >= 90.0  # at least the span the three feet saw
    assert len(m.walls) >= 1 and not (m.occupied() & m.free()).any()


def test_a_corner_seen_from_three_stops_is_one_point():
    corner = (150.0, 40.0)
    m = ArcMap(CANVAS)
    for x, y in ((0.0, 0.0), (20.0, 80.0), (60.0, -50.0)):
        heading = math.degrees(math.atan2(corner[1] - y, corner[0] - x))  # face it: shaft 0 points there
        m.integrate(reference_sweep(x, y, heading, corners=[corner]), Pose(x, y, heading))
    assert m.occupied().sum() == 1  # the hypotheses are built when the map is read
    assert not m.walls
    assert len(m.corners) == 1
    ((px, py),) = m.corners
    assert math.hypot(px - corner[0], py - corner[1]) < 2.0


def test_one_stop_alone_places_no_hypothesis():
    m = ArcMap(CANVAS)
    m.integrate(reference_sweep(0.0, 0.0, 0.0, walls=[(0.0, 1.0, -100.0), (1.0, 0.0, -150.0)]), Pose())
    assert not m.occupied().any() and m.free().any()


@settings(max_examples=examples(15), deadline=None)
@given(
    st.floats(0.0, 360.0),
    st.floats(60.0, 250.0),
    st.lists(st.integers(-6, 6).map(lambda k: 25.0 * k), min_size=3, max_size=4, unique=True),
)
def test_a_wall_at_any_angle_is_recovered_within_a_cell(angle, dist, along):
    """Stops (25 cm apart at least) along a line parallel to the wall at ``dist``; the drawn cells lie within a cell
    (plus the rasterisation's half diagonal) of the true line."""
    nx, ny = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    wall = (nx, ny, -dist)  # n.p = -dist: the origin is on the side n points to, dist away
    m = ArcMap(CANVAS)
    for s in along:
        x, y = -ny * s, nx * s
        heading = (angle * 7.0 + s) % 360.0  # any heading: the cone that holds the foot answers
        m.integrate(reference_sweep(x, y, heading, walls=[wall]), Pose(x, y, heading))
    x, y = occupied_xy(m)
    assert x.size > 0  # every stop has a reading whose cone holds the foot (12 cones 30 degrees apart)
    assert np.all(np.abs(nx * x + ny * y + dist) <= CANVAS.cell_cm * (1 + math.sqrt(0.5)))


def test_a_reading_through_a_doorway_cuts_the_wall_there():
    """Two collinear wall parts (y = -100, |x| >= 40 missing between): the wall hypothesis
    spans the gap, and a reading straight through the gap (a far echo) clears it."""
    wall = (0.0, 1.0, -100.0)
    m = ArcMap(CANVAS)
    for x in (-60.0, -25.0, 25.0, 60.0):  # feet closer than max_gap_cm: one span across the gap
        m.integrate(reference_sweep(x, 0.0, 0.0, walls=[wall]), Pose(x, 0.0, 0.0))
    gap = (np.abs(occupied_xy(m)[0]) < 20.0).sum()
    through = Sweep((0.0,) * 9 + (400.0,) + (0.0,) * 2, min_cm=0.0, max_cm=600.0)  # shaft 270: straight down
    m.integrate(through, Pose(0.0, 0.0, 0.0))
    x, _ = occupied_xy(m)
    assert gap > 0 and (np.abs(x) < 20.0).sum() == 0


def test_make_builder_and_config_checks():
    m = make_builder("arcs", CANVAS, min_support=4)
    assert isinstance(m, ArcMap) and m.config.min_support == 4
    assert set(m.arrays()) >= {"occupied", "free", "wall_spans", "corners"}
    with pytest.raises(MapConfigError, match="min_support"):
        ArcsConfig(min_support=1)
    with pytest.raises(MapConfigError, match="cone_deg"):
        ArcsConfig(cone_deg=0.5)
