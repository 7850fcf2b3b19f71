"""End to end in real time: a separate process with plain pyserial on the pty bridge; `sonarhil serve`."""

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from emulators.clock import RealClock
from emulators.ports.pty_bridge import FINE_SLACK_NS, PtyBridge
from emulators.rig import build_rig
from emulators.trace import Trace
from protocol.trace import read_trace

# How long the client waits between the ranging command and "get range". A plain pty client's
# bytes are stamped when the bridge's thread reads them (docs/serial.md "Host-stamped writes"),
# so on a loaded machine the gap the SRF02 sees is the client's own less the difference of two
# read latencies: measured down to 50.72 ms short (bench/bench_serial_stamps.py, load average
# about 7, docs/serial.md), and under 2-core CPU load in this suite 6 ms short of a 70 ms wait,
# which fails the 65 ms window (SRF02-TIMING-1, SRF02-TIMING-2). These tests check line settings
# and reopening, not that window (virtual time checks it exactly: tests/test_srf02_serial.py),
# so the client waits the 65 ms window plus a 435 ms scheduling allowance, over 8 times the
# worst error measured; a longer wait is still a correct host (the part stays ready).
WAIT_S = 0.5
# a read returns as soon as its 2 bytes are in: the timeout is only a deadline, paid in full
# only where no valid reply comes (19200 baud). The reply is due 2.3 ms after the command
# (SRF02-SER-1); 2 s allows the bridge's pacing thread to run late by far more than the tens of
# ms measured under load
READ_TIMEOUT_S = 2.0
CLIENT = textwrap.dedent(f"""
    import serial, sys, time
    path, baud, bits, parity, stop = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
    p = serial.Serial(path, baudrate=baud, bytesize=bits, parity=parity, stopbits=stop, timeout={READ_TIMEOUT_S})
    p.write(bytes([0x00, 0x51])); time.sleep({WAIT_S}); p.write(bytes([0x00, 0x5E]))
    r = p.read(2)
    print(r.hex())
    p.close()
""")


def client(path, baud=9600, bits=8, parity="N", stop=2):
    out = subprocess.run(
        [sys.executable, "-c", CLIENT, path, str(baud), str(bits), parity, str(stop)],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert out.returncode == 0, out.stderr
    reply = bytes.fromhex(out.stdout.strip())
    return (reply[0] << 8 | reply[1]) if len(reply) == 2 else None


@pytest.fixture
def bridge():
    clock = RealClock()
    trace = Trace()
    rig = build_rig(clock, trace, target_cm=142, options={"tic": False})
    b = PtyBridge(rig.serial_endpoints["srf02"])
    b.start()
    yield b, trace
    b.close()
    clock.close()


def near(value, cm=142):
    return value is not None and abs(value - cm) <= 2


def test_pyserial_process_reads_a_range_at_9600_8n2_and_again_after_reopen(bridge):
    # docs/devices/uart.md UART-PTY-1, UART-PTY-5, UART-DEC-3
    b, trace = bridge
    assert near(client(b.path))
    assert near(client(b.path))  # the host closed and reopened the port
    assert not [e for e in trace.events if e["kind"] == "violation"]


def _timer_slack_ns(native_id: int) -> int:
    with open(f"/proc/{native_id}/timerslack_ns") as f:
        return int(f.read())


def test_the_clock_thread_that_paces_replies_gets_a_1ns_timer_slack_and_no_other_thread_does(bridge):
    # emulators/ports/pty_bridge.py fine_timer_slack: the pacing's wake-ups are the clock thread's
    b, _trace = bridge
    before = _timer_slack_ns(threading.get_native_id())
    fd = os.open(b.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, bytes([0x00, 0x5D]))  # software version: one reply byte, paced by the bridge
        ready, _, _ = select.select([fd], [], [], 10)
        assert ready and len(os.read(fd, 1)) == 1
    finally:
        os.close(fd)
    clock_thread = b.endpoint.clock._thread
    assert clock_thread is not None and clock_thread.native_id is not None
    assert _timer_slack_ns(clock_thread.native_id) == FINE_SLACK_NS
    assert _timer_slack_ns(threading.get_native_id()) == before != FINE_SLACK_NS


def test_a_reply_byte_handed_over_by_a_host_write_leaves_the_writing_threads_timer_slack(bridge):
    # The bridge's reader thread makes the host's writes (endpoint.host_write, set_host): one
    # that comes before the clock thread's wake-up for an arrived byte hands that byte to the
    # bridge itself; the writer's thread is not the clock's and keeps its slack (rev15 review).
    b, _trace = bridge
    before = _timer_slack_ns(threading.get_native_id())
    ep = b.endpoint
    with ep.lock:  # the clock thread's wake-up for the arrival waits here
        ep.line.device_write(ep.clock.now_ns(), bytes([0x05]))
        time.sleep(0.005)  # the byte (one 8N2 frame, ~1.15 ms) has arrived
        scheduled = b._last_target
        ep.host_write(b"")  # as the reader thread does: the arrived byte is handed over now
        assert b._last_target > scheduled  # handed to the bridge on this thread, not the clock's
    assert _timer_slack_ns(threading.get_native_id()) == before != FINE_SLACK_NS


def test_19200_gets_no_valid_range_and_the_trace_says_why(bridge):
    # docs/devices/uart.md UART-PTY-1, UART-RX-3
    b, trace = bridge
    assert not near(client(b.path, baud=19200))
    assert any(e["kind"] == "line" and e.get("baud") == 19200 for e in trace.events)
    assert any(e["kind"] == "violation" and "19200" in e["why"] for e in trace.events)


def test_7e1_the_kernel_hides_data_bits_and_parity_on_a_pty(bridge):
    """Linux ptys force CS8 and clear PARENB (pty_set_termios): the bridge can only see 8N1.

    The 7E1 corruption itself is tested through the pyserial URL (tests/test_serial_line.py);
    here the trace records what the bridge could see: 1 stop bit instead of 2, data bits 8."""
    # docs/devices/uart.md UART-PTY-2
    b, trace = bridge
    client(b.path, bits=7, parity="E", stop=1)
    lines = [e for e in trace.events if e["kind"] == "line" and e.get("why") == "changed"]
    assert any(e["stop"] == 1 and e["bits"] == 8 and e["parity"] == "N" for e in lines)


def test_a_host_that_never_reads_loses_bytes_visibly_and_the_bridge_survives(bridge):
    # docs/devices/uart.md UART-PTY-5, UART-DEC-3
    b, trace = bridge
    fd = os.open(b.path, os.O_RDWR | os.O_NOCTTY)
    try:
        # a host that never reads: fill the pty's input buffer (~64 KiB would take a minute of
        # device output at 9600 baud, so the test stuffs it through the master first)
        deadline = time.monotonic() + 10
        while not b.lost_bytes and time.monotonic() < deadline:
            with b.endpoint.lock:
                while True:
                    try:
                        os.write(b.master, b"\xaa" * 4096)
                    except BlockingIOError:
                        break
            os.write(fd, bytes([0x00, 0x5D, 0x00, 0x5D]))  # two version requests: replies have no room
            time.sleep(0.02)
    finally:
        os.close(fd)
    assert b.lost_bytes > 0
    assert any(e["kind"] == "fault" and "not reading" in e["why"] for e in trace.events)
    assert near(client(b.path))


def test_serve_prints_endpoints_ready_and_exits_0_on_sigterm(tmp_path):
    trace_path = tmp_path / "serve.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sonarhil", "serve", "--target-cm", "88", "--trace", str(trace_path), "--seed", "3"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        lines = []
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, "serve ended before ready"
            lines.append(json.loads(line))
            if lines[-1] == {"ready": True}:
                break
        serial_eps = [d for d in lines if d.get("bus") == "serial"]
        srf = next(d for d in serial_eps if d["device"] == "srf02")
        assert srf["line"] == "9600 8N2" and srf["addresses"] == [0] and os.path.exists(srf["path"])
        assert all({"device", "bus", "path", "line", "addresses"} <= set(d) for d in serial_eps)
        assert near(client(srf["path"]), 88)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    tf = read_trace(trace_path)
    assert not tf.torn_tail and tf.header["seed"] == 3
    assert any(e["kind"] == "serial" and e["dir"] == "dev>host" for e in tf.events)


@pytest.mark.parametrize("value", ["nan", "-1"])
def test_serve_rejects_a_bad_target_before_serving(value):
    out = subprocess.run(
        [sys.executable, "-m", "sonarhil", "serve", "--target-cm", value], capture_output=True, text=True, timeout=20
    )
    assert out.returncode == 2 and "target_cm" in out.stderr and out.stdout == ""


def test_a_bridge_that_fails_says_so_in_the_trace_instead_of_dying_silently(bridge, capsys):
    b, trace = bridge

    def broken(data):
        raise RuntimeError("model exploded")

    b.endpoint.host_write = broken
    fd = os.open(b.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"\x00\x51")
        deadline = time.monotonic() + 10
        while not [e for e in trace.events if e["kind"] == "fault"] and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        os.close(fd)
    faults = [e for e in trace.events if e["kind"] == "fault"]
    assert faults and "model exploded" in faults[0]["why"]
    # the bridge notes the fault, then prints the traceback and its thread ends: wait for the end
    b._thread.join(timeout=10)
    assert not b._thread.is_alive()
    assert "model exploded" in capsys.readouterr().err
