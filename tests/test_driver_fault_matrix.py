"""Driver x fault kind x outcome (issue 11): every result is correct (within the unit's
resolution), or the driver's documented exception, or -- only where the protocol cannot
tell -- a wrong value inside the documented bound of what slips through. Never a hang:
every call is bounded in virtual time. The table is docs/faults.md's "What a caller gets".

Each cell: fault rate 0.3 on the device's I2C address, N calls, in virtual time.
"""

from __future__ import annotations

import pytest

from emulators.buses.i2c import I2CBus
from emulators.clock import VirtualClock
from emulators.devices.cmps03 import CMPS03, CMPS03Config
from emulators.devices.sources import FixedHeading
from emulators.devices.srf02 import SRF02I2C, SRF02Config
from emulators.devices.tic import TicController, TicI2C
from emulators.faults import FaultyI2C
from emulators.ports.smbus import VirtualSMBus
from mapper.drivers.cmps03 import CMPS03BadReply, CMPS03Driver, CMPS03NoDevice
from mapper.drivers.srf02 import SRF02BadReply, SRF02I2CDriver, SRF02NoDevice, SRF02Timeout
from mapper.drivers.tic import TicBadReply, TicI2CDriver, TicTimeout
from sonarhil.fuzz_drivers import Stepping  # a different distance every ping, remembered

N = 60
RATE = 0.3
MS = 1_000_000
I2C_FAULTS = ("nak", "busy", "corrupt")


def _bus(model, fault: str, seed: int, address: int):
    clock = VirtualClock()
    bus = I2CBus()
    faulty = FaultyI2C(model, {"seed": seed, fault: RATE})
    bus.attach(address, faulty)
    return clock, VirtualSMBus(bus, clock), faulty


def _tally(outcomes: dict, key: str) -> None:
    outcomes[key] = outcomes.get(key, 0) + 1


# -- CMPS03 ------------------------------------------------------------------------------
@pytest.mark.parametrize("fault", I2C_FAULTS)
@pytest.mark.parametrize("heading", [0.0, 77.3, 359.96])
def test_cmps03_bearings_under_faults(fault: str, heading: float) -> None:
    cfg = CMPS03Config(noise_sigma_deg=0.0)
    ref_clock = VirtualClock()
    ref_bus = I2CBus()
    ref_bus.attach(0x60, CMPS03(FixedHeading(heading), config=cfg))
    want_byte, want_word = CMPS03Driver(VirtualSMBus(ref_bus, ref_clock), ref_clock).bearings()
    clock, smbus, faulty = _bus(CMPS03(FixedHeading(heading), config=cfg), fault, 5, 0x60)
    drv = CMPS03Driver(smbus, clock)
    outcomes: dict[str, int] = {}
    for _ in range(N):
        t0 = clock.now_ns()
        try:
            byte, word = drv.bearing_byte(), drv.bearing_word()
        except (CMPS03BadReply, CMPS03NoDevice) as exc:
            _tally(outcomes, type(exc).__name__)
        else:
            assert byte == want_byte, (fault, byte, want_byte)  # never a wrong byte
            if word == want_word:
                _tally(outcomes, "correct")
            else:  # only a low-order word bit can slip past the byte check (corrupt only)
                assert fault == "corrupt" and abs(word - want_word) <= 8, (fault, word, want_word)
                _tally(outcomes, "low-bit word error <= 0.8 deg")
        assert clock.now_ns() - t0 < 20 * MS  # bounded: retries are 1 ms apart
        clock.sleep_ns(37 * MS)
    print(f"\n{fault}: {outcomes}")
    assert outcomes.get("correct", 0) > 0 and faulty.injected > 0, outcomes


# -- Tic over I2C ---------------------------------------------------------------------------
@pytest.mark.parametrize("fault", I2C_FAULTS)
def test_tic_i2c_position_under_faults(fault: str) -> None:
    ctl = TicController()
    clock, smbus, faulty = _bus(TicI2C(ctl), fault, 9, 14)
    drv = TicI2CDriver(smbus, clock)
    for _ in range(50):  # set a position (a NAKed write raises: try again)
        try:
            drv.halt_and_set_position(123_457)
            break
        except TicTimeout:
            clock.sleep_ns(MS)
    want = 123_457
    outcomes: dict[str, int] = {}
    for _ in range(N):
        t0 = clock.now_ns()
        try:
            position, velocity = drv.position_and_velocity()
        except (TicBadReply, TicTimeout) as exc:
            _tally(outcomes, type(exc).__name__)
        else:
            if (position, velocity) == (want, 0):
                _tally(outcomes, "correct")
            else:
                # no checksum on I2C: a flipped low bit inside what the speed limit allows
                # between reads passes (corrupt only); a stuck bus or a NAK never does
                assert fault == "corrupt", (fault, position, velocity)
                assert position == want or abs(position - want) <= 2 * (P_REACH_PER_MS * 10 + 1)
                _tally(outcomes, "undetectable corruption")
        assert clock.now_ns() - t0 < 20 * MS
        clock.sleep_ns(7 * MS)
    print(f"\n{fault}: {outcomes}")
    assert outcomes.get("correct", 0) > 0 and faulty.injected > 0, outcomes
    if fault != "corrupt":
        assert set(outcomes) <= {"correct", "TicBadReply", "TicTimeout"}


P_REACH_PER_MS = 500_000_000 // 10_000_000  # the Tic's speed limit: steps a ms


# -- SRF02 in I2C mode --------------------------------------------------------------------
@pytest.mark.parametrize("fault", I2C_FAULTS)
@pytest.mark.parametrize("policy", ["nak", "ack"])
def test_srf02_i2c_polling_driver_under_faults(fault: str, policy: str) -> None:
    source = Stepping()
    model = SRF02I2C(source=source, config=SRF02Config(i2c_busy_policy=policy))
    clock, smbus, faulty = _bus(model, fault, 3, 0x70)
    drv = SRF02I2CDriver(smbus, clock, 0x70, poll=True)
    outcomes: dict[str, int] = {}
    for _ in range(N):
        t0 = clock.now_ns()
        n_before = len(source.pings)
        try:
            cm = drv.range_cm()
        except (SRF02Timeout, SRF02NoDevice, SRF02BadReply) as exc:
            _tally(outcomes, type(exc).__name__)
        else:
            assert len(source.pings) == n_before + 1  # this call's ranging, not the previous one
            if abs(cm - source.pings[-1]) <= 1:
                _tally(outcomes, "correct")
            else:  # no checksum: a flipped bit in the result bytes (corrupt only)
                assert fault == "corrupt", (fault, cm, source.pings[-1])
                _tally(outcomes, "undetectable corruption")
        assert clock.now_ns() - t0 < 250 * MS  # the window, the poll timeout, a retry wait
        clock.sleep_ns(3 * MS)
    print(f"\n{fault}: {outcomes}")
    assert outcomes.get("correct", 0) > 0 and faulty.injected > 0, outcomes
    if fault != "corrupt":
        assert set(outcomes) <= {"correct", "SRF02Timeout", "SRF02NoDevice", "SRF02BadReply"}
