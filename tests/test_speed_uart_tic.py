"""The per-transaction caches of the serial path (issue 14) against what they cache.

protocol/uart.py keeps each line configuration's frame timing (sample offsets, frame length,
the frame period, each value's last rise to idle) and the derived `LineConfig` figures;
emulators/devices/tic.py keeps the command-timeout deadline and the fields a block read's
span covers. Each is compared with the uncached computation after sequences that would
expose a stale or mis-keyed cache (configurations sharing a baud or a frame length; inputs
that move the deadline; spans sharing a start).
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from emulators.devices import tic as T
from emulators.devices.tic import TicController, TicSerial
from examples_budget import examples
from protocol import tic as P
from protocol import uart as U
from protocol.uart import LineConfig, UartReceiver, encode

MS = 1_000_000
configs = st.builds(
    LineConfig,
    st.one_of(st.sampled_from([300, 9600, 19200, 115200]), st.integers(50, 20_000_000)),
    st.sampled_from([5, 6, 7, 8]),
    st.sampled_from("NEOMS"),
    st.sampled_from([1, 1.5, 2]),
)


def uncached_timing(cfg: LineConfig) -> tuple[tuple[int, ...], int, float]:
    """From the framing facts (docs/devices/uart.md UART-FRAME-1, UART-RX-1), not from LineConfig."""
    bit = 1e9 / cfg.baud
    n = 1 + cfg.bits + (cfg.parity != "N") + 1  # start, data, parity, first stop
    frame_bits = 1 + cfg.bits + (cfg.parity != "N") + cfg.stop
    return tuple(round((k + 0.5) * bit) for k in range(n)), round(frame_bits * 1e9 / cfg.baud), frame_bits * bit


@settings(max_examples=examples(150))
@given(st.lists(configs, min_size=1, max_size=12), st.data())
def test_cached_timing_equals_the_uncached_computation(cfgs, data):
    # the same baud or frame length with other bits/parity/stop in one sequence: a cache keyed
    # by less than the whole configuration answers one of them with another's timing
    for cfg in cfgs + [LineConfig(c.baud, c.bits, c.parity, c.stop) for c in reversed(cfgs)]:
        offsets, frame_ns, period = uncached_timing(cfg)
        for t in (U._timing(cfg), cfg._frame_timing):
            assert (t.offsets, t.frame_ns, t.period) == (offsets, frame_ns, period)
        assert U._timing(cfg)[:3] == U._compute_timing(cfg)[:3]
        assert (cfg.byte_ns, cfg.bit_ns, cfg.mask) == (frame_ns, 1e9 / cfg.baud, (1 << cfg.bits) - 1)
        assert cfg.stop_sample_ns == offsets[-1]
        count, start = data.draw(st.integers(0, 6)), data.draw(st.integers(0, 10**9))
        gap = data.draw(st.integers(0, 10**6))
        assert U.frame_starts(count, cfg, start, gap) == [start + round(i * (period + gap)) for i in range(count)]


def test_timing_cache_stays_right_when_full():
    cfgs = [LineConfig(1000 + i) for i in range(U._TIMINGS_MAX + 10)]
    for cfg in cfgs + cfgs[:20]:
        assert U._timing(cfg)[:3] == uncached_timing(cfg)
    assert len(U._TIMINGS) <= U._TIMINGS_MAX


@settings(max_examples=examples(150))
@given(configs, st.lists(st.binary(min_size=1, max_size=4), min_size=1, max_size=6), st.integers(0, 2_000_000))
def test_fast_receiver_ends_where_the_encoded_line_ends(cfg, writes, gap):
    """The fast path's last transition (kept per value) is the last one `encode` makes: a later
    feed before it is refused as before, one at it is not (UART-RX-1)."""
    rx = UartReceiver(cfg)
    t = 0
    for data in writes:
        rx.feed_frames(data, cfg, t, gap)
        assert rx._last_t == encode(data, cfg, t, gap)[-1][0]
        assert U._last_rise_ns(data[-1] & 0xFF, cfg) == encode(data[-1:], cfg, 0)[-1][0]
        t = rx._last_t + round(cfg.frame_bits * cfg.bit_ns)


actions = st.lists(
    st.one_of(
        st.tuples(st.just("cmd"), st.sampled_from(sorted(P.KEEPALIVE_COMMANDS - {P.SET_TARGET_VELOCITY}))),
        st.tuples(st.just("cmd"), st.sampled_from([P.DEENERGIZE, P.ENTER_SAFE_START, P.CLEAR_DRIVER_ERROR])),
        st.tuples(st.just("serial_error"), st.sampled_from(sorted(T.SERIAL_ERROR_BITS))),
        st.tuples(st.just("driver_error"), st.none()),
        st.tuples(st.just("wait"), st.integers(0, 2500)),
        st.tuples(st.just("read"), st.sampled_from([P.GET_VARIABLE, P.GET_VARIABLE_AND_CLEAR_ERRORS])),
    ),
    max_size=30,
)
VALUES = {P.SET_TARGET_POSITION: 400, P.HALT_AND_SET_POSITION: 0}


@settings(max_examples=examples(100), deadline=None)
@given(actions, st.sampled_from([0, 1, 250, 1000]))
def test_kept_deadline_follows_every_input(steps, timeout_ms):
    """`next_deadline` (kept, read without the lock) equals `_deadline()` (computed) after every
    input, timeouts firing included (docs/devices/tic.md TIC-ERR-6)."""
    ctl = TicController(T.TicConfig(command_timeout_ns=timeout_ms * MS))
    front = TicSerial(ctl)
    t = 0
    for kind, arg in steps:
        if kind == "cmd":
            ctl.command(t, arg, VALUES.get(arg))
        elif kind == "serial_error":
            ctl.serial_error(t, arg)
        elif kind == "driver_error":
            ctl.inject_driver_error(t)
        elif kind == "wait":
            t += arg * MS
            front.poll(t)
        else:
            ctl.block(t, arg, P.Var.ERRORS_OCCURRED, 4)
        assert ctl.next_deadline() == front.next_deadline() == ctl._deadline()


@settings(max_examples=examples(150))
@given(st.lists(st.tuples(st.integers(0, P.VARIABLES_SIZE), st.integers(0, 40)), min_size=1, max_size=8))
def test_block_read_fields_by_span(spans):
    """A block read encodes the fields its span overlaps (kept by span): its bytes are the
    whole variable block's at the same instant, for spans sharing a start or an end."""
    ctl = TicController()
    ctl.command(0, P.EXIT_SAFE_START)
    ctl.command(0, P.SET_TARGET_POSITION, -1234)
    for k, (lo, n) in enumerate(spans):
        t = (k + 1) * 137 * MS
        whole = ctl.variables(t)
        assert ctl.variables(t, span=(lo, lo + n))[lo : lo + n] == whole[lo : lo + n]
        # every variable (P.VAR_LAYOUT) is in the block, so the kept fields are those overlapping
        want = {o for o, (size, _) in P.VAR_LAYOUT.items() if o < lo + n and o + size > lo}
        assert set(T._SPAN_FIELDS[(lo, lo + n)]) == want
