"""ADNS-3080 rules: overflow, the Motion/Delta read order, the poll interval, the serial-port
timing (tSRAD, tSWW, tSWR, tSRW, tSRR) and the SPI mode and clock, all from the SPI transfers."""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterator, Sequence

from protocol import adns3080 as adns

from .base import Context, Event, Finding, ms, rule
from .wire import SpiAccess, spi_accesses

DESIGN_SPEED_M_S = 0.5  # docs/devices/adns3080.md ADNS-DRV-1: the speed a poll interval must cope with
MAX_COUNTS = 127  # ADNS-MOT-2: 8-bit two's complement deltas
MOTION_READS = (adns.MOTION, adns.MOTION_BURST)


def adns_register_reads(events: Sequence[Event], port_prefix: str = "spi") -> Iterator[tuple[int, str, int, bytes]]:
    """(t_ns, port, register, data) for every ADNS register read (kept for callers of the
    single-module rules)."""
    for acc in spi_accesses(events, port_prefix):
        if not acc.write:
            yield acc.ev["t_ns"], acc.port, acc.reg, acc.data


def _motion_byte(acc: SpiAccess) -> int | None:
    if acc.write or acc.reg not in MOTION_READS or not acc.data:
        return None
    return acc.data[0]


@rule(
    "adns-no-overflow",
    "the host reads the mouse deltas before they overflow (Motion OVF never set)",
    facts=("ADNS-MOT-1", "ADNS-MOT-4", "ADNS-DRV-1"),
    fix="poll Motion (or Motion_Burst) more often: at 1600 cpi and 0.5 m/s at least every 4 ms",
)
def _no_overflow(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    """A Motion byte clocked out before its delays (tSRAD, tSWR, tSRR) is not the register's value
    but whatever MISO held (ADNS-TIME-1, ADNS-DEC-1: the previous byte): adns-timing's finding,
    never evidence of an overflow (a stale Product_ID 0x17 has the OVF bit set).

    Each finding says how long before it the previous Motion read was and what the loop's median
    interval is. An overflow right after one stall of a loop that otherwise polls within
    ADNS-DRV-1's interval (the host not scheduled for a while: it happens to a Python loop on a
    loaded machine) is a warning: the counts are lost, but the loop is right; one in a loop that
    polls too slowly is an error."""
    me = _no_overflow
    last: dict[str, SpiAccess] = {}
    cpi: dict[str, int] = {}
    polls: dict[str, list[tuple[SpiAccess, int]]] = {}  # port -> Motion reads (on time) and the cpi in force
    overflows: list[tuple[SpiAccess, int, int]] = []  # access, motion byte, index in its port's polls
    for acc in spi_accesses(events):
        prev, last[acc.port] = last.get(acc.port), acc
        if acc.write and acc.reg == adns.CONFIGURATION_BITS and acc.data:
            cpi[acc.port] = adns.cpi_from_config(acc.data[0])
        motion = _motion_byte(acc)
        if motion is None or _timing_breaks(prev, acc):
            continue
        seq = polls.setdefault(acc.port, [])
        seq.append((acc, cpi.get(acc.port, 400)))
        if motion & adns.MOTION_OVF:
            overflows.append((acc, motion, len(seq) - 1))
    for acc, motion, i in overflows:
        seq = polls[acc.port]
        gaps = [b.t_ns - a.t_ns for (a, _), (b, _) in itertools.pairwise(seq)]
        gap = acc.t_ns - seq[i - 1][0].t_ns if i else None
        typical = int(statistics.median(gaps)) if len(gaps) >= 2 else None
        limit = _limit_ns(seq[i][1], adns.counts_from_m(DESIGN_SPEED_M_S, seq[i][1]))
        stall = gap is not None and typical is not None and typical <= limit and gap >= 2 * typical
        where = f" {ms(gap)} after the previous Motion read" if gap is not None else ""
        loop = f" (the loop's median interval {ms(typical)})" if typical is not None else ""
        yield me.finding(
            acc.ev,
            f"Motion reported OVF{where}{loop}: "
            + (
                "the host stalled once and counts were lost (the loop itself is fast enough)"
                if stall
                else "the host polled too slowly and counts were clamped"
            ),
            severity="warning" if stall else None,
            register=f"0x{acc.reg:02x}",
            value=f"0x{motion:02x}",
            gap_ns=gap,
            interval_ns=typical,
            limit_ns=limit,
        )


@rule(
    "adns-motion-order",
    "Motion is read before Delta_X/Delta_Y, and the deltas before the next Motion",
    facts=("ADNS-MOT-3", "ADNS-MOT-2", "ADNS-MOT-5"),
    fix="read 0x02, then 0x03 and 0x04 when MOT is set (or read Motion_Burst 0x50); never a delta alone",
)
def _motion_order(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _motion_order
    frozen: dict[str, set[int]] = {}  # deltas frozen by a Motion read with MOT set and not yet read
    armed: dict[str, set[int]] = {}  # deltas a Motion read has made valid to read
    for acc in spi_accesses(events):
        if acc.write:
            continue
        port = acc.port
        if acc.reg == adns.MOTION_BURST:
            frozen[port], armed[port] = set(), set()
        elif acc.reg == adns.MOTION and acc.data:
            left = frozen.get(port, set())
            if left:
                names = " and ".join("Delta_X" if r == adns.DELTA_X else "Delta_Y" for r in sorted(left))
                yield me.finding(
                    acc.ev, f"Motion read again before {names}: the frozen motion is lost", unread=sorted(left)
                )
            mot = bool(acc.data[0] & adns.MOTION_MOT)
            frozen[port] = {adns.DELTA_X, adns.DELTA_Y} if mot else set()
            armed[port] = {adns.DELTA_X, adns.DELTA_Y}
        elif acc.reg in (adns.DELTA_X, adns.DELTA_Y):
            name = "Delta_X" if acc.reg == adns.DELTA_X else "Delta_Y"
            if acc.reg not in armed.get(port, set()):
                yield me.finding(acc.ev, f"{name} read without reading Motion first", register=f"0x{acc.reg:02x}")
            armed.setdefault(port, set()).discard(acc.reg)
            frozen.setdefault(port, set()).discard(acc.reg)


def _limit_ns(cpi: int, counts_per_s: float) -> int:
    """The longest poll interval that keeps the deltas within 127 counts at ``counts_per_s``."""
    return round(MAX_COUNTS / counts_per_s * 1e9)


def _speed_counts_per_s(seq: list[tuple[SpiAccess, int, int, int]]) -> float | None:
    """The fastest floor speed the deltas show (counts a second, over each poll interval), None if
    they show no motion at all."""
    best = 0.0
    for (a, *_), (b, _m, _c, counts) in itertools.pairwise(seq):
        if b.t_ns > a.t_ns and counts:
            best = max(best, counts / ((b.t_ns - a.t_ns) / 1e9))
    return best or None


@rule(
    "adns-poll-interval",
    "a host polling the mouse does so often enough for the speed and resolution in force (127 counts a report)",
    severity="warning",
    facts=("ADNS-DRV-1", "ADNS-REG-4", "ADNS-MOT-2", "ADNS-MOT-1"),
    fix="poll at least every 16 ms at 400 cpi, every 4 ms at 1600 cpi (at 0.5 m/s), or lower the resolution",
)
def _poll_interval(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    """The speed in force is the fastest the deltas show; a trace whose deltas show no motion
    (a still floor, or deltas never read) is judged at ADNS-DRV-1's design speed, 0.5 m/s. The
    loop's interval is the median of its gaps: a pause between loops or a host the scheduler
    stalled once does not make it slow (counts lost in a stall are adns-no-overflow's)."""
    cpi: dict[str, int] = {}
    reads: dict[str, list[tuple[SpiAccess, int, int, int]]] = {}  # port -> access, motion, cpi, max |delta|
    for acc in spi_accesses(events):
        if acc.write and acc.reg == adns.CONFIGURATION_BITS and acc.data:
            cpi[acc.port] = adns.cpi_from_config(acc.data[0])
            continue
        seq = reads.setdefault(acc.port, [])  # this port's polls so far
        motion = _motion_byte(acc)
        if motion is not None:
            counts = (
                max(abs(adns.s8(b)) for b in acc.data[1:3]) if acc.reg == adns.MOTION_BURST and acc.data[1:3] else 0
            )
            seq.append((acc, motion, cpi.get(acc.port, 400), counts))
        elif not acc.write and acc.reg in (adns.DELTA_X, adns.DELTA_Y) and acc.data and seq:
            poll, mot, res, counts = seq[-1]
            seq[-1] = (poll, mot, res, max(counts, abs(adns.s8(acc.data[0]))))
    for port, polls in reads.items():
        observed = _speed_counts_per_s(polls)
        by_cpi: dict[int, list[tuple[int, SpiAccess]]] = {}
        for a, b in itertools.pairwise(polls):
            by_cpi.setdefault(b[2], []).append((b[0].t_ns - a[0].t_ns, b[0]))
        for res, gaps in by_cpi.items():
            if len(gaps) < 2:
                continue  # two reads are not a polling loop
            rate = observed if observed is not None else adns.counts_from_m(DESIGN_SPEED_M_S, res)
            limit = _limit_ns(res, rate)
            typical = int(statistics.median(g for g, _ in gaps))
            if typical <= limit:
                continue
            first = next(acc for g, acc in gaps if g > limit)
            speed = "the speed the deltas show" if observed is not None else "0.5 m/s (ADNS-DRV-1)"
            yield _poll_interval.finding(
                first.ev,
                f"Motion polled every {ms(typical)} (median of {len(gaps)} intervals) at {res} cpi: at {speed} the "
                f"deltas pass 127 counts after {ms(limit)}",
                port=port,
                interval_ns=typical,
                longest_ns=max(g for g, _ in gaps),
                limit_ns=limit,
                cpi=res,
                counts_per_s=round(rate, 1),
            )


@rule(
    "adns-timing",
    "the serial-port delays are kept: tSRAD (50 us, 75 us for Motion) before data, tSWW/tSWR 50 us after a write",
    facts=("ADNS-TIME-1", "ADNS-TIME-2", "ADNS-SPI-2"),
    fix="split a read into the address transfer, a delay (delay_usecs=75 or a sleep) and the data transfer; wait "
    "50 us after each write",
)
def _timing(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _timing
    last: dict[str, SpiAccess] = {}
    for acc in spi_accesses(events):
        prev = last.get(acc.port)
        last[acc.port] = acc
        for name, gap, need in _timing_breaks(prev, acc):
            if name == "tSRAD":
                message = f"tSRAD: data of 0x{acc.reg:02x} clocked {gap} ns after its address (at least {need} ns)"
            else:
                assert prev is not None
                message = (
                    f"{name}: {gap} ns after the {'write' if prev.write else 'read'} of 0x{prev.reg:02x}, before the "
                    f"access to 0x{acc.reg:02x} (at least {need} ns)"
                )
            yield me.finding(acc.ev, message, gap_ns=gap, need_ns=need)


def _timing_breaks(prev: SpiAccess | None, acc: SpiAccess) -> list[tuple[str, int, int]]:
    """The serial-port minimums (ADNS-TIME-1, ADNS-TIME-2) that ``acc`` breaks, as (name, gap,
    need): the delay after the previous access, then tSRAD before a read's data."""
    out = []
    if prev is not None and prev.end_ns is not None:
        gap = acc.t_ns - prev.end_ns
        need = (
            (adns.T_SWW_NS if acc.write else adns.T_SWR_NS)
            if prev.write
            else (adns.T_SRW_NS if acc.write else adns.T_SRR_NS)
        )
        if gap < need:
            out.append(
                (("tSWW" if acc.write else "tSWR") if prev.write else ("tSRW" if acc.write else "tSRR"), gap, need)
            )
    if not acc.write and acc.addr_edge_ns is not None and acc.data_ns is not None:
        gap = acc.data_ns - acc.addr_edge_ns
        if gap < adns.t_srad_ns(acc.reg):
            out.append(("tSRAD", gap, adns.t_srad_ns(acc.reg)))
    return out


@rule(
    "adns-spi-mode",
    "the host talks to the ADNS-3080 in SPI mode 3 at no more than 2 MHz",
    facts=("ADNS-SPI-1",),
    fix="spidev: mode = 3, max_speed_hz <= 2_000_000",
)
def _spi_mode(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    seen: set[tuple[str, object, object]] = set()
    for ev in events:
        if ev["kind"] != "spi" or not str(ev["port"]).startswith("spi"):
            continue
        mode, speed = ev.get("mode"), ev.get("speed_hz")
        bad_mode = isinstance(mode, int) and mode != adns.SPI_MODE
        bad_speed = isinstance(speed, int) and speed > adns.SPI_MAX_HZ
        key = (str(ev["port"]), mode if bad_mode else None, speed if bad_speed else None)
        if not (bad_mode or bad_speed) or key in seen:
            continue
        seen.add(key)
        parts = ([f"mode {mode} (the part speaks mode 3)"] if bad_mode else []) + (
            [f"SCLK {speed} Hz (at most 2 MHz)"] if bad_speed else []
        )
        yield _spi_mode.finding(ev, "SPI " + " and ".join(parts), mode=mode, speed_hz=speed)
