"""The srf02 host driver under drawn fault schedules, as a state machine in virtual time
(tests/driver_fault_machine.py; the judgement is sonarhil/fuzz_drivers.py's, the same as
`sonarhil fuzz --device` without a command)."""

from hypothesis import settings

from driver_fault_machine import machine_for
from examples_budget import examples

Machine = machine_for("srf02")
Machine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=12)
TestSrf02SerialUnderFaults = Machine.TestCase


def test_a_lost_command_byte_does_not_leave_the_ranger_out_of_step():
    """docs/devices/srf02.md SRF02-DEC-6: a lone byte pairs with the next one. The 2nd byte the
    ranger receives (the command of the first frame) is lost while the port is closed; the
    address byte waits for a partner and every later frame is read one byte off, so the
    ranger never answered again. Found by `sonarhil fuzz` against tests/fuzz_dut_careful.py
    (which uses this driver); the driver now brings the framing back in step."""
    from sonarhil.fuzz_drivers import SRF02SerialHarness

    h = SRF02SerialHarness({"srf02": {"schedule": [{"fault": "reopen", "at": 2}], "reopen_ms": 1}})
    try:
        first = h.call("range_cm")
        assert first.ok and first.outcome == "SRF02Timeout", first
        verdict = h.recovers(tries=1)  # the very next call of each operation is right
        assert verdict.ok, verdict
    finally:
        h.close()
