"""ADNS-3080 optical flow sensor model (sans-I/O `SPIModel`).

Registers and decisions: ``docs/devices/adns3080.md`` and ``docs/adns3080.md``.

Motion: ground motion from a `MotionSource` is integrated once per frame (default 2000
fps) into each axis's delta buffer (``counts = metres / 0.0254 * cpi``); frames whose
surface quality is below ``min_squal`` add nothing. The buffer holds
``-buffer_counts..buffer_counts - 1`` whole counts (default 128: the 8-bit deltas); counts
beyond it are lost as they arrive and set OVF ("path data was lost"), never handed back. A
report (reading Motion or Motion_Burst) takes up to -128..127 counts of each buffer; with a
deeper buffer (an option, as the sister parts) the rest stays for the next report.

Frame rate: Extended_Config bit 0 (Fixed_FR) set, the frame period is
Frame_Period_Max_Bound (24 MHz clocks); clear (the reset state, automatic frame rate), it is
``24 MHz / frame_rate_hz`` held between Frame_Period_Min_Bound and Frame_Period_Max_Bound.
As on the ADNS-3090 (the ADNS-3080 page says the same in its register descriptions), new
bounds take effect when Frame_Period_Max_Bound_Upper is written (lower first, then upper).

Serial port: bytes arrive through `transfer` with their clock times. Every access is
checked against the timing minimums; a violating access returns stale data (the previous
byte on MISO), changes nothing in the device and adds a ``violation`` note. Decision: NCS
high ends a burst but, by default, not a pending address byte, so a host may split a
read's address and data into two transfers with the tSRAD delay between them
(python-spidev cannot hold CS across a delay). ``ADNS3080Config(ncs_aborts=True)`` makes
NCS high abort such an access instead; a host then holds NCS itself (spidev ``no_cs`` and
a GPIO chip select, see `emulators.ports.spidev.cs_line`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import reduce
from operator import add
from typing import TYPE_CHECKING

import numpy as np

from emulators import fastpath
from emulators.devices.model import Note
from emulators.devices.sources import ConstantVelocity, MotionSource
from protocol import adns3080 as P

if TYPE_CHECKING:
    from emulators.world.floor import FrameBlock

_READ_ONLY = {
    P.PRODUCT_ID,
    P.REVISION_ID,
    P.MOTION,
    P.DELTA_X,
    P.DELTA_Y,
    P.SQUAL,
    P.PIXEL_SUM,
    P.MAXIMUM_PIXEL,
    P.DATA_OUT_LOWER,
    P.DATA_OUT_UPPER,
    P.SHUTTER_LOWER,
    P.SHUTTER_UPPER,
    P.FRAME_PERIOD_LOWER,
    P.FRAME_PERIOD_UPPER,
    P.SROM_ID,
    P.INVERSE_PRODUCT_ID,
    P.PIXEL_BURST,
    P.MOTION_BURST,
}
# writable registers that just hold what was written, with their reset values (decisions)
_STORED_DEFAULTS = {
    P.CONFIGURATION_BITS: 0x09,
    P.EXTENDED_CONFIG: 0x00,
    P.SROM_ENABLE: 0x00,
    P.FRAME_PERIOD_MAX_BOUND_LOWER: P.FRAME_PERIOD_MAX_BOUND_RESET & 0xFF,  # 0x2EE0: 0xE0 lower, 0x2E upper
    P.FRAME_PERIOD_MAX_BOUND_UPPER: P.FRAME_PERIOD_MAX_BOUND_RESET >> 8,
    P.FRAME_PERIOD_MIN_BOUND_LOWER: P.FRAME_PERIOD_MIN_BOUND_RESET & 0xFF,  # 0x0E7E: 0x7E lower, 0x0E upper
    P.FRAME_PERIOD_MIN_BOUND_UPPER: P.FRAME_PERIOD_MIN_BOUND_RESET >> 8,
    P.SHUTTER_MAX_BOUND_LOWER: 0x00,
    P.SHUTTER_MAX_BOUND_UPPER: 0x4E,
    P.OBSERVATION: 0x00,
}


# the least time from the end of one access to the next (previous + this kind: r/w)
_ACCESS_GAPS = {
    "ww": ("tSWW", P.T_SWW_NS),
    "wr": ("tSWR", P.T_SWR_NS),
    "rw": ("tSRW", P.T_SRW_NS),
    "rr": ("tSRR", P.T_SRR_NS),
}


@dataclass
class ADNS3080Config:
    frame_rate_hz: int = 2000  # the automatic frame rate (held inside the frame-period bounds)
    min_squal: int = 10  # below this the sensor reports no motion
    # whole counts each delta buffer holds: -buffer_counts..buffer_counts - 1; 128 is the
    # 8-bit deltas (the part); more models a deeper internal buffer; the excess is always lost
    buffer_counts: int = 128
    shutter: int = 0x0100
    pixel_sum: int = 110  # register value (sum of pixels / 256) for the simulated texture
    max_pixel: int = 63
    spi_mode: int = P.SPI_MODE
    spi_max_hz: int = P.SPI_MAX_HZ
    # NCS high in the middle of an access (after its address byte) aborts it, as the real
    # datasheet says; off by default so hosts that split address and data into two
    # spidev transfers work (see the module docstring)
    ncs_aborts: bool = False

    def __post_init__(self) -> None:
        if not 100 <= self.frame_rate_hz <= 10_000:
            raise ValueError(f"frame_rate_hz must be 100..10000, got {self.frame_rate_hz}")
        if not 0 <= self.min_squal <= 255:
            raise ValueError(f"min_squal must be 0..255, got {self.min_squal}")
        if not 0 <= self.shutter <= 0xFFFF:
            raise ValueError(f"shutter must be 0..65535, got {self.shutter}")
        if not 128 <= self.buffer_counts <= 1 << 30:
            raise ValueError(f"buffer_counts must be >= 128 (the 8-bit deltas), got {self.buffer_counts}")


def _first_moving_frame(still: Callable[[int, int], bool], o: int, f: int, j: int, k: int) -> int:
    """The first frame of ``j..k`` (frame i spans ``o + (i-1)*f .. o + i*f``) in which the
    floor may move, or ``k + 1``: a galloping then binary search over ``still_between``,
    O(log(k - j)) calls (a still span's sub-spans are still)."""
    if not still(o + (j - 1) * f, o + j * f):
        return j
    good, step = j, 1  # frames j..good are still
    while good < k:
        probe = min(k, good + step)
        if still(o + (j - 1) * f, o + probe * f):
            good, step = probe, step * 2
            continue
        bad = probe  # frames j..bad are not all still: the first moving one is in good+1..bad
        while bad - good > 1:
            mid = (good + bad) // 2
            if still(o + (j - 1) * f, o + mid * f):
                good = mid
            else:
                bad = mid
        return bad
    return k + 1


class _Block:
    """A source's `FrameBlock` with what the model folds from it: per frame the counts at a
    resolution, 0.0 for a frame that adds none (it did not move, or its SQUAL is under
    ``min_squal``), and the largest of them per axis; Python lists for ``reduce``."""

    def __init__(self, frames: FrameBlock, source: MotionSource) -> None:
        self.frames, self.source = frames, source
        self.o, self.f, self.first, self.last = frames.o, frames.f, frames.first, frames.last
        self.squal: list[int] = frames.squal.tolist()
        self.counts_for: tuple[int, int] | None = None
        self.cx: list[float] = []
        self.cy: list[float] = []
        self.big_x = self.big_y = 0.0

    def set_counts(self, cpi: int, min_squal: int) -> None:
        seen = self.frames.squal >= min_squal
        # `counts_from_m` on arrays: its two float operations, elementwise, as on each frame
        cx = np.where(seen, P.counts_from_m(self.frames.mx, cpi), 0.0)  # type: ignore[arg-type]
        cy = np.where(seen, P.counts_from_m(self.frames.my, cpi), 0.0)  # type: ignore[arg-type]
        self.cx, self.cy = cx.tolist(), cy.tolist()
        self.big_x, self.big_y = float(np.abs(cx).max()), float(np.abs(cy).max())
        self.counts_for = (cpi, min_squal)


def _clamp8(value: int) -> int:
    return max(-128, min(127, value))


class ADNS3080:
    """The sensor behind one chip select. ``source`` gives ground motion and surface quality."""

    def __init__(
        self, source: MotionSource | None = None, *, seed: int = 0, config: ADNS3080Config | None = None
    ) -> None:
        self.source: MotionSource = source if source is not None else ConstantVelocity()
        self.seed = seed
        self.config = config or ADNS3080Config()
        self.spi_mode = self.config.spi_mode
        self.spi_max_hz = self.config.spi_max_hz
        self._notes: list[Note] = []
        self._miso = 0x00  # the last byte the device put on MISO
        self._prev_kind: str | None = None  # "r" | "w": the last access, for tSWW/tSWR/tSRW/tSRR
        self._prev_end_ns = -(10**12)
        self._reset_high_since: int | None = None
        self._ready_ns = 0  # accesses before this violate the reset timing
        self._bexit_from: int | None = None  # NCS went high at the end of a burst then
        self._block: _Block | None = None  # the source's frames of one drive phase (fast path)
        # skip still frames in closed form when the source has ``still_between`` (False: the
        # per-frame loop for every frame, the reference the tests compare against)
        self.closed_form = True
        # the fast path (emulators/fastpath.py; off with SONARHIL_EXACT=1): a drive phase's
        # frames from the source's `FrameBlock` (a fast floor's), a latched Motion_Burst's
        # remaining bytes as one slice; the same bytes, notes and state as byte by byte
        self.fast = not fastpath.exact()
        self._power_on(0)

    # -- state -------------------------------------------------------------------------
    def _power_on(self, t_ns: int) -> None:
        self._regs = dict(_STORED_DEFAULTS)
        self.position = [0.0, 0.0]  # counts since reset, wide (the floor under the sensor)
        self.owed = [0.0, 0.0]  # the delta buffers: counts not yet reported (fraction kept)
        self._ovf = [False, False]  # a buffer overflowed (counts lost) since the last report
        self.lost = [0, 0]  # counts lost to overflow since the last report
        self._latched: list[int | None] = [None, None]
        self._bounds = (P.FRAME_PERIOD_MAX_BOUND_RESET, P.FRAME_PERIOD_MIN_BOUND_RESET)  # in force
        self.frame_clocks = self._period_clocks()
        self.frame_ns = P.frame_period_ns(self.frame_clocks)
        self._frame_origin = 0  # frame j of the current period ends at origin + j * frame_ns
        self._frame_k = max(0, t_ns) // self.frame_ns
        self._squal = 0
        self.needs_reset = False  # after a frame capture
        self._capture_ready_ns: int | None = None
        self._pixels: list[int] = []
        self._pixel_index = 0
        self._burst: list[int] = []  # the Motion_Burst bytes being clocked out
        self._phase: tuple | None = None  # ("r"|"w", reg, addr_last_rise_ns, ok) or ("burst", reg, index, ok)
        self._burst_phase: tuple | None = None  # the burst NCS last ended
        self._selected = False

    @property
    def cpi(self) -> int:
        return P.cpi_from_config(self._regs[P.CONFIGURATION_BITS])

    def pending(self) -> tuple[int, int]:
        """Whole counts in the delta buffers, not yet reported (latched deltas not included)."""
        return (math.floor(self.owed[0]), math.floor(self.owed[1]))

    def _period_clocks(self) -> int:
        """The frame period in 24 MHz clocks: Frame_Period_Max_Bound with Fixed_FR, else the
        automatic rate held between the bounds in force."""
        max_bound, min_bound = self._bounds
        if self._regs[P.EXTENDED_CONFIG] & P.EXTENDED_CONFIG_FIXED_FR:
            return max(1, max_bound)
        return max(1, min(max_bound, max(min_bound, P.FRAME_CLOCK_HZ // self.config.frame_rate_hz)))

    def _set_frame_period(self, t_ns: int) -> None:
        """Recompute the frame period; frames so far keep their times, the new period counts
        from the last frame boundary."""
        clocks = self._period_clocks()
        if clocks == self.frame_clocks:
            return
        self._advance(t_ns)
        self._frame_origin += self._frame_k * self.frame_ns
        self._frame_k = 0
        self.frame_clocks, self.frame_ns = clocks, P.frame_period_ns(clocks)

    def _advance(self, t_ns: int) -> None:
        """Integrate every frame that ended by ``t_ns``."""
        o, f = self._frame_origin, self.frame_ns
        k = max(0, t_ns - o) // f
        if k <= self._frame_k:
            return
        if self.needs_reset or t_ns < self._ready_ns or self._reset_high_since is not None:
            self._frame_k = k  # no tracking: motion in these frames is not seen
            return
        cpi, src, min_squal = self.cpi, self.source, self.config.min_squal
        hi, lo = self.config.buffer_counts, -self.config.buffer_counts  # owed must stay in [lo, hi)
        # idle time in closed form: a source that can say where the floor stands still
        # (``still_between``) lets whole runs of still frames be skipped at once; each of
        # them would add exactly 0 counts in the loop below, so the result is the same
        still = getattr(src, "still_between", None) if self.closed_form else None
        check = still is not None  # look for a still run here (at the start, after a still frame)
        # the fast path (not with SONARHIL_EXACT=1): the frames inside one drive phase from
        # a `FrameBlock`, the same numbers as frame by frame
        fast = self.fast and still is not None and getattr(src, "_timeline", None) is not None
        squal_k = -1  # the SQUAL at frame k's end, when a block has it
        j = self._frame_k + 1
        while j <= k:
            blk = self._block_at(o, f, j) if fast else None
            if blk is not None and check and blk.squal[j - blk.first] < 0:
                blk = None  # frame j did not move: let the still search decide
            if blk is None and check:
                j = _first_moving_frame(still, o, f, j, k)  # type: ignore[arg-type]
                if j > k:
                    break
                blk = self._block_at(o, f, j) if fast else None
            if blk is not None:
                e = min(k, blk.last)
                self._add_block(blk, j, e, cpi, min_squal, lo, hi)
                squal_k = blk.squal[e - blk.first]
                check = squal_k < 0
                j = e + 1
                continue
            mx, my = src.ground_motion_m(o + (j - 1) * f, o + j * f)
            check = still is not None and not (mx or my)
            squal_k = -1
            # SQUAL only gates motion: a still frame adds nothing whatever the floor, so it
            # is asked only for frames that moved (the robot stands still half of a run)
            if (mx or my) and src.surface_quality(o + j * f) >= min_squal:
                self._add_counts(mx, my, cpi, lo, hi)
            j += 1
        # the SQUAL register: the last frame's
        self._squal = squal_k if squal_k >= 0 else src.surface_quality(o + k * f)
        self._frame_k = k

    def _block_at(self, o: int, f: int, j: int) -> _Block | None:
        """The source's `FrameBlock` holding frame ``j`` (the last one is kept: a drive
        phase spans many polls), with its per-frame counts at the current resolution."""
        blk, src = self._block, self.source
        if blk is None or not (blk.first <= j <= blk.last and blk.o == o and blk.f == f and blk.source is src):
            frames = src.frame_block(o, f, j)  # type: ignore[attr-defined]
            blk = self._block = None if frames is None else _Block(frames, src)
        return blk

    def _add_block(self, blk: _Block, j: int, e: int, cpi: int, min_squal: int, lo: int, hi: int) -> None:
        """Frames ``j..e`` of ``blk`` into the delta buffers, as `_add_counts` frame by frame:
        a left fold of the same per-frame counts (frames that add nothing add 0.0, which
        leaves a sum that is never -0.0 as it is), unless a buffer may leave ``[lo, hi)`` on
        the way (then frame by frame, for the overflow)."""
        if blk.counts_for != (cpi, min_squal):
            blk.set_counts(cpi, min_squal)
        s, n = j - blk.first, e - j + 1
        owed, pos = self.owed, self.position
        # every partial sum stays within n * the largest count of the start (plus far more
        # than any rounding): then no frame can reach a buffer's end
        rx, ry = n * blk.big_x + 1.0, n * blk.big_y + 1.0
        if lo + rx <= owed[0] < hi - rx and lo + ry <= owed[1] < hi - ry:
            xs, ys = blk.cx[s : s + n], blk.cy[s : s + n]
            owed[0], owed[1] = reduce(add, xs, owed[0]), reduce(add, ys, owed[1])
            pos[0], pos[1] = reduce(add, xs, pos[0]), reduce(add, ys, pos[1])
            return
        mx, my = blk.frames.mx, blk.frames.my
        for i in range(s, s + n):
            if blk.squal[i] >= min_squal:
                self._add_counts(float(mx[i]), float(my[i]), cpi, lo, hi)

    def _add_counts(self, mx: float, my: float, cpi: int, lo: int, hi: int) -> None:
        """One frame's ground motion (metres) into the delta buffers; counts beyond a full
        buffer are lost (OVF)."""
        pos, owed = self.position, self.owed
        for axis, m in ((0, mx), (1, my)):
            c = P.counts_from_m(m, cpi)
            pos[axis] += c
            owed[axis] += c
            if not lo <= owed[axis] < hi:  # the buffer is full: these counts are lost
                whole = math.floor(owed[axis])
                keep = min(hi - 1, max(lo, whole))
                self.lost[axis] += whole - keep
                owed[axis] -= whole - keep
                self._ovf[axis] = True

    # -- the reset line ----------------------------------------------------------------
    def set_reset_line(self, t_ns: int, high: bool) -> None:
        """Drive the RESET pin (active high). A pulse of at least 10 us resets the part;
        the first access must come 500 us after the falling edge."""
        if high:
            if self._reset_high_since is None:
                self._advance(t_ns)
                self._reset_high_since = t_ns
            return
        if self._reset_high_since is None:
            return
        width = t_ns - self._reset_high_since
        self._reset_high_since = None
        if width < P.T_RESET_PULSE_NS:
            self._note(t_ns, "violation", f"adns3080: reset pulse {width} ns < {P.T_RESET_PULSE_NS} ns: not a reset")
            return
        self._power_on(t_ns)
        self._ready_ns = t_ns + P.T_RESET_WAIT_NS
        self._frame_k = self._ready_ns // self.frame_ns
        self._bexit_from = None

    def reset(self, t0_ns: int, t1_ns: int) -> None:
        """A reset pulse from ``t0_ns`` to ``t1_ns``."""
        self.set_reset_line(t0_ns, True)
        self.set_reset_line(t1_ns, False)

    # -- SPIModel ----------------------------------------------------------------------
    @property
    def selected(self) -> bool:
        """NCS is low (asserted)."""
        return self._selected

    def select(self, t_ns: int) -> None:
        self._selected = True
        if self._bexit_from is not None:
            high_ns, burst, self._bexit_from = t_ns - self._bexit_from, self._burst_phase, None
            if high_ns < P.T_BEXIT_NS and burst is not None:  # too short a pulse: still in the burst
                self._note(
                    t_ns,
                    "violation",
                    f"adns3080: tBEXIT: NCS high {high_ns} ns < {P.T_BEXIT_NS} ns after a "
                    f"burst of {burst[1]:#04x}: still in burst mode",
                    reg=burst[1],
                )
                self._phase = burst

    def deselect(self, t_ns: int) -> None:
        self._selected = False
        if self._phase is None:
            return
        if self._phase[0] == "burst":
            self._burst_phase, self._phase = self._phase, None  # NCS high ends a burst (after tBEXIT)
            self._bexit_from = t_ns
        elif self.config.ncs_aborts:
            self._note(t_ns, "ignored", f"adns3080: NCS high aborted the access to {self._phase[1]:#04x}")
            self._phase = None

    def take_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        if not self._selected:  # SCLK while NCS is high: the part ignores it, MISO floats
            self._note(t_ns, "ignored", f"adns3080: {len(tx)} byte(s) clocked while NCS is high")
            return b"\xff" * len(tx)
        out = bytearray()
        for i, byte in enumerate(tx):
            phase = self._phase
            if phase is not None and phase[0] == "burst" and phase[1] == P.MOTION_BURST and phase[2] > 0 and self.fast:
                out += self._motion_burst_rest(len(tx) - i, t_ns + len(tx) * byte_ns)
                break
            start = t_ns + i * byte_ns
            out.append(self._byte(start, start + byte_ns, byte, byte_ns))
        return bytes(out)

    def _motion_burst_rest(self, n: int, end: int) -> bytes:
        """The next ``n`` bytes of a Motion_Burst whose report is latched (its first byte
        clocked), ending at ``end``, at once: what `_burst_byte` gives byte by byte (the
        report's next bytes, then 0x00; stale MISO bytes in a burst that failed its timing).
        Nothing else can happen inside: MOSI is not read, and no timing rule applies
        between the bytes of a burst."""
        _, reg, index, ok = self._phase  # type: ignore[misc]
        self._phase = ("burst", reg, index + n, ok)
        self._prev_kind, self._prev_end_ns = "r", end
        if not ok:
            return bytes((self._miso,)) * n
        rest = bytes(self._burst[index : index + n]).ljust(n, b"\x00")
        self._miso = rest[-1]
        return rest

    def _note(self, t_ns: int, kind: str, why: str, **fields: object) -> None:
        self._notes.append(Note(t_ns, kind, {"why": why, **fields}))

    def _timing_ok(self, start: int, kind: str, reg: int) -> bool:
        if self._reset_high_since is not None or start < self._ready_ns:
            self._note(
                start, "violation", f"adns3080: access to {reg:#04x} during reset or within 500 us after it", reg=reg
            )
            return False
        if self._prev_kind is not None:
            name, need = _ACCESS_GAPS[self._prev_kind + kind]
            gap = start - self._prev_end_ns
            if gap < need:
                self._note(
                    start, "violation", f"adns3080: {name}: {gap} ns < {need} ns before access to {reg:#04x}", reg=reg
                )
                return False
        return True

    def _byte(self, start: int, end: int, byte: int, byte_ns: int) -> int:
        phase = self._phase
        if phase is None:  # an address byte
            reg = byte & 0x7F
            kind = "w" if byte & P.WRITE_BIT else "r"
            ok = self._timing_ok(start, kind, reg)
            # SPI mode 3: each bit opens with a falling SCLK edge and is sampled on the rising
            # edge half a bit later, so the byte's last rising edge is 7.5 bits in; tSRAD runs
            # from there to the data byte's first falling edge (its start)
            self._phase = (kind, reg, start + byte_ns * 15 // 16, ok)
            return self._miso
        if phase[0] == "w":
            _, reg, _, ok = phase
            self._phase = None
            self._prev_kind, self._prev_end_ns = "w", end
            if ok:
                self._write(start, reg, byte)
            return self._miso
        if phase[0] == "r":
            _, reg, addr_rise, ok = phase
            need = P.t_srad_ns(reg)
            if ok and start - addr_rise < need:
                self._note(
                    start,
                    "violation",
                    f"adns3080: tSRAD: {start - addr_rise} ns < {need} ns reading {reg:#04x}",
                    reg=reg,
                )
                ok = False
            self._prev_kind, self._prev_end_ns = "r", end
            if reg in (P.MOTION_BURST, P.PIXEL_BURST):
                self._phase = ("burst", reg, 0, ok)
                return self._burst_byte(start, end)
            self._phase = None
            if not ok:
                return self._miso
            self._miso = self._read(start, reg)
            return self._miso
        return self._burst_byte(start, end)

    def _burst_byte(self, start: int, end: int) -> int:
        _, reg, index, ok = self._phase  # type: ignore[misc]
        self._phase = ("burst", reg, index + 1, ok)
        self._prev_kind, self._prev_end_ns = "r", end
        if not ok:
            return self._miso
        if reg == P.PIXEL_BURST and index == 0:
            if self._capture_ready_ns is None:  # one note for the burst, then stale bytes
                self._note(start, "ignored", "adns3080: Pixel_Burst without a frame capture")
                self._phase = ("burst", reg, 1, False)
                return self._miso
            if not self._pixels_ready(start):
                self._phase = ("burst", reg, 1, False)
                return self._miso
        if reg == P.MOTION_BURST:
            if index == 0:
                self._advance(start)
                motion, dx, dy = self._latch(start)
                self._latched = [None, None]  # both deltas taken (`_take_delta`) by this burst
                self._burst = [
                    motion,
                    dx & 0xFF,
                    dy & 0xFF,
                    self._squal & 0xFF,
                    (self.config.shutter >> 8) & 0xFF,
                    self.config.shutter & 0xFF,
                    self.config.max_pixel,
                ]
            value = self._burst[index] if index < P.MOTION_BURST_LEN else 0x00
        else:
            value = self._next_pixel(start)
        self._miso = value
        return value

    # -- registers ---------------------------------------------------------------------
    def _latch(self, t_ns: int) -> tuple[int, int, int]:
        """Latch a report: (Motion, the deltas now latched for Delta_X and Delta_Y)."""
        if self.needs_reset:
            self._latched = [0, 0]
            return self._motion_res_bit(), 0, 0
        latched, owed = self._latched, self.owed
        if latched[0] or latched[1]:
            self._notes.append(Note(t_ns, "truth", {"adns_lost": [v or 0 for v in latched]}))
        ovf = self._ovf[0] or self._ovf[1]
        if ovf:  # what overflowed the buffers since the last report: gone for good
            self._notes.append(Note(t_ns, "truth", {"adns_overflow_lost": list(self.lost)}))
            self._ovf, self.lost = [False, False], [0, 0]
        x, y = _clamp8(math.floor(owed[0])), _clamp8(math.floor(owed[1]))
        owed[0] -= x
        owed[1] -= y
        latched[0], latched[1] = x, y
        motion = self._motion_res_bit()
        if ovf:
            motion |= P.MOTION_OVF
        if ovf or x or y:
            motion |= P.MOTION_MOT
        return motion, x, y

    def _motion_res_bit(self) -> int:
        return P.MOTION_RES if self.cpi == 1600 else 0

    def _take_delta(self, axis: int) -> int:
        value = self._latched[axis]
        self._latched[axis] = None
        if value is None:  # not latched by a Motion read: report (and clear) the counter now
            if self.needs_reset:
                return 0
            value = _clamp8(math.floor(self.owed[axis]))
            self.owed[axis] -= value
        return value

    def _read(self, t_ns: int, reg: int) -> int:
        self._advance(t_ns)
        regs = self._regs
        if reg == P.PRODUCT_ID:
            return P.PRODUCT_ID_VALUE
        if reg == P.INVERSE_PRODUCT_ID:
            return P.INVERSE_PRODUCT_ID_VALUE
        if reg == P.REVISION_ID:
            return P.REVISION_ID_VALUE
        if reg == P.MOTION:
            return self._latch(t_ns)[0]
        if reg in (P.DELTA_X, P.DELTA_Y):
            return self._take_delta(reg - P.DELTA_X) & 0xFF
        if reg == P.SQUAL:
            return self._squal & 0xFF
        if reg == P.PIXEL_SUM:
            return self.config.pixel_sum
        if reg == P.MAXIMUM_PIXEL:
            return self.config.max_pixel
        if reg == P.SHUTTER_UPPER:
            return (self.config.shutter >> 8) & 0xFF
        if reg == P.SHUTTER_LOWER:
            return self.config.shutter & 0xFF
        if reg in (P.FRAME_PERIOD_UPPER, P.FRAME_PERIOD_LOWER):
            period = self.frame_clocks
            return (period >> 8) & 0xFF if reg == P.FRAME_PERIOD_UPPER else period & 0xFF
        if reg == P.FRAME_CAPTURE:  # pixels one at a time, as ArduPilot reads them
            return self._next_pixel(t_ns)
        return regs.get(reg, 0x00)

    def _write(self, t_ns: int, reg: int, value: int) -> None:
        self._advance(t_ns)
        if reg == P.MOTION_CLEAR:
            self.owed = [o - math.floor(o) for o in self.owed]
            self._ovf, self.lost = [False, False], [0, 0]
            self._latched = [None, None]
            return
        if reg == P.FRAME_CAPTURE:
            if value != P.FRAME_CAPTURE_START:
                self._note(t_ns, "ignored", f"adns3080: Frame_Capture takes 0x83, got {value:#04x}", reg=reg)
                return
            self._start_capture(t_ns)
            return
        if reg == P.CONFIGURATION_BITS:
            old_cpi = self.cpi
            self._regs[reg] = value
            if self.cpi != old_cpi:  # keep whole counts, rescale the fraction to the new resolution
                for wide in (self.position, self.owed):
                    for axis in (0, 1):
                        whole = math.floor(wide[axis])
                        wide[axis] = whole + (wide[axis] - whole) * self.cpi / old_cpi
            return
        if reg in _STORED_DEFAULTS:
            self._regs[reg] = value
            if reg == P.FRAME_PERIOD_MAX_BOUND_UPPER:  # the bounds take effect now
                r = self._regs
                self._bounds = (
                    (r[P.FRAME_PERIOD_MAX_BOUND_UPPER] << 8) | r[P.FRAME_PERIOD_MAX_BOUND_LOWER],
                    (r[P.FRAME_PERIOD_MIN_BOUND_UPPER] << 8) | r[P.FRAME_PERIOD_MIN_BOUND_LOWER],
                )
            if reg in (P.FRAME_PERIOD_MAX_BOUND_UPPER, P.EXTENDED_CONFIG):
                self._set_frame_period(t_ns)
            return
        if reg == P.SROM_LOAD:
            self._note(t_ns, "ignored", "adns3080: SROM download is not emulated", reg=reg)
            return
        why = "read-only" if reg in _READ_ONLY else "not a register"
        self._note(t_ns, "ignored", f"adns3080: write to {reg:#04x} ({why})", reg=reg)

    # -- frame capture -----------------------------------------------------------------
    def _start_capture(self, t_ns: int) -> None:
        self._capture_ready_ns = t_ns + 3 * self.frame_ns + P.T_CAPTURE_EXTRA_NS
        step = self.cpi // 400  # decision: one pixel of floor texture per 1/400 inch
        ox = math.floor(self.position[0]) // step
        oy = math.floor(self.position[1]) // step
        pixels = []
        for row in range(P.FRAME_SIDE):
            for col in range(P.FRAME_SIDE):
                h = zlib.crc32(f"adns:{self.seed}:{ox + col}:{oy + row}".encode())
                pixels.append((h >> 8) & P.PIXEL_MASK)
        pixels[0] |= P.PIXEL_FIRST_BIT
        self._pixels = pixels
        self._pixel_index = 0
        self.needs_reset = True  # as on the real part, motion stops until a reset

    def _pixels_ready(self, t_ns: int) -> bool:
        if self._capture_ready_ns is not None and t_ns < self._capture_ready_ns:
            self._note(
                t_ns, "violation", f"adns3080: pixel read {self._capture_ready_ns - t_ns} ns before the frame is ready"
            )
            return False
        return True

    def _next_pixel(self, t_ns: int) -> int:
        if self._capture_ready_ns is None:
            self._note(t_ns, "ignored", "adns3080: pixel read without a frame capture")
            return 0x00
        if not self._pixels_ready(t_ns):
            return self._miso
        if self._pixel_index >= P.FRAME_PIXELS:
            return 0x00
        value = self._pixels[self._pixel_index]
        self._pixel_index += 1
        return value
