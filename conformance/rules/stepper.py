"""Bare-stepper rules: coil phases on port pins (the firmware co-simulation's ``phase`` events).

Judged from the pins alone and the motor's stated pull-in interval carried in each event,
so a logic-analyser capture of the phase lines is judged the same way (docs/firmware.md).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from .base import Context, Event, Finding, rule


@rule(
    "stepper-phase-sequence",
    "each coil-phase change moves the field 1-3 half steps, no faster than pull-in",
    facts=("STEP-SEQ-2", "STEP-RATE-1", "STEP-DEC-1", "STEP-DEC-2"),
    fix="step through the half-step table in order (A, AB, B, BA', A', A'B', B', B'A) one entry at a time, "
    "and wait at least the motor's pull-in interval between changes",
)
def _stepper_phase_sequence(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    last_field: dict[str, int] = {}
    last_t: dict[str, int] = {}
    for ev in events:
        if ev["kind"] != "phase" or not isinstance(ev.get("field"), int):
            continue
        port, field, t = ev["port"], ev["field"], ev["t_ns"]
        if port in last_field:
            d = (field - last_field[port]) % 8
            if d == 4:
                yield _stepper_phase_sequence.finding(
                    ev,
                    f"pins {ev.get('pins')}: the field jumped half an electrical cycle (a stall)",
                    pins=ev.get("pins"),
                )
            elif d:
                gap, need = t - last_t[port], ev.get("min_interval_ns")
                if isinstance(need, int) and gap < need:
                    yield _stepper_phase_sequence.finding(
                        ev,
                        f"phase change {gap} ns after the last, pull-in needs {need} ns",
                        pins=ev.get("pins"),
                        gap_ns=gap,
                        need_ns=need,
                    )
        if field != last_field.get(port):
            last_t[port] = t
        last_field[port] = field
