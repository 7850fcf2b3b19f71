"""Public virtual-time API, fast path against ``SONARHIL_EXACT=1``, where a `call_at`
callback waits itself: a blocking ``port.read`` in a callback (a rig's ports time out after
0.5 s by default) runs the clock on to its reply or timeout from inside the callback. The
clock then stood back at the callback's instant (`VirtualClock.advance_to` ended with
``now = t``): time went back, and what came after differed fast against exact (the fast
``run_until_idle`` stood at a reply's last skipped arrival, the exact one at the callback;
the exact bit-level line even raised "frame ... starts before committed time"). Found by
random programs on `sonarhil.testing.VirtualRig`, fast and exact.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from fast_vs_exact import run_program as _run
from sonarhil.testing import VirtualRig


def _reading_callback(then: str) -> Callable[[VirtualRig], list]:
    """A callback at 4.125 ms reads the Tic (nothing comes: 100 ms timeout) while a ranging
    reply (0x54: 65 ms, then 2 bytes) is on its way on the SRF02; then the host goes on."""

    def program(rig: VirtualRig) -> list:
        srf02, tic = rig.serial("srf02", timeout=0), rig.serial("tic", timeout=0.1)
        clock, seen = rig.clock, []
        clock.call_at(4_125_002, lambda: seen.append(("callback", clock.now_ns(), tic.read(6), clock.now_ns())))
        srf02.write(bytes([0x00, 0x54]))
        if then == "idle":
            clock.run_until_idle(clock.now_ns() + 200_000_000)
        elif then == "advance_to":
            clock.advance_to(10_000_000)
        else:  # another command once the callback is done
            clock.advance_to(10_000_000)
            tic.write(bytes([0xA1, 0x00, 0x0F]))  # get variables: 15 bytes (TIC-CMD-1)
            seen.append(tic.read(15))
        seen += [clock.now_ns(), srf02.in_waiting, srf02.read(2), clock.now_ns()]
        return seen

    return program


@pytest.mark.parametrize("then", ["idle", "advance_to", "command"])
def test_a_callback_that_waits_leaves_the_clock_where_its_wait_ended(monkeypatch, then):
    exact_seen, exact_events = _run(monkeypatch, True, _reading_callback(then))
    fast_seen, fast_events = _run(monkeypatch, False, _reading_callback(then))
    assert exact_seen[0] == ("callback", 4_125_002, b"", 104_125_002)
    assert exact_seen[-4] >= 104_125_002  # not back at the callback's instant (or at 10 ms)
    assert fast_seen == exact_seen
    assert fast_events == exact_events
