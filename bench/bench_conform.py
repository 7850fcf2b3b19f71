"""`sonarhil conform` wall time for a 10 s program: the rig's start, the run, the rules and
the readings check, against the same program under `sonarhil exec` (no judging).

The program is bench/conform_dut.py (a serial SRF02 + I2C CMPS03 reader printing ~12 readings
a second) in the default moving scene. Prints the wall times, the difference and the report's
counts. Measured for docs/conform.md:

    .venv/bin/python bench/bench_conform.py [SECONDS]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SONARHIL = [sys.executable, "-m", "sonarhil"]


def timed(cmd: list[str]) -> tuple[float, int]:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
    return time.monotonic() - t0, proc.returncode


def main() -> None:
    seconds = sys.argv[1] if len(sys.argv) > 1 else "10"
    dut = [sys.executable, os.path.join(HERE, "conform_dut.py"), "{srf02_tty}", "{i2c_dev}", seconds]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.jsonl")
        exec_s, _ = timed([*SONARHIL, "exec", "--scenario", "paper-fig3", "--", *dut])
        conform_s, status = timed([*SONARHIL, "conform", "--json", out, "--", *dut])
        with open(out, encoding="utf-8") as fh:
            summary = json.loads(fh.read().splitlines()[-1])["summary"]
    print(f"program: {seconds} s of bench/conform_dut.py (SRF02 serial + CMPS03 I2C, moving scene paper-fig3)")
    print(f"sonarhil exec    : {exec_s:6.2f} s wall")
    print(f"sonarhil conform : {conform_s:6.2f} s wall (exit {status}); {conform_s - exec_s:+.2f} s for judging")
    print(
        f"report: {summary['events']} events, {summary['readings']} readings, {summary['findings']} findings, "
        f"{summary['rules']} checks"
    )


if __name__ == "__main__":
    main()
