"""The adns3080 host driver under drawn fault schedules, as a state machine in virtual time
(tests/driver_fault_machine.py; the judgement is sonarhil/fuzz_drivers.py's, the same as
`sonarhil fuzz --device` without a command)."""

import pytest
from hypothesis import settings

from driver_fault_machine import machine_for
from examples_budget import examples

Machine = machine_for("adns3080")
Machine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=12)
TestAdns3080UnderFaults = Machine.TestCase


class _StuckHigh:
    """An spidev whose MISO is stuck high: every byte reads 0xFF (a released or absent part)."""

    mode = max_speed_hz = 0

    def xfer2(self, data):
        return [0xFF] * len(data)


class _Clock:
    t = 0

    def now_ns(self):
        return self.t

    def sleep_ns(self, ns):
        self.t += ns


def test_a_stuck_miso_is_not_motion():
    """docs/devices/adns3080.md ADNS-MOT-1: Motion defines bits 7, 4 and 0 only, so 0xFF is no
    Motion byte. Found by the state machine above: the driver took it for motion with both
    deltas -1 and an overflow, on every poll, and added the counts."""
    from mapper.drivers.adns3080 import ADNS3080BadReply, ADNS3080Driver

    drv = ADNS3080Driver(_StuckHigh(), _Clock())
    for read in (drv.read_motion, drv.burst):
        with pytest.raises(ADNS3080BadReply, match="reserved bits"):
            read()
    assert drv.total_counts == [0, 0] and drv.overflows == 0


def test_a_stuck_miso_is_not_a_revision():
    """Product_ID and its inverse can read right and the bus stick before Revision_ID is read:
    0xff is then what MISO reads, not a revision (the state machine found it returned)."""
    from mapper.drivers.adns3080 import ADNS3080BadReply, ADNS3080Driver

    class ThenStuck(_StuckHigh):
        """Each register read is an address transfer, then a data transfer: data answers 0x17,
        0xe8, then the line sticks high."""

        def __init__(self):
            self.data = [0x17, 0xE8]
            self.calls = 0

        def xfer2(self, tx):
            self.calls += 1
            if self.calls % 2:
                return [0x00] * len(tx)  # the address byte
            return [self.data.pop(0) if self.data else 0xFF for _ in tx]

    drv = ADNS3080Driver(ThenStuck(), _Clock())
    with pytest.raises(ADNS3080BadReply, match="Revision_ID 0xff"):
        drv.check_product()
