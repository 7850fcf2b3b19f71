"""ADNS-3080 datasheet checks (docs/devices/adns3080.md): product and inverse IDs, Motion latching
the deltas, reading clearing them, and accesses at exactly the timing minimums."""

from __future__ import annotations

from typing import Any

from protocol import adns3080 as adns
from sonarhil.selftest.core import check, expect


def read(target: Any, spi: Any, register: int, t_srad_ns: int | None = None) -> int:
    """A register read: the address, tSRAD (ADNS-TIME-1), the data byte; then tSRR."""
    spi.xfer2([adns.read_address(register)])
    target.clock.sleep_ns(adns.t_srad_ns(register) if t_srad_ns is None else t_srad_ns)
    value = int(spi.xfer2([0])[0])
    target.clock.sleep_ns(1_000)  # tSRR / tSRW 250 ns (ADNS-TIME-2), with room
    return value


def write(target: Any, spi: Any, register: int, value: int) -> None:
    spi.xfer2([adns.write_address(register), value])
    target.clock.sleep_ns(adns.T_SWW_NS)  # tSWW = tSWR (ADNS-TIME-2)


@check("adns3080", "product and inverse IDs", "ADNS-REG-2", "ADNS-SPI-2")
def test_product_ids(target: Any) -> None:
    spi = target.spi()
    pid, inverse = read(target, spi, adns.PRODUCT_ID), read(target, spi, adns.INVERSE_PRODUCT_ID)
    target.measured(f"Product_ID {pid:#04x}, Inverse {inverse:#04x}")
    expect(pid == adns.PRODUCT_ID_VALUE, f"Product_ID {pid:#04x}, want 0x17")
    expect(inverse == adns.INVERSE_PRODUCT_ID_VALUE, f"Inverse_Product_ID {inverse:#04x}, want 0xe8")


MOVE = "slide the sensor slowly over a textured surface during the next second"


@check("adns3080", "Motion latches the deltas", "ADNS-MOT-1", "ADNS-MOT-3", "ADNS-MOT-2", setup=MOVE)
def test_motion_latching(target: Any) -> None:
    spi = target.spi()
    target.setup(MOVE, lambda: target.move_floor(0.05))
    write(target, spi, adns.MOTION_CLEAR, 0)
    target.clock.sleep_ns(20_000_000)
    motion = read(target, spi, adns.MOTION)
    dx, dy = adns.s8(read(target, spi, adns.DELTA_X)), adns.s8(read(target, spi, adns.DELTA_Y))
    target.measured(f"Motion {motion:#04x}, deltas ({dx}, {dy})")
    expect(bool(motion & adns.MOTION_MOT), f"Motion {motion:#04x}: MOT not set after moving")
    expect((dx, dy) != (0, 0), "MOT set but both deltas read 0")


STILL = "hold the sensor still on a textured surface"


@check("adns3080", "reading clears the deltas", "ADNS-MOT-2", "ADNS-MOT-6", setup=STILL)
def test_delta_clearing(target: Any) -> None:
    def moved_then_still() -> None:
        target.move_floor(0.05)
        target.clock.sleep_ns(10_000_000)
        target.move_floor(0.0)

    spi = target.spi()
    target.setup(STILL, moved_then_still)
    read(target, spi, adns.MOTION)  # latch whatever moved before
    read(target, spi, adns.DELTA_X), read(target, spi, adns.DELTA_Y)
    target.clock.sleep_ns(5_000_000)
    again = [read(target, spi, r) for r in (adns.MOTION, adns.DELTA_X, adns.DELTA_Y)]
    write(target, spi, adns.MOTION_CLEAR, 0)
    after_clear = read(target, spi, adns.MOTION)
    target.measured(
        f"after reading: Motion {again[0]:#04x}, deltas {again[1]}, {again[2]}; after clear {after_clear:#04x}"
    )
    expect(not again[0] & adns.MOTION_MOT and again[1:] == [0, 0], f"still, yet Motion/deltas read {again}")
    expect(not after_clear & adns.MOTION_MOT, f"Motion {after_clear:#04x} after Motion_Clear")


@check("adns3080", "accesses at the timing minimums", "ADNS-TIME-1", "ADNS-TIME-2", "ADNS-REG-4")
def test_timing_minimums(target: Any) -> None:
    spi = target.spi()
    pid = read(target, spi, adns.PRODUCT_ID, adns.T_SRAD_NS)  # exactly tSRAD, 50 µs
    motion = read(target, spi, adns.MOTION, adns.T_SRAD_MOTION_NS)  # exactly 75 µs for Motion
    config = read(target, spi, adns.CONFIGURATION_BITS)
    write(target, spi, adns.CONFIGURATION_BITS, config ^ 0x10)  # resolution bit; tSWR = 50 µs after
    changed = read(target, spi, adns.CONFIGURATION_BITS, adns.T_SRAD_NS)
    write(target, spi, adns.CONFIGURATION_BITS, config)
    restored = read(target, spi, adns.CONFIGURATION_BITS)
    target.measured(f"Product_ID {pid:#04x} at 50 µs; Configuration {config:#04x} -> {changed:#04x} -> {restored:#04x}")
    expect(pid == adns.PRODUCT_ID_VALUE, f"Product_ID read at tSRAD = 50 µs gave {pid:#04x}")
    expect(motion & 0x6E == 0, f"Motion read at 75 µs gave {motion:#04x}: reserved bits set")
    expect(changed == config ^ 0x10, f"wrote {config ^ 0x10:#04x}, read back {changed:#04x} 50 µs later")
    expect(restored == config, f"restored {config:#04x}, read {restored:#04x}")
