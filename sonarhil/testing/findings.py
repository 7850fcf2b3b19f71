"""The conformance rules over a test's trace, as a verdict a test can fail on.

A finding's severity, datasheet fact and evidence come from `Finding.as_dict()` when the
rule gives them; a finding without a severity counts as an ``"error"`` (the rules that
predate severities all report errors), one without a fact is described by its rule's summary.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

from conformance.rules import RULES, check_trace

# lowest first; ``fail_on="never"`` runs the rules and reports, but fails nothing
SEVERITIES = ("info", "warning", "error")
FAIL_ON = (*SEVERITIES, "never")


def _rank(severity: object) -> int:
    return SEVERITIES.index(severity) if severity in SEVERITIES else SEVERITIES.index("error")


def check_fail_on(fail_on: object) -> str:
    """``fail_on`` as given, or a ValueError naming the choices."""
    if fail_on not in FAIL_ON:
        raise ValueError(f"fail_on must be one of {', '.join(map(repr, FAIL_ON))}, got {fail_on!r}")
    return str(fail_on)


def judge(
    events: Iterable[dict[str, Any]], *, fail_on: str = "error", rules: Sequence[str] | None = None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(every finding, those that fail at ``fail_on``), each as a dict with ``severity`` filled in."""
    check_fail_on(fail_on)
    found = []
    for f in check_trace(events, rules):
        d = dict(f.as_dict())
        if d.get("severity") is None:
            d["severity"] = "error"
        found.append(d)
    return found, select(found, fail_on)


def select(found: Sequence[dict[str, Any]], fail_on: str) -> list[dict[str, Any]]:
    """The findings that fail a test at ``fail_on``: at or above it (an unknown severity is an error)."""
    if check_fail_on(fail_on) == "never":
        return []
    return [d for d in found if _rank(d.get("severity")) >= SEVERITIES.index(fail_on)]


def render_finding(d: dict[str, Any]) -> str:
    """One finding in one line: severity, rule id, datasheet fact, time, port, message, evidence."""
    rule = str(d.get("rule", "?"))
    fact = d.get("fact") or (RULES[rule].summary if rule in RULES else "")
    t_ns = d.get("t_ns")
    when = f"{t_ns / 1e6:.3f} ms" if isinstance(t_ns, int) else "?"
    line = f"[{d.get('severity', 'error')}] {rule} ({fact}) at {when} on {d.get('port', '?')}: {d.get('message', '')}"
    evidence = d.get("evidence")
    if evidence:
        text = evidence if isinstance(evidence, str) else json.dumps(evidence, sort_keys=True, default=str)
        line += f"; evidence: {text}"
    return line
