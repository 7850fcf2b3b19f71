"""The Tic serial driver with CRC (`TicSerialDriver(crc=True)` on a Tic with setting 0x0B) under
drawn fault schedules, as a state machine in virtual time (tests/driver_fault_machine.py; the
judgement is sonarhil/fuzz_drivers.py's, the same as `sonarhil fuzz --device tic` without a
command)."""

from hypothesis import settings

from driver_fault_machine import machine_for
from examples_budget import examples

Machine = machine_for("tic-crc")
Machine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=12)
TestTicCrcUnderFaults = Machine.TestCase


def test_a_doubled_and_a_dropped_byte_in_one_reply_pass_without_crc_and_not_with_it():
    """docs/tic.md, "What CRC-7 catches": the status reply (4 bytes) with byte 1 doubled and byte
    3 dropped has the right length again, so the plain line takes it as data; CRC-7 refuses it."""
    from sonarhil.fuzz_drivers import TicSerialCRCHarness, TicSerialHarness

    schedule = {"tic": {"schedule": [{"fault": "duplicate", "at": 1}, {"fault": "drop", "at": 3}]}}
    plain, crc = TicSerialHarness(schedule), TicSerialCRCHarness(schedule)
    try:
        assert plain.call("status").outcome == "undetectable"
        assert crc.call("status").outcome == "TicBadReply"
    finally:
        plain.close()
        crc.close()
