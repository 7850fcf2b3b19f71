"""CMPS03 datasheet checks (docs/devices/cmps03.md): the registers, the word's range 0..3599 over
a full turn, the byte and the word telling the same bearing, and the update period."""

from __future__ import annotations

import itertools
from typing import Any

from protocol import cmps03
from sonarhil.selftest.core import NotRun, check, expect, ms


def _bus(target: Any) -> Any:
    bus = target.i2c()
    try:
        bus.read_byte_data(target.cmps03_address, cmps03.REG_REVISION)
    except OSError:
        raise NotRun(f"no CMPS03 answers at {target.cmps03_address:#04x} on the I2C bus") from None
    return bus


def bearing(target: Any, bus: Any) -> tuple[int, int]:
    """(byte, word) read together: registers 1..3 in one transfer (CMPS03-I2C-1)."""
    raw = bus.read_i2c_block_data(target.cmps03_address, cmps03.REG_BEARING_BYTE, 3)
    return raw[0], cmps03.decode_word(raw[1], raw[2])


def disagreement(byte: int, word: int) -> int:
    """How far apart byte and word are, in byte counts, round the circle."""
    want = round(word * cmps03.BYTE_FULL_CIRCLE / cmps03.WORD_FULL_CIRCLE) % cmps03.BYTE_FULL_CIRCLE
    d = abs(byte - want) % cmps03.BYTE_FULL_CIRCLE
    return min(d, cmps03.BYTE_FULL_CIRCLE - d)


@check("cmps03", "registers", "CMPS03-I2C-1", "CMPS03-REG-1", "CMPS03-REG-3", "CMPS03-I2C-2")
def test_registers(target: Any) -> None:
    bus = _bus(target)
    regs = bus.read_i2c_block_data(target.cmps03_address, 0, cmps03.NUM_REGISTERS)
    single = [bus.read_byte_data(target.cmps03_address, r) for r in (cmps03.REG_REVISION,)]
    word = cmps03.decode_word(regs[cmps03.REG_BEARING_HIGH], regs[cmps03.REG_BEARING_LOW])
    target.measured(f"revision {regs[0]}, byte {regs[1]}, word {word}")
    target.record("cmps03.revision", regs[0])
    expect(len(regs) == cmps03.NUM_REGISTERS, f"read {len(regs)} of 16 registers in one transfer")
    expect(single[0] == regs[0], f"register 0 reads {single[0]} alone, {regs[0]} in a block")
    expect(word < cmps03.WORD_FULL_CIRCLE, f"word {word} is not 0..3599")


@check("cmps03", "byte and word agree", "CMPS03-REG-2", "CMPS03-REG-3", "CMPS03-DEC-7")
def test_byte_word_agree(target: Any) -> None:
    bus = _bus(target)
    worst = (0, 0, 0)
    for _ in range(20):
        byte, word = bearing(target, bus)
        if disagreement(byte, word) >= worst[0]:
            worst = (disagreement(byte, word), byte, word)
        target.clock.sleep_ns(20_000_000)
    target.measured(f"worst: byte {worst[1]} for word {worst[2]} ({worst[0]} counts apart)")
    expect(worst[0] <= 1, f"byte {worst[1]} for word {worst[2]}: {worst[0]} counts apart")


TURN = "turn the compass slowly through a full circle, level, within the next 8 s"


@check("cmps03", "word range 0..3599 over a turn", "CMPS03-REG-3", "CMPS03-REG-2", setup=TURN)
def test_word_range_full_turn(target: Any) -> None:
    bus = _bus(target)
    target.setup(TURN, lambda: target.turn_compass(60.0))
    t0 = target.clock.now_ns()
    words, worst = [], 0
    while target.clock.now_ns() - t0 < 8_000_000_000:
        byte, word = bearing(target, bus)
        words.append(word)
        worst = max(worst, disagreement(byte, word))
        target.clock.sleep_ns(20_000_000)
    sectors = {w * 12 // cmps03.WORD_FULL_CIRCLE for w in words if w < cmps03.WORD_FULL_CIRCLE}
    target.measured(f"words {min(words)}..{max(words)}, {len(sectors)} of 12 sectors seen")
    expect(max(words) < cmps03.WORD_FULL_CIRCLE, f"word {max(words)} is beyond 3599")
    expect(len(sectors) >= 10, f"the turn covered only {len(sectors)} of 12 30° sectors")
    expect(worst <= 1, f"byte and word {worst} counts apart while turning")


PERIOD = "keep turning the compass slowly (the bearing must change) for the next 3 s"


@check("cmps03", "update period", "CMPS03-REG-6", "CMPS03-DEC-4", setup=PERIOD)
def test_update_period(target: Any) -> None:
    bus = _bus(target)
    target.setup(PERIOD, lambda: target.turn_compass(30.0))
    t0 = target.clock.now_ns()
    changes, last = [], bearing(target, bus)[1]
    while target.clock.now_ns() - t0 < 3_000_000_000:
        word = bearing(target, bus)[1]
        if word != last:
            changes.append(target.clock.now_ns())
            last = word
        target.clock.sleep_ns(2_000_000)
    gaps = sorted(b - a for a, b in itertools.pairwise(changes))
    expect(len(gaps) >= 3, f"the bearing changed only {len(changes)} times in 3 s")
    median = gaps[len(gaps) // 2]
    target.measured(f"median {ms(median)}, shortest {ms(gaps[0])} between updates")
    target.record("cmps03.update_ns", median)
    # the fastest documented scan period is 33 ms (CMPS03-REG-6); polling adds up to 2 ms of jitter
    expect(gaps[0] >= 30_000_000, f"bearing changed {ms(gaps[0])} after the previous change: faster than 33 ms")
