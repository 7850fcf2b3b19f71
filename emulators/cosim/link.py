"""The robot's link: the TCP/IP stack device between the firmware and the base station.

On the robot (docs/firmware.md, "Wiring") the firmware's link output is a bit-banged
9600 8N1 line on P3.4 into the device's serial input; the device's serial output (what the
base station sends) is tied to the 8051's RXD with the SRF02's Tx (both are quiet unless
spoken to). The device bridges that serial line to one TCP connection; the base station is
its client. Here the device is `LinkDevice`: it decodes the P3.4 level timeline with the
project's bit-level UART receiver, traces the bytes (port ``link``), and sends them to the
connected client over a real TCP socket on 127.0.0.1. What the client sends is put on the
RXD line (the SRF02 endpoint's line, driver ``link``) at the virtual time it was sent.

`VirtualTcpPort` is the base station's end: a pyserial-like port over a real TCP socket
whose reads wait in *virtual* time (the clock runs the co-simulation until the device has
delivered a byte, then the byte is read from the socket). Both ends live in one process
and thread, so which bytes a read returns never depends on the host's scheduling.
"""

from __future__ import annotations

import functools
import socket
from typing import Any

from emulators.clock import VirtualClock
from emulators.ports.serial_port import SerialEndpoint
from emulators.trace import Trace
from protocol.uart import LineConfig, UartReceiver

LINK_LINE = LineConfig(9600, 8, "N", 1)


class LinkDevice:
    """The TCP/IP stack device (see the module docstring)."""

    def __init__(self, clock: VirtualClock, trace: Trace | None, rxd: SerialEndpoint | None) -> None:
        self.clock, self.trace, self.rxd = clock, trace, rxd
        self._rx = UartReceiver(LINK_LINE)
        self._level = 1
        self.delivered = 0
        self.received: list[tuple[int, bytes]] = []
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(1)
        self.address = self._server.getsockname()
        self._conn: socket.socket | None = None
        self._backlog = bytearray()

    # --- the firmware's side -------------------------------------------------------------
    def pin(self, t_ns: int, level: int) -> None:
        """The link Tx pin (P3.4) at ``t_ns``."""
        if level != self._level:
            self._level = level
            self._rx.feed([(t_ns, level)])

    def poll(self, t_ns: int) -> None:
        for item in self._rx.decode(t_ns):
            data = bytes([item.value])
            if self.trace is not None:
                fields: dict[str, Any] = {
                    "dir": "host>dev",
                    "data": data,
                    "line": LINK_LINE.describe(),
                    "src": "firmware",
                }
                if not item.ok:
                    fields["why"] = "framing error on the link"
                self.trace.emit(item.t_ns, "link", "serial", **fields)
            self.received.append((item.t_ns, data))
            # s51 runs ahead of the clock: the base station gets the byte when the clock is at
            # its stop bit, not before the firmware sent it
            self.clock.call_at(item.t_ns, functools.partial(self._to_client, data))

    def next_deadline(self) -> int | None:
        return self._rx.next_decision_ns()

    def _to_client(self, data: bytes) -> None:
        self._backlog += data
        self.delivered += len(data)
        if self._conn is not None:
            self._conn.sendall(bytes(self._backlog))
            self._backlog.clear()

    # --- the base station's side ---------------------------------------------------------
    def accept(self, timeout_s: float = 5.0) -> None:
        self._server.settimeout(timeout_s)
        self._conn, _ = self._server.accept()
        self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self._backlog:
            self._conn.sendall(bytes(self._backlog))
            self._backlog.clear()

    def from_client(self, n: int) -> None:
        """The client sent ``n`` bytes: take them off the socket and put them on RXD now."""
        assert self._conn is not None
        data = b""
        self._conn.settimeout(5.0)
        while len(data) < n:
            chunk = self._conn.recv(n - len(data))
            if not chunk:
                break
            data += chunk
        if self.rxd is not None and data:
            # +1 ns: the line has committed its level up to now inclusive (SerialEndpoint.service)
            self.rxd.line.device_write(self.clock.now_ns() + 1, data, driver="link")
            self.rxd.service()

    def close(self) -> None:
        for s in (self._conn, self._server):
            if s is not None:
                s.close()


class VirtualTcpPort:
    """The base station's TCP connection to the link device, read in virtual time."""

    def __init__(self, device: LinkDevice, clock: VirtualClock, timeout: float = 1.0) -> None:
        self.device, self.clock, self.timeout = device, clock, timeout
        self.sock = socket.create_connection(device.address, timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        device.accept()
        self._read = 0  # bytes taken off the socket so far

    def write(self, data: bytes) -> int:
        self.sock.sendall(bytes(data))
        self.device.from_client(len(data))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        deadline = self.clock.now_ns() + int(self.timeout * 1e9)
        self.clock.advance_until(lambda: self.device.delivered - self._read >= size, deadline)
        n = min(size, self.device.delivered - self._read)
        out = b""
        while len(out) < n:
            out += self.sock.recv(n - len(out))
        self._read += len(out)
        return out

    def close(self) -> None:
        self.sock.close()
