"""Host-stamped serial writes (wire version 4, WRITE): under the shim a program's write() on a
served pty reaches the line model at the CLOCK_MONOTONIC time of the call, so a late bridge or
server thread (CPU load) no longer shortens the wait a correct driver kept.

The lateness is injected (the first delivery of the host's bytes held back 50 ms, as a loaded
machine holds back the thread that reads them), so the tests are exact and never timing-flaky;
the figures under real CPU load are bench/bench_serial_stamps.py's (docs/serial.md).
"""

from __future__ import annotations

import errno
import os
import socket
import struct
import subprocess
import sys
import textwrap
import time

from conformance.rules import check_trace
from protocol import shim_wire as wire
from shim_support import pty_served, shim_lib

__all__ = ["pty_served", "shim_lib"]

LATE_NS = 50_000_000
# a correct serial SRF02 driver: ranging (0x51), wait 70 ms (> the 65 ms of SRF02-TIMING-2),
# get range (0x5E); prints CLOCK_MONOTONIC just before each write and the reply
DRIVER = textwrap.dedent("""
    import serial, sys, time
    p = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.5)
    t1 = time.monotonic_ns(); p.write(bytes([0x00, 0x51]))
    time.sleep(0.07)
    t2 = time.monotonic_ns(); p.write(bytes([0x00, 0x5E]))
    print(t1, t2, "reply:" + p.read(2).hex())
    p.close()
""")


def hold_back_first_delivery(bridge) -> None:
    """The first bytes the host wrote reach the endpoint LATE_NS late (a thread that was not
    scheduled); later ones at once."""
    inner, calls = bridge.endpoint.host_write, []

    def late(data, t_ns=None):
        calls.append(len(data))
        if len(calls) == 1:
            time.sleep(LATE_NS / 1e9)
        return inner(data, t_ns)

    bridge.endpoint.host_write = late


def run_driver(env, path):
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, path], env=env, capture_output=True, text=True, timeout=30, check=True
    )
    t1, t2, reply = proc.stdout.split()
    return int(t1), int(t2), bytes.fromhex(reply.removeprefix("reply:"))


def host_writes(events):
    return [e for e in events if e["kind"] == "serial" and e["dir"] == "host>dev" and e["port"] == "srf02"]


def srf02_findings(events):
    return [f for f in check_trace(events) if f.port == "srf02"]


def test_a_correct_driver_waiting_70ms_is_not_flagged_under_the_shim_when_its_bytes_arrive_late(pty_served):
    """docs/devices/srf02.md SRF02-TIMING-2: with host stamps the wait is the program's own
    (>= 70 ms) although its command reached the model 50 ms late; the model answers."""
    bridge, server, trace = pty_served
    hold_back_first_delivery(bridge)
    t1, t2, reply = run_driver(server.client_env(), bridge.path)
    writes = host_writes(trace.events)
    assert [e["data"] for e in writes] == ["0051", "005e"]
    # the clock's epoch on CLOCK_MONOTONIC, bracketed by two reads (a preemption between
    # them widens the bracket instead of shifting the answer)
    before = time.monotonic_ns()
    now = bridge.endpoint.clock.now_ns()
    after = time.monotonic_ns()
    epoch_lo, epoch_hi = before - now, after - now
    # the trace's times are the program's write() calls (the shim stamps before it sends)
    for write, t_host in ((writes[0], t1), (writes[1], t2)):
        assert write["t_ns"] - (t_host - epoch_hi) >= 0
        assert write["t_ns"] - (t_host - epoch_lo) < 2_000_000
    assert writes[1]["t_ns"] - writes[0]["t_ns"] >= 70_000_000
    assert len(reply) == 2 and bridge.stamped_bytes == 4
    assert not srf02_findings(trace.events)
    assert not [e for e in trace.events if e["kind"] == "ignored"]


def test_without_the_shim_the_same_lateness_shortens_the_wait_and_is_flagged(pty_served):
    """The control: a plain pty client's bytes are stamped when the bridge reads them, so the
    50 ms lateness leaves 20 ms between the commands: the get-range is inside the 65 ms
    (SRF02-TIMING-2), the model ignores it and the rules flag it."""
    bridge, _server, trace = pty_served
    hold_back_first_delivery(bridge)
    plain = {k: v for k, v in os.environ.items() if not k.startswith("SONARHIL_") and k != "LD_PRELOAD"}
    _t1, _t2, reply = run_driver(plain, bridge.path)
    writes = host_writes(trace.events)
    assert writes[1]["t_ns"] - writes[0]["t_ns"] < 65_000_000
    assert reply == b"" and bridge.stamped_bytes == 0
    assert srf02_findings(trace.events)


def ask(server, version, op, payload):
    head, rep = wire.REQ, wire.REP
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(5)
        s.connect(server.socket_path)
        s.sendall(head.pack(b"SH", version, op, 9, len(payload)) + payload)
        data = b""
        while len(data) < rep.size:
            chunk = s.recv(rep.size - len(data))
            assert chunk
            data += chunk
        return rep.unpack(data)[4]


def test_write_requests_on_the_wire(pty_served):
    """WRITE is version 4 only (ENOSYS before), for the peer's own pid (EPERM), for a served
    pty (ENOENT); a good one puts the bytes on the line at the stamp, converted to the rig's clock."""
    bridge, server, trace = pty_served
    me, path = os.getpid(), bridge.path
    stamp = time.monotonic_ns() - 30_000_000  # written 30 ms ago
    assert ask(server, 3, wire.OP_WRITE, wire.encode_write(me, path, stamp, b"\x00\x5d")) == errno.ENOSYS
    assert ask(server, 4, wire.OP_WRITE, wire.encode_write(me + 1, path, stamp, b"\x00\x5d")) == errno.EPERM
    assert ask(server, 4, wire.OP_WRITE, wire.encode_write(me, "/dev/pts/999", stamp, b"\x00\x5d")) == errno.ENOENT
    assert ask(server, 4, wire.OP_WRITE, struct.pack("<IHHQ", me, 0, 0, stamp)) == errno.EINVAL
    assert not host_writes(trace.events)
    assert ask(server, 4, wire.OP_WRITE, wire.encode_write(me, path, stamp, b"\x00\x5d")) == 0
    (ev,) = host_writes(trace.events)
    expected = stamp - (time.monotonic_ns() - bridge.endpoint.clock.now_ns())
    assert ev["data"] == "005d" and abs(ev["t_ns"] - expected) < 2_000_000


def test_a_stamp_from_the_future_is_taken_as_now(pty_served):
    bridge, server, trace = pty_served
    future = time.monotonic_ns() + 10_000_000_000
    assert ask(server, 4, wire.OP_WRITE, wire.encode_write(os.getpid(), bridge.path, future, b"\x00\x5d")) == 0
    (ev,) = host_writes(trace.events)
    assert ev["t_ns"] <= bridge.endpoint.clock.now_ns()


def test_an_older_server_that_refuses_write_gets_the_bytes_through_the_pty(pty_served):
    """A server of wire version 3 answers WRITE with EPROTONOSUPPORT: the shim writes the bytes
    into the pty as before (stamped when read), and the driver still gets its range."""
    bridge, server, trace = pty_served
    server._write = lambda conn, payload: (errno.EPROTONOSUPPORT, b"")
    _t1, _t2, reply = run_driver(server.client_env(), bridge.path)
    assert len(reply) == 2 and bridge.stamped_bytes == 0
    assert [e["data"] for e in host_writes(trace.events)] == ["0051", "005e"]


OPOST_CLIENT = textwrap.dedent("""
    import os, sys, termios, time
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
    attrs = termios.tcgetattr(fd)
    attrs[1] |= termios.OPOST | termios.ONLCR
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    os.write(fd, b"\\x00\\n")
    time.sleep(0.1)
    os.close(fd)
""")


def test_with_output_processing_on_the_kernel_gets_the_bytes(pty_served):
    """OPOST|ONLCR: the kernel turns the newline into CR LF, so the shim leaves the write to it."""
    bridge, server, trace = pty_served
    subprocess.run([sys.executable, "-c", OPOST_CLIENT, bridge.path], env=server.client_env(), timeout=30, check=True)
    deadline = time.monotonic() + 5
    while len("".join(e["data"] for e in host_writes(trace.events))) < 6 and time.monotonic() < deadline:
        time.sleep(0.01)  # the bridge's thread reads the pty
    assert bridge.stamped_bytes == 0
    assert "".join(e["data"] for e in host_writes(trace.events)) == "000d0a"


def test_a_longer_write_is_stamped_whole(pty_served):
    """300 bytes (more than the shim's stack buffer): one WRITE, all bytes on the line in order."""
    bridge, server, trace = pty_served
    data = bytes(range(256)) + bytes(44)
    client = (
        "import os, sys; fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY); "
        "print(os.write(fd, bytes.fromhex(sys.argv[2])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", client, bridge.path, data.hex()],
        env=server.client_env(),
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    assert out.stdout.strip() == "300" and bridge.stamped_bytes == 300
    assert "".join(e["data"] for e in host_writes(trace.events)) == data.hex()
