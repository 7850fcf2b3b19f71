"""`sonarhil check TRACE`: run the conformance rules over a recorded trace."""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import conformance.rules_firmware  # noqa: F401  (registers stepper-phase-sequence, docs/firmware.md)
from conformance.rules import RULES, check_trace
from protocol.trace import TraceFile, TraceFormatError, read_trace
from sonarhil.options import HelpFormatter

DESCRIPTION = """\
Check a recorded trace against the conformance rules: the timing, framing and protocol rules a
driver must respect with these devices (each rule cites its device fact in docs/devices/). A
trace comes from sonarhil run (out/run/trace.jsonl), sonarhil serve --trace or sonarhil exec
--trace, or from a capture of real hardware in the same format (docs/trace.md).

Prints a table of the findings (time, port, rule, what happened), or one JSON object a line
with --json. Exit status: 0 no findings, 1 findings, 2 the trace cannot be read. A last line
cut short (a recording that was killed) is left out and noted."""

EPILOG = """\
examples:
  sonarhil check out/run/trace.jsonl
  sonarhil check run.jsonl --rule srf02-i2c-wait --json
  sonarhil check --list                          the rules, one a line"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="check a recorded trace against the conformance rules (exit 1 on findings)",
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
    p.add_argument("--json", action="store_true", help="one JSON finding a line instead of a table")
    p.add_argument("--list", action="store_true", help="list the rules and exit")
    p.set_defaults(func=run, parser=p)


def _read(path: str) -> TraceFile:
    """The trace at ``path``; every problem a ValueError naming the file once."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{path}: no such trace file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a trace file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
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


def run(args: argparse.Namespace) -> int:
    if args.list:
        for rule in RULES.values():
            print(f"{rule.name:30} {rule.summary}")
        return 0
    if not args.trace:
        args.parser.error("a trace file is needed (or --list)")
    trace = _read(args.trace)
    findings = check_trace(trace.events, args.rules)
    if args.json:
        for f in findings:
            print(json.dumps(f.as_dict()))
    elif not findings:
        print(f"{args.trace}: {len(trace.events)} events, no findings")
    else:
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"{args.trace}: {len(trace.events)} events, {len(findings)} findings")
        for column in ("t (ms)", "port", "rule", "finding"):
            table.add_column(column)
        for f in findings:
            table.add_row(f"{f.t_ns / 1e6:.3f}", f.port, f.rule, f.message)
        Console(file=sys.stdout, width=140).print(table)
    if trace.torn_tail:
        note = "note: the last line was cut short (the recording was killed); it was not checked"
        print(note, file=sys.stderr if args.json else sys.stdout)
    return 1 if findings else 0
