"""A pyserial read with ``timeout=None`` that can never be satisfied, fast against exact
(``SONARHIL_EXACT=1``): it reads "until nothing more is scheduled" (protocol_sonarhil), a
``violation``, and the program goes on from that instant, so the instant is in every later
trace line. The bit-level line's last wake-up for a reply is its last frame's end; the fast
line skips frame ends (they decide nothing) and the lazy arrivals skip the arrivals, of
this port and of any other port on the clock. The give-up instant must still be the exact
path's: found with sonarhil_rig-style clients (SRF02 9600 8N2, Tic 9600 8N1), the fast trace
stood 1.5 bit times (156 us) early on its own reply and a whole reply early on the other
port's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from fast_vs_exact import run_program as _run
from sonarhil.testing import VirtualRig


def _own_reply(rig: VirtualRig) -> list:
    """read(5) of a 1-byte reply (software version, SRF02-CMD-5), then the program goes on."""
    port = rig.serial("srf02", timeout=None)
    port.write(bytes([0x00, 0x5D]))
    seen = [port.read(5), rig.clock.now_ns()]
    port.write(bytes([0x00, 0x5D]))
    port.timeout = 0.01
    return [*seen, port.read(5), rig.clock.now_ns()]


def _other_ports_reply(rig: VirtualRig, **tic_settings: Any) -> list:
    """A read on the Tic that nothing answers while the SRF02's reply is on its way (after
    the Tic's command timeout, TIC-SET-2, which is scheduled until it has fired)."""
    srf02, tic = rig.serial("srf02"), rig.serial("tic", timeout=None, **tic_settings)
    seen = [tic.read(1), rig.clock.now_ns()]  # until the Tic's command timeout, 1 s
    srf02.write(bytes([0x00, 0x5E]))  # get range: 2 bytes back
    srf02.flush()
    seen += [tic.read(1), rig.clock.now_ns()]
    return [*seen, srf02.read(2), rig.clock.now_ns()]


def _other_port_mismatched(rig: VirtualRig) -> list:
    """The same with the reading port's settings off the device's (its line is bit-level)."""
    return _other_ports_reply(rig, baudrate=19200)


def _partial_reply(rig: VirtualRig) -> list:
    """A 15-byte Tic reply read 1 byte short of twice, with timeout=None."""
    tic = rig.serial("tic", timeout=None)
    tic.write(bytes([0xA1, 0x00, 0x0F]))  # get variables: 15 bytes (TIC-CMD-1)
    seen = [tic.read(16), rig.clock.now_ns()]
    tic.write(bytes([0xA1, 0x00, 0x02]))
    return [*seen, tic.read(3), rig.clock.now_ns()]


@pytest.mark.parametrize("program", [_own_reply, _other_ports_reply, _other_port_mismatched, _partial_reply])
def test_a_read_that_would_block_forever_gives_up_where_the_exact_path_does(monkeypatch, program):
    exact_seen, exact_events = _run(monkeypatch, True, program)
    fast_seen, fast_events = _run(monkeypatch, False, program)
    assert any(e["kind"] == "violation" and "timeout=None" in e["why"] for e in exact_events)
    assert fast_seen == exact_seen
    assert fast_events == exact_events


def _read_until(rig: VirtualRig) -> list:
    """read_until over a 15-byte Tic reply with a 6 ms timeout (the command itself takes
    3.1 ms on the wire): pyserial stops once the timeout is spent, which here is virtual time
    (a byte takes 1.04 ms at 9600 8N1)."""
    tic = rig.serial("tic", timeout=0.006)
    tic.write(bytes([0xA1, 0x00, 0x0F]))
    t0 = rig.clock.now_ns()
    seen = [tic.read_until(b"\xff"), rig.clock.now_ns() - t0]
    tic.write(bytes([0xA1, 0x00, 0x0F]))
    return [*seen, tic.read_until(b"\xff", size=4), tic.read_until(b"\x80")]


def test_read_until_spends_its_timeout_in_virtual_time(monkeypatch):
    """Not the wall's: the same bytes however fast the process runs, fast path or exact."""
    exact_seen, exact_events = _run(monkeypatch, True, _read_until)
    fast_seen, fast_events = _run(monkeypatch, False, _read_until)
    assert fast_seen == exact_seen and fast_events == exact_events
    line, spent = exact_seen[0], exact_seen[1]
    assert 0 < len(line) < 15  # the reply takes 15.6 ms: the 6 ms ran out first
    assert 6_000_000 <= spent < 6_000_000 + 1_041_667  # stopped at the first byte after the timeout
    assert exact_seen[2:] == [exact_seen[2][:4], exact_seen[3]] and len(exact_seen[2]) == 4


def _idle_after(limits_ns: list[int | None]) -> Callable[[VirtualRig], list]:
    """Commands on both serial ports, each followed by `run_until_idle` (with a limit or not),
    then what the host has: the instant and the bytes waiting (README: the clock's API)."""

    def program(rig: VirtualRig) -> list:
        srf02, tic = rig.serial("srf02", timeout=0), rig.serial("tic", timeout=0)
        seen: list = []
        commands = [(srf02, bytes([0x00, 0x5D])), (srf02, bytes([0x00, 0x54])), (tic, bytes([0xA1, 0x00, 0x0F]))]
        for (port, command), limit in zip(commands * len(limits_ns), limits_ns, strict=False):
            port.write(command)
            rig.clock.run_until_idle(None if limit is None else rig.clock.now_ns() + limit)
            seen += [rig.clock.now_ns(), srf02.in_waiting, tic.in_waiting, srf02.read(8), tic.read(20)]
        return seen

    return program


@settings(max_examples=examples(15), deadline=None)
@given(st.lists(st.none() | st.integers(0, 80_000_000), min_size=1, max_size=4))
def test_run_until_idle_stands_where_the_exact_path_does(limits_ns):
    # the fast line skips a reply's arrivals and frame ends; the exact line wakes at each, so
    # `run_until_idle` stood earlier on the fast path and the host saw fewer bytes
    with pytest.MonkeyPatch.context() as monkeypatch:
        exact = _run(monkeypatch, True, _idle_after(limits_ns))
        fast = _run(monkeypatch, False, _idle_after(limits_ns))
    assert fast == exact


@pytest.mark.parametrize("limit_ns", [None, 69_427_083, 69_427_084, 70_500_000])
def test_run_until_idle_at_a_ranging_reply(monkeypatch, limit_ns):
    # 0x54 (range, send back): 65 ms busy, then 2 reply frames; limits at and just after a
    # reply byte's stop sample, mid-reply and none
    exact = _run(monkeypatch, True, _idle_after([None, limit_ns]))
    fast = _run(monkeypatch, False, _idle_after([None, limit_ns]))
    assert fast == exact


def _until_waiting(counts: list[int]) -> Callable[[VirtualRig], list]:
    """Commands, each followed by `advance_until(in_waiting >= n, now + 200 ms)` (README: the
    clock's API): the instant the predicate first holds is an exact-path wake-up."""

    def program(rig: VirtualRig) -> list:
        srf02, tic = rig.serial("srf02", timeout=0), rig.serial("tic", timeout=0)
        seen: list = []
        commands = [(srf02, bytes([0x00, 0x54])), (tic, bytes([0xA1, 0x00, 0x0F])), (srf02, bytes([0x00, 0x5D]))]
        for (port, command), n in zip(commands * len(counts), counts, strict=False):
            port.write(command)
            held = rig.clock.advance_until(
                lambda port=port, n=n: port.in_waiting >= n, rig.clock.now_ns() + 200_000_000
            )
            seen += [held, rig.clock.now_ns(), port.read(20)]
        return seen

    return program


@settings(max_examples=examples(15), deadline=None)
@given(st.lists(st.integers(0, 16), min_size=1, max_size=4))
def test_advance_until_a_reply_holds_where_the_exact_path_does(counts):
    # the lazy arrivals are no events: the predicate must still be tested at each one, or the
    # fast path returned at the deadline (500 ms) where the exact one returned at 69.27 ms
    with pytest.MonkeyPatch.context() as monkeypatch:
        exact = _run(monkeypatch, True, _until_waiting(counts))
        fast = _run(monkeypatch, False, _until_waiting(counts))
    assert fast == exact
