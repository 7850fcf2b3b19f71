"""Rules for firmware traces (the co-simulation's ``phase`` events), beside conformance/rules.py.

Importing this module registers its rules in `conformance.rules.RULES`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from conformance.rules import Event, Finding, rule


@rule("stepper-phase-sequence", "each coil-phase change moves the field 1-3 half steps, no faster than pull-in")
def _stepper_phase_sequence(events: Sequence[Event]) -> Iterator[Finding]:
    """docs/devices/stepper.md STEP-SEQ-2 (the half-step sequence), STEP-DEC-1 (a jump of four
    half steps stalls), STEP-RATE-1 / STEP-DEC-2 (changes faster than pull-in are missed).
    Judged from the wire (the pins and the motor's stated pull-in interval in each event)."""
    last_field: dict[str, int] = {}
    last_t: dict[str, int] = {}
    for ev in events:
        if ev["kind"] != "phase" or not isinstance(ev.get("field"), int):
            continue
        port, field, t = ev["port"], ev["field"], ev["t_ns"]
        if port in last_field:
            d = (field - last_field[port]) % 8
            if d == 4:
                yield Finding(
                    "stepper-phase-sequence",
                    t,
                    port,
                    f"pins {ev.get('pins')}: the field jumped half an electrical cycle",
                )
            elif d:
                gap, need = t - last_t[port], ev.get("min_interval_ns")
                if isinstance(need, int) and gap < need:
                    yield Finding(
                        "stepper-phase-sequence",
                        t,
                        port,
                        f"phase change {gap} ns after the last, pull-in needs {need} ns",
                    )
        if field != last_field.get(port):
            last_t[port] = t
        last_field[port] = field
