"""SRF02 datasheet checks, I2C mode (docs/devices/srf02.md): the registers, the 65 ms busy window
seen by polling register 0, no acknowledge while ranging, and the result readable by 70 ms."""

from __future__ import annotations

from typing import Any

from protocol import srf02
from sonarhil.selftest.core import NotRun, check, expect, ms

POLL_NS = 1_000_000


def _bus(target: Any) -> Any:
    bus = target.i2c()
    try:
        bus.read_byte_data(target.srf02_i2c_address, srf02.REG_UNUSED)
    except OSError:
        raise NotRun(f"no SRF02 answers at {target.srf02_i2c_address:#04x} on the I2C bus") from None
    return bus


def start(target: Any, bus: Any) -> int:
    """Start a ranging in cm; the time the write ended."""
    bus.write_byte_data(target.srf02_i2c_address, srf02.REG_COMMAND, srf02.REAL_RANGE_CM)
    return int(target.clock.now_ns())


@check("srf02-i2c", "registers", "SRF02-I2C-1", "SRF02-I2C-2", "SRF02-DEC-10")
def test_registers(target: Any) -> None:
    bus = _bus(target)
    regs = bus.read_i2c_block_data(target.srf02_i2c_address, 0, srf02.NUM_REGISTERS)
    target.measured("registers 0..5: " + " ".join(f"{b:02x}" for b in regs))
    target.record("srf02.version", regs[0])
    expect(1 <= regs[0] <= 0xFE, f"software revision {regs[0]:#04x} is not 1..254")
    expect(regs[1] == srf02.UNUSED_VALUE, f"register 1 reads {regs[1]:#04x}, want 0x80")


@check("srf02-i2c", "65 ms busy (polling register 0)", "SRF02-TIMING-2", "SRF02-I2C-5")
def test_busy_65ms(target: Any) -> None:
    bus = _bus(target)
    # timed from when the write began, not from its return: a host descheduled after the
    # transaction must not take that delay off the part's window (a correct part failing under
    # load); the write's own wire time (0.3 ms at 100 kHz) is the price
    t0 = int(target.clock.now_ns())
    start(target, bus)
    ready = None
    while target.clock.now_ns() - t0 < 2 * srf02.READY_NS:
        try:
            if bus.read_byte_data(target.srf02_i2c_address, srf02.REG_REVISION) != srf02.BUSY_VALUE:
                ready = target.clock.now_ns() - t0
                break
        except OSError:
            pass  # not acknowledged: still ranging (SRF02-I2C-4)
        if target.clock.now_ns() - t0 < srf02.MAX_RANGING_NS - 5_000_000:
            target.clock.sleep_ns(POLL_NS)  # near the boundary: back to back, a poll's wire time apart
    expect(ready is not None, "still busy after 140 ms")
    assert ready is not None
    target.measured(f"ready after {ms(ready)}")
    target.record("srf02.busy_ns", ready)
    expect(ready >= srf02.MAX_RANGING_NS, f"ready after {ms(ready)}: before the 65 ms window ended")
    expect(ready <= srf02.READY_NS + 2 * POLL_NS, f"ready after {ms(ready)}: later than 70 ms")


@check("srf02-i2c", "no answer while ranging", "SRF02-I2C-4")
def test_silent_while_ranging(target: Any) -> None:
    bus = _bus(target)
    t0 = start(target, bus)
    target.clock.sleep_ns(10_000_000)
    try:
        value = bus.read_byte_data(target.srf02_i2c_address, srf02.REG_REVISION)
    except OSError as exc:
        target.measured(f"not acknowledged ({exc.strerror or exc})")
        target.record("srf02.i2c_busy", "nak")
        return
    finally:
        target.clock.sleep_ns(max(0, t0 + 80_000_000 - target.clock.now_ns()))
    target.record("srf02.i2c_busy", "ack")
    target.measured(f"acknowledged, read {value:#04x}")
    expect(False, f"acknowledged its address 10 ms into a ranging and read {value:#04x}")


@check("srf02-i2c", "ready by 70 ms", "SRF02-TIMING-1", "SRF02-I2C-5")
def test_ready_by_70ms(target: Any) -> None:
    bus = _bus(target)
    t0 = start(target, bus)
    target.clock.sleep_ns(t0 + srf02.READY_NS - target.clock.now_ns())
    try:
        regs = bus.read_i2c_block_data(target.srf02_i2c_address, 0, 4)
    except OSError as exc:
        expect(False, f"not acknowledged at 70 ms ({exc.strerror or exc})")
        return
    target.measured(f"revision {regs[0]:#04x}, {srf02.decode_result(bytes(regs[2:4]))} cm at 70 ms")
    expect(regs[0] != srf02.BUSY_VALUE, "register 0 still reads 0xff at 70 ms")
