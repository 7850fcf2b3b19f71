"""The shim server against malformed, truncated and hostile requests: it answers what it can
with an errno, drops a connection that is not the protocol, and keeps serving other clients.
Clients' transactions on one bus take turns (none starts before the previous one is over)."""

from __future__ import annotations

import errno
import socket
import struct
import threading
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulators.buses.i2c import I2CBus, I2CMsg, transaction_ns
from emulators.clock import RealClock
from emulators.ports.shim_server import ShimServer
from emulators.trace import Trace
from examples_budget import examples

REQ = struct.Struct("<2sBBII")
REP = struct.Struct("<2sBBIiI")


class Echo:
    """An I2C device that ACKs and reads back a counter (taking ``slow_s`` of real time to
    answer, as a heavy model does)."""

    def __init__(self, slow_s: float = 0.0) -> None:
        self.n = 0
        self.slow_s = slow_s

    def ack_address(self, t_ns: int, read: bool) -> bool:
        return True

    def write(self, t_ns: int, data: bytes) -> None:
        pass

    def read(self, t_ns: int, length: int) -> bytes:
        self.n += 1
        if self.slow_s:
            time.sleep(self.slow_s)
        return bytes([self.n & 0xFF]) * length

    def take_notes(self) -> list:
        return []


def make_server(pace: bool = False, slow_s: float = 0.0) -> tuple[ShimServer, Trace, RealClock]:
    clock, trace = RealClock(), Trace(None)
    bus = I2CBus(trace, port="i2c")
    bus.attach(0x42, Echo(slow_s))
    server = ShimServer(i2c={"/dev/i2c-1": bus}, spi={}, clock=clock, trace=trace, pace=pace).start()
    return server, trace, clock


def connect(server: ShimServer) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(server.socket_path)
    return s


def ask(s: socket.socket, op: int, payload: bytes, version: int = 1, seq: int = 1) -> tuple[int, bytes]:
    s.sendall(REQ.pack(b"SH", version, op, seq, len(payload)) + payload)
    head = recv_exact(s, REP.size)
    magic, ver, rop, rseq, status, length = REP.unpack(head)
    assert (magic, ver, rop, rseq) == (b"SH", version, op | 0x80, seq)
    return status, recv_exact(s, length)


def recv_exact(s: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = s.recv(n - len(buf))
        assert chunk, "server closed the connection"
        buf += chunk
    return buf


OPEN_I2C = bytes([1, 0, 0, 0]) + struct.pack("<I", 1) + b"/dev/i2c-1"


def read_one(s: socket.socket) -> tuple[int, bytes]:
    return ask(s, 0x02, struct.pack("<HH", 1, 0) + struct.pack("<HHH", 0x42, 1, 1))


def dropped(s: socket.socket) -> bool:
    try:
        return s.recv(100) == b""
    except ConnectionResetError:  # closed with our bytes unread
        return True


def a_good_client_works(server: ShimServer) -> None:
    with connect(server) as s:
        assert ask(s, 0x01, OPEN_I2C)[0] == 0
        status, body = read_one(s)
        assert status == 0 and len(body) == 1


def test_malformed_requests_get_an_errno_and_the_server_stays_up():
    server, _, clock = make_server()
    try:
        with connect(server) as s:
            assert ask(s, 0x02, struct.pack("<HH", 1, 0))[0] == errno.EBADF  # I2C before OPEN
            assert ask(s, 0x01, b"")[0] == errno.EPROTO  # OPEN without its payload
            assert ask(s, 0x01, bytes([1, 0, 0, 0]) + struct.pack("<I", 1) + b"/dev/i2c-9")[0] == errno.ENOENT
            assert ask(s, 0x01, bytes([2, 0, 0, 0]) + struct.pack("<I", 1) + b"/dev/i2c-1")[0] == errno.ENOENT
            assert ask(s, 0x01, OPEN_I2C)[0] == 0
            # n = 5 messages announced, one (truncated) present
            assert ask(s, 0x02, struct.pack("<HH", 5, 0) + struct.pack("<HH", 0x42, 0))[0] == errno.EPROTO
            # a write message whose data is shorter than its len
            assert ask(s, 0x02, struct.pack("<HH", 1, 0) + struct.pack("<HHH", 0x42, 0, 9) + b"ab")[0] == errno.EPROTO
            assert ask(s, 0x02, b"")[0] == errno.EPROTO
            assert ask(s, 0x7F, b"xyz")[0] == errno.ENOSYS
            # and the same connection still serves a good transaction
            assert read_one(s)[0] == 0
        # not the protocol at all: dropped
        with connect(server) as s:
            s.sendall(b"GET / HTTP/1.0\r\n\r\n")
            assert dropped(s)
        # truncated header / truncated payload, then the client goes away
        for junk in (b"SH\x01", REQ.pack(b"SH", 1, 0x02, 1, 100) + b"\x01\x00"):
            with connect(server) as s:
                s.sendall(junk)
        # a length over the limit: dropped, nothing allocated
        with connect(server) as s:
            s.sendall(REQ.pack(b"SH", 1, 0x02, 1, 0xFFFFFFFF))
            assert dropped(s)
        a_good_client_works(server)
    finally:
        server.stop()
        clock.close()


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(op=st.integers(0, 255), version=st.sampled_from([1, 2]), payload=st.binary(max_size=64))
def test_any_payload_gets_a_well_formed_answer(op, version, payload):
    server, _, clock = make_server()
    try:
        with connect(server) as s:
            if op in (0x02, 0x03, 0x04):
                ask(s, 0x01, OPEN_I2C)
            status, _ = ask(s, op, payload, version=version, seq=7)
            assert status >= 0
        a_good_client_works(server)
    finally:
        server.stop()
        clock.close()


def test_clients_take_turns_on_one_bus():
    """Two clients hammering one paced bus: in the trace, each transaction starts when the
    one before it is over (start + transaction_ns of its messages)."""
    server, trace, clock = make_server(pace=True, slow_s=0.001)
    try:

        def client() -> None:
            with connect(server) as s:
                assert ask(s, 0x01, OPEN_I2C)[0] == 0
                for _ in range(30):
                    assert read_one(s)[0] == 0

        threads = [threading.Thread(target=client) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
        events = [e for e in trace.events if e["kind"] == "i2c"]
        assert len(events) == 90
        starts = [e["t_ns"] for e in events]
        assert starts == sorted(starts)
        gaps = [b - a for a, b in zip(starts, starts[1:])]
        wire = transaction_ns([I2CMsg(0x42, read=True, length=1)], 100_000)
        assert min(gaps) >= wire
    finally:
        server.stop()
        clock.close()


def test_serve_shim_on_a_serial_only_rig_leaves_no_server_running(tmp_path, monkeypatch):
    """A rig with nothing on I2C or SPI has no shim endpoint to print: serve_shim returns none
    and must not leave its accept thread and socket directory behind (nothing would stop them).
    The socket directories go to this test's own temporary directory: under pytest-xdist
    another worker's servers come and go in /tmp meanwhile."""
    import os
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    from emulators.ports.shim_server import serve_shim
    from emulators.rig import build_rig

    clock = RealClock()
    try:
        rig = build_rig(clock, Trace(None), options={"tic": False, "cmps03": False, "adns3080": False})
        before = {t.name for t in threading.enumerate()}
        dirs_before = set(os.listdir(tmp_path))
        assert serve_shim(rig) == []
        assert {t.name for t in threading.enumerate()} - before == set()
        assert set(os.listdir(tmp_path)) - dirs_before == set()
        rig.close()
    finally:
        clock.close()
