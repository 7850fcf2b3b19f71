"""Wake-ups the fast serial line leaves out (frame ends, lazy arrivals), fast against exact
(``SONARHIL_EXACT=1``).

The bit-level line wakes its port at every device frame's end (and at every arrival, stop
sample + 1); the fast line and the lazy arrivals skip those wake-ups because they decide
nothing on the host side. Where they still mattered, found by random
`sonarhil.testing.VirtualRig` programs whose sleeps, clock runs, callbacks and writes were
put at the exact path's frame ends and stop samples (+- a few ns; the property at the end
does the same):

- A frame end is a wake-up that polls to end + 1, so a host byte whose stop sample at the
  device is that very instant (UART-RX-1: a receiver decides at the middle of the stop bit)
  is decided there, and the device's reply starts 1 ns earlier than from the byte's own
  wake-up (stop + 1, polling to stop + 2). A natural SRF02 program hits it: a send-back
  ranging (0x53, SRF02-CMD-2), a flush, the 65 ms ranging time (SRF02-TIMING-1), then the
  next command while the 2-byte reply is still on the wire: each host byte's stop sample
  falls on a reply frame's end (the host started 1.5 bit times after the reply). The fast
  path started the 0x5F reply (SRF02-CMD-5) at 69,427,085 ns, the exact models at
  69,427,084.
- A host that looks 1 ns before a frame's end (``in_waiting`` polls to now + 1) made the
  fast line drop the frame, and with it the frame end that the exact path's armed wake-up
  still stands at: ``run_until_idle`` stood 1 ns early and ``advance_until`` with a
  predicate on the clock skipped to its deadline. Only the host's look leaves that wake-up
  armed: the port's own wake-up 1 ns before the end (a device character decided there)
  re-arms past it on the exact path, so there is none at the end.
- A host that acts at a frame's end (new settings, then a write), having run the clock
  there, comes after the exact path's wake-up at that end, which polled to end + 1 (the next
  frame's start bit committed to the host's receiver); the fast port polled only to the end,
  so at the new baud rate the break it then reads was decided later, and traced after the
  device's next note instead of before.
- An arrival the port's own wake-up has already passed (a host byte decided at the reply
  byte's stop sample: that wake-up polls to stop + 1 and hands the byte over) is no wake-up
  of the exact path's any more: ``run_until_idle`` stood 1 ns late on it.
- A callback at the very instant of a lazy arrival's wake-up (stop sample + 1), scheduled
  after the exact path's port armed that wake-up, runs after it there: ``advance_until`` and
  a read returned before the callback on the exact path and after it on the fast one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from emulators.buses.serial_line import SRF02_LINE, TIC_LINE
from examples_budget import examples
from fast_vs_exact import run_program as _run
from sonarhil.testing import VirtualRig


def _both_ways(monkeypatch: pytest.MonkeyPatch, program: Callable[[VirtualRig], list]) -> tuple[list, list]:
    """The program's (returns, trace events) on the exact models, after checking that the
    fast paths give the same."""
    exact = _run(monkeypatch, True, program)
    fast = _run(monkeypatch, False, program)
    assert fast[0] == exact[0]
    assert fast[1] == exact[1]
    return exact


def _reply_while_writing(rig: VirtualRig) -> list:
    """0x53 (range in inches, sent back when done), flush, 65 ms, then 0x5F (get the auto-tune
    minimum) while the range's 2 bytes are still coming; read all 4 bytes."""
    clock, port = rig.clock, rig.serial("srf02", timeout=0.2)
    port.write(bytes([0x00, 0x53]))
    port.flush()
    clock.sleep_ns(65_000_000)
    port.write(bytes([0x00, 0x5F]))
    return [port.read(4), clock.now_ns()]


def test_a_host_byte_decided_at_a_reply_frames_end_is_answered_as_on_the_exact_path(monkeypatch):
    exact_seen, exact_events = _both_ways(monkeypatch, _reply_while_writing)
    replies = [e["t_ns"] for e in exact_events if e["kind"] == "serial" and e["dir"] == "dev>host"]
    # the range reply starts when ranging ends; the 0x5F's stop sample at the device is the
    # range reply's last frame end, 69_427_083 ns: its wake-up there polls to ...084
    assert replies == [67_135_417, 69_427_084]


def _look_before_the_end(then: str):
    """A 1-byte reply (software version, SRF02-CMD-5) read, then the host looks 1 ns before
    the reply frame's end and runs the clock on over it."""

    def program(rig: VirtualRig) -> list:
        clock, port = rig.clock, rig.serial("srf02", timeout=0.1)
        port.write(bytes([0x00, 0x5D]))
        seen: list = [port.read(1), clock.now_ns()]
        start = next(e["t_ns"] for e in rig.events if e["kind"] == "serial" and e["dir"] == "dev>host")
        end = start + SRF02_LINE.byte_ns
        clock.advance_to(end - 1)
        seen.append(port.in_waiting)
        if then == "idle":
            clock.run_until_idle(end + 5)
        else:
            seen.append(clock.advance_until(lambda: clock.now_ns() >= end, end + 100))
        return [*seen, clock.now_ns() - end]

    return program


@pytest.mark.parametrize("then", ["idle", "until"])
def test_a_frame_end_just_ahead_of_the_host_is_still_a_wakeup(monkeypatch, then):
    exact_seen, exact_events = _both_ways(monkeypatch, _look_before_the_end(then))
    assert exact_seen[-1] == 0  # the exact path stands at the frame's end


def _decided_before_the_end(rig: VirtualRig) -> list:
    """A host byte (0x83, exit safe start: no reply) whose stop sample at the Tic is 2 ns
    before the end of the second frame of a 4-byte reply (get variable, TIC-CMD-1): the
    port's wake-up for it, 1 ns before the end, polls past the end."""
    clock, tic = rig.clock, rig.serial("tic", timeout=0.1)
    tic.write(bytes([0xA1, 0x22, 0x04]))
    seen: list = [tic.read(1), clock.now_ns()]
    start = next(e["t_ns"] for e in rig.events if e["kind"] == "serial" and e["dir"] == "dev>host")
    end = start + 2 * TIC_LINE.byte_ns
    clock.sleep_ns(end - 2 - TIC_LINE.stop_sample_ns - clock.now_ns())
    tic.write(bytes([0x83]))
    clock.run_until_idle(end + 5)
    return [*seen, clock.now_ns() - end]


def test_the_ports_own_wakeup_before_a_frame_end_leaves_no_wakeup_at_the_end(monkeypatch):
    exact_seen, exact_events = _both_ways(monkeypatch, _decided_before_the_end)
    assert exact_seen[-1] == -1  # the exact path's last wake-up: the byte's decision


def _act_at_a_frame_end(rig: VirtualRig) -> list:
    """A 4-byte Tic reply (TIC-CMD-1); the clock run until idle within its first frame's end
    (it stands there); then 19200 baud and, in a callback at that instant, two bytes."""
    clock, tic = rig.clock, rig.serial("tic", timeout=0.1)
    clock.advance_to(4_661_254)
    tic.write(bytes([0xA1, 0x22, 0x04]))
    clock.run_until_idle(clock.now_ns() + 4_114_585)
    seen = [clock.now_ns()]
    tic.baudrate = 19200
    clock.call_at(clock.now_ns(), lambda: tic.write(bytes([0x00, 0x5D])))
    clock.run_until_idle()
    return [*seen, clock.now_ns()]


def test_a_host_acting_at_a_frame_end_comes_after_the_exact_paths_wakeup_there(monkeypatch):
    exact_seen, exact_events = _both_ways(monkeypatch, _act_at_a_frame_end)
    assert exact_seen[0] == 4_661_254 + 3_072_918 + TIC_LINE.byte_ns  # the first reply frame's end


def _callback_at_the_arrival(then: str):
    """A callback at the first reply byte's arrival wake-up (stop sample + 1) of a send-back
    ranging (0x55, SRF02-CMD-2), scheduled once the reply is on its way; then the host waits
    for that byte (``advance_until`` on ``in_waiting``, or a read)."""

    def program(rig: VirtualRig) -> list:
        clock, port = rig.clock, rig.serial("srf02", timeout=0.1)
        port.write(bytes([0x00, 0x55]))
        clock.sleep_ns(67_200_000)
        start = next(e["t_ns"] for e in rig.events if e["kind"] == "serial" and e["dir"] == "dev>host")
        seen: list = []
        at = start + SRF02_LINE.stop_sample_ns + 1
        clock.call_at(at, lambda: seen.append(("callback", clock.now_ns(), port.in_waiting)))
        if then == "until":
            seen.append(clock.advance_until(lambda: port.in_waiting >= 1, clock.now_ns() + 100_000_000))
        else:
            seen.append(port.read(1))
        return [*seen, clock.now_ns() - at]

    return program


@pytest.mark.parametrize("then", ["until", "read"])
def test_a_callback_at_an_arrivals_instant_runs_after_its_wakeup(monkeypatch, then):
    exact_seen, exact_events = _both_ways(monkeypatch, _callback_at_the_arrival(then))
    assert len(exact_seen) == 2 and exact_seen[-1] == 0  # returned at the arrival, before the callback


def _two_ports_at_one_instant(rig: VirtualRig) -> list:
    """The Tic's wake-up for a host byte (written in a callback at the SRF02 reply's first
    frame end) and the SRF02 reply's second arrival fall on one nanosecond; both were armed
    at that frame end, the Tic's first: the exact path runs it (its note traced) before the
    arrival satisfies the host. The frame end is off the fast line by then, and still counts
    as the instant the arrival's wake-up was armed at."""
    clock = rig.clock
    srf02, tic = rig.serial("srf02", timeout=0.1), rig.serial("tic", timeout=0.1)
    clock.advance_to(202_000_000)
    clock.call_at(270_281_250, lambda: tic.write(bytes([0x00, 0x5D])))
    srf02.write(bytes([0x00, 0x55]))  # range in us, sent back when done (SRF02-CMD-2)
    return [clock.advance_until(lambda: srf02.in_waiting >= 2, clock.now_ns() + 100_000_000), clock.now_ns()]


def test_wakeups_of_two_ports_at_one_instant_run_in_the_exact_paths_order(monkeypatch):
    exact_seen, exact_events = _both_ways(monkeypatch, _two_ports_at_one_instant)
    assert exact_events[-1]["port"] == "tic" and exact_events[-1]["t_ns"] == 271_270_833


def _arrival_passed_by_the_ports_own_wakeup(rig: VirtualRig) -> list:
    """A send-back ranging (0x55), then, as its reply starts, two version requests whose first
    byte's stop sample at the device is 1 ns before the reply's first stop sample: the port's
    wake-up for it (stop + 1) hands the reply byte over; the host then runs the clock until
    idle within the reply's first frame."""
    clock, port = rig.clock, rig.serial("srf02", timeout=0.1)
    clock.advance_to(80_000_000)
    port.write(bytes([0x00, 0x55]))
    clock.run_until_idle(147_291_667)
    port.write(bytes([0x00, 0x5D, 0x01, 0x5D]))
    clock.run_until_idle(148_281_249)
    return [clock.now_ns()]


def test_an_arrival_the_ports_own_wakeup_passed_is_no_wakeup(monkeypatch):
    seen, _ = _both_ways(monkeypatch, _arrival_passed_by_the_ports_own_wakeup)
    assert seen == [148_125_000]  # the byte's decision (stop 148_124_999 + 1), not the arrival after it


def _look_in_an_early_callback(rig: VirtualRig) -> list:
    """A host byte (0x5E) decided at a reply frame's end, and a callback at that very instant,
    scheduled before the port armed its wake-up there, that changes the timeout (new
    settings: a host action) and reads: it comes first on the exact path, so the action polls
    only to its instant and the 0x5E's reply starts then."""
    clock, port = rig.clock, rig.serial("srf02", timeout=0.1)
    port.write(bytes([0x00, 0x5F]))
    seen: list = []

    def look() -> None:
        port.timeout = 0
        seen.append(port.read(2))
        port.timeout = 0.1

    clock.call_at(4_427_084, look)
    port.write(bytes([0x00, 0x5E]))
    clock.sleep_ns(10_000_000)
    return [*seen, port.read(8), clock.now_ns()]


def test_a_host_acting_in_an_earlier_callback_comes_before_the_wakeup(monkeypatch):
    _, events = _both_ways(monkeypatch, _look_in_an_early_callback)
    replies = [e["t_ns"] for e in events if e["kind"] == "serial" and e["dir"] == "dev>host"]
    assert replies == [2_135_418, 4_427_084]


def _write_where_the_clock_stood(rig: VirtualRig) -> list:
    """A send-back ranging's reply (0x53); the host runs the clock until idle within the reply
    (it stands at the first frame's end), reads the first byte, writes a byte to the Tic and
    waits for the second byte: the Tic's decision of that byte (9.5 bit times on) and the
    second byte's arrival (9.5 bit times into its frame) fall on one nanosecond; the exact
    path armed the arrival at the frame end, before the host's write, so it runs first and
    the wait ends before the Tic's note."""
    clock = rig.clock
    srf02, tic = rig.serial("srf02", timeout=0.1), rig.serial("tic", timeout=0.1)
    clock.advance_to(1_000_000)
    srf02.write(bytes([0x00, 0x53]))
    clock.run_until_idle(69_537_500)
    seen = [clock.now_ns(), srf02.read(1)]
    tic.write(bytes([0x54]))
    seen.append(clock.advance_until(lambda: srf02.in_waiting >= 1, clock.now_ns() + 100_000_000))
    return [*seen, clock.now_ns()]


def test_a_write_where_the_clock_stood_comes_after_the_wakeup_armed_there(monkeypatch):
    seen, events = _both_ways(monkeypatch, _write_where_the_clock_stood)
    assert seen == [69_281_250, b"\x00", True, 70_270_834]
    assert not any(e["port"] == "tic" and e["kind"] == "ignored" for e in events)


# --- random programs with the host acting at the exact path's frame boundaries -------------

_SRF02_COMMANDS = [b"\x00\x54", b"\x00\x53", b"\x00\x5d", b"\x00\x5e", b"\x00\x5f"]  # SRF02-CMD-2, -5
_TIC_COMMANDS = [b"\xa1\x22\x04", b"\xa1\x00\x0f", b"\x83", b"\x8c"]  # TIC-CMD-1, exit safe start, keep-alive
_PORTS = ("srf02", "tic")

_base_op = st.one_of(
    st.tuples(st.just("w"), st.sampled_from([0, 1]), st.integers(0, 4)),
    st.tuples(st.just("r"), st.sampled_from([0, 1]), st.integers(1, 4), st.sampled_from([0, 1e-6, 0.002, 0.1])),
    st.tuples(st.just("wait"), st.sampled_from([0, 1])),
    st.tuples(st.just("sleep"), st.one_of(st.integers(0, 3_000_000), st.just(65_000_000))),
    st.tuples(st.just("flush"), st.sampled_from([0, 1])),
)


def _boundaries(events: list) -> tuple[list[int], list[int]]:
    """From a trace: every reply byte's stop sample and end at the host, and the instants a
    host frame must start at for its stop sample at the device to be such an end."""
    lines = {"srf02": SRF02_LINE, "tic": TIC_LINE}
    times, aligned = [], []
    for e in events:
        if e["kind"] == "serial" and e.get("dir") == "dev>host":
            line = lines[e["port"]]
            for i in range(len(e["data"]) // 2):
                start = e["t_ns"] + i * line.byte_ns
                times += [start + line.stop_sample_ns, start + line.byte_ns]
                aligned.append(start + line.byte_ns - line.stop_sample_ns)
    return times, aligned


def _program(ops: list) -> Callable[[VirtualRig], list]:
    def program(rig: VirtualRig) -> list:
        clock, seen = rig.clock, []
        ports = [rig.serial("srf02", timeout=0.1), rig.serial("tic", timeout=0.1)]

        def look(port: Any, how: str) -> object:
            if how == "wait":
                return port.in_waiting
            if how == "read0":
                port.timeout = 0
                data = port.read(2)
                port.timeout = 0.1
                return data
            return port.write(_SRF02_COMMANDS[2] if port is ports[0] else _TIC_COMMANDS[2])

        for o in ops:
            kind = o[0]
            out: object = None
            if kind == "w":
                out = ports[o[1]].write((_SRF02_COMMANDS, _TIC_COMMANDS)[o[1]][o[2] % (5 - o[1])])
            elif kind == "r":
                if ports[o[1]].timeout != o[3]:
                    ports[o[1]].timeout = o[3]
                out = ports[o[1]].read(o[2])
            elif kind == "wait":
                out = ports[o[1]].in_waiting
            elif kind == "sleep":
                clock.sleep_ns(o[1])
            elif kind == "flush":
                ports[o[1]].flush()
            elif kind == "at":  # run the clock to t (three ways), then the host looks or writes
                _, t, how, port, then = o
                if clock.now_ns() < t:
                    if how == "sleep":
                        clock.sleep_ns(t - clock.now_ns())
                    elif how == "advance":
                        clock.advance_to(t)
                    else:
                        clock.run_until_idle(t)
                out = look(ports[port], then)
            else:  # a callback at t that looks or writes
                _, t, port, then = o
                record = lambda p=ports[port], h=then: seen.append(("cb", look(p, h), clock.now_ns()))  # noqa: E731
                clock.call_at(max(t, clock.now_ns()), record)
            seen.append((kind, out, clock.now_ns()))
        clock.run_until_idle(clock.now_ns() + 200_000_000)
        return [*seen, clock.now_ns()]

    return program


def _on(program: Callable[[VirtualRig], Any], exact: bool) -> tuple[Any, list]:
    """`run_program` under @given (no function-scoped monkeypatch): the environment restored after."""
    with pytest.MonkeyPatch.context() as mp:
        return _run(mp, exact, program)


@settings(max_examples=examples(80), deadline=None)
@given(st.lists(_base_op, min_size=1, max_size=10), st.data())
def test_random_programs_acting_at_frame_boundaries(ops, data):
    """A random program runs on the exact models once; then sleeps, clock runs and callbacks
    are put at its reply bytes' stop samples and ends (+- 2 ns), and writes where a host
    byte's stop sample at the device meets a reply frame's end: both paths must give the
    same bytes at the same instants and the same trace."""
    _, events = _on(_program(ops), exact=True)
    times, aligned = _boundaries(events)
    assume(times)
    offset = st.integers(-2, 3)
    at = st.tuples(st.just("at"), st.sampled_from(times), st.sampled_from(["sleep", "advance", "idle"]))
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(ops)))
        if data.draw(st.booleans()):
            _, t, how = data.draw(at)
            look = (data.draw(st.sampled_from([0, 1])), data.draw(st.sampled_from(["wait", "read0", "write"])))
            ops = [*ops[:pos], ("at", t + data.draw(offset), how, *look), *ops[pos:]]
        else:
            t = data.draw(st.sampled_from(times)) + data.draw(offset)
            look = (data.draw(st.sampled_from([0, 1])), data.draw(st.sampled_from(["wait", "read0", "write"])))
            ops = [*ops[:pos], ("cb", t, *look), *ops[pos:]]
    if data.draw(st.booleans()):
        pos = data.draw(st.integers(0, len(ops)))
        t = data.draw(st.sampled_from(aligned)) + data.draw(offset)
        ops = [*ops[:pos], ("at", t, "sleep", data.draw(st.sampled_from([0, 1])), "write"), *ops[pos:]]
    assert _on(_program(ops), exact=False) == _on(_program(ops), exact=True)
