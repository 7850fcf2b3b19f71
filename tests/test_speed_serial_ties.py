"""Two ports' callbacks at one virtual instant, fast against exact (``SONARHIL_EXACT=1``).

The clock runs callbacks due at one instant in the order they were scheduled, and an endpoint
re-arms its callback at each of its wake-ups. The fast line and the lazy arrivals skip the
wake-ups at a reply's arrivals and frame ends, so a port with a reply on its wire armed its
next callback earlier than the exact path would have, and when it fell on the same nanosecond
as another port's, the two ran (and traced) in the other order: the trace bytes differed.
Found by random pyserial programs on both ports (1 in 300); here the smallest such program:
the Tic replying while both hosts write 3 bytes at the same instant at 9600 baud, so each
device decides its bytes at the same nanoseconds (the SRF02's host at 8N1 against its 8N2: a
bit-level line that keeps every wake-up). The endpoint now arms its callback as of the last
wake-up it skipped (`VirtualClock.call_at`'s ``as_of_ns``).
"""

from __future__ import annotations

import pytest

from fast_vs_exact import run_program
from sonarhil.testing import VirtualRig


def _events(monkeypatch: pytest.MonkeyPatch, exact: bool, tic_first: bool) -> list:
    def program(rig: VirtualRig) -> None:
        srf02 = rig.serial("srf02", stopbits=1)
        tic = rig.serial("tic", timeout=0)
        tic.write(bytes([0xA1, 0x00, 0x0F]))  # get variables: 15 bytes back (TIC-CMD-1)
        rig.clock.sleep_ns(6_300_000)  # the reply on the wire
        writes = [(tic, bytes([0xA1, 0x00, 0x01])), (srf02, bytes([0x00, 0x5D, 0x00]))]
        for port, data in writes if tic_first else writes[::-1]:
            port.write(data)
        rig.clock.sleep_ns(40_000_000)

    return run_program(monkeypatch, exact, program)[1]


@pytest.mark.parametrize("tic_first", [True, False], ids=["tic-first", "srf02-first"])
def test_callbacks_at_one_instant_run_in_the_exact_paths_order(monkeypatch, tic_first):
    exact = _events(monkeypatch, True, tic_first)
    fast = _events(monkeypatch, False, tic_first)
    ties = {e["t_ns"] for e in exact if e["port"] == "srf02"} & {e["t_ns"] for e in exact if e["port"] == "tic"}
    assert ties  # the case: both ports trace at one nanosecond
    assert fast == exact
