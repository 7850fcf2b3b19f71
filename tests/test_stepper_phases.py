"""The bare stepper behind a ULN2003 against a reference written from docs/devices/stepper.md."""

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from emulators.devices.stepper_phases import PhaseStepper, StepperSpec
from tests.examples_budget import examples

# docs/devices/stepper.md STEP-SEQ-2: A, AB, B, BA', A', A'B', B', B'A (bit 0 = A, 1 = B, 2 = A', 3 = B')
HALF = [0b0001, 0b0011, 0b0010, 0b0110, 0b0100, 0b1100, 0b1000, 0b1001]
SPEC = StepperSpec()


def test_eight_half_steps_are_thirty_degrees_and_reverse_order_turns_back():
    """STEP-MOTOR-1 (96 half steps a turn), STEP-SEQ-2, STEP-SEQ-3 (direction from the order)."""
    m = PhaseStepper()
    t = 0
    for k in range(1, 9):
        t += 10_000_000
        m.set_pins(t, HALF[k % 8])
    assert m.shaft_angle_deg(t + 100_000_000) == 30.0
    for k in range(7, -1, -1):
        t += 10_000_000
        m.set_pins(t, HALF[k % 8])
    assert m.shaft_angle_deg(t + 100_000_000) == 0.0


def test_pull_in_boundary():
    """STEP-DEC-2: a change 4 ms after the last followed one is followed, 3.999999 ms is missed."""
    m = PhaseStepper()
    m.set_pins(0, HALF[0])
    m.set_pins(10_000_000, HALF[1])
    assert m.set_pins(10_000_000 + SPEC.min_interval_ns, HALF[2]).moved == 1
    late = m.set_pins(10_000_000 + 2 * SPEC.min_interval_ns - 1, HALF[3])
    assert late.moved == 0 and late.why.startswith("missed")


def test_half_cycle_jump_stalls_and_wave_order_mistake_loses_steps():
    """STEP-DEC-1: A to A' gives no torque; the wiring-order mistake A, A', B, B' goes nowhere useful."""
    m = PhaseStepper()
    t = 0
    for pins in [0b0001, 0b0100, 0b0010, 0b1000] * 3:
        t += 10_000_000
        m.set_pins(t, pins)
    assert any(c.why.startswith("stall") for c in m.changes)
    assert m.position != 12 * 2  # twelve wave steps forward would be 24 half steps


class Reference:
    """Position from the docs alone: follow moves of 1..3 half steps (signed) that are not faster
    than the pull-in interval; stay on 4 (STEP-DEC-1), on no field (STEP-DEC-3, STEP-HOLD-2)."""

    def __init__(self) -> None:
        self.position, self.last, self.pins = 0, None, 0
        self.travel = 0  # half steps followed so far: the most the rotor can still owe

    def change(self, t: int, pins: int) -> None:
        if pins == self.pins:
            return
        self.pins = pins
        if pins not in HALF:
            return
        d = (HALF.index(pins) - self.position) % 8
        if d in (0, 4):
            return
        if self.last is not None and t - self.last < SPEC.min_interval_ns:
            return
        self.position += d if d < 4 else d - 8
        self.travel += d if d < 4 else 8 - d
        self.last = t


class StepperMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.model, self.ref, self.t = PhaseStepper(), Reference(), 0

    @rule(dt=st.integers(0, 12_000_000), pins=st.integers(0, 15))
    def write(self, dt: int, pins: int) -> None:
        self.t += dt
        self.model.set_pins(self.t, pins | 0xF0)  # the port's high nibble is not the motor's
        self.ref.change(self.t, pins)

    @invariant()
    def same_position_and_settled_angle(self) -> None:
        assert self.model.position == self.ref.position
        # the rotor turns move_ns a half step from where it is (STEP-DEC-2), so changes that come
        # before it arrived leave a backlog; it has settled once it could have made every step
        settled = self.t + (self.ref.travel + 1) * SPEC.move_ns
        assert self.model.shaft_angle_deg(settled) == self.ref.position * 360 / SPEC.half_steps_per_rev


StepperMachine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=40, deadline=None)
TestStepperMachine = StepperMachine.TestCase
