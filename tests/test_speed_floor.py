"""The mouse floor's fast path against the exact per-frame computation (emulators/world/floor.py).

`WorldMotion` built with ``SONARHIL_EXACT=1`` integrates every frame from the drive's
phases (`sensor_motion_cm`) and looks every SQUAL up over all floor patches; the fast one
keeps per-phase constants and only the patches a phase's sensor path can meet. On the
embedded arena (rubble, glossy floor patches) with turns and drives, at any mount, both
must give equal floats and equal SQUALs for any interval, and the ADNS-3080 fed by either
must report the same bytes.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from emulators import fastpath
from emulators.devices.adns3080 import ADNS3080
from emulators.world.floor import WorldMotion
from emulators.world.scenario import MouseMount, load_scenario
from emulators.world.world import World
from protocol import adns3080 as P
from tests.examples_budget import examples

SCENARIO = load_scenario("arena")


def _tour(turn_deg: float, moves: int) -> World:
    world = World.from_scenario(SCENARIO, 0)
    t = world.drive.start_turn(1_000_000, heading_deg=turn_deg)
    for _ in range(moves):
        t = world.drive.start_move(t + 3_000_000)
    return world


def _sources(world: World, mount: MouseMount) -> tuple[WorldMotion, WorldMotion]:
    exact = WorldMotion(world.drive, world.floor, mount)
    exact._timeline = None  # what SONARHIL_EXACT=1 builds (test_exact_switch_builds_the_exact_floor)
    fast = WorldMotion(world.drive, world.floor, mount)
    assert fast._timeline is not None
    return exact, fast


def test_exact_switch_builds_the_exact_floor(monkeypatch):
    world = _tour(10.0, 1)
    monkeypatch.setenv(fastpath.EXACT_ENV, "1")
    assert WorldMotion(world.drive, world.floor, MouseMount())._timeline is None
    monkeypatch.setenv(fastpath.EXACT_ENV, "0")
    assert WorldMotion(world.drive, world.floor, MouseMount())._timeline is not None


mounts = st.builds(
    MouseMount,
    st.floats(-30, 30, allow_nan=False),
    st.floats(-30, 30, allow_nan=False),
    st.sampled_from([0.0, 90.0, -90.0, 180.0, 33.3]),
)


@settings(max_examples=examples(30), deadline=None)
@given(
    mounts,
    st.floats(0, 359, allow_nan=False),
    st.integers(1, 3),
    st.lists(st.tuples(st.integers(0, 60_000_000_000), st.integers(0, 2_000_000_000)), min_size=1, max_size=40),
)
def test_fast_floor_equals_exact_floor(mount, turn_deg, moves, spans):
    world = _tour(turn_deg, moves)
    exact, fast = _sources(world, mount)
    for t0, dt in spans:
        assert fast.ground_motion_m(t0, t0 + dt) == exact.ground_motion_m(t0, t0 + dt)
        for t in (t0, t0 + dt, t0 + dt // 2):
            assert fast.surface_quality(t) == exact.surface_quality(t)


def test_adns_on_fast_floor_reports_what_it_reports_on_exact_floor():
    world = _tour(45.0, 2)
    end = 40_000_000_000
    out = []
    for source in _sources(world, SCENARIO.mouse_mount):
        dev = ADNS3080(source)
        dev.closed_form = True
        reports = []
        t = 1_000_000
        while t < end:
            dev.select(t)
            dev.transfer(t, bytes([P.MOTION_BURST]), 1000)
            reports.append(dev.transfer(t + 100_000, bytes(7), 1000))
            dev.deselect(t + 200_000)
            t += 4_000_000
        out.append(reports)
    assert any(r[1] or r[2] for r in out[0])  # the tour moved the mouse
    assert out[0] == out[1]


@settings(max_examples=examples(15), deadline=None)
@given(
    mounts,
    st.floats(0, 359, allow_nan=False),
    st.lists(st.integers(1, 40_000_000), min_size=1, max_size=300),
    st.sampled_from([400, 2000, 6400]),
)
def test_adns_batches_equal_the_frame_loop_at_any_poll_times(mount, turn_deg, gaps, fps):
    """Motion_Burst reports through the per-phase blocks (`WorldMotion.frame_block`)
    equal the per-frame loop over the exact floor, at random poll times and frame rates."""
    from emulators.devices.adns3080 import ADNS3080Config

    world = _tour(turn_deg, 2)
    out = []
    for source in _sources(world, mount):
        dev = ADNS3080(source, config=ADNS3080Config(frame_rate_hz=fps))
        reports, t = [], 1_000_000
        for gap in gaps:
            t += gap
            dev.select(t)
            dev.transfer(t, bytes([P.MOTION_BURST]), 1000)
            reports.append(dev.transfer(t + 100_000, bytes(7), 1000))
            dev.deselect(t + 200_000)
            t += 200_000
        out.append((reports, dev.position, dev.owed, dev.lost))
    assert out[0] == out[1]
