"""The serial line between a host UART and device UART(s), at the bit level. Sans-I/O.

`SerialLine` knows the device's fixed settings (9600 8N2 for the SRF02, 9600 8N1 for the
Tic) and the host's current settings (its termios, which may change at any time; each
change is a ``line`` trace event). Bytes the host writes are put on the wire at the
host's byte time and sampled by a `protocol.uart.UartReceiver` with the *device's*
settings; bytes devices send are paced at the device's byte time, wired-AND-ed (their Tx
pins are tied) and sampled with the *host's* settings. So a matching line passes bytes
through and a mismatched one gives exactly what real UARTs would make of it.

Decisions (see docs/serial.md):
- Device side: a character received with a framing or parity error (or a break) is
  delivered to the model with its value kept, as a PIC's EUSART does (value in RCREG,
  FERR flagged; a break reads 0x00 with FERR), and annotated in the trace as a
  ``violation`` with the reason. ``drop_errors=True`` drops such characters instead
  (annotated ``ignored``).
- Host side: what reaches the host program follows the Linux tty input rules for its
  ``c_iflag`` (`HostInput`, after n_tty's receive_break / receive_parity_error): a break
  arrives as one 0x00 byte (IGNBRK: nothing; BRKINT: nothing, input flushed; PARMRK:
  FF 00 00); a framing or parity error is only checked with INPCK (then IGNPAR drops the
  character, PARMRK marks it FF 00 c, else it reads 0x00). Without INPCK, as in the raw
  settings pyserial and cfmakeraw use, the character arrives as received. ISTRIP is
  honoured. Anything the host receives differently from what was sent is a ``violation``.
- Several devices transmitting at once: see `emulators.buses.serial_bus` (the wired-AND is
  computed here, in `TxLine`, at the bit level).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emulators import fastpath
from emulators.trace import Trace
from protocol.uart import LineConfig, RxItem, UartReceiver, encode, encode_break

try:  # Linux termios flag values; the fallbacks are Linux's own
    import termios as _t

    IGNBRK, BRKINT, IGNPAR, PARMRK, INPCK, ISTRIP = (_t.IGNBRK, _t.BRKINT, _t.IGNPAR, _t.PARMRK, _t.INPCK, _t.ISTRIP)
except ImportError:  # pragma: no cover
    IGNBRK, BRKINT, IGNPAR, PARMRK, INPCK, ISTRIP = 0o1, 0o2, 0o4, 0o10, 0o20, 0o40

SRF02_LINE = LineConfig(9600, 8, "N", 2)
TIC_LINE = LineConfig(9600, 8, "N", 1)


@dataclass(frozen=True)
class HostInput:
    """The host tty's input processing of received characters (from its ``c_iflag``)."""

    ignbrk: bool = False
    brkint: bool = False
    ignpar: bool = False
    parmrk: bool = False
    inpck: bool = False
    istrip: bool = False

    @classmethod
    def from_iflag(cls, iflag: int) -> HostInput:
        return cls(
            bool(iflag & IGNBRK),
            bool(iflag & BRKINT),
            bool(iflag & IGNPAR),
            bool(iflag & PARMRK),
            bool(iflag & INPCK),
            bool(iflag & ISTRIP),
        )

    def deliver(self, item: RxItem) -> tuple[bytes, str | None]:
        """Bytes the program reads for one received character, and why they differ (or None)."""
        if item.is_break:
            if self.ignbrk:
                return b"", "break ignored (IGNBRK)"
            if self.brkint:
                return b"", "break flushes input (BRKINT)"
            return (b"\xff\x00\x00" if self.parmrk else b"\x00"), "break"
        value = item.value & (0x7F if self.istrip else 0xFF)
        if item.framing_error or item.parity_error:
            why = "framing error" if item.framing_error else "parity error"
            if not self.inpck:  # n_tty_receive_parity_error: unchecked, the character as received
                data = b"\xff\xff" if value == 0xFF and self.parmrk and not self.istrip else bytes([value])
                return data, why + " not checked (no INPCK): read as received"
            if self.ignpar:
                return b"", why + " ignored (IGNPAR)"
            if self.parmrk:
                return b"\xff\x00" + bytes([value]), why + " marked (PARMRK)"
            return b"\x00", why + " read as 0x00 (INPCK)"
        if value == 0xFF and self.parmrk and not self.istrip:
            return b"\xff\xff", None
        return bytes([value]), None


RAW_INPUT = HostInput()  # cfmakeraw / pyserial: no IGNBRK, BRKINT, IGNPAR, PARMRK, INPCK, ISTRIP


@dataclass
class _Frame:
    start: int
    end: int
    transitions: list[tuple[int, int]] | None  # None: a fast frame (its level timeline not built)
    driver: str
    value: int
    stop_sample: int  # middle of its first stop bit: when a receiver with matching settings decides
    received: int = 0  # what a receiver with the sender's settings reads (value & mask)
    delivered: bool = False  # a fast frame already handed to the host


class TxLine:
    """One wire driven by several open-drain-like transmitters: the level is the AND.

    Frames are scheduled (possibly in the future); `commit(horizon)` returns the combined
    transitions strictly before ``horizon``, which are final because any frame added later
    starts at or after the time it is added.
    """

    def __init__(self) -> None:
        self.frames: list[_Frame] = []
        self._committed = -(1 << 62)
        self._level = 1
        self.fast_frames = 0  # frames without a bit timeline (see `add`)
        self.exact_frames = 0
        self.gone_end = -(1 << 62)  # the latest end of a fast frame taken off the wire

    def add(self, driver: str, value: int, config: LineConfig, start_ns: int, *, fast: bool = False) -> list[_Frame]:
        """Schedule one frame; returns the other drivers' frames it overlaps (a collision).

        ``fast``: the frame's bit timeline is not built; `commit_fast` hands it over whole at
        its stop sample (what a receiver with the sender's settings decides then). A frame
        that collides turns every fast frame into a bit-level one (`to_exact`)."""
        if start_ns < self._committed:
            raise ValueError(f"frame at {start_ns} starts before committed time {self._committed}")
        byte_ns, stop_ns, mask = config.byte_ns, config.stop_sample_ns, config.mask
        end = start_ns + byte_ns
        tr = None if fast else encode([value], config, start_ns)
        frame = _Frame(start_ns, end, tr, driver, value, start_ns + stop_ns, value & mask)
        clash = [f for f in self.frames if f.driver != driver and f.start < end and start_ns < f.end]
        self.frames.append(frame)
        if fast:
            self.fast_frames += 1
        else:
            self.exact_frames += 1
        return clash

    def add_fast_run(self, driver: str, data: bytes, config: LineConfig, start_ns: int) -> list[int]:
        """`add` (``fast=True``) of each byte of ``data``, one frame after another, from a
        driver alone on the line (no collision possible); returns the frames' starts."""
        if start_ns < self._committed:
            raise ValueError(f"frame at {start_ns} starts before committed time {self._committed}")
        byte_ns, stop_ns, mask = config.byte_ns, config.stop_sample_ns, config.mask
        starts = [start_ns + i * byte_ns for i in range(len(data))]
        self.frames += [_Frame(t, t + byte_ns, None, driver, v, t + stop_ns, v & mask) for t, v in zip(starts, data)]
        self.fast_frames += len(data)
        return starts

    def to_exact(self, config: LineConfig) -> int:
        """Build the bit timelines of the fast frames not yet handed over (their sender's
        ``config``), so `commit` can combine them; those handed over are past their stop
        sample and idle high until their end. Returns the committed time before the call:
        committing up to it again gives the levels a bit-level line would have committed."""
        upto = self._committed
        lowest = None
        for f in self.frames:
            if f.transitions is None:
                if f.delivered:
                    f.transitions = []
                else:
                    f.transitions = encode([f.value], config, f.start)
                    lowest = f.start if lowest is None else min(lowest, f.start)
                self.exact_frames += 1
        self.fast_frames = 0
        if lowest is not None and lowest < self._committed:
            # nothing of these frames was committed as levels: the line is high until them
            self._committed = lowest
            self._level = 1
        return upto

    def commit_fast(self, horizon_ns: int) -> list[tuple[int, bytes]]:
        """Fast frames whose stop sample is before ``horizon_ns``, as (stop sample, byte) of
        what a receiver with the sender's settings reads, in time order (the line must hold
        only fast frames)."""
        out: list[tuple[int, bytes]] = []
        prune = False
        for f in self.frames:
            if f.stop_sample < horizon_ns:
                if not f.delivered:
                    f.delivered = True
                    out.append((f.stop_sample, bytes((f.received,))))
                prune = prune or f.end <= horizon_ns
        if len(out) > 1:
            out.sort()  # by time: fast frames never overlap, so no two share a stop sample
        if horizon_ns > self._committed:
            self._committed = horizon_ns
        if prune:  # a frame ends after its stop sample: only those can have ended
            self.gone_end = max([self.gone_end, *(f.end for f in self.frames if f.end <= horizon_ns)])
            self.frames = [f for f in self.frames if f.end > horizon_ns]
            self.fast_frames = len(self.frames)
        return out

    def next_commit_ns(self) -> int | None:
        """When the next frame reaches its stop sample (or its end): worth committing then."""
        times = [t for f in self.frames for t in (f.stop_sample + 1, f.end) if t > self._committed]
        return min(times) if times else None

    def next_stop_sample_ns(self) -> int | None:
        """The horizon that hands over the next fast frame (its stop sample + 1)."""
        times = [f.stop_sample + 1 for f in self.frames if not f.delivered]
        return min(times) if times else None

    def busy_until(self, driver: str) -> int:
        return max((f.end for f in self.frames if f.driver == driver), default=-(1 << 62))

    def others(self, driver: str) -> bool:
        """Whether another driver has a frame on the line (only then can ``driver``'s collide)."""
        return any(f.driver != driver for f in self.frames)

    @staticmethod
    def _frame_level(frame: _Frame, t: int) -> int:
        level = 1
        for tt, lv in frame.transitions or ():  # a bit-level line holds no fast frame (to_exact)
            if tt > t:
                break
            level = lv
        return level

    def commit(self, horizon_ns: int) -> list[tuple[int, int]]:
        times = sorted({t for f in self.frames for t, _ in f.transitions or () if self._committed <= t < horizon_ns})
        out: list[tuple[int, int]] = []
        for t in times:
            lv = 1
            for f in self.frames:
                if f.start <= t and self._frame_level(f, t) == 0:
                    lv = 0
                    break
            if lv != self._level:
                out.append((t, lv))
                self._level = lv
        self._committed = max(self._committed, horizon_ns)
        self.frames = [f for f in self.frames if f.end > horizon_ns]
        self.exact_frames = len(self.frames)
        return out


class SerialLine:
    """Host UART <-> device UART(s) on one line, in the caller's time (integer ns).

    Inputs: `set_host` (termios changed), `host_write`, `device_write`. Outputs:
    `poll(t_ns)` -> (characters the device UART received, (t_ns, bytes) the host program
    reads). `next_deadline()` says when to poll next. Trace events are written as things
    happen on ``port``.
    """

    def __init__(
        self,
        device: LineConfig,
        host: LineConfig | None = None,
        *,
        trace: Trace | None = None,
        port: str = "serial",
        drop_errors: bool = False,
        host_input: HostInput = RAW_INPUT,
    ) -> None:
        self.device = device
        self.host = host or device
        self.host_input = host_input
        self.trace = trace
        self.port = port
        self.drop_errors = drop_errors
        self._dev_rx = UartReceiver(device)
        self._host_rx = UartReceiver(self.host)
        self._host_free = -(1 << 62)
        self.tx = TxLine()
        self._announced = False
        self.host_source: str | None = None  # where the host's settings came from (pty bridge: termios|shim)
        # the fast path (emulators/fastpath.py): device bytes reach the host whole at their
        # stop sample while host and device settings match and the host reads them as sent
        self.fast = not fastpath.exact()
        self._host_rx_busy = False  # the bit-level host receiver may still decide something
        # the device's receiver may still decide something (fed since it was last idle); an
        # idle receiver is not asked: its answers would be nothing, at a cost per poll
        self._dev_rx_busy = not self.fast
        self._fast_host = self._fast_settings()

    def _fast_settings(self) -> bool:
        """Host and device settings match and the host's input processing passes any
        correctly received byte through unchanged (no PARMRK doubling of 0xFF, no ISTRIP)."""
        hi = self.host_input
        self._same = self.host == self.device  # asked for every received character
        return self.fast and self._same and not (hi.parmrk or hi.istrip)

    # --- trace helper --------------------------------------------------------------------
    def _emit(self, t_ns: int, kind: str, **fields: Any) -> None:
        if self.trace is not None:
            self.trace.emit(t_ns, self.port, kind, **fields)

    def announce(self, t_ns: int, why: str = "open") -> None:
        """Record the host's current settings (a ``line`` event)."""
        extra = {"source": self.host_source} if self.host_source is not None else {}
        self._emit(t_ns, "line", why=why, device=self.device.describe(), **self.host.as_dict(), **extra)
        self._announced = True

    # --- inputs --------------------------------------------------------------------------
    def set_host(
        self, t_ns: int, config: LineConfig, host_input: HostInput | None = None, source: str | None = None
    ) -> bool:
        """The host's settings at ``t_ns``; returns whether they changed (then a ``line`` event).

        ``source`` (optional) says where the transport learnt them; it goes into the event."""
        new_input = host_input if host_input is not None else self.host_input
        new_source = source if source is not None else self.host_source
        if config == self.host and new_input == self.host_input and new_source == self.host_source and self._announced:
            return False
        self.host = config
        self.host_input = new_input
        self.host_source = new_source
        self._fast_host = self._fast_settings()
        if not self._fast_host:
            self._leave_fast()  # under the settings the bytes so far were received with
        self._host_rx.reconfigure(config)
        self.announce(t_ns, "changed" if self._announced else "open")
        return True

    def host_write(self, t_ns: int, data: bytes) -> int:
        """The host program wrote ``data`` at ``t_ns``; returns when its last frame ends.

        The host's UART sends one frame after another at the host's byte time, so a long
        write occupies the wire for len(data) frames.
        """
        if not data:
            return max(t_ns, self._host_free)
        if not self._announced:
            self.announce(t_ns)
        start = max(t_ns, self._host_free)
        self._emit(start, "serial", dir="host>dev", data=bytes(data), line=self.host.describe())
        self._dev_rx.feed_frames(data, self.host, start)
        self._dev_rx_busy = True
        self._host_free = start + round(len(data) * self.host.frame_bits * self.host.bit_ns)
        return self._host_free

    def wakeups_between_ns(self, after_ns: int, before_ns: int) -> list[int]:
        """The bit-level line's wake-ups strictly between the two instants for the frames now on
        the wire (a stop sample + 1 or a frame's end, `TxLine.next_commit_ns`), which the fast
        path may not schedule (a frame handed over already has only its end left: the poll that
        handed it over passed its arrival)."""
        frames = self.tx.frames
        if not frames:
            return []
        times = [t for f in frames for t in ((f.end,) if f.delivered else (f.stop_sample + 1, f.end))]
        return [t for t in times if after_ns < t < before_ns]

    def next_wire_event_ns(self) -> int | None:
        """The bit-level line's next wake-up for the frames on the device-to-host wire (a stop
        sample + 1 or a frame's end; the fast line skips the ends)."""
        return self.tx.next_commit_ns()

    def host_busy_until(self) -> int:
        """When the host's UART has sent everything written so far."""
        return self._host_free

    def host_break(self, t_ns: int, duration_ns: int) -> int:
        """The host held its Tx low for ``duration_ns`` (tcsendbreak); returns when it ends."""
        if not self._announced:
            self.announce(t_ns)
        start = max(t_ns, self._host_free)
        self._emit(start, "line", why="break", duration_ns=int(duration_ns), **self.host.as_dict())
        self._dev_rx.feed(encode_break(start, duration_ns))
        self._dev_rx_busy = True
        # the line must be seen high for a moment before the next start bit
        self._host_free = start + int(duration_ns) + round(self.host.bit_ns)
        return self._host_free

    def device_write(self, t_ns: int, data: bytes, driver: str = "device") -> list[int]:
        """A device starts sending ``data`` at ``t_ns``; paced at the device's byte time.

        Returns each byte's start time. Never closer than one frame to the same driver's
        previous byte.
        """
        starts: list[int] = []
        t = max(t_ns, self.tx.busy_until(driver))
        fast = self._fast_host and not self.tx.exact_frames and not self._host_rx_busy
        if fast and data and not self.tx.others(driver):  # nothing to collide with
            starts = self.tx.add_fast_run(driver, data, self.device, t)
            self._emit(starts[0], "serial", dir="dev>host", data=bytes(data), src=driver)
            return starts
        byte_ns = self.device.byte_ns
        for value in data:
            clash = self.tx.add(driver, value, self.device, t, fast=fast)
            if clash and fast:
                self._leave_fast()
                fast = False
            if clash:
                self._emit(
                    t,
                    "collision",
                    driver=driver,
                    value=f"{value:02x}",
                    others=[f.driver for f in clash],
                    why="devices transmitting at once: the host sees the wired-AND of their bits",
                )
            starts.append(t)
            t += byte_ns
        if data:
            self._emit(starts[0], "serial", dir="dev>host", data=bytes(data), src=driver)
        return starts

    def _leave_fast(self) -> None:
        """Hand the fast frames still on the wire to the bit-level model, in the state it
        would be in: their levels so far committed to the host's receiver."""
        if not self.tx.fast_frames:
            return
        upto = self.tx.to_exact(self.device)
        self._host_rx.feed(self.tx.commit(upto))
        self._host_rx.decode(upto)  # decides nothing (those frames were handed over) but its horizon
        self._host_rx_busy = True

    # --- outputs -------------------------------------------------------------------------
    def next_deadline(self, host: bool = True) -> int | None:
        """When to poll next. The fast path asks only what can decide something: a busy
        receiver, the next fast frame's stop sample (a bit-level line also wakes at each
        frame's end, which decides nothing when only fast frames are on it).

        ``host=False`` leaves out the fast frames' arrivals at the host (`host_arrivals`):
        for a caller that hands them over when the host looks (`take_host_before`)."""
        if not self.fast:
            cands = [self._dev_rx.next_decision_ns(), self._host_rx.next_decision_ns(), self.tx.next_commit_ns()]
        else:
            dev = self._dev_rx.next_decision_ns() if self._dev_rx_busy else None
            if self._host_rx_busy or self.tx.exact_frames:
                cands = [dev, self._host_rx.next_decision_ns(), self.tx.next_commit_ns()]
            elif host and self.tx.frames:
                cands = [dev, self.tx.next_stop_sample_ns()]
            else:
                return dev  # the usual case, asked at every wake-up: no list
        due = [c for c in cands if c is not None]
        return min(due) if due else None

    def _fast_to_host(self) -> bool:
        """Device bytes reach the host whole at their stop samples (`poll`'s fast branch)."""
        return self._fast_host and not self.tx.exact_frames and not self._host_rx_busy

    def host_arrivals(self) -> list[int] | None:
        """The stop samples (in time order) at which the device bytes now on the wire reach the
        host, each whole; None while the host side is bit-level (then `next_deadline` covers it).

        Known in advance because a fast frame is final once scheduled: anything that could
        change it (a collision, a settings change) first hands the line to the bit model."""
        if not self._fast_to_host():
            return None
        stops = [f.stop_sample for f in self.tx.frames if not f.delivered]
        stops.sort()
        return stops

    def skipped_wakeup_at(self, t_ns: int, arrivals: bool) -> bool:
        """Whether the bit-level line wakes at ``t_ns`` for a frame on the wire where this fast
        line does not: at a frame's end (never scheduled here) or, with ``arrivals`` (a port
        that hands arrivals over when the host looks), at a stop sample + 1. That wake-up
        polls to ``t_ns + 1``, so it decides a device-side character due then one ns before
        the wake-up the fast line asks for (the character's stop sample + 1)."""
        frames = self.tx.frames
        if not frames or not self._fast_to_host():
            return False
        return any(f.end == t_ns or (arrivals and not f.delivered and f.stop_sample + 1 == t_ns) for f in frames)

    def take_host_before(self, t_ns: int) -> list[tuple[int, bytes]]:
        """The host-readable bytes of the fast frames whose stop sample is before ``t_ns``
        (what `poll(t_ns)` would hand over on the host side, without asking the device side)."""
        if not self._fast_to_host():
            return []
        return self.tx.commit_fast(t_ns)

    def poll(self, t_ns: int) -> tuple[list[RxItem], list[tuple[int, bytes]]]:
        """Everything decided before ``t_ns``: (device-received chars, host-readable bytes)."""
        to_device: list[RxItem] = []
        received = self._dev_rx.decode(t_ns) if self._dev_rx_busy else []
        if self.fast and self._dev_rx_busy:
            self._dev_rx_busy = self._dev_rx.pending()
        for item in received:
            if item.ok and self._same:
                to_device.append(item)
                continue
            why = self._why(item, self.host, self.device)
            if not item.ok and self.drop_errors:
                self._emit(item.t_ns, "ignored", dir="host>dev", rx=f"{item.value:02x}", why=why + "; dropped")
                continue
            self._emit(
                item.t_ns, "violation", dir="host>dev", rx=f"{item.value:02x}", errors=self._errors(item), why=why
            )
            to_device.append(item)
        tx = self.tx
        if self._fast_host and not tx.exact_frames and not self._host_rx_busy:
            return to_device, tx.commit_fast(t_ns)
        self._leave_fast()
        self._host_rx.feed(tx.commit(t_ns))
        decided = self._host_rx.decode(t_ns)
        self._host_rx_busy = self._host_rx.pending()
        to_host: list[tuple[int, bytes]] = []
        for item in decided:
            data, why = self.host_input.deliver(item)
            mismatch = self.host != self.device
            if why is not None or mismatch or not item.ok:
                self._emit(
                    item.t_ns,
                    "violation",
                    dir="dev>host",
                    rx=data,
                    errors=self._errors(item),
                    why=why or self._why(item, self.device, self.host),
                )
            if data:
                to_host.append((item.t_ns, data))
        return to_device, to_host

    @staticmethod
    def _errors(item: RxItem) -> list[str]:
        return [
            name
            for name, on in (("framing", item.framing_error), ("parity", item.parity_error), ("break", item.is_break))
            if on
        ]

    @staticmethod
    def _why(item: RxItem, sender: LineConfig, receiver: LineConfig) -> str:
        parts = []
        if item.is_break:
            parts.append("break (line low longer than a frame)")
        elif item.framing_error:
            parts.append("framing error (stop bit read low)")
        if item.parity_error:
            parts.append("parity error")
        if sender != receiver:
            parts.append(f"sender {sender.describe()} but receiver {receiver.describe()}")
        return "; ".join(parts) or "ok"
