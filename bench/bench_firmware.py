"""Firmware in the loop: co-simulation speed and trace size (docs/firmware.md, README note).

Runs the reference firmware (firmware/build/sonar.ihx, `make firmware`) under s51 against
paper-fig3: boot, then two sweeps. Prints simulated seconds per wall second for the sweeps,
console exchanges a sweep, and trace bytes a sweep. ``--compare`` runs it again without
the idle-loop wake library (emulators/cosim/wake.py), the previous ~100 ms an exchange, and
prints the ratio (slow: ~45 s).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from emulators.cosim.session import FirmwareSession
from emulators.world.scenario import load_scenario

IHX = Path(__file__).resolve().parents[1] / "firmware" / "build" / "sonar.ihx"


def sweeps() -> float:
    """Boot, two sweeps; prints the figures and returns simulated s per wall s."""
    with tempfile.TemporaryDirectory() as tmp:
        trace = Path(tmp) / "fw.jsonl"
        with FirmwareSession(IHX, load_scenario("paper-fig3"), trace_path=trace, keep=False) as s:
            s.boot()
            size0, ex0, sim0, wall0 = trace.stat().st_size, s.cosim.sim.exchanges, s.clock.now_ns(), time.perf_counter()
            for _ in range(2):
                s.sweep()
            wall = time.perf_counter() - wall0
            sim = (s.clock.now_ns() - sim0) / 1e9
            exchanges = s.cosim.sim.exchanges - ex0
            fast = s.cosim.sim.fast_console
            late_ms = max(s.cosim.stats.rx_late_ns, default=0) / 1e6
        size = trace.stat().st_size - size0
    print(f"2 sweeps: {sim:.2f} s simulated in {wall:.1f} s wall = {sim / wall:.3f} simulated s per wall s")
    print(f"{exchanges / 2:.0f} s51 console exchanges a sweep, {wall / exchanges * 1e3:.2f} ms wall each (all costs)")
    print(f"s51 idle-loop wake library: {'on' if fast else 'off (no C compiler: ~100 ms an exchange)'}")
    print(f"bytes to the firmware: at most {late_ms:.2f} ms after their line time (rx_late_ns)")
    print(f"trace: {size / 2 / 1000:.1f} KB a sweep")
    return sim / wall


def main() -> None:
    fast = sweeps()
    if "--compare" in sys.argv[1:]:
        os.environ["SONARHIL_S51_WAKE"] = "0"
        slow = sweeps()
        print(f"with the wake library: {fast / slow:.1f}x faster")


if __name__ == "__main__":
    main()
