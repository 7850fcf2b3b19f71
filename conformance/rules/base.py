"""The rule machinery: `Finding`, `Rule`, the registry and `check_trace`.

A rule is a function over the trace's events (and the header's description of the rig, when
the trace has one) that yields `Finding`s. Each rule states its default severity, the
docs/devices fact IDs it rests on and how a host fixes what it finds, so a finding is
evidence: rule, fact, time, port, bytes, the command before it.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

Event = dict[str, Any]
SEVERITIES = ("error", "warning", "info")
SEVERITY_RANK = {name: rank for rank, name in enumerate(reversed(SEVERITIES))}  # info 0 < warning 1 < error 2


@dataclass(frozen=True)
class Finding:
    """One place where a host broke a rule. ``fact``: the docs/devices IDs it rests on;
    ``evidence``: what the trace shows (time, port, the bytes or transaction, the command
    before it), every value JSON-ready."""

    rule: str
    t_ns: int
    port: str
    message: str
    severity: str = "error"
    fact: tuple[str, ...] = ()
    evidence: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {self.severity!r}")

    def as_dict(self) -> dict[str, Any]:
        """The JSON shape of `sonarhil check --json` and `sonarhil conform`: ``fact`` is the
        IDs joined by ", ", ``facts`` the list."""
        return {
            "rule": self.rule,
            "severity": self.severity,
            "message": self.message,
            "t_ns": self.t_ns,
            "port": self.port,
            "fact": ", ".join(self.fact),
            "facts": list(self.fact),
            "evidence": dict(self.evidence),
        }


@dataclass(frozen=True)
class Context:
    """What the trace header says about the rig (empty for a capture without one)."""

    header: Mapping[str, Any] = field(default_factory=dict)

    @property
    def rig(self) -> Mapping[str, Any]:
        rig = self.header.get("rig")
        return rig if isinstance(rig, Mapping) else {}

    def serial_addresses(self, port: str) -> list[int] | None:
        """The SRF02 addresses on serial ``port`` per the header, or None if it does not say."""
        serial = self.rig.get("serial")
        desc = serial.get(port) if isinstance(serial, Mapping) else None
        if isinstance(desc, Mapping) and isinstance(desc.get("addresses"), list):
            return [a for a in desc["addresses"] if isinstance(a, int)]
        return None

    def i2c_addresses(self) -> list[int] | None:
        """The 7-bit I2C addresses on the bus per the header, or None."""
        i2c = self.rig.get("i2c")
        if not isinstance(i2c, list):
            return None
        out = []
        for a in i2c:
            try:
                out.append(int(a, 0) if isinstance(a, str) else int(a))
            except (TypeError, ValueError):
                continue
        return out


Check = Callable[[Sequence[Event], Context], Iterator[Finding]]


@dataclass(frozen=True)
class Rule:
    name: str
    summary: str
    severity: str
    facts: tuple[str, ...]
    fix: str
    fn: Check

    def check(self, events: Sequence[Event], header: Mapping[str, Any] | None = None) -> Iterator[Finding]:
        return self.fn(events, Context(header or {}))

    def finding(
        self,
        ev_or_t: Event | int,
        message: str,
        *,
        port: str | None = None,
        severity: str | None = None,
        fact: tuple[str, ...] | None = None,
        **evidence: Any,
    ) -> Finding:
        """A finding of this rule at an event (or a time, with ``port``); evidence keeps the
        event's bytes unless given."""
        if isinstance(ev_or_t, dict):
            t, port = int(ev_or_t["t_ns"]), port or str(ev_or_t["port"])
            ev_evidence: dict[str, Any] = {
                k: ev_or_t[k] for k in ("data", "msgs", "addr", "tx", "rx", "dir") if k in ev_or_t
            }
            evidence = {**ev_evidence, **evidence}
        else:
            t = int(ev_or_t)
        return Finding(
            self.name,
            t,
            port or "",
            message,
            severity or self.severity,
            fact or self.facts,
            {"t_ns": t, "port": port or "", **evidence},
        )


RULES: dict[str, Rule] = {}


def rule(
    name: str, summary: str, *, severity: str = "error", facts: tuple[str, ...], fix: str
) -> Callable[[Check], Rule]:
    """Register a rule; the decorated function takes (events, context) and yields findings."""
    if severity not in SEVERITIES:
        raise ValueError(f"{name}: severity {severity!r}")

    def register(fn: Check) -> Rule:
        if name in RULES:
            raise ValueError(f"rule {name} registered twice")
        RULES[name] = Rule(name, summary, severity, facts, fix, fn)
        return RULES[name]

    return register


def check_trace(
    events: Iterable[Event], names: Iterable[str] | None = None, *, header: Mapping[str, Any] | None = None
) -> list[Finding]:
    """Run the named rules (all by default) and return their findings in time order."""
    events = list(events)
    selected = list(RULES) if names is None else list(names)
    unknown = [n for n in selected if n not in RULES]
    if unknown:
        raise ValueError(f"unknown rule(s) {', '.join(unknown)}; known: {', '.join(RULES)}")
    findings = [f for name in selected for f in RULES[name].check(events, header)]
    actions = _host_actions(events) if findings else {}
    return sorted((_with_preceding(f, actions) for f in findings), key=lambda f: (f.t_ns, f.rule))


def host_action(ev: Event) -> str | None:
    """A host action on a wire in a few characters (``w 0051``, ``w 02 r 0064``, ``tx 0200``), or None."""
    if ev["kind"] == "serial" and ev.get("dir") == "host>dev":
        return f"w {ev.get('data', '')}"
    if ev["kind"] == "i2c":
        parts = [f"{m.get('op', '?')} {m.get('data', 'nak')}" for m in ev.get("msgs", []) if isinstance(m, dict)]
        return f"@0x{ev.get('addr', 0):02x} " + " ".join(parts)
    if ev["kind"] == "spi":
        return f"tx {ev.get('tx', '')}"
    return None


def _host_actions(events: Sequence[Event]) -> dict[str, tuple[list[int], list[dict[str, Any]]]]:
    """Per port: the times and descriptions of the host's actions, in time order."""
    out: dict[str, tuple[list[int], list[dict[str, Any]]]] = {}
    for ev in sorted(events, key=lambda e: e["t_ns"]):
        action = host_action(ev)
        if action is not None:
            times, items = out.setdefault(str(ev["port"]), ([], []))
            times.append(int(ev["t_ns"]))
            items.append({"t_ns": int(ev["t_ns"]), "action": action})
    return out


def _with_preceding(f: Finding, actions: dict[str, tuple[list[int], list[dict[str, Any]]]]) -> Finding:
    """Evidence gets ``before``: the host's last action on the finding's port before it."""
    if "before" in f.evidence or f.port not in actions:
        return f
    times, items = actions[f.port]
    i = bisect.bisect_left(times, f.t_ns)
    if i == 0:
        return f
    return Finding(f.rule, f.t_ns, f.port, f.message, f.severity, f.fact, {**f.evidence, "before": items[i - 1]})


def ms(dt_ns: int) -> str:
    return f"{dt_ns / 1e6:.3f} ms"
