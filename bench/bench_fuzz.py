"""Fuzz campaign throughput (README, "Fuzzing"): external-DUT runs per minute and faults per
second (the careful SRF02 program of tests/, served in real time), virtual-time driver calls
per second under faults, and campaign throughput of the virtual-time self-check with 1
worker (in process) and 2 and 4 workers on a Dask LocalCluster, each against the 1-worker
figure. The machine has 2 cores: 4 workers there is the simulated cluster the issue asks
for, not a speed-up to expect.

Usage: python bench/bench_fuzz.py [--quick]
"""

from __future__ import annotations

import random
import sys
import tempfile
import time
from pathlib import Path

from conformance.fuzz_campaign import InProcess, run_campaign
from conformance.fuzz_cluster import DaskExampleDatabase, dask_executor
from conformance.fuzz_external import ExternalTarget
from conformance.fuzz_space import FuzzSpace, device_targets
from emulators.faults import SERIAL_FAULTS
from sonarhil.execute import expand
from sonarhil.fuzz_drivers import HARNESSES, TARGET_OF, DriverTarget

QUICK = "--quick" in sys.argv
CAREFUL = [sys.executable, str(Path(__file__).parent.parent / "tests" / "fuzz_dut_careful.py"), "{srf02_tty}"]


def external(seconds: float) -> None:
    target = ExternalTarget(tuple(CAREFUL), "srf02", expand)
    with tempfile.TemporaryDirectory() as work:
        result = run_campaign(
            target, FuzzSpace(device_targets("srf02")), InProcess(), work, seconds=seconds, chunk_runs=4
        )
    t = result.totals
    print(
        f"external DUT (careful SRF02 program, real time): {t.runs} runs in {t.seconds:.1f} s = "
        f"{t.runs * 60 / t.seconds:.0f} runs/min, {t.injected} faults = {t.injected / t.seconds:.1f} faults/s, "
        f"failures {t.failures}"
    )


def driver_calls(seconds_each: float) -> None:
    """Driver calls per second of virtual-time harnesses, 10 % of every applicable fault kind."""
    for name, harness_type in HARNESSES.items():
        calls = injected = 0
        start = time.perf_counter()
        seed = 0
        while time.perf_counter() - start < seconds_each:
            plan = {"seed": seed, **dict.fromkeys(harness_type.kinds, 0.1 / len(harness_type.kinds))}
            h = harness_type({TARGET_OF[name]: plan}, seed=seed)
            rng = random.Random(seed)
            for _ in range(50):
                h.call(rng.choice(harness_type.ops), rng.randrange(-1000, 1000))
            calls += h.calls
            injected += h.injected
            h.close()
            seed += 1
        wall = time.perf_counter() - start
        print(f"  {name:10s} {calls / wall:8.0f} calls/s under faults ({injected / wall:7.0f} faults/s)")


def campaigns(runs: int) -> None:
    target = DriverTarget("srf02")
    space = FuzzSpace({"srf02": SERIAL_FAULTS})
    rates = {}
    for workers in (1, 2, 4):
        with tempfile.TemporaryDirectory() as work:
            if workers == 1:
                result = run_campaign(target, space, InProcess(), work, runs=runs, chunk_runs=25)
            else:
                with dask_executor(workers=workers) as ex:
                    db = DaskExampleDatabase.create(ex.client, f"bench-{workers}")
                    result = run_campaign(
                        target, space, ex, work, runs=runs, chunk_runs=25, slots=ex.slots(), database=db
                    )
        t = result.totals
        rates[workers] = t.runs / t.seconds
        ratio = rates[workers] / rates[1]
        print(
            f"  {workers} worker(s): {t.runs} runs in {t.seconds:.1f} s = {rates[workers]:.1f} runs/s "
            f"({ratio:.2f} x 1 worker), {t.injected / t.seconds:.0f} faults/s"
        )


def main() -> int:
    print("bench_fuzz (measured with other jobs running, if any: see the load)")
    external(10.0 if QUICK else 60.0)
    print("virtual-time driver calls under faults (sonarhil/fuzz_drivers.py harnesses):")
    driver_calls(0.5 if QUICK else 3.0)
    print("campaign throughput, self-check of the serial SRF02 driver (30 calls a run), chunks of 25 runs:")
    campaigns(100 if QUICK else 400)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
