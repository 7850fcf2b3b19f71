"""Host-stamped serial writes under CPU load: a correct SRF02 driver (ranging, 70 ms, get range)
through a real pty, TRIALS times with the shim (its write()s stamped at the call, wire v4) and
TRIALS times as a plain pty client (stamped when the bridge thread reads them), with HOGS busy
processes competing for the CPUs. Prints, for each, how often the trace shows less than the
65 ms between the two commands (docs/devices/srf02.md SRF02-TIMING-2: a rule finding, and the
model ignores the get-range), how often the reply was missing, and the spread of the traced gap
less the program's own.

    .venv/bin/python bench/bench_serial_stamps.py [TRIALS] [HOGS]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import textwrap

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from emulators.clock import RealClock
from emulators.ports.pty_bridge import PtyBridge
from emulators.ports.shim_server import ShimServer, build_library
from emulators.rig import build_rig
from emulators.trace import Trace

DRIVER = textwrap.dedent("""
    import serial, sys, time
    p = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.5)
    t1 = time.monotonic_ns(); p.write(bytes([0x00, 0x51]))
    time.sleep(0.07)
    t2 = time.monotonic_ns(); p.write(bytes([0x00, 0x5E]))
    print(t2 - t1, len(p.read(2)))
""")
HOG = "while True: pass"


def trial(env: dict[str, str], bridge: PtyBridge, trace: Trace) -> tuple[int, int, bool]:
    n = len(trace.events)
    out = subprocess.run(
        [sys.executable, "-c", DRIVER, bridge.path], env=env, capture_output=True, text=True, timeout=60, check=True
    ).stdout.split()
    own_gap, got = int(out[0]), int(out[1])
    writes = [e["t_ns"] for e in trace.events[n:] if e["kind"] == "serial" and e["dir"] == "host>dev"]
    return writes[1] - writes[0], own_gap, got == 2


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    hogs = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    build_library()
    clock, trace = RealClock(), Trace(keep=True)
    rig = build_rig(clock, trace, options={"tic": False, "cmps03": False, "adns3080": False})
    bridge = PtyBridge(rig.serial_endpoints["srf02"])
    bridge.start()
    server = ShimServer(serial={bridge.path: bridge}, clock=clock, trace=trace).start()
    shim_env = server.client_env()
    plain = {k: v for k, v in os.environ.items() if not k.startswith("SONARHIL_") and k != "LD_PRELOAD"}
    procs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
    try:
        results: dict[str, list[tuple[int, int, bool]]] = {"shim (stamped)": [], "plain pty": []}
        for _ in range(trials):  # interleaved, so both see the same load
            results["shim (stamped)"].append(trial(shim_env, bridge, trace))
            results["plain pty"].append(trial(plain, bridge, trace))
    finally:
        for p in procs:
            p.kill()
        server.stop()
        bridge.close()
        clock.close()
    print(f"{trials} trials each, {hogs} CPU hogs, {os.cpu_count()} CPUs; a correct driver waiting 70 ms")
    for name, rows in results.items():
        short = sum(gap < 65_000_000 for gap, _, _ in rows)
        missing = sum(not ok for _, _, ok in rows)
        err = [(gap - own) / 1e6 for gap, own, _ in rows]
        print(
            f"{name:15}: traced gap < 65 ms in {short}/{trials}, reply missing {missing}/{trials}; "
            f"traced - own gap: median {statistics.median(err):+.2f} ms, min {min(err):+.2f}, max {max(err):+.2f}"
        )


if __name__ == "__main__":
    main()
