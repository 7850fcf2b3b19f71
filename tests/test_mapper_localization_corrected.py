"""The corrected localization (mapper/localization_corrected.py) on paths simulated by the
independent reference of tests/test_mapper_localization.py (a differential drive: forward
speed and turn rate, the sensor's own-axes motion integrated finely, whole counts): the offset
mouse alone recovers the turns, a compass turned by a magnetic zone is rejected, and a run of
polls the sensor could not track (low SQUAL, no counts) is filled from its neighbours."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.acquisition import LOW_SQUAL
from mapper.localization import DeadReckoning, LocalizationError, MouseMount, wrap180
from mapper.localization_corrected import (
    CorrectedReckoning,
    MatchedReckoning,
    fill_low_squal,
    make_localizer,
)
from test_mapper_localization import simulate

ZONE_DEG = 12.0  # the arena's steel cabinet turns the compass by this much


def turned(compass, deg):
    return [(t, (b + deg) % 360.0) for t, b in compass]


segments = st.tuples(st.floats(0.0, 30.0), st.floats(-90.0, 90.0), st.floats(0.2, 1.5))
levers = st.one_of(st.floats(-15.0, -4.0), st.floats(4.0, 15.0))


@settings(max_examples=examples(15), deadline=None)
@given(st.lists(segments, min_size=1, max_size=3), levers, st.floats(-5.0, 5.0))
def test_a_compass_turned_by_a_magnetic_zone_is_rejected_and_the_mouse_keeps_the_heading(path, lever, side):
    mount = MouseMount(x_cm=lever, y_cm=side)
    polls, compass, (tx, ty, tth) = simulate(path, mount)
    zone = turned(compass, ZONE_DEG)  # the whole move and the stop inside the zone
    corrected = CorrectedReckoning(mount, compass_lag_ns=0)
    corrected.start(0.0)
    p = corrected.move(0, polls, zone, zone[-1][1], squals=[100] * len(polls))
    assert corrected.rejected == [1]
    assert abs(wrap180(p.theta_deg - tth)) < 0.05
    arm = math.hypot(mount.x_cm, mount.y_cm)
    length = sum(abs(v) * s + abs(math.radians(w)) * s * arm for v, w, s in path)
    assert math.hypot(p.x_cm - tx, p.y_cm - ty) < 0.3 + 0.005 * length
    paper = DeadReckoning(mount, compass_lag_ns=0)
    paper.start(0.0)
    q = paper.move(0, polls, zone, zone[-1][1])
    assert abs(wrap180(q.theta_deg - tth) + ZONE_DEG) < 0.5  # the paper's follows the zone


def test_a_compass_that_agrees_with_the_mouse_is_used():
    mount = MouseMount(x_cm=-8.0, y_cm=2.0)
    polls, compass, (_, _, tth) = simulate([(0.0, 45.0, 1.0), (20.0, 0.0, 1.0)], mount)
    dr = CorrectedReckoning(mount, compass_lag_ns=0)
    dr.start(0.0)
    p = dr.move(0, polls, compass, (compass[-1][1] + 0.5) % 360.0)  # half a degree off: within the gate
    assert dr.rejected == []
    assert -0.5 < wrap180(p.theta_deg - tth) < 0.0  # pulled towards the compass, not all the way


def test_polls_the_mouse_could_not_track_are_filled_from_their_neighbours():
    mount = MouseMount(x_cm=-8.0, y_cm=2.0)
    polls, compass, (tx, ty, _) = simulate([(20.0, 0.0, 3.0)], mount)  # 60 cm straight on
    squals = [100] * len(polls)
    lost = range(400, 700)  # 0.6 s on a glossy patch: no counts, SQUAL under the threshold
    polls = [(t, 0, 0) if i in lost else (t, dx, dy) for i, (t, dx, dy) in enumerate(polls)]
    for i in lost:
        squals[i] = LOW_SQUAL - 1
    corrected = CorrectedReckoning(mount, compass_lag_ns=0)
    corrected.start(0.0)
    p = corrected.move(0, polls, compass, compass[-1][1], squals=squals)
    assert corrected.filled_polls == 300
    assert math.hypot(p.x_cm - tx, p.y_cm - ty) < 0.3
    paper = DeadReckoning(mount, compass_lag_ns=0)
    paper.start(0.0)
    q = paper.move(0, polls, compass, compass[-1][1], squals=squals)  # squals ignored
    assert tx - q.x_cm == pytest.approx(12.0, abs=0.3)  # 0.6 s at 20 cm/s lost


def test_fill_low_squal_edges():
    counts = [(5, 1), (0, 0), (0, 0), (7, 3)]
    out, n = fill_low_squal(counts, [100, 3, 3, 100], 10)
    assert n == 2 and out[1].tolist() == [6.0, 2.0] and out[2].tolist() == [6.0, 2.0]
    out, n = fill_low_squal(counts, [3, 3, 3, 3], 10)  # nothing good to fill from: left as read
    assert n == 0 and out.tolist() == [[5, 1], [0, 0], [0, 0], [7, 3]]
    with pytest.raises(LocalizationError, match="squals"):
        fill_low_squal(counts, [100], 10)


def test_make_localizer_names():
    assert type(make_localizer("paper", MouseMount())) is DeadReckoning
    assert type(make_localizer("corrected", MouseMount())) is CorrectedReckoning
    assert type(make_localizer("matched", MouseMount())) is MatchedReckoning
    with pytest.raises(LocalizationError, match="localization must be one of"):
        make_localizer("slam", MouseMount())
