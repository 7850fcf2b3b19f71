"""The tic host driver under drawn fault schedules, as a state machine in virtual time
(tests/driver_fault_machine.py; the judgement is sonarhil/fuzz_drivers.py's, the same as
`sonarhil fuzz --device` without a command)."""

from hypothesis import settings

from driver_fault_machine import machine_for
from examples_budget import examples

Machine = machine_for("tic")
Machine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=12)
TestTicSerialUnderFaults = Machine.TestCase
