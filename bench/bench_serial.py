"""pty bridge in real time, side by side with a plain socat pty pair (the baseline, measured in
the same run): command-to-reply latency of auto-send-back ranging (0x54) against the SRF02's
65-70 ms window, and the spacing of the two reply bytes against 1.146 ms (one 9600 8N2 frame).

Everything is measured on the host side, in a separate pyserial process, with
CLOCK_MONOTONIC (one clock for every process), by two host clients, each against the bridge and
against socat in the same run:

- blocking: pyserial ``read(1)`` twice, as a host program does. Each byte's time is when its
  read() returns, so the client's own wake-up from the kernel's sleep is in every gap; it is
  measured separately (from the writer's write into the pty to the read returning) and is not
  the bridge's pacing.
- spinning: the fd non-blocking and read in a loop, each byte stamped the moment a read first
  returns it. That is what the pty delivers (the writer's timing plus the kernel's pty flip
  buffer / line discipline work), without a wake-up. It sleeps 60 ms after the command (no reply
  can come before the 65 ms ranging, SRF02-TIMING) and spins from there; a reply already there
  when it starts spinning is counted as early and left out. On this 2-core machine the spinning
  client holds one core and the bridge's clock thread spins the last part before each byte
  (emulators/ports/pty_bridge.py) on the other, so other jobs running skew this row most: with
  both cores taken, the kernel's pty work (a kworker) and the bridge's clock thread wait for one.
  So between reads it calls sched_yield (no sleep: on an idle core it returns at once), which
  gives its core to them: at load 6.4-6.9, 31-56 % within +-5 % against 18-29 % for a spin
  without it, in the same runs (both bytes in one read: 13-25 against 38-50 of 100).

With socat the "device" is this script: it waits for the command, sleeps the same 65 ms
window and writes the two bytes one frame apart, spinning to each byte's time, anchored to the
schedule as the bridge does (so the writer-side spacing is alike and the rows compare the two
paths through the kernel: the bridge's one pty against socat's two ptys and its relay).
One more socat row has the device reply 2 ms after the command instead of 65: the blocking
client's first byte then comes after a short sleep, not a long one, which shows how much of the
first byte's later wake-up (and so of the gaps' shortfall) is the host's own long sleep.

Every row prints the gaps' p50/p95/p99, the share within +-5 % and +-10 % of one frame, the
writer-side spacing and, per reply byte, the time from the write into the pty to the client
seeing it (the blocking client's wake-up; the spinning client's: the kernel's delivery). The
bridge's rows add its writes against their scheduled times and the spin left at each of its
wake-ups (the byte's arrival at the host's UART, `PACE_LEAD_NS` before the byte's time; the
pacing's own, `SPIN_NS` before): what the bridge's pacing itself does. Then, per client, the
ratio bridge/socat.
"""

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from typing import SupportsIndex

from emulators.clock import RealClock
from emulators.ports.pty_bridge import PtyBridge
from emulators.rig import build_rig
from emulators.trace import Trace

N = 100
FRAME_MS = 11 / 9600 * 1000  # one 9600 8N2 frame
CLIENTS = ("blocking", "spinning")
HOST = textwrap.dedent("""
    import json, os, serial, sys, time
    p = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.5)
    spin = sys.argv[3] == "spinning"
    fd = p.fileno()
    out = {"lat": [], "gaps": [], "reads": [], "early": 0, "together": 0}

    def spin_read(t0):
        time.sleep(0.060)  # no reply before the 65 ms ranging
        got, first = [], True
        while len(got) < 2 and time.monotonic_ns() - t0 < 500_000_000:
            try:
                chunk = os.read(fd, 2 - len(got))  # VMIN 0, VTIME 0: b"" when nothing is there
            except BlockingIOError:
                chunk = b""
            t = time.monotonic_ns()
            if not chunk:
                first = False
                os.sched_yield()  # never sleeps: gives the core to whatever else is runnable
                continue
            if first:
                return None  # already there when the spin began: its time is unknown
            got += [t] * len(chunk)
        return got if len(got) == 2 else []

    for _ in range(int(sys.argv[2])):
        p.reset_input_buffer()
        p.write(bytes([0x00, 0x54])); p.flush()
        t0 = time.monotonic_ns()  # the write has left the host's buffer
        if spin:  # pyserial opened the fd O_NONBLOCK: a read never sleeps
            got = spin_read(t0)
            if got is None:
                out["early"] += 1
                out["reads"].append(None)
                time.sleep(0.02)
                continue
        else:
            b1 = p.read(1); t1 = time.monotonic_ns()
            b2 = p.read(1); t2 = time.monotonic_ns()
            got = [t1, t2] if len(b1 + b2) == 2 else []
        out["reads"].append(got or None)  # one entry a ranging, so the writer's times line up
        if got:
            t1, t2 = got
            out["together"] += t1 == t2
            out["lat"].append((t2 - t0) / 1e6); out["gaps"].append((t2 - t1) / 1e6)
        time.sleep(0.005)
    print(json.dumps(out))
""")


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


def share(xs, tol):
    return sum(abs(g - FRAME_MS) <= tol * FRAME_MS for g in xs) / len(xs) if xs else 0.0


def host(path: str, client: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", HOST, path, str(N), client], capture_output=True, text=True, timeout=180
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout)


class _Due(list[tuple[int, int]]):
    """The bridge's queue of (scheduled time, byte), noting each byte's time as it is taken to be written."""

    def __init__(self, due: list[int]) -> None:
        super().__init__()
        self.due = due

    def pop(self, i: SupportsIndex = -1) -> tuple[int, int]:
        item = super().pop(i)
        self.due.append(item[0])
        return item


def bridge_run() -> tuple[dict[str, tuple[dict, list[int]]], dict[str, dict[str, list[float]]]]:
    clock = RealClock()
    rig = build_rig(clock, Trace(keep=False), target_cm=100, options={"tic": False})
    bridge = PtyBridge(rig.serial_endpoints["srf02"])
    due: list[int] = []  # each reply byte's scheduled time (the clock's ns)
    bridge._pending = _Due(due)
    left: dict[str, list[float]] = {"arrival": [], "pacing": []}  # us before the next byte's time
    to_host, drain = bridge._to_host, bridge._drain
    in_arrival = [False]

    def timed_to_host(t_ns: int, data: bytes) -> None:  # the clock's wake-up for a byte's arrival
        in_arrival[0] = True
        try:
            to_host(t_ns, data)
        finally:
            in_arrival[0] = False

    def timed_drain() -> None:  # from the arrival, or the pacing's own wake-up SPIN_NS before the byte
        if bridge._pending:
            left["arrival" if in_arrival[0] else "pacing"].append((bridge._pending[0][0] - clock.now_ns()) / 1e3)
        drain()

    bridge._to_host, bridge._drain = timed_to_host, timed_drain  # type: ignore[method-assign]
    bridge.start()
    written: list[int] = []  # when each reply byte went into the pty (CLOCK_MONOTONIC)
    write_now = bridge._write_now

    def timed_write(data: bytes) -> None:
        written.append(time.monotonic_ns())  # the call's start: the write's return includes waking the reader
        write_now(data)

    bridge._write_now = timed_write  # type: ignore[method-assign]
    assert bridge.path is not None
    try:
        runs, late = {}, {}
        for client in CLIENTS:
            written.clear()
            due.clear()
            for v in left.values():
                v.clear()
            r = host(bridge.path, client)
            runs[client] = (r, list(written))
            late[client] = {k: list(v) for k, v in left.items()}
            late[client]["write"] = [(w - clock._epoch - d) / 1e3 for w, d in zip(written, due)]
        return runs, late
    finally:
        bridge.close()
        clock.close()


def socat_device(fd: int, written: list[int], stop: threading.Event, reply_after_ns: int) -> None:
    """The baseline's device: the command, 65 ms (the ranging), two bytes one frame apart (spun, anchored)."""
    frame_ns = round(FRAME_MS * 1e6)
    while not stop.is_set():
        got = b""
        while len(got) < 2:
            try:
                chunk = os.read(fd, 2 - len(got))
            except OSError:
                return
            if not chunk:
                return
            got += chunk
        t = time.monotonic_ns() + reply_after_ns
        for byte in (0x00, 0x64):
            while time.monotonic_ns() < t - 150_000:
                time.sleep(0.0001)
            while time.monotonic_ns() < t:
                pass
            written.append(time.monotonic_ns())
            os.write(fd, bytes((byte,)))
            t += frame_ns


def socat_run(clients: tuple[str, ...] = CLIENTS, reply_after_ms: int = 65) -> dict[str, tuple[dict, list[int]]]:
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
        stop = threading.Event()
        th = threading.Thread(target=socat_device, args=(fd, written, stop, reply_after_ms * 1_000_000), daemon=True)
        th.start()
        runs = {}
        try:
            for client in clients:
                written.clear()
                r = host(b, client)
                runs[client] = (r, list(written))
        finally:
            stop.set()
            os.close(fd)
        return runs
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        shutil.rmtree(tmp, ignore_errors=True)


def report(label: str, r: dict, written: list[int], bridge: dict[str, list[float]] | None = None) -> dict:
    lat, gaps = r["lat"], r["gaps"]
    wake: list[list[float]] = [[], []]  # the writer wrote two bytes a ranging: line them up when nothing was lost
    if len(written) == 2 * len(r["reads"]):
        for i, got in enumerate(r["reads"]):
            for k, (t, w) in enumerate(zip(got or (), written[2 * i : 2 * i + 2])):
                wake[k].append((t - w) / 1e6)
    pairs = [(y - x) / 1e6 for x, y in zip(written[::2], written[1::2])]
    row = {"lat": statistics.median(lat), "within5": share(gaps, 0.05), "within10": share(gaps, 0.10)}
    row["p99dev"] = pct([abs(g - FRAME_MS) for g in gaps], 0.99)
    print(f"{label}: {len(lat)}/{N} rangings" + (f" ({r['early']} early, left out)" if r["early"] else ""))
    print(f"  command-to-reply (last byte) ms: p50 {row['lat']:.2f}  p99 {pct(lat, 0.99):.2f}  max {max(lat):.2f}")
    print(
        f"  host-side reply byte gap ms: p50 {pct(gaps, 0.5):.3f}  p95 {pct(gaps, 0.95):.3f}  "
        f"p99 {pct(gaps, 0.99):.3f}  min {min(gaps):.3f}  max {max(gaps):.3f};  "
        f"within +-5% of {FRAME_MS:.3f} ms: {row['within5']:.0%}  +-10%: {row['within10']:.0%}"
        + (f";  both bytes in one read: {r['together']}" if r["together"] else "")
    )
    print(
        f"  writer-side spacing ms: p50 {pct(pairs, 0.5):.3f}  min {min(pairs):.3f}  max {max(pairs):.3f}  "
        f"(within +-5%: {share(pairs, 0.05):.0%})"
    )
    for k, seen in enumerate(wake):
        if seen:
            print(
                f"  write into the pty -> byte {k + 1} seen by the client ms: p50 {pct(seen, 0.5):.3f}  "
                f"p95 {pct(seen, 0.95):.3f}  p99 {pct(seen, 0.99):.3f}  max {max(seen):.3f}"
            )
    if bridge:
        for kind, xs in (("at the arrival", bridge["arrival"]), ("at the pacing wake-up", bridge["pacing"])):
            if xs:
                print(
                    f"  time left to spin {kind} us: p50 {pct(xs, 0.5):.0f}  p5 {pct(xs, 0.05):.0f}  "
                    f"min {min(xs):.0f}  (none left: {sum(x < 0 for x in xs)}/{len(xs)})"
                )
        late = bridge["write"]
        print(
            f"  bridge's write vs its schedule us: p50 {pct(late, 0.5):+.1f}  p95 {pct(late, 0.95):+.1f}  "
            f"p99 {pct(late, 0.99):+.1f}  max {max(late):+.1f}  (more than 5% of a frame late: "
            f"{sum(x > 0.05 * FRAME_MS * 1e3 for x in late)}/{len(late)})"
        )
    return row


def ratio(a: float, b: float) -> str:
    return f"x{a / b:.2f}" if b else "x-"


def main() -> int:
    print(f"load average {os.getloadavg()[0]:.2f} (other jobs running inflate every real-time figure)")
    runs, late = bridge_run()
    bridge = {c: report(f"pty bridge, {c} client (emulated SRF02, 100 cm)", *v, late[c]) for c, v in runs.items()}
    if shutil.which("socat") is None:
        print("socat not installed (apt-get install socat): no baseline")
        return 0
    base = {c: report(f"baseline: socat pty pair, {c} client", *v) for c, v in socat_run().items()}
    # the same with a reply 2 ms after the command: how much of the first byte's late wake-up is
    # the host having slept through the 65 ms ranging (not comparable to the SRF02's latency)
    short = socat_run(("blocking",), reply_after_ms=2)["blocking"]
    report("baseline: socat pty pair, blocking client, the device replying 2 ms after the command", *short)
    for c in CLIENTS:
        br, so = bridge[c], base[c]
        print(
            f"bridge/socat, {c} client: latency {br['lat']:.2f} vs {so['lat']:.2f} ms ({ratio(br['lat'], so['lat'])}); "
            f"within +-5% {br['within5']:.0%} vs {so['within5']:.0%} ({ratio(br['within5'], so['within5'])}); "
            f"+-10% {br['within10']:.0%} vs {so['within10']:.0%} ({ratio(br['within10'], so['within10'])}); "
            f"p99 |gap - frame| {br['p99dev']:.3f} vs {so['p99dev']:.3f} ms ({ratio(br['p99dev'], so['p99dev'])})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
