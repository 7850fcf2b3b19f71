"""The trace tools: VCD export speed, show/diff speed and memory, replay overhead, a sigrok sample.

1. A large trace: the four golden traces repeated (each copy shifted past the previous one) to
   about 40,000 events. Times `trace vcd` (events/s, edges/s), `trace show` and `trace diff`
   (events/s), and the peak Python memory of `show` on it and on a trace 4x the size (tracemalloc):
   the streaming claim is that the peak does not grow with the trace.
2. Replay overhead: `sonarhil exec --trace` runs tests/replay_program.py (the mapper's drivers on
   the SRF02 pty, the CMPS03 on /dev/i2c-1, the ADNS-3080 on /dev/spidev0.0) and records; `sonarhil
   trace replay` runs it against the recording. Wall time of each (best of 3) and the SRF02's
   reply latency (host command's start to the reply's start, from each trace): recorded vs
   replayed.
3. A decoded sigrok sample: the first annotations sigrok-cli's uart decoder prints for the VCD of
   traces/srf02-serial.jsonl.

    .venv/bin/python bench/bench_trace.py
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from contextlib import redirect_stdout
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from conformance.trace_vcd import export  # noqa: E402
from protocol.trace import dumps  # noqa: E402
from sonarhil import cli  # noqa: E402

GOLDEN = sorted((ROOT / "traces").glob("*.jsonl"))


def big_trace(path: Path, copies: int) -> int:
    """The golden traces ``copies`` times over, each copy after the previous one ends."""
    n = 0
    offset = 0
    with open(path, "w") as out:
        out.write(GOLDEN[0].read_text().splitlines()[0] + "\n")
        for _ in range(copies):
            for g in GOLDEN:
                last = 0
                for line in g.read_text().splitlines()[1:]:
                    ev = json.loads(line)
                    last = max(last, ev["t_ns"])
                    ev["t_ns"] += offset
                    out.write(dumps(ev) + "\n")
                    n += 1
                offset += last + 10_000_000
    return n


def quiet(argv: list[str]) -> float:
    """Run a sonarhil command with its output thrown away (not kept: the memory figure is show's own)."""
    t0 = time.perf_counter()
    with open(os.devnull, "w") as sink, redirect_stdout(sink):
        cli.main(argv)
    return time.perf_counter() - t0


def peak_show_kib(path: Path) -> float:
    tracemalloc.start()
    quiet(["trace", "show", str(path)])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1024


def part1(tmp: Path) -> None:
    path = tmp / "big.jsonl"
    n = big_trace(path, 60)
    t0 = time.perf_counter()
    with open(tmp / "big.vcd", "w") as f:
        plan = export(path, f)
    dt = time.perf_counter() - t0
    size = os.path.getsize(tmp / "big.vcd") / 1e6
    print(
        f"trace vcd: {n} events, {plan.edges} edges in {dt:.2f} s: {n / dt:,.0f} events/s, "
        f"{plan.edges / dt:,.0f} edges/s ({size:.1f} MB VCD; {plan.shifted} events shifted)"
    )
    dt = quiet(["trace", "show", str(path)])
    print(f"trace show: {n / dt:,.0f} events/s")
    dt = quiet(["trace", "diff", str(path), str(path)])
    print(f"trace diff (a trace with itself): {2 * n / dt:,.0f} events/s")
    big4 = tmp / "big4.jsonl"
    n4 = big_trace(big4, 240)
    print(
        f"trace show peak Python memory: {peak_show_kib(path):.0f} KiB on {n} events "
        f"({os.path.getsize(path) / 1e6:.1f} MB), {peak_show_kib(big4):.0f} KiB on {n4} events "
        f"({os.path.getsize(big4) / 1e6:.1f} MB)"
    )


def sonarhil(*args: str) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "sonarhil", *args], capture_output=True, text=True, timeout=120)
    return time.perf_counter() - t0, proc


def reply_latencies_us(path: Path) -> list[float]:
    out, last_host = [], None
    for line in path.read_text().splitlines()[1:]:
        ev = json.loads(line)
        if ev["kind"] != "serial" or ev["port"] != "srf02":
            continue
        if ev["dir"] == "host>dev":
            last_host = ev["t_ns"]
        elif last_host is not None:
            out.append((ev["t_ns"] - last_host) / 1000)
    return out


def part2(tmp: Path) -> None:
    program = [sys.executable, str(ROOT / "tests" / "replay_program.py"), "{srf02_tty}", "{i2c_bus}"]
    rec, rep = tmp / "rec.jsonl", tmp / "rep.jsonl"
    t_exec = min(sonarhil("exec", "--trace", str(rec), "--", *program)[0] for _ in range(3))
    runs = [sonarhil("trace", "replay", str(rec), "--trace", str(rep), "--", *program) for _ in range(3)]
    assert all(p.returncode == 0 for _, p in runs), runs[0][1].stderr
    t_rep = min(t for t, _ in runs)
    print(
        f"replay: exec (emulated devices) {t_exec:.2f} s, replay (recorded devices) {t_rep:.2f} s "
        f"wall for the whole program run (best of 3): ratio {t_rep / t_exec:.2f}"
    )
    a, b = reply_latencies_us(rec), reply_latencies_us(rep)
    print(
        f"SRF02 reply latency (command start to reply start), median: recorded {statistics.median(a):.0f} us, "
        f"replayed {statistics.median(b):.0f} us (+{statistics.median(b) - statistics.median(a):.0f} us); "
        f"max recorded {max(a):.0f} us, replayed {max(b):.0f} us"
    )


def part3(tmp: Path) -> None:
    sigrok = shutil.which("sigrok-cli")
    if sigrok is None:
        print("sigrok sample: sigrok-cli is not installed")
        return
    vcd = tmp / "s.vcd"
    with open(vcd, "w") as f:
        export(ROOT / "traces" / "srf02-serial.jsonl", f)
    out = subprocess.run(
        [
            sigrok,
            "-I",
            "vcd:downsample=100",
            "-i",
            str(vcd),
            "-P",
            "uart:rx=srf02_h2d:tx=srf02_d2h:baudrate=9600:stop_bits=2.0",
            "-A",
            "uart=rx-data:tx-data",
            "--protocol-decoder-samplenum",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    print("sigrok-cli uart decoder on the VCD of traces/srf02-serial.jsonl (samples at 10 MHz):")
    for line in out[:6]:
        print("   ", line)


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        part1(tmp)
        part2(tmp)
        part3(tmp)


if __name__ == "__main__":
    main()
