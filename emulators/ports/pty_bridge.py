"""A real pty in real time in front of a `SerialEndpoint` (the model behind a serial port).

`PtyBridge(endpoint).start()` creates a pty in raw mode with echo off and prints nothing
itself: ``bridge.path`` is the slave's path (e.g. /dev/pts/7) that a host program opens.
A reader thread waits on the master; every time the host writes, and every ``poll_ns``
(10 ms) in between, the bridge reads the slave's termios through the master (on Linux
``tcgetattr(master)`` returns the slave's settings; non-standard speeds via TCGETS2) and
gives them to the line model, so a host at 19200 baud or 7E1 talks to the SRF02's 9600 8N2
UART exactly as badly as it would on a wire. What the device sends reaches the pty at the
device's byte time, one character at a time, from the `RealClock`'s thread.

Decisions:
- The bridge keeps its own slave descriptor open, so the master never sees EIO when the
  host closes the port; the host can close and reopen it at will (pyserial flushes stale
  input on open). An EIO from the master is still treated as "no host", never as an error.
- Writes to the master are non-blocking. When the host does not read and the pty's input
  buffer is full, a real UART keeps sending and its bytes are lost: the bridge drops them
  and records one ``fault`` event (``why``: host not reading, buffer full) per run of lost
  bytes, with the count, plus an ``ignored`` with the dropped data.
- A Linux pty forces CS8 and clears PARENB on every tcsetattr (``pty_set_termios``), so
  termios alone shows a 7E1 host as 8N1. A program run with the LD_PRELOAD shim reports
  what it asked for (`shim_settings`, from ``emulators.ports.shim_server``) just before its
  tcsetattr / TCSETS* reaches the kernel. The bridge uses that report (``line`` event
  ``source`` "shim") for as long as the kernel's view agrees with it on everything a pty
  keeps (baud, CSTOPB, PARODD, CMSPAR); when the kernel's settings change without a report
  (another program without the shim) or the program closes the port (`shim_release`), it
  goes back to termios (``source`` "termios").
- Host-stamped writes: a program under the shim (wire version 4) sends its write()s on the pty
  to the shim server with the CLOCK_MONOTONIC time of the call, and the server hands them to
  `stamped_write`: the bytes go on the line at that time, not when this thread reads them.
  Bytes the program wrote around the shim (stdio's internal writes, a program without the shim)
  still come through the master and are stamped when read (docs/serial.md).
- Reply pacing (`_to_host`, `_drain`): each byte at its own scheduled time, anchored to the
  schedule, slept to `SPIN_NS` before it and spun the rest on the clock thread, whose timer
  slack the bridge sets to 1 ns the first time it paces a byte (`fine_timer_slack`: the
  default 50 us slack made every wake-up for a byte ~50 us later). No spin outside a reply.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import select
import struct
import sys
import termios
import threading
import traceback
import tty
from dataclasses import dataclass
from typing import Any

from emulators.buses.serial_line import HostInput
from emulators.clock import Handle, RealClock
from emulators.ports.serial_port import SerialEndpoint
from protocol.uart import LineConfig, LineConfigError

CMSPAR = getattr(termios, "CMSPAR", 0o10000000000)
BOTHER = getattr(termios, "BOTHER", 0o10000)
TCGETS2 = 0x802C542A  # Linux: _IOR('T', 0x2A, struct termios2)
SPIN_NS = 150_000  # reply pacing: the last stretch before a byte's time is spun, not slept
# reply pacing: each byte goes into the pty this long after the host's UART has it, so the
# clock thread's wake-up for it (late by tens of microseconds when idle) is absorbed and
# every byte, the first of a reply too, is spun to its time: gaps of exactly one frame
PACE_LEAD_NS = 300_000
PR_SET_TIMERSLACK = 29  # Linux prctl: how late the kernel may fire this thread's timers (default 50 us)
FINE_SLACK_NS = 1  # 0 would mean "back to the default"


def fine_timer_slack() -> bool:
    """Let the kernel fire the calling thread's timed waits on time rather than up to 50 us late
    (the default timer slack groups wake-ups to save power; it costs nothing else). The pacing's
    wake-ups are the clock thread's: its wake-up for a reply byte was ~80 us late (p50, ~90-110
    us p95) and is ~30 us (p95 ~50-60 us) with a 1 ns slack (2026-12-15, load 3-6), so more of
    the `SPIN_NS` before each byte is left to absorb a late wake-up. False where the call is not
    available (then the default slack is kept)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(FINE_SLACK_NS), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


_SPEEDS = {
    getattr(termios, f"B{b}"): b
    for b in (
        50,
        75,
        110,
        134,
        150,
        200,
        300,
        600,
        1200,
        1800,
        2400,
        4800,
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        576000,
        921600,
        1000000,
        1152000,
        1500000,
        2000000,
        2500000,
        3000000,
        3500000,
        4000000,
    )
    if hasattr(termios, f"B{b}")
}
_SIZES = {termios.CS5: 5, termios.CS6: 6, termios.CS7: 7, termios.CS8: 8}


def _custom_speed(fd: int) -> int | None:
    try:
        buf = fcntl.ioctl(fd, TCGETS2, bytes(44))
    except OSError:
        return None
    ispeed, ospeed = struct.unpack_from("II", buf, 36)
    return ospeed or ispeed or None


def termios_to_line(attrs: list[Any], fd: int | None = None) -> tuple[LineConfig, HostInput]:
    """A tcgetattr list -> (LineConfig, HostInput). Unknown speed codes use TCGETS2 on ``fd``."""
    iflag, _oflag, cflag, _lflag, ispeed, ospeed = attrs[:6]
    code = ospeed or ispeed
    baud = _SPEEDS.get(code)
    if baud is None and fd is not None:
        baud = _custom_speed(fd)
    if baud is None:
        raise LineConfigError(f"termios speed code {code:#o} is not a baud rate this bridge knows")
    # NB: a Linux pty forces CS8 and clears PARENB on every tcsetattr (pty_set_termios), so
    # through a pty the host's data bits and parity are not visible: they read as 8N.
    return cflag_to_line(cflag, baud), HostInput.from_iflag(iflag)


def cflag_to_line(cflag: int, baud: int) -> LineConfig:
    """c_cflag's CSIZE / PARENB / PARODD / CMSPAR / CSTOPB and a baud rate -> LineConfig."""
    bits = _SIZES[cflag & termios.CSIZE]
    if cflag & termios.PARENB:
        if cflag & CMSPAR:
            parity = "M" if cflag & termios.PARODD else "S"
        else:
            parity = "O" if cflag & termios.PARODD else "E"
    else:
        parity = "N"
    stop: float = (1.5 if bits == 5 else 2) if cflag & termios.CSTOPB else 1
    return LineConfig(baud, bits, parity, stop)


# what a pty keeps of c_cflag's line bits (CSIZE and PARENB are forced to CS8, no parity)
_KEPT = termios.CSTOPB | termios.PARODD | CMSPAR


@dataclass(frozen=True)
class ShimReport:
    """What a program under the shim asked tcsetattr / TCSETS* for (see `PtyBridge.shim_settings`)."""

    pid: int
    cflag: int
    baud: int
    config: LineConfig | None  # None: not a line this model can represent (then termios is used)
    why: str = ""

    def matches(self, kernel_cflag: int, kernel_baud: int) -> bool:
        """Whether the kernel's view of the slave is what this request leaves in a pty."""
        return self.baud == kernel_baud and (self.cflag & _KEPT) == (kernel_cflag & _KEPT)


class PtyBridge:
    def __init__(self, endpoint: SerialEndpoint, *, poll_ns: int = 10_000_000) -> None:
        self.endpoint = endpoint
        self.poll_ns = poll_ns
        self.master: int | None = None
        self.slave: int | None = None
        self.path: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dropping = 0  # bytes lost in the current run of a full buffer
        self._last_attrs: list[Any] | None = None
        self._pending: list[tuple[int, int]] = []  # (when it goes into the pty, byte)
        self._slack_thread: int | None = None  # the thread whose timer slack `fine_timer_slack` set
        self._last_target = -(1 << 62)
        self._drain_handle: Handle | None = None
        self.lost_bytes = 0
        self.stamped_bytes = 0  # bytes the shim delivered with their write() time (stamped_write)
        self._io = threading.RLock()  # termios checks and master reads, in order
        self._shim: ShimReport | None = None
        self._applied: tuple[Any, ...] | None = None

    # --- lifetime --------------------------------------------------------------------------
    def start(self) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~(termios.ECHO | termios.ECHONL | termios.ICANON)
        # start at the device's own settings, so a host that never sets termios matches
        dev = self.endpoint.device_line
        attrs[4] = attrs[5] = next((c for c, b in _SPEEDS.items() if b == dev.baud), attrs[5])
        attrs[2] = (attrs[2] & ~termios.CSIZE) | {v: k for k, v in _SIZES.items()}[dev.bits]
        attrs[2] = attrs[2] | termios.CSTOPB if dev.stop != 1 else attrs[2] & ~termios.CSTOPB
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        self.path = os.ttyname(slave)
        self.endpoint.host_sink = self._to_host
        self.endpoint.description["path"] = self.path
        self.endpoint.pty_bridge = self  # type: ignore[attr-defined]  # found by shim_server.server_for_rig
        self._check_termios(force=True)
        self._thread = threading.Thread(target=self._run, name=f"pty:{self.endpoint.name}", daemon=True)
        self._thread.start()
        return self.path

    def close(self) -> None:
        self._stop.set()
        if self._drain_handle is not None:
            self.endpoint.clock.cancel(self._drain_handle)
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.endpoint.close()
        with self._io, self.endpoint.lock:
            self.endpoint.host_sink = None
            for fd in (self.master, self.slave):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self.master = self.slave = None

    def __enter__(self) -> PtyBridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- host settings ---------------------------------------------------------------------
    def _check_termios(self, force: bool = False) -> None:
        with self._io:
            if self.master is None:
                return
            try:
                attrs = termios.tcgetattr(self.master)
            except termios.error:
                return
            if attrs[:6] == (self._last_attrs or [None])[:6] and not force:
                return
            changed = self._last_attrs is not None and attrs[:6] != self._last_attrs[:6]
            self._last_attrs = attrs
            try:
                cfg, host_input = termios_to_line(attrs, self.master)
            except (LineConfigError, KeyError) as exc:
                if self._applied != ("bad", str(exc)):
                    self._applied = ("bad", str(exc))
                    self.endpoint.note("violation", why=f"host line settings not representable: {exc}")
                return
            source = "termios"
            shim = self._shim
            if shim is not None and shim.config is not None:
                if shim.matches(attrs[2], cfg.baud):
                    cfg, source = shim.config, "shim"
                elif changed:
                    # the kernel's settings moved away from the report without a new one: a
                    # program without the shim set them; the report no longer describes the host
                    self._shim = None
                elif self._applied is not None and len(self._applied) == 3:
                    return  # the reported call has not reached the kernel yet: keep what is in use
            self._applied = (cfg, host_input, source)
            self.endpoint.set_host(cfg, host_input, source)

    def shim_settings(self, pid: int, cflag: int, ispeed: int, ospeed: int) -> None:
        """A program under the shim (process ``pid``) is about to set c_cflag ``cflag`` at
        ``ispeed``/``ospeed`` baud (0 = same as the other) on this pty.

        Bytes the host wrote before are taken in at the old settings first; the report is
        used from the moment the kernel's view of the slave agrees with it (at once when it
        already does)."""
        baud = ospeed or ispeed
        try:
            cfg: LineConfig | None = cflag_to_line(cflag, baud)
            why = ""
        except (LineConfigError, KeyError) as exc:
            cfg, why = None, str(exc)
        with self._io:
            self._pump()
            self._shim = ShimReport(int(pid), int(cflag), int(baud), cfg, why)
            if cfg is None:
                self.endpoint.note("violation", why=f"host line settings not representable: {why}", source="shim")
            self._check_termios(force=True)

    def shim_release(self, pid: int) -> None:
        """The program ``pid`` closed its last fd of this pty: its report no longer applies."""
        with self._io:
            if self._shim is not None and self._shim.pid == pid:
                self._pump()
                self._shim = None
                self._check_termios(force=True)

    def stamped_write(self, data: bytes, t_ns: int | None) -> None:
        """A program wrote ``data`` at ``t_ns`` (the rig's clock; None: now), told by the shim.

        What it wrote on the pty itself before is taken in first, and the settings checked,
        so the line sees everything in the order the program wrote it."""
        with self._io:
            self._pump()
            self._check_termios()
            self.stamped_bytes += len(data)
            self.endpoint.host_write(data, t_ns)

    @property
    def host_source(self) -> str | None:
        """Where the settings in use came from: "termios" or "shim" (None before start)."""
        return self._applied[2] if self._applied and len(self._applied) == 3 else None

    # --- the two directions --------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._serve()
        except Exception as exc:  # never die silently: say so in the trace and on stderr
            self.endpoint.note("fault", why=f"pty bridge stopped: {type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stderr)

    def _serve(self) -> None:
        master = self.master
        assert master is not None
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master], [], [], self.poll_ns / 1e9)
            except (OSError, ValueError):
                return
            with self._io:
                self._check_termios()
                if not ready:
                    continue
                if not self._pump():
                    self._stop.wait(self.poll_ns / 1e9)  # no host has the slave open (only without our own fd)

    def _pump(self) -> bool:
        """Give the line model whatever the host has written (non-blocking); False on EIO."""
        master = self.master
        if master is None:
            return True
        while True:
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                return True
            except OSError as exc:
                if exc.errno == errno.EIO:
                    return False
                raise
            if not data:
                return True
            self.endpoint.host_write(data)

    def _to_host(self, t_ns: int, data: bytes) -> None:
        """Called (under the endpoint lock; from the clock thread, or the reader thread when a host write
        hands over a byte that arrived before the clock's wake-up for it) when the host's UART has a byte.

        Pacing on the frame: each byte goes into the pty at its own scheduled time, ``t_ns``
        (when the host's UART has it) + `PACE_LEAD_NS`, never sooner than one device frame
        after the previous byte's scheduled time. Writes are anchored to the schedule, not to when the previous
        write actually happened, so one late wake-up does not push every later byte late.
        """
        clock = self.endpoint.clock
        if self._slack_thread != threading.get_ident() and isinstance(clock, RealClock) and clock.on_scheduler_thread():
            # the clock's thread only: its wake-ups pace the bytes; a byte handed over by a host
            # write (the reader thread, `_run`) leaves that thread's slack as it was (rev15)
            self._slack_thread = threading.get_ident()
            fine_timer_slack()
        step = self.endpoint.device_line.byte_ns
        for b in data:
            target = max(int(t_ns) + PACE_LEAD_NS, self._last_target + step)
            self._pending.append((target, b))
            self._last_target = target
        self._drain()

    def _drain(self) -> None:
        """Write the bytes that are due: sleep on the clock until ``SPIN_NS`` before a byte's
        time, then spin to it (a timed wait wakes up tens of microseconds late)."""
        clock = self.endpoint.clock
        with self.endpoint.lock:
            self._drain_handle = None
            while self._pending:
                target, b = self._pending[0]
                if clock.now_ns() < target - SPIN_NS:
                    self._drain_handle = clock.call_at(target - SPIN_NS, self._drain)
                    return
                while clock.now_ns() < target:
                    pass
                self._pending.pop(0)
                self._write_now(bytes((b,)))

    def _write_now(self, data: bytes) -> None:
        if self.master is None:
            return
        try:
            written = os.write(self.master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            written = 0
        lost = data[written:]
        if lost:
            if not self._dropping:
                self.endpoint.note(
                    "fault",
                    dir="dev>host",
                    why="host not reading: pty input buffer full, the UART keeps sending and bytes are lost",
                )
            self._dropping += len(lost)
            self.lost_bytes += len(lost)
            self.endpoint.note("ignored", dir="dev>host", data=lost.hex(), why="lost: host buffer full")
        elif self._dropping:
            self.endpoint.note("fault", dir="dev>host", why="host reading again", lost=self._dropping)
            self._dropping = 0
