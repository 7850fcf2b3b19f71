"""`sonarhil conform [options] -- CMD ARGS...`: run a program against the emulators and judge it.

Serves the rig as `sonarhil exec` does (ptys, the LD_PRELOAD shim, the placeholders), in a
moving world by default (``paper-fig3``, the robot touring its three stops on a timer), runs
the program with its stdout on a pty (so stdio flushes every line) and records the trace.
Then every conformance rule runs over the trace (`conformance.rules.check_trace`) and the
program's printed readings are compared with what the devices presented
(`conformance.readings`). One human report grouped by rule on stdout; ``--json FILE`` (one
finding a line, then ``{"summary": ...}``) and ``--junit FILE`` (JUnit XML: one test case per
rule, the readings check and the program's own exit). Exit 0 when nothing at or above
``--fail-on`` was found and the program exited 0; 1 otherwise; 2 when the run could not be made.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from conformance import readings as rd
from conformance.rules import RULES, check_trace
from emulators.served import ServedRig
from emulators.world.scenario import load_scenario
from protocol.trace import read_trace
from sonarhil.execute import WORLD_HELP, add_world_option, bench_and_world, run_program
from sonarhil.options import BENCH_HELP, HelpFormatter, add_rig_options, check_report_path

DEFAULT_SCENE = "paper-fig3"  # a room, a box, three stops: 2 s at each, a 5 s drive between them
SEVERITIES = ("error", "warning", "info")
RANK = {"info": 0, "warning": 1, "error": 2}
SHOWN_PER_RULE = 5
DEFAULT_TIMEOUT_S = 600.0

DESCRIPTION = f"""\
Run one program against the emulated devices (as sonarhil exec), record the trace, run every
conformance rule over it and compare the readings the program prints with what the devices
presented; print one report grouped by rule (evidence, the datasheet fact, how to fix it).

The world: by default the {DEFAULT_SCENE} scenario, the robot touring its stops on a timer;
--target-cm N instead keeps the fixed target of sonarhil exec, --scenario picks another world.

Readings: a line the program prints on stdout as a JSON object with "device" is a reading, e.g.
  {{"device": "srf02", "value": 123, "unit": "cm"}}        unit cm, inch or us
  {{"device": "cmps03", "value": 271.5, "unit": "deg"}}    unit deg or raw
  {{"device": "adns3080", "quantity": "dx", "value": -3}}  counts (quantity dx or dy)
  {{"device": "tic", "value": 400}}                        steps (the current position)
optional "address" and "port"; see docs/conform.md. Other lines are passed through.

Exit status: 0 nothing at or above --fail-on and the program exited 0; 1 findings at or above
--fail-on, or the program failed (exit status, signal, --timeout); 2 the run could not be made.

"""

EPILOG = """\
examples:
  sonarhil conform -- python3 my_driver.py {srf02_tty} {i2c_dev} {spi_dev}
  sonarhil conform --json out.jsonl --junit out.xml -- ./firmware-test
  sonarhil conform --target-cm 42 --fail-on warning -- python3 ranger.py {srf02_tty}
  sonarhil conform --firmware firmware/build/sonar.ihx --junit fw.xml   (no CMD: the 8051 under s51)"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "conform",
        usage="%(prog)s [-h] [--bench FILE] [--scenario NAME|PATH | --target-cm CM] [--junit FILE] [--json FILE] "
        "[--fail-on error|warning] [--timeout S] -- CMD [ARGS...]",
        description=DESCRIPTION + WORLD_HELP + "\n" + BENCH_HELP,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    add_rig_options(parser)
    add_world_option(parser)
    parser.add_argument("--json", metavar="FILE", help="write the findings as JSON lines, then a summary object")
    parser.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (a test case per rule)")
    parser.add_argument(
        "--fail-on",
        choices=("error", "warning"),
        default="error",
        help="exit 1 on findings of this severity or worse (default: error)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help=f"kill the program after S seconds, a failure (default {DEFAULT_TIMEOUT_S:g})",
    )
    parser.add_argument(
        "--firmware",
        metavar="FILE.ihx",
        help="judge the robot's 8051 firmware instead of a program: it runs under s51 in virtual time, "
        "the base station touring the scenario's stops and asking it to sweep at each (docs/firmware.md); no CMD",
    )
    parser.add_argument("cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS...", help="the program and its arguments")
    parser.set_defaults(func=run)


# --------------------------------------------------------------------------- the program's stdout


class LineReader:
    """The program's stdout (a pty, raw, so its stdio flushes each line): each line passed
    on to ``echo``, stamped with the rig's clock, and its reading (if any) kept."""

    def __init__(self, now_ns: Callable[[], int], echo: Any = None) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.slave: int | None = slave
        self.now_ns = now_ns
        self.echo: Any = echo if echo is not None else sys.stdout
        self.readings: list[rd.Reading] = []
        self.bad: list[rd.Finding] = []
        self.lines = 0
        self._buf = b""
        self._thread = threading.Thread(target=self._run, name="conform-stdout", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:  # EIO: every writer closed the slave
                break
            if not chunk:
                break
            self._take(chunk, self.now_ns())
        if self._buf:
            self._line(self._buf, self.now_ns())

    def _take(self, chunk: bytes, t_ns: int) -> None:
        self._buf += chunk
        *lines, self._buf = self._buf.split(b"\n")
        for raw in lines:
            self._line(raw, t_ns)

    def _line(self, raw: bytes, t_ns: int) -> None:
        self.lines += 1
        text = raw.decode("utf-8", "replace").rstrip("\r")
        if self.echo is not None:
            try:
                print(text, file=self.echo, flush=True)
            except OSError:  # our stdout is gone (`| head`): keep reading, or the program blocks on its pty
                self.echo = None
        try:
            reading = rd.parse_reading(text, t_ns, self.lines)
        except rd.ReadingError as exc:
            self.bad.append(rd.schema_finding(t_ns, self.lines, text, str(exc)))
            return
        if reading is not None:
            self.readings.append(reading)

    def close_slave(self) -> None:
        """Our copy of the slave closes (once the program has its own): the reader sees EOF
        when the program's copies close."""
        if self.slave is not None:
            os.close(self.slave)
            self.slave = None

    def finish(self, timeout_s: float = 5.0) -> None:
        self.close_slave()
        self._thread.join(timeout_s)
        os.close(self.master)


# --------------------------------------------------------------------------- the verdict


@dataclass
class Verdict:
    argv: list[str]
    status: int
    timed_out: bool
    wall_s: float
    events: int
    trace: str | None
    scenario: str | None
    findings: list[dict[str, Any]] = field(default_factory=list)
    readings: int = 0
    fail_on: str = "error"
    torn_tail: bool = False

    @property
    def program_failed(self) -> bool:
        return self.status != 0 or self.timed_out

    def counted(self) -> list[dict[str, Any]]:
        return [f for f in self.findings if RANK[f["severity"]] >= RANK[self.fail_on]]

    @property
    def failed(self) -> bool:
        return self.program_failed or bool(self.counted())

    def summary(self) -> dict[str, Any]:
        by_sev = {s: sum(f["severity"] == s for f in self.findings) for s in SEVERITIES}
        by_rule: dict[str, int] = {}
        for f in self.findings:
            by_rule[f["rule"]] = by_rule.get(f["rule"], 0) + 1
        return {
            "findings": len(self.findings),
            "by_severity": by_sev,
            "by_rule": by_rule,
            "rules": len(RULES) + 1,
            "readings": self.readings,
            "events": self.events,
            "program": {"argv": self.argv, "status": self.status, "timed_out": self.timed_out},
            "wall_s": round(self.wall_s, 3),
            "scenario": self.scenario,
            "trace": self.trace,
            "torn_tail": self.torn_tail,
            "fail_on": self.fail_on,
            "failed": self.failed,
        }


def normalise(finding: Any) -> dict[str, Any]:
    """A finding as a JSON-ready dict; a finding without a severity (rules before they had
    one) is an error, without a fact an empty one."""
    d = dict(finding.as_dict())
    d.setdefault("severity", "error")
    if d["severity"] not in RANK:
        d["severity"] = "error"
    d.setdefault("fact", "")
    d.setdefault("evidence", {})
    return d


def run_rules(events: list[dict[str, Any]], header: dict[str, Any]) -> list[Any]:
    """Every rule; the header goes to rules that take it."""
    return list(check_trace(events, header=header))


def _rule_info(name: str) -> tuple[str, str]:
    """(summary, how to fix) of a rule."""
    if name == rd.RULE:
        return "the readings the program prints are what the devices presented", rd.FIX
    r = RULES.get(name)
    if r is None:
        return "", ""
    return getattr(r, "summary", ""), getattr(r, "fix", "") or ""


def _evidence(ev: dict[str, Any]) -> str:
    keep = {k: v for k, v in ev.items() if k not in ("t_ns", "port", "line", "lineno")}  # the line is in the message
    text = json.dumps(keep, separators=(", ", ": "))
    return text if len(text) <= 200 else text[:197] + "..."


def human_report(v: Verdict, out: Any) -> None:
    w = lambda s="": print(s, file=out)  # noqa: E731
    w()
    w(f"sonarhil conform: {' '.join(v.argv)}")
    world = f"scenario {v.scenario}" if v.scenario else "a fixed target"
    w(f"  {world}; {v.events} events; {v.readings} readings; {v.wall_s:.1f} s; trace {v.trace or '(not kept)'}")
    groups: dict[str, list[dict[str, Any]]] = {}
    for f in v.findings:
        groups.setdefault(f["rule"], []).append(f)
    order = sorted(groups, key=lambda r: (-max(RANK[f["severity"]] for f in groups[r]), r))
    for name in order:
        fs = groups[name]
        summary, fix = _rule_info(name)
        sev = max((f["severity"] for f in fs), key=RANK.__getitem__)
        w()
        plural = "s" if len(fs) != 1 else ""
        w(f"{sev.upper()} {name}: {len(fs)} finding{plural}" + (f" ({summary})" if summary else ""))
        facts = sorted({f["fact"] for f in fs if f["fact"]})
        if facts:
            w(f"  fact: {'; '.join(facts)} (docs/devices/)")
        for f in fs[:SHOWN_PER_RULE]:
            w(f"  {f['t_ns'] / 1e6:10.3f} ms  {f['port']:8} {f['message']}")
            shown = _evidence(f["evidence"])
            if shown != "{}":
                w(f"  {'':22}evidence: {shown}")
        if len(fs) > SHOWN_PER_RULE:
            w(f"  ... and {len(fs) - SHOWN_PER_RULE} more (--json FILE lists every one)")
        if fix:
            w(f"  how to fix: {fix}")
    w()
    if v.timed_out:
        w(f"PROGRAM killed after the timeout ({v.wall_s:.1f} s)")
    elif v.status != 0:
        w(f"PROGRAM exited with status {v.status}")
    if v.torn_tail:
        w("note: the trace's last line was cut short; it was not checked")
    counted = len(v.counted())
    verdict = "FAIL" if v.failed else "PASS"
    w(
        f"{verdict}: {len(v.findings)} findings ({counted} at or above {v.fail_on}) from {len(RULES) + 1} checks; "
        f"program status {v.status}"
    )


def write_json(v: Verdict, path: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        for f in v.findings:
            fh.write(json.dumps(f) + "\n")
        fh.write(json.dumps({"summary": v.summary()}) + "\n")


def write_junit(v: Verdict, path: str) -> None:
    """A test case per rule (every rule, also those with no findings), the readings check and
    the program's own exit; a failure for findings at or above --fail-on, the rest as output."""
    suite = ET.Element("testsuite", name="sonarhil conform", time=f"{v.wall_s:.3f}")
    names = [*RULES, rd.RULE]
    failures = 0
    for name in names:
        fs = [f for f in v.findings if f["rule"] == name]
        case = ET.SubElement(suite, "testcase", classname="sonarhil.conform.rules", name=name, time="0")
        bad = [f for f in fs if RANK[f["severity"]] >= RANK[v.fail_on]]
        text = "\n".join(f"{f['t_ns'] / 1e6:.3f} ms {f['port']} [{f['severity']}] {f['message']}" for f in fs)
        if bad:
            failures += 1
            fail = ET.SubElement(case, "failure", message=f"{len(bad)} findings: {bad[0]['message'][:200]}")
            fail.text = text
        elif fs:
            ET.SubElement(case, "system-out").text = text
    case = ET.SubElement(suite, "testcase", classname="sonarhil.conform", name="program exit", time=f"{v.wall_s:.3f}")
    if v.program_failed:
        failures += 1
        why = "killed after the timeout" if v.timed_out else f"exit status {v.status}"
        ET.SubElement(case, "failure", message=f"{' '.join(v.argv)}: {why}")
    suite.set("tests", str(len(names) + 1))
    suite.set("failures", str(failures))
    suite.set("errors", "0")
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)


# --------------------------------------------------------------------------- the command


def run(args: argparse.Namespace) -> int:
    cmd = list(args.cmd)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    if getattr(args, "firmware", None) is not None:
        return _conform_firmware_run(args, cmd)
    if not cmd:
        raise ValueError("no command given: sonarhil conform [options] -- CMD ARGS...")
    if not args.timeout > 0:
        raise ValueError(f"--timeout must be a number of seconds > 0, got {args.timeout:g}")
    for option, path in (("--json", args.json), ("--junit", args.junit)):
        check_report_path(option, path)
    if args.scenario is None and args.target_cm is None:
        args.scenario = DEFAULT_SCENE
    bench, scenario = bench_and_world(args)
    tmpdir = None
    trace_path = args.trace
    if trace_path is None:
        tmpdir = tempfile.TemporaryDirectory(prefix="sonarhil-conform-")
        trace_path = str(Path(tmpdir.name) / "trace.jsonl")
    try:
        return _conform(args, cmd, bench, scenario, trace_path, keep=args.trace is not None)
    finally:
        if tmpdir is not None:
            tmpdir.cleanup()


def _conform(args: argparse.Namespace, cmd: list[str], bench: Any, scenario: Any, trace_path: str, keep: bool) -> int:
    header = {"command": "conform", "argv": cmd}
    t0 = time.monotonic()
    timeouts: list[bool] = []
    with ServedRig(bench, header, trace_path=trace_path, client=True, scenario=scenario) as served:
        out = LineReader(served.clock.now_ns)
        out.start()
        try:
            status = run_program(
                served,
                cmd,
                "sonarhil conform",
                env={"PYTHONUNBUFFERED": "1"},
                stdout=out.slave,
                started=lambda _proc: out.close_slave(),
                timeout_s=args.timeout,
                on_timeout=lambda: timeouts.append(True),
            )
        finally:
            out.finish()
    timed_out = bool(timeouts)
    wall_s = time.monotonic() - t0
    if status in (126, 127) and not out.lines:
        return 2  # not found / not executable: said on stderr by run_program
    trace = read_trace(trace_path)
    # in time order: a host-stamped write (docs/serial.md) is written when it arrives, which
    # may be after events of other ports that happened later; ties keep the file's order
    events = sorted(trace.events, key=lambda e: e["t_ns"])
    findings = [normalise(f) for f in run_rules(events, trace.header)]
    findings += [normalise(f) for f in out.bad]
    findings += [normalise(f) for f in rd.check_readings(events, out.readings)]
    findings.sort(key=lambda f: (f["t_ns"], f["rule"]))
    verdict = Verdict(
        argv=cmd,
        status=status,
        timed_out=timed_out,
        wall_s=wall_s,
        events=len(events),
        trace=trace_path if keep else None,
        scenario=scenario.name if scenario is not None else None,
        findings=findings,
        readings=len(out.readings),
        fail_on=args.fail_on,
        torn_tail=trace.torn_tail,
    )
    if args.json:  # the machine reports first: they survive a closed stdout (`| head`)
        write_json(verdict, args.json)
    if args.junit:
        write_junit(verdict, args.junit)
    human_report(verdict, sys.stdout)
    sys.stdout.flush()
    return 1 if verdict.failed else 0


# --------------------------------------------------------------------------- --firmware FILE.ihx


def _conform_firmware_run(args: argparse.Namespace, cmd: list[str]) -> int:
    """`conform --firmware`: the options checked, the trace's place, then `_conform_firmware`."""
    if cmd:
        raise ValueError("--firmware judges the firmware itself: give no CMD after it")
    if not Path(args.firmware).is_file():
        raise ValueError(f"--firmware {args.firmware}: no such file (build it with `make firmware`)")
    if args.target_cm is not None:
        raise ValueError("--firmware needs a world (--scenario): the firmware sweeps the robot's stops")
    if args.bench:
        raise ValueError("--firmware builds its own rig (the SRF02 on the 8051's UART): --bench does not apply")
    scenario = load_scenario(args.scenario or DEFAULT_SCENE)
    with tempfile.TemporaryDirectory(prefix="sonarhil-conform-") as tmp:
        trace_path = args.trace or str(Path(tmp) / "trace.jsonl")
        return _conform_firmware(args, scenario, trace_path, keep=args.trace is not None)


def _conform_firmware(args: argparse.Namespace, scenario: Any, trace_path: str, keep: bool) -> int:
    """The firmware under s51 in lockstep with the virtual clock (emulators/cosim), through the
    same mission as `sonarhil run --firmware` (no compass calibration: that is the base
    station's), then every rule over its trace; the "program" fails when the mission does
    (no boot, a bad report). No readings check: the firmware prints none (its reports are
    mapped by `sonarhil run --firmware`)."""
    from emulators.cosim.session import firmware_mission
    from emulators.session import robot_mounts
    from mapper.mission import MissionConfig, run_mission
    from protocol.robot_link import ReportError

    argv = ["--firmware", str(args.firmware)]
    mounts = robot_mounts(scenario)
    config = MissionConfig.build(sonar=mounts["sonar"], mouse=mounts["mouse"], calibrate=False)
    header = {"command": "conform", "argv": argv, "scenario": scenario.name}
    t0 = time.monotonic()
    status = 0
    with firmware_mission(args.firmware)(scenario, seed=args.seed, trace_path=trace_path, header=header) as session:
        try:
            run_mission(session.ports, session.clock, config, session.operator, session.observer)
        except (ReportError, TimeoutError, OSError) as exc:
            print(f"sonarhil conform: the firmware's mission failed: {exc}", file=sys.stderr)
            status = 1
    trace = read_trace(trace_path)
    events = sorted(trace.events, key=lambda e: e["t_ns"])  # s51's ports are written ahead (docs/firmware.md)
    findings = sorted((normalise(f) for f in run_rules(events, trace.header)), key=lambda f: (f["t_ns"], f["rule"]))
    verdict = Verdict(
        argv=argv,
        status=status,
        timed_out=False,
        wall_s=time.monotonic() - t0,
        events=len(events),
        trace=trace_path if keep else None,
        scenario=scenario.name,
        findings=findings,
        fail_on=args.fail_on,
        torn_tail=trace.torn_tail,
    )
    human_report(verdict, sys.stdout)
    if args.json:
        write_json(verdict, args.json)
    if args.junit:
        write_junit(verdict, args.junit)
    sys.stdout.flush()
    return 1 if verdict.failed else 0


__all__ = ["DEFAULT_SCENE", "LineReader", "Verdict", "add_parser", "human_report", "run"]
