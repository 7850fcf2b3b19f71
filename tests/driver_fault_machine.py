"""One Hypothesis state machine per host driver under a fault schedule, in virtual time.

`machine_for(name)` builds a `RuleBasedStateMachine` around `sonarhil.fuzz_drivers`'
harness for that driver: it draws a fault schedule over the driver's fault target (the
same strategy `sonarhil fuzz` draws from, conformance/fuzz_space.py), then any sequence of
the driver's calls and waits. After every call the harness's verdict must hold: a correct
value, a wrong one only after a fault the protocol cannot reveal, or a documented
exception; within the call's bound; never a hang; and once the faults stop, correct values
again within three calls (docs/faults.md, "Fuzzing").
"""

from __future__ import annotations

from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, precondition, rule

from conformance.fuzz_space import FuzzSpace, schedules
from sonarhil.fuzz_drivers import HARNESSES, MS


def machine_for(name: str) -> type[RuleBasedStateMachine]:
    harness_type = HARNESSES[name]
    space = FuzzSpace(harness_type.targets(), max_entries=5, max_at=40)

    class DriverUnderFaults(RuleBasedStateMachine):
        harness = None

        @initialize(schedule=schedules(space), seed=st.integers(0, 3))
        def start(self, schedule, seed):
            self.harness = harness_type(schedule.as_dict(), seed=seed)

        @precondition(lambda self: self.harness is not None)
        @rule(op=st.sampled_from(harness_type.ops), arg=st.integers(-100_000, 100_000))
        def call(self, op, arg):
            verdict = self.harness.call(op, arg)
            assert verdict.ok, f"{name}: {verdict.outcome}: {verdict.why}"

        @precondition(lambda self: self.harness is not None)
        @rule()
        def faults_stop(self):
            verdict = self.harness.recovers()
            assert verdict.ok, f"{name}: {verdict.outcome}: {verdict.why}"

        @precondition(lambda self: self.harness is not None)
        @rule(ms=st.integers(0, 300))
        def wait(self, ms):
            self.harness.vclock.sleep_ns(ms * MS)

        def teardown(self):
            if self.harness is not None:
                self.harness.close()

    DriverUnderFaults.__name__ = DriverUnderFaults.__qualname__ = f"{name.replace('-', '_')}_under_faults"
    return DriverUnderFaults
