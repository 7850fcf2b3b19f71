"""pty bridge in real time, side by side with a plain socat pty pair (the baseline, measured in
the same run): command-to-reply latency of auto-send-back ranging (0x54) against the SRF02's
65-70 ms window, and the spacing of the two reply bytes against 1.146 ms (one 9600 8N2 frame).

Everything is measured on the host side, in a separate pyserial process, with
CLOCK_MONOTONIC (one clock for every process): the gap between the two reply bytes as the
host's read()s return them; the share of gaps within +-5 % of one frame; and, separately, the
client's own wake-up (from the bridge's write into the pty to the host's read returning),
which is in every host-side figure and is not the bridge's pacing. With socat the "device" is
this script: it waits for the command, sleeps the same 65 ms window and writes the two bytes
one frame apart, spinning to each byte's time, anchored to the schedule as the bridge does.
"""

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

from emulators.clock import RealClock
from emulators.ports.pty_bridge import PtyBridge
from emulators.rig import build_rig
from emulators.trace import Trace

N = 100
FRAME_MS = 11 / 9600 * 1000  # one 9600 8N2 frame
HOST = textwrap.dedent("""
    import json, serial, sys, time
    p = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.5)
    out = {"lat": [], "gaps": [], "reads": []}
    for _ in range(int(sys.argv[2])):
        p.reset_input_buffer()
        p.write(bytes([0x00, 0x54])); p.flush()
        t0 = time.monotonic_ns()  # the write has left the host's buffer
        b1 = p.read(1); t1 = time.monotonic_ns()
        b2 = p.read(1); t2 = time.monotonic_ns()
        if len(b1 + b2) == 2:
            out["lat"].append((t2 - t0) / 1e6); out["gaps"].append((t2 - t1) / 1e6); out["reads"] += [t1, t2]
        time.sleep(0.005)
    print(json.dumps(out))
""")


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


def host(path: str) -> dict:
    out = subprocess.run([sys.executable, "-c", HOST, path, str(N)], capture_output=True, text=True, timeout=180)
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout)


def bridge_run() -> tuple[dict, list[int]]:
    clock = RealClock()
    rig = build_rig(clock, Trace(keep=False), target_cm=100, options={"tic": False})
    bridge = PtyBridge(rig.serial_endpoints["srf02"])
    bridge.start()
    written: list[int] = []  # when each reply byte went into the pty
    write_now = bridge._write_now

    def timed_write(data: bytes) -> None:
        written.append(time.monotonic_ns())  # the call's start: the write's return includes waking the reader
        write_now(data)

    bridge._write_now = timed_write
    try:
        return host(bridge.path), written
    finally:
        bridge.close()
        clock.close()


def socat_run() -> tuple[dict, list[int]]:
    tmp = tempfile.mkdtemp()
    a, b = os.path.join(tmp, "dev"), os.path.join(tmp, "host")
    proc = subprocess.Popen(
        ["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"], stderr=subprocess.DEVNULL
    )
    try:
        for _ in range(200):
            if os.path.exists(a) and os.path.exists(b):
                break
            time.sleep(0.01)
        fd = os.open(a, os.O_RDWR | os.O_NOCTTY)
        written: list[int] = []
        import threading

        def device() -> None:
            frame_ns = round(FRAME_MS * 1e6)
            for _ in range(N):
                got = b""
                while len(got) < 2:
                    chunk = os.read(fd, 2 - len(got))
                    if not chunk:
                        return
                    got += chunk
                t = time.monotonic_ns() + 65_000_000
                for byte in (0x00, 0x64):
                    while time.monotonic_ns() < t - 150_000:
                        time.sleep(0.0001)
                    while time.monotonic_ns() < t:
                        pass
                    written.append(time.monotonic_ns())
                    os.write(fd, bytes((byte,)))
                    t += frame_ns

        th = threading.Thread(target=device, daemon=True)
        th.start()
        r = host(b)
        os.close(fd)
        return r, written
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        shutil.rmtree(tmp, ignore_errors=True)


def report(label: str, r: dict, written: list[int]) -> dict:
    lat, gaps = r["lat"], r["gaps"]
    wake = [(t - w) / 1e6 for t, w in zip(r["reads"], written)] if len(written) == len(r["reads"]) else []
    within = sum(abs(g - FRAME_MS) <= 0.05 * FRAME_MS for g in gaps) / len(gaps)
    pairs = [(y - x) / 1e6 for x, y in zip(written[::2], written[1::2])]
    print(f"{label}: {len(lat)}/{N} rangings")
    print(
        f"  command-to-reply (last byte) ms: median {statistics.median(lat):.2f}  p99 {pct(lat, 0.99):.2f}  "
        f"max {max(lat):.2f}"
    )
    print(
        f"  host-side reply byte gap ms: median {statistics.median(gaps):.3f}  p99 {pct(gaps, 0.99):.3f}  "
        f"min {min(gaps):.3f}  max {max(gaps):.3f};  within +-5% of {FRAME_MS:.3f} ms: {within:.0%}"
    )
    print(
        f"  writer-side spacing ms: median {statistics.median(pairs):.3f}  min {min(pairs):.3f}  "
        f"max {max(pairs):.3f}  (within +-5%: "
        f"{sum(abs(g - FRAME_MS) <= 0.05 * FRAME_MS for g in pairs) / len(pairs):.0%})"
    )
    if wake:
        print(
            f"  client wake-up (write into the pty -> read returns) ms: median {statistics.median(wake):.3f}  "
            f"p99 {pct(wake, 0.99):.3f}  max {max(wake):.3f}"
        )
    return {"lat": statistics.median(lat), "within": within, "wake": statistics.median(wake) if wake else None}


def main() -> int:
    print(f"load average {os.getloadavg()[0]:.1f} (other jobs running inflate every real-time figure)")
    bridge = report("pty bridge (emulated SRF02, 100 cm)", *bridge_run())
    if shutil.which("socat") is None:
        print("socat not installed (apt-get install socat): no baseline")
        return 0
    base = report("baseline: socat pty pair, this script as the device", *socat_run())
    print(
        f"bridge vs socat: latency {bridge['lat']:.2f} vs {base['lat']:.2f} ms (x{bridge['lat'] / base['lat']:.3f}); "
        f"gaps within +-5%: {bridge['within']:.0%} vs {base['within']:.0%}"
        + (f"; client wake-up {bridge['wake']:.3f} vs {base['wake']:.3f} ms" if bridge["wake"] and base["wake"] else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
