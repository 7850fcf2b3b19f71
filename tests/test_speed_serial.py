"""The serial line's fast path against its bit-level model (emulators/buses/serial_line.py).

Two `SerialLine`s, one exact (``fast=False``, every byte sampled from the wire's level
timeline) and one with the fast path, get the same random history: host writes, device
writes from one or two drivers (collisions), host settings changing (also while device
bytes are in flight: the fast path must fall back to the bits) and polls at increasing
times. Their outputs, deadlines and trace events must be equal.
"""

from __future__ import annotations

import serial
from hypothesis import example, given, settings
from hypothesis import strategies as st

from emulators.buses.serial_line import SRF02_LINE, TIC_LINE, HostInput, SerialLine
from emulators.clock import VirtualClock
from emulators.devices.model import Emit, Note
from emulators.devices.tic import TicController, TicSerial
from emulators.ports import protocol_sonarhil
from emulators.ports.serial_port import SerialEndpoint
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


# --- the endpoint and the pyserial port in virtual time: lazy arrivals against a wake-up per byte


class _Echo:
    """A test model with both kinds of decision: every byte received is answered with its
    complement ``delay_ns`` later (a deadline: `poll`), a byte with the top bit set also
    at once (`receive`), and every byte leaves a note (so the trace shows when it was seen)."""

    def __init__(self, delay_ns: int) -> None:
        self.delay_ns = delay_ns
        self.due: list[tuple[int, int]] = []
        self.notes: list[Note] = []

    def receive(self, t_ns: int, data: bytes) -> list[Emit]:
        self.notes.append(Note(t_ns, "truth", {"rx": data.hex()}))
        self.due += [(t_ns + self.delay_ns, b ^ 0xFF) for b in data]
        return [Emit(t_ns, bytes([b])) for b in data if b & 0x80]

    def poll(self, t_ns: int) -> list[Emit]:
        now = [v for t, v in self.due if t <= t_ns]
        self.due = [(t, v) for t, v in self.due if t > t_ns]
        self.notes.append(Note(t_ns, "truth", {"deadline": len(now)}))
        return [Emit(t_ns, bytes(now))] if now else []

    def next_deadline(self) -> int | None:
        return min((t for t, _ in self.due), default=None)

    def take_notes(self) -> list[Note]:
        notes, self.notes = self.notes, []
        return notes


host_op = st.one_of(
    st.tuples(st.just("write"), st.binary(min_size=1, max_size=3)),
    st.tuples(st.just("read"), st.integers(1, 6), st.sampled_from([0, 0.0005, 0.002, 0.02])),
    st.tuples(st.just("waiting")),
    st.tuples(st.just("sleep"), st.integers(0, 4_000_000)),
    st.tuples(st.just("reset")),
    st.tuples(st.just("dev2"), st.binary(min_size=1, max_size=2)),  # a second driver on the line
    st.tuples(st.just("baud"), st.sampled_from([9600, 9600, 19200])),
    st.tuples(st.just("other"), st.integers(0, 3_000_000)),  # another port's event (traced)
)


def _session(fast: bool, ops: list, delay_ns: int) -> tuple[list, list]:
    """Run ``ops`` through a pyserial ``sonarhil://`` port; (what each op returned, when), trace."""
    clock, trace = VirtualClock(), Trace(None)
    line = SerialLine(SRF02_LINE, trace=trace, port="srf02")
    line.fast = fast
    line._fast_host = line._fast_settings()
    ep = SerialEndpoint("srf02", _Echo(delay_ns), line, clock, trace)
    name = f"speed-{'fast' if fast else 'exact'}"
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint(name, ep)
    port = serial.serial_for_url(f"sonarhil://{name}", baudrate=9600, stopbits=2, timeout=0.01)
    assert ep.lazy == fast
    seen = []
    for o in ops:
        out: object = None
        if o[0] == "write":
            out = port.write(o[1])
        elif o[0] == "read":
            if port.timeout != o[2]:  # setting it reconfigures the port (a settings change)
                port.timeout = o[2]
            out = port.read(o[1])
        elif o[0] == "waiting":
            out = port.in_waiting
        elif o[0] == "sleep":
            clock.sleep_ns(o[1])
        elif o[0] == "reset":
            port.reset_input_buffer()
        elif o[0] == "dev2":
            line.device_write(clock.now_ns() + 1, o[1], driver="b")
            ep.service()
        elif o[0] == "baud":
            port.baudrate = o[1]
        else:
            t = clock.now_ns() + o[1]
            clock.call_at(t, lambda t=t: trace.emit(t, "other", "truth", at=t))
        seen.append((o[0], out, clock.now_ns()))
    port.timeout = 0.2  # (a settings change, too)
    seen.append(("last", port.read(64), clock.now_ns()))
    port.timeout = None  # until nothing is scheduled: the last frame's end, as the bit-level line wakes there
    seen.append(("rest", port.read(64), clock.now_ns()))
    protocol_sonarhil.unregister_endpoint(name)
    return seen, trace.events


@settings(max_examples=examples(200), deadline=None)
@given(st.lists(host_op, max_size=20), st.sampled_from([0, 300_000, 2_000_000, 65_000_000]))
# a device byte's arrival (stop sample s; its wake-up at s + 1 polls to s + 2) and a host
# byte decided at the device 2 ns later: that wake-up decides it, so its reply leaves then
@example([("dev2", b"\x01"), ("sleep", 2), ("write", b"\x81"), ("read", 2, 0.01)], 0)
# a read's timeout and an input flush at a byte's stop sample: it arrives 1 ns later
@example([("dev2", b"\x01"), ("sleep", 489_584), ("read", 2, 0.0005), ("waiting",)], 0)
@example([("dev2", b"\x01"), ("sleep", 989_584), ("reset",), ("read", 1, 0.002)], 0)
# a settings change while a byte is on its way: the bit model decides it, at its own time
@example([("dev2", b"\x00"), ("baud", 19200), ("other", 989585)], 0)
# a settings change while a reply's next byte is about to start: the bit model starts at the
# end of the byte before (a frame end the fast line skips), then decides at 19200 by itself
@example([("write", b"\x80"), ("read", 1, 0.002), ("baud", 19200), ("sleep", 651042), ("reset",)], 0)
@example([("write", b"\x80"), ("read", 1, 0.002), ("baud", 19200), ("sleep", 651042), ("dev2", b"\x00")], 0)
def test_lazy_arrivals_give_the_host_the_same_bytes_at_the_same_instants(ops, delay_ns):
    """A host's writes, reads with timeouts, in_waiting, sleeps, input flushes, a second
    driver (collisions: the bit model takes over), a baud change and other ports' events:
    the fast endpoint (no wake-up per arriving byte, reads going straight to the arrival)
    returns the same bytes at the same virtual times, and traces the same events in the
    same order, as the exact one (a wake-up at every bit-level decision)."""
    exact_seen, exact_events = _session(False, ops, delay_ns)
    fast_seen, fast_events = _session(True, ops, delay_ns)
    assert fast_seen == exact_seen
    assert fast_events == exact_events


def test_a_read_returns_at_the_arrival_of_its_last_byte_without_waking_per_byte():
    """The reply of 3 bytes: the fast read returns at the third byte's stop sample + 1 ns
    (where the exact path's wake-up hands it over), the clock woken only for the model."""
    clock = VirtualClock()
    ep = SerialEndpoint("srf02", _Echo(10**9), SerialLine(SRF02_LINE), clock)
    ticks = []
    inner = ep._tick
    ep._tick = lambda: (ticks.append(clock.now_ns()), inner())  # type: ignore[method-assign]
    ep.line.device_write(0, b"\x01\x02\x03")
    ep.service()
    assert ep.host_ready_ns(3) == 2 * SRF02_LINE.byte_ns + SRF02_LINE.stop_sample_ns + 1
    assert clock.advance_to_ready(lambda: ep.host_ready_ns(3), 10**8)
    assert clock.now_ns() == ep.host_ready_ns(3) and ticks == []
    ep.service()
    assert ep.take_host_rx() == b"\x01\x02\x03"


def test_opening_the_port_or_attaching_a_sink_arms_nothing_new():
    """The Tic's command timeout (TIC-SET-2) is applied at its next input: a port
    opened (settings) or bridged (a sink) with no traffic must not wake the clock for it."""
    clock = VirtualClock()
    ep = SerialEndpoint("tic", TicSerial(TicController()), SerialLine(TIC_LINE), clock)
    assert ep.model.next_deadline() is not None
    ep.set_host(TIC_LINE)
    ep.host_sink = lambda t, data: None
    assert clock.next_event_ns() is None
