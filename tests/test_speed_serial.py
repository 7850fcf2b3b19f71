"""The serial line's fast path against its bit-level model (emulators/buses/serial_line.py).

Two `SerialLine`s, one exact (``fast=False``, every byte sampled from the wire's level
timeline) and one with the fast path, get the same random history: host writes, device
writes from one or two drivers (collisions), host settings changing (also while device
bytes are in flight: the fast path must fall back to the bits) and polls at increasing
times. Their outputs, deadlines and trace events must be equal.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from emulators.buses.serial_line import SRF02_LINE, HostInput, SerialLine
from emulators.trace import Trace
from protocol.uart import LineConfig
from tests.examples_budget import examples

CONFIGS = [SRF02_LINE, SRF02_LINE, LineConfig(9600, 8, "N", 1), LineConfig(19200, 8, "E", 2), LineConfig(4800, 7)]
INPUTS = [HostInput(), HostInput(), HostInput(parmrk=True), HostInput(istrip=True, inpck=True)]

op = st.one_of(
    st.tuples(st.just("host"), st.binary(min_size=1, max_size=3)),
    st.tuples(st.just("dev"), st.binary(min_size=1, max_size=4), st.sampled_from(["a", "a", "b"])),
    st.tuples(st.just("set"), st.sampled_from(range(len(CONFIGS))), st.sampled_from(range(len(INPUTS)))),
    st.tuples(st.just("poll"), st.integers(0, 3_000_000)),
)


def _line(fast: bool) -> tuple[SerialLine, Trace]:
    trace = Trace(None)
    line = SerialLine(SRF02_LINE, trace=trace, port="srf02")
    line.fast = fast
    line._fast_host = line._fast_settings()
    return line, trace


@settings(max_examples=examples(200))
@given(st.lists(op, max_size=25), st.integers(0, 10))
def test_fast_line_equals_bit_level_line(ops, step):
    """Both lines get the same inputs and are polled at the same times (the bit-level
    line's deadlines); the fast line's own deadline is never earlier, and equal whenever
    the bit-level line's poll there decides something (it skips only wake-ups that decide
    nothing: frame ends)."""
    (exact, exact_trace), (fast, fast_trace) = _line(False), _line(True)
    t = 0

    def both(fn):
        a, b = fn(exact), fn(fast)
        assert a == b
        return a

    def poll_until(horizon):
        while (d := exact.next_deadline()) is not None and d <= horizon:
            f = fast.next_deadline()
            out = both(lambda line: line.poll(d))
            assert f == d if out != ([], []) else f is None or f >= d

    for o in ops:
        if o[0] == "poll":
            poll_until(t + o[1])
            t += o[1]
            both(lambda line, t=t: line.poll(t))
        elif o[0] == "host":
            both(lambda line, t=t, o=o: line.host_write(t, o[1]))
        elif o[0] == "dev":
            both(lambda line, t=t, o=o: line.device_write(t, o[1], driver=o[2]))
        else:
            both(lambda line, t=t, o=o: line.set_host(t, CONFIGS[o[1]], INPUTS[o[2]]))
        t += step
    poll_until(1 << 60)
    assert fast.next_deadline() is None
    assert exact_trace.events == fast_trace.events


def test_matching_unshared_line_uses_the_fast_path_and_a_collision_falls_back():
    line, _ = _line(True)
    line.device_write(0, b"\x01\x02", driver="a")
    assert line.tx.fast_frames == 2 and line.tx.exact_frames == 0
    line.device_write(SRF02_LINE.byte_ns // 2, b"\x03", driver="b")  # overlaps a's first frame
    assert line.tx.fast_frames == 0 and line.tx.exact_frames == 3
