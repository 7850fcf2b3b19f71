"""CMPS03 rules: the bearing word read whole, and how often the bearing is worth reading."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from protocol import cmps03 as C

from .base import Context, Event, Finding, ms, rule
from .wire import CMPS03_I2C, i2c_accesses, registers_read

UPDATE_NS = 66_000_000  # docs/devices/cmps03.md CMPS03-DEC-4 (the PWM cycle's low time, CMPS03-PWM-1)
FAST_READS = 3  # reads in a row, each within one update period: a loop polling faster than the bearing changes
BEARING = (C.REG_BEARING_BYTE, C.REG_BEARING_HIGH, C.REG_BEARING_LOW)


@rule(
    "cmps03-word-read",
    "the bearing word is read as registers 2 and 3 in one read, high byte first",
    severity="warning",
    facts=("CMPS03-REG-3", "CMPS03-I2C-1"),
    fix="write 0x02 and read 2 bytes in one transaction (smbus read_i2c_block_data(0x60, 2, 2)); two single-byte "
    "reads can straddle a bearing update",
)
def _word_read(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for acc in i2c_accesses(events, CMPS03_I2C):
        regs = registers_read(acc)
        high, low = C.REG_BEARING_HIGH in regs, C.REG_BEARING_LOW in regs
        if high != low:
            half = "high" if high else "low"
            yield _word_read.finding(
                acc.ev,
                f"the bearing word's {half} byte read alone: the two halves can come from two updates",
                register=acc.reg,
            )


@rule(
    "cmps03-read-rate",
    "the bearing is not read faster than it updates (information only)",
    severity="info",
    facts=("CMPS03-DEC-4", "CMPS03-REG-6"),
    fix="read the bearing at most every 66 ms (or set a faster scan period); faster reads return the same value",
)
def _read_rate(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    period: dict[tuple[str, int], int] = {}
    unlock: dict[tuple[str, int], list[int]] = {}
    last: dict[tuple[str, int], int] = {}
    run: dict[tuple[str, int], int] = {}  # fast reads in a row
    for acc in i2c_accesses(events, CMPS03_I2C):
        key = (acc.port, acc.addr)
        if acc.op == "w":
            for i, value in enumerate(acc.data):
                reg = (acc.reg or 0) + i
                if reg in C.REG_UNLOCK:
                    unlock.setdefault(key, []).append(value)
                elif reg == C.REG_CALIBRATE and unlock.get(key, [])[-3:] == list(C.UNLOCK_CONFIG):
                    period[key] = C.SCAN_PERIOD_NS.get(value, period.get(key, UPDATE_NS))
            continue
        if not set(registers_read(acc)) & set(BEARING):
            continue
        prev, last[key] = last.get(key), acc.t_ns
        need = period.get(key, UPDATE_NS)
        if prev is None or acc.t_ns - prev >= need:
            run[key] = 0
            continue
        run[key] = run.get(key, 0) + 1
        if run[key] != FAST_READS - 1:
            continue  # a word and a byte read together is not a polling loop; three reads in a row are
        yield _read_rate.finding(
            acc.ev,
            f"bearing read {ms(acc.t_ns - prev)} after the last read; it updates every {ms(need)}",
            interval_ns=acc.t_ns - prev,
            update_ns=need,
        )
