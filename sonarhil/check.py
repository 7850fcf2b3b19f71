"""`sonarhil check TRACE`: run the conformance rules over a recorded trace and report.

The report functions (`render_report`, `summary`, `junit_xml`, `fails`) take findings from any
source, so `sonarhil conform` prints and writes the same shapes.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

from conformance.rules import RULES, SEVERITIES, SEVERITY_RANK, Finding, check_trace
from protocol.trace import TraceFile, TraceFormatError, file_errors_named, read_trace
from sonarhil.options import HelpFormatter

DESCRIPTION = """\
Check a recorded trace against the conformance rules: the timing, framing and protocol rules a
driver must respect with these devices, each resting on device facts in docs/devices/ (the
catalogue: docs/conformance.md). A trace comes from sonarhil run (out/arena-grid/trace.jsonl), sonarhil
serve --trace or sonarhil exec --trace, or from a capture of real hardware in the same format
(docs/trace.md).

Prints the findings grouped by rule, each with its severity (error, warning, info), the device
facts it rests on, how to fix it and the evidence (time, port, bytes, the command before it).
--json prints one JSON object a finding (rule, severity, message, t_ns, port, fact, evidence)
and a last {"summary": ...} line, also when there are no findings; --junit FILE writes a JUnit
XML report (one test case a rule). A last line cut short (a recording that was killed) is left
out and always reported. Exit status: 1 when a finding is at or above --fail-on (default error),
0 otherwise, 2 if the trace cannot be read."""

EPILOG = """\
examples:
  sonarhil check out/arena-grid/trace.jsonl
  sonarhil check run.jsonl --rule srf02-i2c-wait --json
  sonarhil check run.jsonl --junit report.xml --fail-on warning
  sonarhil check --list                          the rules, one a line"""

FACT_PAGES = {"SRF02": "srf02", "TIC": "tic", "CMPS03": "cmps03", "ADNS": "adns3080", "UART": "uart"}
SHOWN_PER_RULE = 20


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("trace", nargs="?", metavar="TRACE", help="a sonarhil trace file (JSON Lines, .jsonl)")
    p.add_argument(
        "--rule",
        action="append",
        dest="rules",
        metavar="NAME",
        help="run only this rule; repeat for more (default: every rule; see --list)",
    )
    p.add_argument("--json", action="store_true", help="one JSON finding a line and a summary line, no report")
    p.add_argument("--junit", metavar="FILE", help="also write a JUnit XML report to FILE")
    p.add_argument(
        "--fail-on",
        choices=SEVERITIES,
        default="error",
        help="exit 1 when a finding has this severity or a higher one (default: error)",
    )
    p.add_argument("--list", action="store_true", help="list the rules and exit")
    p.set_defaults(func=run, parser=p)


def _read(path: str) -> TraceFile:
    """The trace at ``path``; every problem a ValueError naming the file once."""
    with file_errors_named(path):
        raw = Path(path).read_bytes()
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path}: not a sonarhil trace (byte {raw[exc.start]:#04x} at offset {exc.start} is not ASCII)"
        ) from None
    try:
        return read_trace(io.StringIO(text))
    except TraceFormatError as exc:
        if text.strip() and str(exc).startswith("empty trace"):
            # text but no header: its first line has no end and is not JSON (the writer stopped inside it)
            raise ValueError(f"{path}: the header line is cut short (the recording stopped mid-line)") from None
        raise ValueError(f"{path}: {exc}") from None


def fact_refs(ids: Iterable[str]) -> str:
    """``SRF02-TIMING-1 (docs/devices/srf02.md), ...``"""
    out = []
    for fid in ids:
        page = FACT_PAGES.get(fid.split("-")[0])
        out.append(f"{fid} (docs/devices/{page}.md)" if page else fid)
    return ", ".join(out)


def fails(findings: Iterable[Finding], fail_on: str = "error") -> bool:
    """Whether any finding is at or above ``fail_on``."""
    return any(SEVERITY_RANK[f.severity] >= SEVERITY_RANK[fail_on] for f in findings)


def summary(findings: Sequence[Finding], *, events: int, torn: bool, fail_on: str = "error") -> dict[str, Any]:
    by_severity = {s: sum(f.severity == s for f in findings) for s in SEVERITIES}
    by_rule: dict[str, int] = {}
    for f in findings:
        by_rule[f.rule] = by_rule.get(f.rule, 0) + 1
    return {
        "events": events,
        "findings": len(findings),
        **by_severity,
        "rules": by_rule,
        "torn_tail": torn,
        "fail_on": fail_on,
        "failed": fails(findings, fail_on),
    }


def _evidence_text(f: Finding) -> str:
    shown = {k: v for k, v in f.evidence.items() if k not in ("t_ns", "port") and v is not None}
    return " ".join(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in shown.items())


def render_report(findings: Sequence[Finding], title: str, *, torn: bool = False) -> str:
    """The human report: findings grouped by rule (most severe first), with fact, fix and evidence."""
    counts = summary(findings, events=0, torn=torn)
    lines = [
        f"{title}: {len(findings)} finding(s): {counts['error']} error, {counts['warning']} warning, "
        f"{counts['info']} info"
    ]
    groups: dict[str, list[Finding]] = {}
    for f in findings:
        groups.setdefault(f.rule, []).append(f)
    order = sorted(groups, key=lambda r: (-max(SEVERITY_RANK[f.severity] for f in groups[r]), r))
    for name in order:
        items = groups[name]
        rule = RULES.get(name)
        lines.append("")
        lines.append(f"[{items[0].severity}] {name}: {rule.summary if rule else ''} ({len(items)} finding(s))")
        lines.append(f"  fact: {fact_refs(items[0].fact)}")
        if rule is not None:
            lines.append(f"  fix:  {rule.fix}")
        for f in items[:SHOWN_PER_RULE]:
            lines.append(f"  at {f.t_ns / 1e6:10.3f} ms  {f.port}: {f.message}")
            ev = _evidence_text(f)
            if ev:
                lines.append(f"      evidence: {ev[:300]}")
        if len(items) > SHOWN_PER_RULE:
            lines.append(f"  ... and {len(items) - SHOWN_PER_RULE} more (--json lists all)")
    if torn:
        lines.append("")
        lines.append("note: the last line was cut short (the recording was killed); it was not checked")
    return "\n".join(lines)


def junit_xml(
    findings: Sequence[Finding],
    rules: Iterable[str],
    *,
    suite: str,
    torn: bool = False,
    fail_on: str = "error",
) -> str:
    """A JUnit report: one test case a rule, failed by its findings at or above ``fail_on``
    (those below go to the case's system-out)."""
    cases = []
    failures = 0
    for name in rules:
        mine = [f for f in findings if f.rule == name]
        bad = [f for f in mine if SEVERITY_RANK[f.severity] >= SEVERITY_RANK[fail_on]]
        body = ""
        if bad:
            failures += 1
            text = "\n".join(f"{f.t_ns / 1e6:.3f} ms {f.port}: {f.message} [{', '.join(f.fact)}]" for f in bad)
            body += (
                f"<failure message={quoteattr(f'{len(bad)} finding(s): {bad[0].message}')} "
                f"type={quoteattr(bad[0].severity)}>{escape(text)}</failure>"
            )
        low = [f for f in mine if f not in bad]
        if low:
            text = "\n".join(f"[{f.severity}] {f.t_ns / 1e6:.3f} ms {f.port}: {f.message}" for f in low)
            body += f"<system-out>{escape(text)}</system-out>"
        cases.append(f'<testcase classname="sonarhil.conformance" name={quoteattr(name)}>{body}</testcase>')
    note = (
        "<system-err>the last line of the trace was cut short (the recording was killed); it was not checked"
        "</system-err>"
        if torn
        else ""
    )
    props = f'<properties><property name="torn_tail" value="{str(torn).lower()}"/></properties>'
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<testsuite name={quoteattr(suite)} tests="{len(cases)}" failures="{failures}" errors="0">'
        f"{props}{''.join(cases)}{note}</testsuite>\n"
    )


def run(args: argparse.Namespace) -> int:
    if args.list:
        for rule in RULES.values():
            print(f"{rule.name:30} {rule.severity:8} {rule.summary}  [{', '.join(rule.facts)}]")
        return 0
    if not args.trace:
        args.parser.error("a trace file is needed (or --list)")
    if args.junit and not Path(args.junit).resolve().parent.is_dir():
        raise ValueError(f"{args.junit}: no such directory for the JUnit report")
    trace = _read(args.trace)
    selected = args.rules or list(RULES)
    findings = check_trace(trace.events, selected, header=trace.header)
    if args.json:
        for f in findings:
            print(json.dumps(f.as_dict()))
        print(
            json.dumps(
                {"summary": summary(findings, events=len(trace.events), torn=trace.torn_tail, fail_on=args.fail_on)}
            )
        )
        if trace.torn_tail:
            print("note: the last line was cut short (the recording was killed); it was not checked", file=sys.stderr)
    elif not findings:
        print(f"{args.trace}: {len(trace.events)} events, no findings")
        if trace.torn_tail:
            print("note: the last line was cut short (the recording was killed); it was not checked")
    else:
        print(render_report(findings, f"{args.trace}: {len(trace.events)} events", torn=trace.torn_tail))
    if args.junit:
        xml = junit_xml(
            findings, selected, suite=f"sonarhil check {args.trace}", torn=trace.torn_tail, fail_on=args.fail_on
        )
        try:
            Path(args.junit).write_text(xml, encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{args.junit}: cannot write the JUnit report: {exc.strerror or exc}") from None
    return 1 if fails(findings, args.fail_on) else 0
