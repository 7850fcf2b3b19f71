"""The mouse's fast path against the exact one: the ADNS-3080 model (emulators/devices/adns3080.py),
its floor (emulators/world/floor.py) and the SPI port (emulators/ports/spidev.py).

Fast: a drive phase's frames computed at once (`WorldMotion.frame_block`, numpy) and folded
into the delta buffers with ``reduce``; a latched Motion_Burst's remaining bytes as one
slice; the SPI port's findings and event fields kept per configuration. Exact: what
``SONARHIL_EXACT=1`` builds (the floor frame by frame over every patch, the model byte by
byte). Driven by random access sequences (bursts whole, split across transfers with NCS held
and resumed after too short an NCS pulse; register reads and writes, resolution and
frame-period changes, Motion_Clear, a frame capture), with delays on both sides of tSRAD,
tSWW/tSWR, tSRR/tSRW and tBEXIT, at random frame rates, mounts and floor patches (SQUAL
under and over ``min_squal``), both must give the same MISO bytes, notes and state; through
the port and the driver, the same trace.
"""

from __future__ import annotations

import dataclasses
import io

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulators.clock import VirtualClock
from emulators.devices.adns3080 import ADNS3080, ADNS3080Config
from emulators.ports.spidev import VirtualSpiDev
from emulators.trace import Trace
from emulators.world.scenario import FloorPatch, MouseMount, load_scenario
from emulators.world.world import World
from mapper.drivers.adns3080 import ADNS3080Driver
from protocol import adns3080 as P
from test_speed_floor import _sources, mounts  # the floor's fast/exact sources and mount strategy
from tests.examples_budget import examples

SCENARIO = load_scenario("arena")


def _world(patches: list[tuple[float, float, float, float, int]], turn_deg: float, moves: int) -> World:
    floor = tuple(FloorPatch(((x, y), (x + w, y), (x + w, y + h), (x, y + h)), q) for x, y, w, h, q in patches)
    world = World.from_scenario(dataclasses.replace(SCENARIO, floor=floor), 0)
    t = world.drive.start_turn(1_000_000, heading_deg=turn_deg)
    for _ in range(moves):
        t = world.drive.start_move(t + 3_000_000)
    return world


def _pair(world: World, mount: MouseMount, config: ADNS3080Config) -> tuple[ADNS3080, ADNS3080]:
    """(exact, fast) models over the same drive."""
    exact_src, fast_src = _sources(world, mount)  # the exact floor is what SONARHIL_EXACT=1 builds
    exact = ADNS3080(exact_src, config=config)
    exact.fast = False
    fast = ADNS3080(fast_src, config=config)
    assert fast.fast and fast.source._timeline is not None  # type: ignore[attr-defined]
    return exact, fast


patches = st.lists(
    st.tuples(
        st.floats(0, 300),
        st.floats(0, 250),
        st.floats(1, 120),
        st.floats(1, 120),
        st.sampled_from([0, 5, 9, 10, 11, 60, 255]),  # around the default min_squal (10)
    ),
    max_size=4,
)
# a gap either side of every timing rule's minimum, or anything
gaps = st.one_of(
    st.sampled_from(
        [
            g + d
            for g in (P.T_SWW_NS, P.T_SRR_NS, P.T_BEXIT_NS, 500_000, 4_000_000)  # tSWW = tSWR, tSRR = tSRW
            for d in (-1, 0, 1)
        ]
    ),
    st.integers(0, 30_000_000),
)
srad_deltas = st.one_of(st.sampled_from([-1, 0, 1]), st.integers(-3000, 3000))
ops = st.one_of(
    # Motion_Burst: gap, tSRAD delta, data bytes, split (bytes in a first transfer, NCS held), and
    # after NCS has been high for `again` ns (around tBEXIT), more bytes (a resumed burst)
    st.tuples(
        st.just("burst"),
        gaps,
        srad_deltas,
        st.integers(1, 9),
        st.none() | st.integers(1, 8),
        st.none() | st.tuples(st.sampled_from([P.T_BEXIT_NS - 1, P.T_BEXIT_NS, 1]), st.integers(1, 4)),
    ),
    st.tuples(
        st.just("read"),
        gaps,
        srad_deltas,
        st.sampled_from(
            [P.MOTION, P.DELTA_X, P.DELTA_Y, P.SQUAL, P.FRAME_PERIOD_UPPER, P.PIXEL_BURST, P.CONFIGURATION_BITS]
        )
        | st.integers(0, 0x7F),
    ),
    st.tuples(
        st.just("write"),
        gaps,
        st.sampled_from(
            [
                (P.CONFIGURATION_BITS, 0x19),  # 1600 cpi
                (P.CONFIGURATION_BITS, 0x09),  # 400 cpi
                (P.EXTENDED_CONFIG, 0x01),  # fixed frame rate
                (P.EXTENDED_CONFIG, 0x00),
                (P.FRAME_PERIOD_MAX_BOUND_LOWER, 0x40),
                (P.FRAME_PERIOD_MAX_BOUND_UPPER, 0x1F),
                (P.MOTION_CLEAR, 0x00),
                (P.FRAME_CAPTURE, P.FRAME_CAPTURE_START),
            ]
        ),
    ),
)


def _run(dev: ADNS3080, program: list[tuple], byte_ns: int) -> list[object]:
    """Every transfer's MISO bytes and the notes after each access, then the model's state."""
    log: list[object] = []
    t = 1_000_000

    def frame(*txs: bytes, gap_ns: int = 0) -> None:
        nonlocal t
        dev.select(t)
        for tx in txs:
            log.append(dev.transfer(t, tx, byte_ns))
            t += len(tx) * byte_ns + gap_ns
        dev.deselect(t)
        log.append(dev.take_notes())

    def read(reg: int, delta: int, *data: int) -> None:
        """Address, tSRAD (+ delta) after its last rising edge, data (NCS held across)."""
        nonlocal t
        dev.select(t)
        log.append(dev.transfer(t, bytes([P.read_address(reg)]), byte_ns))
        t += byte_ns * 15 // 16 + max(0, P.t_srad_ns(reg) + delta)
        for n in data:
            log.append(dev.transfer(t, bytes(n), byte_ns))
            t += n * byte_ns
        dev.deselect(t)
        log.append(dev.take_notes())

    for op in program:
        t += op[1]
        if op[0] == "burst":
            _, _, delta, n, split, again = op
            read(P.MOTION_BURST, delta, *((n,) if split is None else (split, n)))
            if again is not None:
                t += again[0]
                frame(bytes(again[1]))
        elif op[0] == "read":
            read(op[3], op[2], 1)
        else:
            frame(bytes([P.write_address(op[2][0]), op[2][1]]))
    log.append((dev.position, dev.owed, dev.lost, dev.pending(), dev._squal, dev._frame_k, dev._miso, dev._phase))
    log.append((dev._prev_kind, dev._prev_end_ns))
    return log


@settings(max_examples=examples(40), deadline=None)
@given(
    patches,
    mounts,
    st.floats(0, 359, allow_nan=False),
    st.sampled_from([100, 400, 2000, 3333, 6400, 10_000]),
    st.sampled_from([500, 1000, 8000]),
    st.lists(ops, min_size=1, max_size=60),
)
def test_fast_mouse_equals_exact_mouse(floor, mount, turn_deg, fps, byte_ns, program):
    world = _world(floor, turn_deg, 2)
    exact, fast = _pair(world, mount, ADNS3080Config(frame_rate_hz=fps))
    assert _run(fast, program, byte_ns) == _run(exact, program, byte_ns)


@settings(max_examples=examples(20), deadline=None)
@given(
    patches,
    mounts,
    st.sampled_from([400, 2000, 6400]),
    st.sampled_from([128, 1 << 20]),
    st.lists(st.integers(1, 150_000_000), min_size=1, max_size=80),
)
def test_fast_mouse_equals_exact_mouse_at_any_poll_times(floor, mount, fps, buffer_counts, polls):
    """Long and short polls of whole Motion_Bursts (the mission's): with the 8-bit buffer
    a long poll overflows (OVF, counts lost, the frame-by-frame path inside a block), with a
    deep one it does not."""
    world = _world(floor, 30.0, 3)
    config = ADNS3080Config(frame_rate_hz=fps, buffer_counts=buffer_counts)
    exact, fast = _pair(world, mount, config)
    program = [("burst", gap, 0, P.MOTION_BURST_LEN, None, None) for gap in polls]
    assert _run(fast, program, 500) == _run(exact, program, 500)


FRAME_6400_NS = P.frame_period_ns(P.FRAME_CLOCK_HZ // 6400)  # the fastest automatic rate the reset bounds allow


@pytest.mark.parametrize(
    "fps, start_ns, poll_ns, polls", [(2000, 0, 4_000_000, 2500), (6400, 2_100_000_000, FRAME_6400_NS, 8000)]
)
def test_the_fast_path_is_taken_and_the_mouse_moves(fps, start_ns, poll_ns, polls):
    """Not a vacuous equality: the polls above go through blocks and slices and count
    motion; at one frame a poll, SQUAL (the last frame's) steps at each stripe's edge."""
    stripes = [(70.0 + 4 * i, 0.0, 2.0, 300.0, (5, 60)[i % 2]) for i in range(20)]  # across the first drive
    world = _world(stripes, 30.0, 3)
    exact, fast = _pair(world, SCENARIO.mouse_mount, ADNS3080Config(frame_rate_hz=fps))
    blocks = []
    real = fast._add_block
    fast._add_block = lambda blk, *a: blocks.append(blk) or real(blk, *a)  # type: ignore[method-assign]
    access_ns = 500 * 15 // 16 + P.T_SRAD_MOTION_NS + 500 * P.MOTION_BURST_LEN  # a burst at 2 MHz
    program = [("burst", start_ns, 0, P.MOTION_BURST_LEN, None, None)]
    program += [("burst", poll_ns - access_ns, 0, P.MOTION_BURST_LEN, None, None)] * polls
    got = _run(fast, program, 500)
    assert got == _run(exact, program, 500)
    assert len(blocks) > len(program) // 2 and len({id(b) for b in blocks}) >= 3
    reports = [r for r in got if isinstance(r, bytes) and len(r) == P.MOTION_BURST_LEN]
    assert sum(1 for r in reports if r[1] or r[2]) > len(program) // 4
    squals = [r[3] for r in reports]
    assert sum(a != b for a, b in zip(squals, squals[1:])) >= 5  # stripes under the sensor (5: no motion counted)


def _driven_trace(fast: bool, polls: list[int], cpi: int, floor: list) -> str:
    """The mission's polling through the real driver and the SPI port, as trace text."""
    world = _world(floor, 60.0, 2)
    exact, quick = _pair(world, SCENARIO.mouse_mount, ADNS3080Config())
    dev = quick if fast else exact
    clock = VirtualClock()
    out = io.StringIO()
    trace = Trace(out, keep=False)
    spi = VirtualSpiDev(dev, clock, trace)
    spi.open(0, 0)
    driver = ADNS3080Driver(spi, clock)
    driver.set_resolution(cpi)
    for gap in polls:
        clock.sleep_ns(gap)
        driver.burst()
    return out.getvalue()


@settings(max_examples=examples(10), deadline=None)
@given(st.lists(st.integers(1, 8_000_000), min_size=1, max_size=200), st.sampled_from([400, 1600]), patches)
def test_the_driven_mouse_traces_the_same_bytes(polls, cpi, floor):
    assert _driven_trace(True, polls, cpi, floor) == _driven_trace(False, polls, cpi, floor)


class _Echo:
    """An SPIModel that answers each byte with its complement and notes each transfer."""

    def __init__(self, mode: int, lsb: bool, max_hz: int) -> None:
        self.spi_mode, self.spi_lsb_first, self.spi_max_hz = mode, lsb, max_hz
        self._notes: list = []

    def select(self, t_ns: int) -> None: ...

    def deselect(self, t_ns: int) -> None: ...

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        from emulators.devices.model import Note

        self._notes.append(Note(t_ns, "truth", {"n": len(tx)}))
        return bytes(b ^ 0xFF for b in tx)

    def take_notes(self) -> list:
        notes, self._notes = self._notes, []
        return notes


settings_changes = st.one_of(
    st.tuples(st.just("mode"), st.integers(0, 3)),
    st.tuples(st.just("lsbfirst"), st.booleans()),
    st.tuples(st.just("cshigh"), st.booleans()),
    st.tuples(st.just("no_cs"), st.booleans()),
    st.tuples(st.just("bits_per_word"), st.sampled_from([8, 9, 16])),
    st.tuples(st.just("max_speed_hz"), st.sampled_from([100_000, 1_000_000, 2_000_000, 2_000_001, 125_000_000])),
)
transfers = st.tuples(
    st.sampled_from(["xfer", "xfer2", "xfer3", "readbytes", "writebytes"]),
    st.lists(st.integers(-300, 300), min_size=1, max_size=6),
    st.sampled_from([0, 500_000, 3_000_000]),  # speed_hz
    st.sampled_from([0, 1, 7]),  # delay_usecs
    st.sampled_from([0, 8, 16]),  # bits_per_word
)


def _port_trace(steps: list, device: tuple[int, bool, int], kept: bool) -> tuple[list, list]:
    clock = VirtualClock()
    trace = Trace(None, keep=True)
    spi = VirtualSpiDev(_Echo(*device), clock, trace, seed=3)
    spi.open(0, 0)
    got = []
    for change, setting, (op, values, *args) in steps:
        if change == 0:  # a setting changes before one transfer in three
            setattr(spi, *setting)
        if not kept:
            spi._plan = (None,)  # the reference: every frame's findings and fields made afresh
        if op in ("readbytes", "writebytes"):
            got.append(spi.readbytes(len(values)) if op == "readbytes" else spi.writebytes(values))
        else:
            got.append(getattr(spi, op)(list(values), *args))
    return got, trace.events or []


@settings(max_examples=examples(60), deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 2), settings_changes, transfers), min_size=1, max_size=30),
    st.tuples(st.integers(0, 3), st.booleans(), st.sampled_from([1_000_000, 2_000_000])),
)
def test_port_plans_give_what_fresh_findings_give(steps, device):
    """A kept per-configuration plan (findings, bit-order and late-MISO flags, the event's
    fields) gives the same bytes and events as one made for every frame, whatever setting
    changes between frames."""
    assert _port_trace(steps, device, True) == _port_trace(steps, device, False)
