"""A bare stepper motor behind port pins through a ULN2003-style driver. Sans-I/O.

The model of docs/devices/stepper.md: four coil inputs (IN1..IN4 = coils A, B, A', B' of a
unipolar motor; a driver output is on while its input is high, STEP-DRV-1). Each pattern of
energised coils is a field direction in half steps (STEP-SEQ-1, STEP-SEQ-2); the rotor
follows a field that moved by one to three half steps (the sign of the move is the
direction, STEP-SEQ-3), stays where it is when the field jumps by half a turn of the
electrical cycle (four half steps: no torque towards either side, STEP-DEC-1), holds while
a pattern stays energised (STEP-HOLD-1), and misses a change that comes sooner than the
pull-in interval after the last one it followed (STEP-DEC-2): the phase it skipped is lost,
and the next change is taken from where the rotor really is. With no coil energised the
rotor stays (detent, STEP-HOLD-2); a pattern with opposing coils on is no field (STEP-DEC-3).

``set_pins(t_ns, value)`` takes the port's low nibble at ``t_ns``; changes may be given
for any time at or after the last one. ``shaft_angle_deg(t_ns)`` answers for any time (a
`ShaftSource`, so the world's sonar reads the turntable from it): the rotor moves linearly
over ``move_ns`` per half step after each followed change. Every change is also kept as a
`PhaseChange` for the trace.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from emulators.devices.model import Note

COILS = ("A", "B", "A'", "B'")  # IN1..IN4 (P1.0..P1.3)
# STEP-SEQ-2: the half-step sequence A, AB, B, BA', A', A'B', B', B'A (field angle 0..7 half steps)
FIELD_HALF_STEP = {0b0001: 0, 0b0011: 1, 0b0010: 2, 0b0110: 3, 0b0100: 4, 0b1100: 5, 0b1000: 6, 0b1001: 7}


@dataclass(frozen=True)
class StepperSpec:
    """A 48-step permanent-magnet unipolar motor (7.5 degrees a full step, STEP-MOTOR-1)."""

    full_steps_per_rev: int = 48
    pull_in_half_steps_s: int = 250  # STEP-DEC-2: fastest change rate the rotor follows
    move_ns: int = 2_000_000  # time the rotor takes for one half step once it follows

    @property
    def half_steps_per_rev(self) -> int:
        return 2 * self.full_steps_per_rev

    @property
    def min_interval_ns(self) -> int:
        return 1_000_000_000 // self.pull_in_half_steps_s


@dataclass(frozen=True)
class PhaseChange:
    t_ns: int
    pins: int  # the four coil inputs, bit 0 = A
    field: int | None  # field direction in half steps (0..7), None: no field
    moved: int  # half steps the rotor moved (signed)
    position: int  # rotor position after the change, half steps from the start
    why: str  # "step", "hold", "missed: ...", "stall: ...", "free"


class PhaseStepper:
    """The rotor of one motor driven through its coil inputs (see the module docstring)."""

    def __init__(self, spec: StepperSpec | None = None, *, name: str = "stepper") -> None:
        self.spec = spec or StepperSpec()
        self.name = name
        self.pins = 0
        self.position = 0  # half steps, counter-clockwise positive
        self._last_follow_ns: int | None = None
        self._times: list[int] = [0]  # start of each motion segment
        self._segments: list[tuple[int, float, int]] = [(0, 0.0, 0)]  # (t0, from, to) half steps
        self.changes: list[PhaseChange] = []
        self._notes: list[Note] = []

    # --- input ---------------------------------------------------------------------------
    def set_pins(self, t_ns: int, value: int) -> PhaseChange | None:
        """The coil inputs at ``t_ns`` (low nibble of ``value``); None when they did not change."""
        pins = value & 0x0F
        if t_ns < self._times[-1]:
            raise ValueError(f"phase change at {t_ns} before the last one at {self._times[-1]}")
        if pins == self.pins:
            return None
        self.pins = pins
        field = FIELD_HALF_STEP.get(pins)
        moved, why = 0, "free" if pins == 0 else "no field: opposing coils"
        if field is not None:
            delta = (field - self.position) % 8
            signed = delta - 8 if delta > 4 else delta
            if delta == 0:
                why = "hold"
            elif delta == 4:
                why = "stall: the field jumped half an electrical cycle"
            elif self._last_follow_ns is not None and t_ns - self._last_follow_ns < self.spec.min_interval_ns:
                gap = t_ns - self._last_follow_ns
                why = f"missed: {gap} ns after the last step, pull-in needs {self.spec.min_interval_ns}"
            else:
                moved, why = signed, "step"
                self._last_follow_ns = t_ns
        # the rotor may still be moving from the previous segment: start from where it is
        here = self._half_steps_at(t_ns)
        self.position += moved
        self._times.append(t_ns)
        self._segments.append((t_ns, here, self.position))
        change = PhaseChange(t_ns, pins, field, moved, self.position, why)
        self.changes.append(change)
        return change

    # --- ShaftSource ---------------------------------------------------------------------
    def _half_steps_at(self, t_ns: int) -> float:
        i = bisect.bisect_right(self._times, t_ns) - 1
        if i < 0:
            return 0.0
        t0, start, end = self._segments[i]
        span = abs(end - start) * self.spec.move_ns
        if span == 0 or t_ns >= t0 + span:
            return float(end)
        return start + (end - start) * (t_ns - t0) / span

    def shaft_angle_deg(self, t_ns: int) -> float:
        return self._half_steps_at(t_ns) * 360.0 / self.spec.half_steps_per_rev

    def moving(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether the shaft turned at any time in [t0, t1]."""
        i = max(0, bisect.bisect_right(self._times, t0_ns) - 1)
        for t0, start, end in self._segments[i:]:
            if t0 > t1_ns:
                break
            if start != end and t0 + abs(end - start) * self.spec.move_ns > t0_ns:
                return True
        return False

    def take_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes
