"""The shim server under abuse (issue 11): a connection limit, request and idle timeouts,
payloads read as they arrive, peer credentials (SO_PEERCRED), LINE / RELEASE only for the
peer's own pid, a killed program's line report dropped with its connection, and a
tcsetattr the kernel refuses never reported. Every wait here is bounded."""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import pytest

from emulators.ports.shim_server import (
    IDLE_TIMEOUT_NS,
    MAX_CONNECTIONS,
    REQUEST_TIMEOUT_NS,
    ShimServer,
    peer_allowed,
)
from emulators.trace import Trace
from protocol import shim_wire as wire
from shim_support import HEADING_DEG, PTY_TARGET_CM, bearing_byte, pty_served, python, run, serve, shim_lib

__all__ = ["pty_served", "shim_lib"]

READ_BEARING = textwrap.dedent("""
    import sys, time
    from smbus2 import SMBus
    pause = float(sys.argv[1]) if len(sys.argv) > 1 else 0.0
    with SMBus(1) as bus:
        a = bus.read_byte_data(0x60, 1)
        time.sleep(pause)
        b = bus.read_byte_data(0x60, 1)
    print(a, b)
""")
TRY_BEARING = textwrap.dedent("""
    from smbus2 import SMBus
    try:
        SMBus(1)
        print("opened")
    except OSError as exc:
        print("errno", exc.errno)
""")

S = 1_000_000_000  # ns a second


@pytest.fixture
def served_i2c(shim_lib):
    s = serve(pace=False)
    try:
        yield s
    finally:
        s.stop()


def raw(server: ShimServer, timeout: float = 5.0) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout)
    sock.connect(server.socket_path)
    return sock


def ask(sock: socket.socket, op: int, payload: bytes, version: int = 1) -> int:
    sock.sendall(wire.encode_request(op, payload, version=version))
    head = b""
    while len(head) < wire.REP.size:
        chunk = sock.recv(wire.REP.size - len(head))
        assert chunk, "the server closed the connection"
        head += chunk
    _, _, _, status, length = wire.decode_reply_header(head)
    while length:
        length -= len(sock.recv(length))
    return status


def closed_within(sock: socket.socket, limit_s: float) -> float:
    """Seconds until the server closes sock (EOF or reset); fails after limit_s."""
    t0 = time.monotonic()
    sock.settimeout(limit_s)
    try:
        while sock.recv(4096):
            pass
    except ConnectionResetError:
        pass
    except TimeoutError:
        pytest.fail(f"the connection was still open after {limit_s} s")
    return time.monotonic() - t0


def wait_for(cond, limit_s: float = 5.0) -> bool:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_the_documented_defaults():
    assert (MAX_CONNECTIONS, REQUEST_TIMEOUT_NS, IDLE_TIMEOUT_NS, wire.MAX_REQUEST) == (64, 5 * S, 30 * S, 1 << 20)
    assert peer_allowed(1000, 1000) and peer_allowed(0, 1000) and not peer_allowed(1001, 1000)


# --- connections ---------------------------------------------------------------------------


def test_connections_over_the_limit_are_refused_at_once_and_the_server_keeps_serving(served_i2c):
    server = served_i2c.server
    server.max_connections = 8
    held = [raw(server) for _ in range(8)]
    try:
        for sock in held:  # each holds an open /dev/i2c-1, as a quiet program does
            assert ask(sock, wire.OP_OPEN, wire.encode_open(wire.KIND_I2C, os.getpid(), "/dev/i2c-1")) == 0
        assert server.connections == 8
        extra = raw(server)
        assert closed_within(extra, 2.0) < 1.0  # closed at once, before anything was read
        extra.close()
        # a shim program while the server is full: EIO at once, never a wait
        t0 = time.monotonic()
        assert python(served_i2c.env, TRY_BEARING).stdout.split() == ["errno", str(errno.EIO)]
        assert time.monotonic() - t0 < 10
        assert server.refused["limit"] >= 2
        assert not [e for e in served_i2c.trace.events or [] if e["kind"] != "i2c"]  # nothing traced
    finally:
        for sock in held:
            sock.close()
    assert wait_for(lambda: server.connections == 0)
    byte = bearing_byte(HEADING_DEG)
    assert python(served_i2c.env, READ_BEARING).stdout.split() == [str(byte), str(byte)]


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to connect as another user")
def test_a_client_of_another_user_is_refused(served_i2c):
    server = served_i2c.server
    os.chmod(os.path.dirname(server.socket_path), 0o755)
    os.chmod(server.socket_path, 0o777)
    code = textwrap.dedent(f"""
        import socket, struct
        s = socket.socket(socket.AF_UNIX); s.settimeout(5); s.connect({server.socket_path!r})
        payload = bytes([1, 0, 0, 0]) + struct.pack("<I", 1) + b"/dev/i2c-1"
        try:
            s.sendall(struct.pack("<2sBBII", b"SH", 1, 1, 1, len(payload)) + payload)
            print("answer" if s.recv(16) else "closed")
        except (BrokenPipeError, ConnectionResetError):
            print("closed")
    """)
    proc = subprocess.run(
        ["/usr/bin/python3", "-c", code], user=65534, capture_output=True, text=True, timeout=20, cwd="/"
    )
    assert proc.stdout.strip() == "closed", proc.stderr
    assert server.refused.get("uid") == 1
    assert server.connections == 0


# --- timeouts and sizes ----------------------------------------------------------------------


def test_a_half_sent_header_is_closed_after_the_request_timeout_while_others_are_served(served_i2c):
    server = served_i2c.server
    server.request_timeout_ns = S // 2
    stalled = raw(server)
    stalled.sendall(b"SH\x01")  # half a header, then nothing
    big = raw(server)  # a 1 MiB payload announced, 10 bytes sent
    big.sendall(wire.REQ.pack(wire.MAGIC, 1, wire.OP_OPEN, 1, wire.MAX_REQUEST) + bytes(10))
    byte = bearing_byte(HEADING_DEG)
    assert python(served_i2c.env, READ_BEARING).stdout.split() == [str(byte), str(byte)]
    closed_within(stalled, 5.0)
    closed_within(big, 5.0)
    over = raw(server)
    over.sendall(wire.REQ.pack(wire.MAGIC, 1, wire.OP_OPEN, 1, wire.MAX_REQUEST + 1))
    assert closed_within(over, 2.0) < 1.0  # over the cap: closed before any payload is read
    for sock in (stalled, big, over):
        sock.close()
    assert server.refused["timeout"] == 2 and server.refused["protocol"] == 1


def test_a_request_slower_than_the_timeout_is_cut_but_one_inside_it_is_served(served_i2c):
    server = served_i2c.server
    server.request_timeout_ns = S
    with raw(server) as sock:
        req = wire.encode_request(wire.OP_OPEN, wire.encode_open(wire.KIND_I2C, os.getpid(), "/dev/i2c-1"))
        sock.sendall(req[:5])
        time.sleep(0.3)  # in pieces, but whole within the timeout
        sock.sendall(req[5:])
        assert ask(sock, wire.OP_I2C, wire.encode_i2c([wire.I2CWireMsg(0x60, True, 1)])) == 0
        t0 = time.monotonic()
        sock.sendall(req[:3])
        closed_within(sock, 5.0)
        assert 0.8 < time.monotonic() - t0 < 4.0


def test_an_idle_connection_that_holds_nothing_is_closed_but_an_open_device_is_not(served_i2c):
    server = served_i2c.server
    server.idle_timeout_ns = S // 2
    connecting = time.monotonic()
    silent = raw(server)  # connects and never sends
    unserved = raw(server)  # its OPEN failed: holds nothing
    assert ask(unserved, wire.OP_OPEN, wire.encode_open(wire.KIND_I2C, os.getpid(), "/dev/i2c-7")) == errno.ENOENT
    quiet = raw(server)  # holds /dev/i2c-1 open and says nothing for 3 idle timeouts
    assert ask(quiet, wire.OP_OPEN, wire.encode_open(wire.KIND_I2C, os.getpid(), "/dev/i2c-1")) == 0
    closed_within(silent, 5.0)
    # idle since it connected, so not before the timeout from then (measured from the connect
    # call, which the server's accept can only follow); the set-up above may take long under load
    assert 0.5 <= time.monotonic() - connecting < 4.0
    closed_within(unserved, 5.0)
    time.sleep(1.5)
    assert ask(quiet, wire.OP_I2C, wire.encode_i2c([wire.I2CWireMsg(0x60, True, 1)])) == 0
    # an unmodified program that keeps /dev/i2c-1 open and is quiet for longer than the idle timeout
    byte = bearing_byte(HEADING_DEG)
    assert run(served_i2c.env, [sys.executable, "-c", READ_BEARING, "1.5"]).stdout.split() == [str(byte), str(byte)]
    for sock in (silent, unserved, quiet):
        sock.close()
    assert server.refused["idle"] == 2


# --- serial line reports -------------------------------------------------------------------------

TARGET_CM = PTY_TARGET_CM
# pyserial at the given settings, then ranging commands: 0x51 (cm), 70 ms, 0x5E, two bytes back
RANGER = textwrap.dedent("""
    import serial, sys, time
    path, baud, bits, parity, stop, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], \\
        int(sys.argv[5]), int(sys.argv[6])
    p = serial.Serial(path, baudrate=baud, bytesize=bits, parity=parity, stopbits=stop, timeout=0.5)
    for _ in range(n):
        p.write(bytes([0x00, 0x51])); time.sleep(0.07); p.write(bytes([0x00, 0x5E]))
        print(p.read(2).hex(), flush=True)
    if n == 0:
        print("ready", flush=True)
        time.sleep(60)
""")
# tcsetattr with 7E2 that glibc refuses (EINVAL: no such optional_actions), then ranging on the same fd
REFUSED = textwrap.dedent("""
    import serial, sys, termios, time
    p = serial.Serial(sys.argv[1], baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0.5)
    attrs = termios.tcgetattr(p.fd)
    attrs[2] = (attrs[2] & ~termios.CSIZE) | termios.CS7 | termios.PARENB | termios.CSTOPB
    for when in (99, termios.TCSANOW):  # 99: glibc's EINVAL; TCSANOW: glibc's EINVAL where the pty dropped PARENB
        try:
            termios.tcsetattr(p.fd, when, attrs)
            print("accepted")
        except termios.error as exc:
            print("errno", exc.args[0])
        if when == termios.TCSANOW:
            attrs[2] = (attrs[2] & ~(termios.CSIZE | termios.PARENB)) | termios.CS8
            termios.tcsetattr(p.fd, termios.TCSADRAIN, attrs)  # back to 8N2, reported
    for _ in range(3):
        p.write(bytes([0x00, 0x51])); time.sleep(0.07); p.write(bytes([0x00, 0x5E]))
        print(p.read(2).hex(), flush=True)
""")


def expected_cm(target_cm: float) -> int:
    return int((2 * target_cm / 100 / 343.2 * 1e6) // 58)


def ranges(stdout: str) -> list[int | None]:
    out: list[int | None] = []
    for line in stdout.split():
        if len(line) == 4:
            out.append(int(line, 16))
        elif not line.isalpha() and not line.isdigit():
            out.append(None)
    return out


def good(values: list[int | None]) -> int:
    return sum(v is not None and abs(v - expected_cm(TARGET_CM)) <= 1 for v in values)


def plain_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("SONARHIL_") and k != "LD_PRELOAD"}


def shim_lines(trace: Trace) -> list[dict]:
    return [e for e in trace.events if e["kind"] == "line" and e.get("source") == "shim"]


def start_holder(env: dict[str, str], path: str, bits: int, parity: str, stop: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", RANGER, path, "9600", str(bits), parity, str(stop), "0"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline() if proc.stdout else ""  # the program prints ready once it is set
        assert line.strip() == "ready", proc.stderr.read() if proc.stderr else ""
    except BaseException:
        proc.kill()
        proc.wait(timeout=10)
        raise
    return proc


def test_a_killed_programs_line_report_is_dropped_and_a_plain_8n2_client_ranges(pty_served):
    bridge, server, trace = pty_served
    holder = start_holder(server.client_env(), bridge.path, 7, "E", 2)
    try:
        assert bridge.host_source == "shim"  # 7E2: a pty keeps 9600 and CSTOPB, so the report is in force
        assert any((e["bits"], e["parity"], e["stop"]) == (7, "E", 2) for e in shim_lines(trace))
        holder.send_signal(signal.SIGKILL)  # no close, no RELEASE
        holder.wait(timeout=10)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=10)
    assert wait_for(lambda: bridge.host_source == "termios")  # its connection closed: report dropped
    out = subprocess.run(
        [sys.executable, "-c", RANGER, bridge.path, "9600", "8", "N", "2", "3"],
        env=plain_env(),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert good(ranges(out.stdout)) == 3, out.stdout + out.stderr


def test_a_tcsetattr_the_kernel_refuses_leaves_no_report(pty_served):
    bridge, server, trace = pty_served
    out = subprocess.run(
        [sys.executable, "-c", REFUSED, bridge.path],
        env=server.client_env(),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    words = out.stdout.split()
    assert words[:2] == ["errno", str(errno.EINVAL)]
    sevens = [e for e in shim_lines(trace) if e["bits"] == 7]
    if words[2] == "accepted":  # this libc / kernel took 7E2 on the pty: reported, then 8N2 again
        assert len(sevens) == 1
    else:  # refused (glibc checks the pty kept PARENB and CSIZE): never reported
        assert words[2:4] == ["errno", str(errno.EINVAL)] and not sevens
    assert good(ranges(out.stdout)) == 3, out.stdout  # the program ranges at what the kernel has: 8N2


def test_line_and_release_for_another_pid_are_refused(pty_served):
    bridge, server, trace = pty_served
    other = 1  # not this process
    line = wire.LINE_HEAD.pack(other, 0o4275, 9600, 9600, 0, 1, 0, 0) + bridge.path.encode()
    for version in (2, 3):
        with raw(server) as sock:
            assert ask(sock, wire.OP_LINE, line, version=version) == errno.EPERM
    assert bridge._shim is None and not shim_lines(trace)
    holder = start_holder(server.client_env(), bridge.path, 7, "E", 2)
    try:
        with raw(server) as sock:  # forge the holder's RELEASE
            release = wire.RELEASE_HEAD.pack(holder.pid) + bridge.path.encode()
            assert ask(sock, wire.OP_RELEASE, release, version=3) == errno.EPERM
        assert bridge.host_source == "shim"  # the holder's report stands
    finally:
        holder.kill()
        holder.wait(timeout=10)


def test_a_forked_child_reports_on_its_own_connection(pty_served):
    bridge, server, trace = pty_served
    code = textwrap.dedent("""
        import fcntl, os, struct, sys, termios
        fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
        attrs = termios.tcgetattr(fd)
        attrs[2] = (attrs[2] & ~(termios.CSIZE | termios.PARENB)) | termios.CS8 | termios.CSTOPB
        termios.tcsetattr(fd, termios.TCSANOW, attrs)  # the parent's report: its held connection
        pid = os.fork()
        if pid == 0:
            TCGETS2, TCSETS2 = 0x802C542A, 0x402C542B  # a bare ioctl: glibc's pty check is not in the way
            buf = bytearray(fcntl.ioctl(fd, TCGETS2, bytes(44)))
            cflag = struct.unpack_from("I", buf, 8)[0]
            struct.pack_into("I", buf, 8, (cflag & ~termios.CSIZE) | termios.CS7 | termios.PARENB)
            fcntl.ioctl(fd, TCSETS2, bytes(buf))  # the child's report, for the child's own pid
            os._exit(0)
        os.waitpid(pid, 0)
        print(os.getpid(), pid)
        os.close(fd)
    """)
    out = run(server.client_env(), [sys.executable, "-c", code, bridge.path]).stdout.split()
    parent, child = int(out[0]), int(out[1])
    seen = {(e["bits"], e["parity"], e["stop"]) for e in shim_lines(trace)}
    assert {(8, "N", 2), (7, "E", 2)} <= seen, seen  # both taken: each from its own pid's connection
    assert parent != child
    assert wait_for(lambda: bridge.host_source == "termios")
    assert wait_for(lambda: server.connections == 0)  # the report connections went with their processes
