"""Conformance rules: functions over trace events that say where a host broke a device's rules.

A rule reads only what is on the wires (and `truth` events where the rule is about the
world), so it judges a capture of real hardware the same way as an emulator run. Each rule
yields `Finding`s with a severity, the docs/devices fact IDs it rests on and the evidence;
`check_trace` runs a selection and returns them in time order. One module per device or bus;
the catalogue is docs/conformance.md.
"""

from __future__ import annotations

from . import adns3080, cmps03, cross, serial_line, srf02, stepper, tic  # noqa: F401  (registers the rules)
from .adns3080 import adns_register_reads
from .base import RULES, SEVERITIES, SEVERITY_RANK, Context, Event, Finding, Rule, check_trace, rule

__all__ = [
    "RULES",
    "SEVERITIES",
    "SEVERITY_RANK",
    "Context",
    "Event",
    "Finding",
    "Rule",
    "adns_register_reads",
    "check_trace",
    "rule",
]
