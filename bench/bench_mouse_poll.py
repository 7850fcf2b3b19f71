"""The mission's mouse polling in virtual time, CPU per poll: the fast path against the exact
models (``SONARHIL_EXACT=1``) measured in the same run, and where a poll's time goes.

The host's ADNS-3080 driver reads a Motion_Burst every 4 ms (what `Acquisition._track` does
while the robot drives) through `VirtualSpiDev` into the model on the arena's floor, over six
moves of the default tour (~26 s simulated, ~6,500 polls), the trace written to a file.
Each row is the best of ``--repeat`` runs (CPU time: other jobs move it less than wall time):

- exact and fast, trace written; the two trace files must be byte-identical (exit 1 if not);
- fast without a trace: the rest is the trace writer's share (two ``spi`` events a poll);
- the model alone (the port's select/transfer/deselect calls, no port, no driver);
- the driver, port and clock on a do-nothing device (what no model change can remove).

    .venv/bin/python bench/bench_mouse_poll.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from emulators import fastpath
from emulators.clock import VirtualClock
from emulators.devices.adns3080 import ADNS3080
from emulators.ports.spidev import VirtualSpiDev
from emulators.trace import Trace
from emulators.world.scenario import load_scenario
from emulators.world.world import World
from mapper.drivers.adns3080 import ADNS3080Driver
from protocol import adns3080 as P

POLL_NS = 4_000_000  # AcquisitionConfig.mouse_poll_ns
MOVES = 6


def _mouse(exact: bool) -> tuple[ADNS3080, int]:
    """A model on the arena's floor (built with or without SONARHIL_EXACT) and the tour's end."""
    saved = os.environ.get(fastpath.EXACT_ENV)
    os.environ[fastpath.EXACT_ENV] = "1" if exact else "0"
    try:
        world = World.from_scenario(load_scenario("arena"), 0)
        t = 1_000_000
        for _ in range(MOVES):
            t = world.drive.start_move(t + 3_000_000)
        return ADNS3080(world.motion_source(), seed=0), t
    finally:
        if saved is None:
            os.environ.pop(fastpath.EXACT_ENV)
        else:
            os.environ[fastpath.EXACT_ENV] = saved


def driven(exact: bool, trace_path: Path | None) -> tuple[float, int]:
    """CPU seconds and polls of the driver polling Motion_Burst every 4 ms to the tour's end."""
    dev, end = _mouse(exact)
    clock = VirtualClock()
    trace = Trace(trace_path, keep=False) if trace_path is not None else None
    spi = VirtualSpiDev(dev, clock, trace)
    spi.open(0, 0)
    driver = ADNS3080Driver(spi, clock)
    driver.set_resolution(1600)
    polls, tick = 0, clock.now_ns()
    c0 = time.process_time()
    while clock.now_ns() < end:
        tick += POLL_NS
        if tick > clock.now_ns():
            clock.sleep_ns(tick - clock.now_ns())
        driver.burst()
        polls += 1
    cpu = time.process_time() - c0
    if trace is not None:
        trace.close()
    return cpu, polls


def model_alone(exact: bool) -> tuple[float, int]:
    """The same accesses straight into the model (no port, no driver, no trace)."""
    dev, end = _mouse(exact)
    byte_ns, srad = 1000, P.t_srad_ns(P.MOTION_BURST)
    polls, t = 0, 1_000_000
    c0 = time.process_time()
    while t < end:
        dev.select(t)
        dev.transfer(t, bytes([P.MOTION_BURST]), byte_ns)
        dev.deselect(t + byte_ns)
        dev.take_notes()
        t2 = t + byte_ns + srad
        dev.select(t2)
        dev.transfer(t2, bytes(P.MOTION_BURST_LEN), byte_ns)
        dev.deselect(t2 + P.MOTION_BURST_LEN * byte_ns)
        dev.take_notes()
        t += POLL_NS
        polls += 1
    return time.process_time() - c0, polls


class _Nothing:
    """An SPI device that answers zeros and notes nothing."""

    spi_mode, spi_max_hz = P.SPI_MODE, P.SPI_MAX_HZ

    def select(self, t_ns: int) -> None: ...

    def deselect(self, t_ns: int) -> None: ...

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        return bytes(len(tx))

    def take_notes(self) -> list:
        return []


def harness(polls: int) -> tuple[float, int]:
    """The driver, the port and the clock on a do-nothing device, no trace."""
    clock = VirtualClock()
    spi = VirtualSpiDev(_Nothing(), clock, None)
    spi.open(0, 0)
    driver = ADNS3080Driver(spi, clock)
    c0 = time.process_time()
    for _ in range(polls):
        clock.sleep_ns(POLL_NS - 100_000)
        driver.burst()
    return time.process_time() - c0, polls


def best(repeat: int, fn: Callable[..., tuple[float, int]], *args: object) -> float:
    """The best (least) CPU microseconds per poll of ``repeat`` runs."""
    return min(cpu / polls * 1e6 for cpu, polls in (fn(*args) for _ in range(repeat)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each row, the best kept (default 3)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        exact_path, fast_path = Path(tmp) / "exact.jsonl", Path(tmp) / "fast.jsonl"
        rows = {
            "exact, trace written": best(args.repeat, driven, True, exact_path),
            "fast, trace written": best(args.repeat, driven, False, fast_path),
            "fast, no trace": best(args.repeat, driven, False, None),
            "exact model alone": best(args.repeat, model_alone, True),
            "fast model alone": best(args.repeat, model_alone, False),
        }
        _, polls = driven(False, None)
        rows["driver + port + clock on a do-nothing device"] = best(args.repeat, harness, polls)
        same = exact_path.read_bytes() == fast_path.read_bytes()
    load = os.getloadavg()[0]
    print(f"mouse polling: Motion_Burst every 4 ms, {MOVES} moves of the arena tour, {polls} polls; load {load:.1f}")
    for label, us in rows.items():
        print(f"  {label:46s} {us:6.1f} us CPU per poll")
    print(
        f"  fast / exact: x{rows['exact, trace written'] / rows['fast, trace written']:.2f} with the trace, "
        f"model alone x{rows['exact model alone'] / rows['fast model alone']:.2f}; "
        f"the trace writer's share of a fast poll {1 - rows['fast, no trace'] / rows['fast, trace written']:.0%}; "
        f"traces byte-identical: {'yes' if same else 'NO'}"
    )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
