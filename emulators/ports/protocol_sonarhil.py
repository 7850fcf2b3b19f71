"""pyserial URL handler ``sonarhil://<endpoint>``: a driver's pyserial port on an emulated line.

    from emulators.ports import protocol_sonarhil
    protocol_sonarhil.install()                      # adds "emulators.ports" to
    protocol_sonarhil.register_endpoint("srf02", ep)  # serial.protocol_handler_packages
    port = serial.serial_for_url("sonarhil://srf02", baudrate=9600, stopbits=2, timeout=0.1)

Behind the port is a `SerialEndpoint`. With a `VirtualClock` the port runs in virtual
time: a blocking ``read`` advances the clock (``advance_until``) until its bytes have
arrived or its timeout has passed, so a driver runs unchanged and far faster than real
time. With a `RealClock` reads wait on the wall clock. Settings (baudrate, bytesize,
parity, stopbits) go through the same UART line model as the pty bridge: the host's
frames are put on the wire at its own byte time, so 19200 baud or 7E1 against the
SRF02's 9600 8N2 gives the device (and the host) what real UARTs would make of it.
Input processing is pyserial's raw mode (no INPCK: a character with a framing or parity
error arrives as received; a break reads 0x00).

``write`` returns once the bytes are in the "driver's buffer" (as on a real port: the wire
paces them); ``flush`` waits until the last frame has left. ``timeout=None`` in virtual
time reads until nothing more is scheduled (a real port would block forever); that case
is recorded as a ``violation``.
"""

from __future__ import annotations

import math
import threading
import urllib.parse
from typing import Any

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from emulators.buses.serial_line import RAW_INPUT
from emulators.clock import NS_PER_S, VirtualClock
from emulators.ports.serial_port import SerialEndpoint
from protocol.uart import LineConfig, LineConfigError

_ENDPOINTS: dict[str, SerialEndpoint] = {}
_LOCK = threading.Lock()
PACKAGE = "emulators.ports"


def register_endpoint(name: str, endpoint: SerialEndpoint) -> None:
    """Make ``sonarhil://<name>`` reach ``endpoint`` (replacing any earlier one)."""
    with _LOCK:
        _ENDPOINTS[name] = endpoint


def unregister_endpoint(name: str) -> None:
    with _LOCK:
        _ENDPOINTS.pop(name, None)


def registered() -> dict[str, SerialEndpoint]:
    with _LOCK:
        return dict(_ENDPOINTS)


def install() -> None:
    """Let `serial.serial_for_url` find this handler (idempotent)."""
    if PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(PACKAGE)


def line_config_of(port: SerialBase) -> LineConfig:
    """pyserial settings -> LineConfig (ValueError naming the field when unsupported)."""
    stop = port.stopbits
    return LineConfig(int(port.baudrate), int(port.bytesize), str(port.parity), 1.5 if stop == 1.5 else int(stop))


class Serial(SerialBase):
    """pyserial `SerialBase` over a registered `SerialEndpoint`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._ep: SerialEndpoint | None = None
        super().__init__(*args, **kwargs)

    # --- lifetime --------------------------------------------------------------------------
    def from_url(self, url: str) -> SerialEndpoint:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "sonarhil":
            raise SerialException(f"expected sonarhil://<endpoint>, got {url!r}")
        name = parts.netloc or parts.path.lstrip("/")
        with _LOCK:
            ep = _ENDPOINTS.get(name)
            known = sorted(_ENDPOINTS)
        if ep is None:
            raise SerialException(f"sonarhil://{name}: no such endpoint (registered: {known})")
        return ep

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self._ep = self.from_url(self.port)
        self.is_open = True
        try:
            self._reconfigure_port()
        except Exception:
            self.is_open = False
            raise
        self._ep.note("line", why="host opened the port", **line_config_of(self).as_dict())
        self.reset_input_buffer()

    def close(self) -> None:
        if self.is_open and self._ep is not None:
            self._ep.note("line", why="host closed the port")
        self.is_open = False

    def _reconfigure_port(self, force_update: bool = False) -> None:
        if self._ep is None or not self.is_open:
            return
        try:
            cfg = line_config_of(self)
        except LineConfigError as exc:
            raise ValueError(f"sonarhil: unsupported port settings: {exc}") from None
        self._ep.set_host(cfg, RAW_INPUT)

    # --- data ------------------------------------------------------------------------------
    def _endpoint(self) -> SerialEndpoint:
        if not self.is_open or self._ep is None:
            raise PortNotOpenError()
        return self._ep

    @property
    def in_waiting(self) -> int:
        ep = self._endpoint()
        ep.service()
        return len(ep.host_rx)

    @property
    def out_waiting(self) -> int:
        """Frames written but not yet completely on the wire (pyserial: bytes in the output buffer)."""
        ep = self._endpoint()
        left = ep.line.host_busy_until() - ep.clock.now_ns()
        frames = left / (ep.line.host.frame_bits * ep.line.host.bit_ns)
        return max(0, math.ceil(round(frames, 3)))  # frame ends are rounded to whole ns

    def read(self, size: int = 1) -> bytes:
        ep = self._endpoint()
        if size <= 0:
            return b""
        clock = ep.clock
        have = lambda: len(ep.host_rx) >= size  # noqa: E731
        ep.service()
        if self._timeout == 0:
            return ep.take_host_rx(size)
        if isinstance(clock, VirtualClock) and ep.lazy:
            return self._read_lazy(ep, clock, size)
        if isinstance(clock, VirtualClock):
            if self._timeout is None:
                while not have():
                    nxt = clock.next_event_ns()
                    if nxt is None and (quiet := clock.last_skipped_ns()) is not None:
                        clock.advance_to(quiet)  # another line's last frame end (a fast line)
                        ep.service()
                        continue
                    if nxt is None:
                        ep.note(
                            "violation",
                            why=f"read({size}) with timeout=None would block forever (got {len(ep.host_rx)} bytes)",
                        )
                        break
                    clock.advance_until(have, nxt)
            else:
                clock.advance_until(have, clock.now_ns() + round(self._timeout * NS_PER_S))
            return ep.take_host_rx(size)
        deadline = None if self._timeout is None else clock.now_ns() + round(self._timeout * NS_PER_S)
        with ep.data_ready:
            while not have() and self.is_open:
                left = None if deadline is None else (deadline - clock.now_ns()) / NS_PER_S
                if left is not None and left <= 0:
                    break
                ep.data_ready.wait(left)
            return ep.take_host_rx(size)

    def _read_lazy(self, ep: SerialEndpoint, clock: VirtualClock, size: int) -> bytes:
        """Virtual time on the line's fast path: straight to the instant the ``size``-th byte
        arrives (`SerialEndpoint.host_ready_ns`) or to the timeout, running only the events
        due before it; the same bytes at the same instant as waking at every arrival."""
        ready = lambda: ep.host_ready_ns(size)  # noqa: E731
        if self._timeout is None:
            while not clock.advance_to_ready(ready, None):  # nothing scheduled
                quiet = clock.last_skipped_ns()
                if quiet is None:
                    ep.note(
                        "violation",
                        why=f"read({size}) with timeout=None would block forever (got {len(ep.host_rx)} bytes)",
                    )
                    return ep.take_host_rx(size)
                clock.advance_to(quiet)  # the last frame end on a wire: the bit-level line's last wake-up
                ep.service()
        elif not clock.advance_to_ready(ready, clock.now_ns() + round(self._timeout * NS_PER_S)):
            return ep.take_host_rx(size)  # what arrived by the timeout
        ep.service()  # the wake-up at the arrival: hands it over and decides what is due with it
        return ep.take_host_rx(size)

    def read_until(self, expected: bytes = serial.LF, size: int | None = None) -> bytes:
        """pyserial's loop (a byte at a time until ``expected``, ``size`` bytes, a read that
        times out, or ``timeout`` spent), the time spent counted on the port's clock: pyserial
        counts it on the wall (`serial.serialutil.Timeout`), which in virtual time let a
        reply's bytes in for as long as the process was fast enough: not deterministic."""
        ep = self._endpoint()
        if not isinstance(ep.clock, VirtualClock):
            return bytes(super().read_until(expected, size))
        clock, timeout = ep.clock, self._timeout
        end = None if timeout is None else clock.now_ns() + round(timeout * NS_PER_S)
        line = bytearray()
        while True:
            c = self.read(1)
            if not c:
                break
            line += c
            if line[-len(expected) :] == expected or (size is not None and len(line) >= size):
                break
            if end is not None and clock.now_ns() >= end:
                break
        return bytes(line)

    def write(self, data: Any) -> int:
        ep = self._endpoint()
        data = to_bytes(data)
        if data:
            ep.host_write(data)
        return len(data)

    def flush(self) -> None:
        """Wait until every written frame has left the host's UART (tcdrain)."""
        ep = self._endpoint()
        end = ep.line.host_busy_until()
        now = ep.clock.now_ns()
        if end > now:
            ep.clock.sleep_ns(end - now)

    def reset_input_buffer(self) -> None:
        self._endpoint().clear_host_rx()

    def reset_output_buffer(self) -> None:
        self._endpoint()  # frames already on the wire cannot be recalled; nothing is buffered

    def send_break(self, duration: float = 0.25) -> None:
        ep = self._endpoint()
        end = ep.host_break(round(duration * NS_PER_S))
        now = ep.clock.now_ns()
        if end > now:
            ep.clock.sleep_ns(end - now)

    def _update_break_state(self) -> None:
        pass  # break_condition is served by send_break's timed break only

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        self._endpoint()
        return True

    @property
    def dsr(self) -> bool:
        self._endpoint()
        return True

    @property
    def ri(self) -> bool:
        self._endpoint()
        return False

    @property
    def cd(self) -> bool:
        self._endpoint()
        return True
