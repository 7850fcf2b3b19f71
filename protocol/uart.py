"""UART framing at the bit level: line configurations, an encoder and a sampling receiver.

A frame is one start bit (low), ``bits`` data bits LSB first, an optional parity bit and
1, 1.5 or 2 stop bits (high); the line idles high. `encode` turns bytes into a *level
timeline*: a list of transitions ``(t_ns, level)`` with the line high before the first
one. `UartReceiver` samples such a timeline with its own settings the way a hardware UART
does: it waits for a falling edge, checks the start bit in its middle, samples the middle
of every data and parity bit, flags a framing error when the first stop bit reads low and
a break when the line stays low for longer than one whole frame.

Pure: no I/O, no clock, no threads. Time is integer nanoseconds; bit boundaries are
computed in floating point from the frame's own start and rounded, so long bursts do not
drift.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

NS_PER_S = 1_000_000_000
PARITIES = ("N", "E", "O", "M", "S")
STOP_BITS = (1, 1.5, 2)
DATA_BITS = (5, 6, 7, 8)


class LineConfigError(ValueError):
    """A line configuration field out of range; the message names the field."""


@dataclass(frozen=True)
class LineConfig:
    """Baud rate, data bits (5..8), parity ("N"one, "E"ven, "O"dd, "M"ark, "S"pace), stop bits.

    The derived figures (``bit_ns``, ``byte_ns``, ...) are cached on the instance: the fields
    are frozen, and a serial line asks for them at every byte.
    """

    baud: int
    bits: int = 8
    parity: str = "N"
    stop: float = 1

    def __post_init__(self) -> None:
        if isinstance(self.baud, bool) or not isinstance(self.baud, int) or not 50 <= self.baud <= 20_000_000:
            raise LineConfigError(f"baud must be an int 50..20000000, got {self.baud!r}")
        if isinstance(self.bits, bool) or self.bits not in DATA_BITS:
            raise LineConfigError(f"bits must be one of {DATA_BITS}, got {self.bits!r}")
        if self.parity not in PARITIES:
            raise LineConfigError(f"parity must be one of {PARITIES}, got {self.parity!r}")
        if isinstance(self.stop, bool) or self.stop not in STOP_BITS:
            raise LineConfigError(f"stop must be one of {STOP_BITS}, got {self.stop!r}")
        object.__setattr__(self, "stop", 1.5 if self.stop == 1.5 else int(self.stop))

    @classmethod
    def parse(cls, text: str) -> LineConfig:
        """``"9600 8N2"`` or ``"9600,8,N,2"`` -> LineConfig."""
        parts = text.replace(",", " ").split()
        try:
            if len(parts) == 2:
                baud, fmt = parts
                return cls(int(baud), int(fmt[0]), fmt[1].upper(), float(fmt[2:]))
            if len(parts) == 4:
                return cls(int(parts[0]), int(parts[1]), parts[2].upper(), float(parts[3]))
        except (IndexError, ValueError) as exc:
            if isinstance(exc, LineConfigError):
                raise
        raise LineConfigError(f"line settings must look like '9600 8N2', got {text!r}")

    @cached_property
    def parity_bits(self) -> int:
        return 0 if self.parity == "N" else 1

    @cached_property
    def frame_bits(self) -> float:
        """Bits in one frame: start + data + parity + stop (11 for 8N2)."""
        return 1 + self.bits + self.parity_bits + self.stop

    @cached_property
    def bit_ns(self) -> float:
        return NS_PER_S / self.baud

    @cached_property
    def byte_ns(self) -> int:
        """One frame's duration in integer ns (1_145_833 for 9600 8N2)."""
        return round(self.frame_bits * NS_PER_S / self.baud)

    @cached_property
    def stop_sample_ns(self) -> int:
        """From a frame's falling edge to the middle of its first stop bit, where a receiver decides."""
        return round((1 + self.bits + self.parity_bits + 0.5) * self.bit_ns)

    @cached_property
    def mask(self) -> int:
        return (1 << self.bits) - 1

    @cached_property
    def _frame_timing(self) -> _Timing:
        """The frame timing a receiver and `frame_starts` use (`_timing`, kept on the instance)."""
        return _timing(self)

    def describe(self) -> str:
        stop = "1.5" if self.stop == 1.5 else str(self.stop)
        return f"{self.baud} {self.bits}{self.parity}{stop}"

    def as_dict(self) -> dict[str, object]:
        return {"baud": self.baud, "bits": self.bits, "parity": self.parity, "stop": self.stop}

    def __str__(self) -> str:
        return self.describe()


def parity_bit(value: int, bits: int, parity: str) -> int | None:
    """The parity bit a sender appends (None for no parity)."""
    ones = bin(value & ((1 << bits) - 1)).count("1")
    return {"N": None, "E": ones & 1, "O": (ones & 1) ^ 1, "M": 1, "S": 0}[parity]


Timeline = list[tuple[int, int]]


def frame_levels(value: int, config: LineConfig) -> list[int]:
    """Levels of start, data (LSB first) and parity bits; stop bits (high) follow."""
    levels = [0] + [(value >> i) & 1 for i in range(config.bits)]
    par = parity_bit(value, config.bits, config.parity)
    if par is not None:
        levels.append(par)
    return levels


def frame_starts(count: int, config: LineConfig, start_ns: int, gap_ns: int = 0) -> list[int]:
    """Start instants of ``count`` back-to-back frames with ``gap_ns`` idle between them."""
    if gap_ns < 0:
        raise ValueError(f"gap_ns must be >= 0, got {gap_ns}")
    period = config._frame_timing.period + gap_ns
    return [start_ns + round(i * period) for i in range(count)]


def encode(data: bytes | Sequence[int], config: LineConfig, start_ns: int, gap_ns: int = 0) -> Timeline:
    """Bytes -> level timeline. Values wider than ``config.bits`` are truncated (as a UART does).

    The line is high before the first transition and after the last one.
    """
    out: Timeline = []
    level = 1
    bit = config.bit_ns
    for value, t0 in zip(data, frame_starts(len(data), config, start_ns, gap_ns)):
        for k, lv in enumerate(frame_levels(value, config) + [1]):
            if lv != level:
                out.append((t0 + round(k * bit), lv))
                level = lv
    return out


def encode_break(start_ns: int, duration_ns: int) -> Timeline:
    """The line held low for ``duration_ns`` (a break when longer than the receiver's frame)."""
    if duration_ns <= 0:
        raise ValueError(f"duration_ns must be > 0, got {duration_ns}")
    return [(start_ns, 0), (start_ns + duration_ns, 1)]


class RxItem(NamedTuple):
    """One received character: ``t_ns`` is the first stop bit's sample (when a UART has it)."""

    value: int
    t_ns: int
    framing_error: bool = False
    parity_error: bool = False
    is_break: bool = False

    @property
    def ok(self) -> bool:
        return not (self.framing_error or self.parity_error or self.is_break)


class _Timing(NamedTuple):
    """A line configuration's frame timing, the same for every frame it sends or receives."""

    offsets: tuple[int, ...]  # sample offsets from the falling edge: start, data.., parity, first stop
    frame_ns: int  # one frame (`LineConfig.byte_ns`)
    period: float  # frame_bits * bit_ns: the float that `frame_starts` multiplies
    rises: dict[int, int]  # value -> offset of the frame's last rise to idle (filled as values come)


def _compute_timing(config: LineConfig) -> _Timing:
    bit = config.bit_ns
    n = 1 + config.bits + config.parity_bits + 1
    offsets = tuple(round((k + 0.5) * bit) for k in range(n))
    return _Timing(offsets, config.byte_ns, config.frame_bits * config.bit_ns, {})


_TIMINGS: dict[LineConfig, _Timing] = {}
_TIMINGS_MAX = 256  # a fuzz run may try many settings: a bounded cache, emptied when full


def _timing(config: LineConfig) -> _Timing:
    """`_compute_timing` cached by configuration (a frozen, hashable value): a receiver asks at
    every frame and every decode, and the offsets are a dozen float roundings."""
    t = _TIMINGS.get(config)
    if t is None:
        if len(_TIMINGS) >= _TIMINGS_MAX:
            _TIMINGS.clear()
        t = _TIMINGS[config] = _compute_timing(config)
    return t


def _last_rise_ns(value: int, config: LineConfig) -> int:
    """Offset from a frame's falling edge to its last transition, the rise back to idle (the
    last transition `encode` makes for ``value``): one bit after its last low bit."""
    levels = frame_levels(value, config)
    last_low = len(levels) - 1 - levels[::-1].index(0)
    return round((last_low + 1) * config.bit_ns)


def _offsets(config: LineConfig) -> tuple[tuple[int, ...], int]:
    """Sample offsets from the falling edge (start, data.., parity, first stop) and frame length."""
    t = config._frame_timing
    return t.offsets, t.frame_ns


class UartReceiver:
    """A UART receiver sampling a level timeline with its own `LineConfig`.

    Feed transitions with `feed` (or whole frames with `feed_frames`), then call
    `decode(horizon_ns)`: it returns every character whose decision needs only line levels
    strictly before ``horizon_ns`` (the caller promises no transition earlier than that is
    still to come). `next_decision_ns` says when the pending frame can be decided.

    Fast path: `feed_frames` from a sender with exactly the receiver's settings, while the
    receiver is idle, computes the characters directly instead of sampling; the result is
    identical to the sampling path (``fast=False`` forces sampling; tests compare both).
    """

    _HUNT, _WAIT_HIGH = 0, 1

    def __init__(self, config: LineConfig, *, fast: bool = True) -> None:
        self.config = config
        self.fast = fast
        self._times: list[int] = []
        self._levels: list[int] = []
        self._base_level = 1  # level before the first kept transition
        self._state = self._HUNT
        self._from = -(1 << 62)  # search for the next edge from here
        self._ready: list[RxItem] = []  # fast-path items not yet released
        self._last_t = -(1 << 62)
        self._horizon = -(1 << 62)

    # --- input -------------------------------------------------------------------------
    def reconfigure(self, config: LineConfig) -> None:
        """New settings apply from the next frame decision on (a host changing termios)."""
        self.config = config

    def feed(self, transitions: Iterable[tuple[int, int]]) -> None:
        for t, lv in transitions:
            t = int(t)
            if t < self._last_t:
                raise ValueError(f"transitions must be in time order ({t} < {self._last_t})")
            self._last_t = t
            current = self._levels[-1] if self._levels else self._base_level
            if lv == current:
                continue
            if self._times and self._times[-1] == t:  # a zero-length pulse: drop both
                self._times.pop()
                self._levels.pop()
                continue
            self._times.append(t)
            self._levels.append(1 if lv else 0)

    def feed_frames(self, data: bytes | Sequence[int], sender: LineConfig, start_ns: int, gap_ns: int = 0) -> None:
        """Frames a sender put on the line from ``start_ns``; uses the fast path when it can."""
        if not data:
            return
        if (
            self.fast
            and (sender is self.config or sender == self.config)
            and self._state == self._HUNT
            and (not self._times or self._times[-1] <= self._from)
            and (self._levels[-1] if self._levels else self._base_level) == 1
            and self._from <= start_ns
            and start_ns >= self._last_t
            and (not self._ready or self._ready[-1].t_ns < start_ns)
        ):
            timing = sender._frame_timing
            stop_off = timing.offsets[-1]
            starts = frame_starts(len(data), sender, start_ns, gap_ns)
            mask = sender.mask
            self._ready.extend([RxItem(v & mask, t0 + stop_off) for v, t0 in zip(data, starts)])
            self._from = starts[-1] + stop_off
            # the line's last transition: the last frame's rise to idle (what `encode` ends with)
            last = data[-1] & 0xFF
            rise = timing.rises.get(last)
            if rise is None:
                rise = timing.rises[last] = _last_rise_ns(last, sender)
            self._last_t = max(self._last_t, starts[-1] + rise)
            return
        self.feed(encode(data, sender, start_ns, gap_ns))

    # --- decoding ----------------------------------------------------------------------
    def _level(self, t: int) -> int:
        i = bisect.bisect_right(self._times, t)
        return self._levels[i - 1] if i else self._base_level

    def _next_edge(self, t: int, level: int) -> int | None:
        """First transition to ``level`` at or after ``t``."""
        i = bisect.bisect_left(self._times, t)
        while i < len(self._times):
            if self._levels[i] == level:
                return self._times[i]
            i += 1
        return None

    def _prune(self) -> None:
        i = bisect.bisect_right(self._times, self._from)
        if i > 64:
            self._base_level = self._levels[i - 1]
            del self._times[:i]
            del self._levels[:i]

    def next_decision_ns(self) -> int | None:
        """The horizon at which `decode` will have something more to decide, if known now."""
        if self._ready:
            return self._ready[0].t_ns + 1
        if self._state == self._WAIT_HIGH:
            rise = self._from if self._level(self._from) == 1 else self._next_edge(self._from, 1)
            if rise is None:
                return None
            edge = self._next_edge(rise, 0)
        elif self._idle():
            return None
        else:
            edge = self._next_edge(self._from, 0)
        if edge is None:
            return None
        offsets, frame = _offsets(self.config)
        if self._horizon <= edge + offsets[-1]:
            return edge + offsets[-1] + 1
        return edge + frame + 1  # waiting to tell a break from a zero with a bad stop bit

    def _idle(self) -> bool:
        """Hunting with no transition at or after where the search resumes: nothing to decide
        (what `_next_edge` would find, asked at every poll of an idle line without a search)."""
        return self._state == self._HUNT and (not self._times or self._times[-1] < self._from)

    def pending(self) -> bool:
        """Whether characters may still come out of what was fed (line not idle-high)."""
        if self._ready:
            return True
        return not self._idle() and self.next_decision_ns() is not None

    def decode(self, horizon_ns: int) -> list[RxItem]:
        self._horizon = max(self._horizon, horizon_ns)
        out: list[RxItem] = []
        while self._ready and self._ready[0].t_ns < horizon_ns:
            out.append(self._ready.pop(0))
        if self._ready or self._idle():
            return out
        offsets, frame = _offsets(self.config)
        cfg = self.config
        while True:
            if self._state == self._WAIT_HIGH:
                if self._level(self._from) == 1:
                    self._state = self._HUNT
                    continue
                rise = self._next_edge(self._from, 1)
                if rise is None or rise >= horizon_ns:
                    break
                self._from = rise
                self._state = self._HUNT
                continue
            # hunting: a falling edge at or after self._from (the line high just before it)
            edge = self._next_edge(self._from, 0)
            if edge is None or edge >= horizon_ns:
                break
            samples = [edge + off for off in offsets]
            if samples[0] >= horizon_ns:
                break
            if self._level(samples[0]) != 0:  # glitch: false start bit
                self._from = samples[0]
                continue
            # a break decision may need the whole frame; otherwise the stop sample suffices
            if samples[-1] >= horizon_ns:
                break
            levels = [self._level(s) for s in samples]
            stop_low = levels[-1] == 0
            if stop_low and not any(levels[1:]):
                rise = self._next_edge(edge, 1)
                if rise is None and edge + frame >= horizon_ns:
                    break  # cannot tell a break from a zero with a bad stop bit yet
                is_break = rise is None or rise > edge + frame
            else:
                is_break = False
            value = 0
            for i in range(cfg.bits):
                value |= levels[1 + i] << i
            parity_error = False
            if cfg.parity_bits:
                expected = parity_bit(value, cfg.bits, cfg.parity)
                parity_error = levels[1 + cfg.bits] != expected
            if is_break:
                out.append(RxItem(0, samples[-1], True, False, True))
            else:
                out.append(RxItem(value, samples[-1], stop_low, parity_error, False))
            self._from = samples[-1]
            self._state = self._WAIT_HIGH if stop_low else self._HUNT
            self._prune()
        return out

    def receive(self, timeline: Iterable[tuple[int, int]]) -> list[RxItem]:
        """Everything a finished timeline (line idle-high afterwards) gives."""
        self.feed(timeline)
        return self.decode(1 << 62)


def receive(timeline: Iterable[tuple[int, int]], config: LineConfig) -> list[RxItem]:
    """One-shot: what a receiver with ``config`` reads from a finished timeline."""
    return UartReceiver(config, fast=False).receive(timeline)
