"""Firmware in the loop: co-simulation speed and trace size (docs/firmware.md, README note).

Runs the reference firmware (firmware/build/sonar.ihx, `make firmware`) under s51 against
paper-fig3: boot, then two sweeps. Prints simulated seconds per wall second for the sweeps,
console exchanges a sweep, and trace bytes a sweep.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from emulators.cosim.session import FirmwareSession
from emulators.world.scenario import load_scenario

IHX = Path(__file__).resolve().parents[1] / "firmware" / "build" / "sonar.ihx"


def main() -> None:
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
        size = trace.stat().st_size - size0
    print(f"2 sweeps: {sim:.2f} s simulated in {wall:.1f} s wall = {sim / wall:.3f} simulated s per wall s")
    print(f"{exchanges / 2:.0f} s51 console exchanges a sweep, {wall / exchanges * 1e3:.0f} ms wall each")
    print(f"trace: {size / 2 / 1000:.1f} KB a sweep")


if __name__ == "__main__":
    main()
