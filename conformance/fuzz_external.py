"""One run of an unmodified program against the served emulators under a fault schedule.

`ExternalTarget(schedule, run_dir)` serves the bench's rig in real time as ``sonarhil
exec`` does (its own ptys, its own shim socket: runs in parallel never share anything),
with the schedule's plans on the device's fault targets (replacing the bench's own plan
for a target the schedule names), runs the command with the shim's environment, and
judges the run. It fails when:

- the program exits non-zero or is killed by a signal;
- it is still running after ``timeout_s`` (a hang: it is killed, with its process group);
- a conformance rule of severity error has a finding in the run's trace that no injected
  fault explains (`explained_by_faults`; the ``no-injected-faults`` listing is left out:
  the faults are what the campaign injects);
- it reports a reading that differs from what the device presented, when this install has
  the readings check of ``sonarhil conform`` (see `readings_findings`).

The run directory gets ``trace.jsonl``, ``stdout.txt``, ``stderr.txt`` and ``bench.toml``.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from conformance.fuzz import Outcome
from conformance.rules import RULES, check_trace
from emulators.bench import Bench, load_bench, resolve
from emulators.faults import FaultSchedule, injected_faults
from emulators.served import ServedRig
from protocol.trace import TraceFormatError, read_trace

EXCLUDED_RULES = ("no-injected-faults",)
TAIL_CHARS = 2000


BLAME_WINDOW_NS = 2_000_000_000


def explained_by_faults(
    findings: Sequence[dict[str, Any]], events: Sequence[dict[str, Any]], window_ns: int = BLAME_WINDOW_NS
) -> list[dict[str, Any]]:
    """The findings an injected fault explains: on a port where a fault was injected at most
    ``window_ns`` before (2 s: a reply timeout, the drivers' resync of up to 1 s and a retry).
    The rules judge the wire and know nothing of faults, so a byte a fault dropped looks like
    a reply the host did not wait for; injected faults themselves are not findings. A
    decision: a real mistake of the program in that window is not reported either (the next
    runs meet it without a fault nearby)."""
    faults: dict[str, list[int]] = {}
    for ev in events:
        if ev.get("kind") == "fault" and ev.get("injected") is True:
            faults.setdefault(str(ev["port"]), []).append(int(ev["t_ns"]))
    return [f for f in findings if any(0 <= f["t_ns"] - t <= window_ns for t in faults.get(str(f["port"]), ()))]


def rule_reasons(events: Sequence[dict[str, Any]], detail: dict[str, Any]) -> list[str]:
    """The campaign's rule criterion, shared by every target (a program, the firmware): each
    finding of severity error that no injected fault explains is a reason the run failed;
    ``detail`` gets ``findings`` and ``explained_by_faults``."""
    findings = [f.as_dict() for f in check_trace(list(events), [r for r in RULES if r not in EXCLUDED_RULES])]
    explained = explained_by_faults(findings, events)
    errors = [f for f in findings if severity(f) == "error" and f not in explained]
    detail["findings"] = findings
    detail["explained_by_faults"] = explained
    return [f"rule {f['rule']} (error) at {f['t_ns'] / 1e6:.3f} ms on {f['port']}: {f['message']}" for f in errors]


def severity(finding: dict[str, Any]) -> str:
    """A finding's severity; rules that predate severities count as errors."""
    return str(finding.get("severity") or "error")


def readings_findings(events: Sequence[dict[str, Any]], lines: Sequence[tuple[int, str]]) -> list[dict[str, Any]]:
    """The readings criterion: each ``{"device": "srf02", "value": 123, "unit": "cm"}`` line
    the program printed (``lines``: (rig time it was seen, text)), judged against what the
    device presented by ``sonarhil conform``'s `conformance.readings` (`parse_reading`,
    `check_readings`), which undoes the injected faults."""
    from conformance import readings as rd

    parsed, findings = [], []
    for lineno, (t_ns, text) in enumerate(lines, 1):
        try:
            reading = rd.parse_reading(text, t_ns, lineno)
        except rd.ReadingError as exc:
            findings.append(rd.schema_finding(t_ns, lineno, text, str(exc)).as_dict())
            continue
        if reading is not None:
            parsed.append(reading)
    return findings + [f.as_dict() for f in rd.check_readings(events, parsed)]


@dataclass(frozen=True)
class ExternalTarget:
    """``command`` run against the bench (``bench_text``: a bench file's TOML, kept whole so a
    reproduction file rebuilds the same rig anywhere). ``expand(arg, placeholders)`` fills in
    ``{srf02_tty}`` and the other placeholders as ``sonarhil exec`` does."""

    command: tuple[str, ...]
    device: str
    expand: Callable[[str, dict[str, str]], str]
    bench_text: str = ""
    bench_name: str = ""
    seed: int | None = None
    target_cm: float | None = None
    timeout_s: float = 30.0

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "program",
            "command": list(self.command),
            "device": self.device,
            "bench": {"name": self.bench_name, "text": self.bench_text},
            "seed": self.seed,
            "target_cm": self.target_cm,
            "timeout_s": self.timeout_s,
        }

    def bench(self, run_dir: Path, schedule: FaultSchedule) -> Bench:
        path = run_dir / "bench.toml"
        path.write_text(self.bench_text, encoding="utf-8")
        bench = resolve(load_bench(path), seed=self.seed, target_cm=self.target_cm)
        faults = {**bench.options.faults, **schedule.plans}
        return dataclasses.replace(bench, options=msgspec.structs.replace(bench.options, faults=faults))

    def __call__(self, schedule: FaultSchedule, run_dir: Path) -> Outcome:
        started = time.monotonic()
        bench = self.bench(run_dir, schedule)
        trace_path = run_dir / "trace.jsonl"
        header = {"command": "fuzz", "argv": list(self.command), "schedule": schedule.as_dict()}
        reasons: list[str] = []
        detail: dict[str, Any] = {}
        with (
            ServedRig(bench, header, trace_path=trace_path, client=True) as served,
            open(run_dir / "stdout.txt", "w", encoding="utf-8") as out,
            open(run_dir / "stderr.txt", "wb") as err,
        ):
            argv = [self.expand(a, served.placeholders) for a in self.command]
            status, lines = _run(argv, served.client_env(), out, err, self.timeout_s, served.clock.now_ns)
        detail["status"] = status
        if status is None:
            reasons.append(f"hang: still running after {self.timeout_s:g} s (killed)")
        elif status < 0:
            reasons.append(f"crash: killed by signal {-status} ({signal.Signals(-status).name})")
        elif status != 0:
            reasons.append(f"exit status {status}")
        stdout = (run_dir / "stdout.txt").read_text(encoding="utf-8", errors="replace")
        detail["stdout_tail"] = stdout[-TAIL_CHARS:]
        detail["stderr_tail"] = (run_dir / "stderr.txt").read_text(encoding="utf-8", errors="replace")[-TAIL_CHARS:]
        events = _events(trace_path, reasons)
        reasons += rule_reasons(events, detail)
        judged = readings_findings(events, lines)
        detail["readings"] = {"lines": len(lines), "checked": True}
        for f in judged:
            if severity(f) == "error":
                reasons.append(f"reading: {f.get('message', f)}")
        return Outcome(
            bool(reasons), reasons, len(injected_faults(events)), time.monotonic() - started, str(trace_path), detail
        )


def _run(
    argv: list[str], env: dict[str, str], out: Any, err: Any, timeout_s: float, now_ns: Callable[[], int]
) -> tuple[int | None, list[tuple[int, str]]]:
    """The program's exit status (negative: killed by that signal; None after a hang; 127/126
    as a shell says for a program not found / not executable) and its output lines, each
    with the rig time it was seen (the readings check compares them with the trace)."""
    lines: list[tuple[int, str]] = []
    try:
        proc = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True
        )
    except OSError as exc:
        err.write(f"sonarhil fuzz: {argv[0]}: {exc.strerror or exc}\n".encode())
        return (127 if isinstance(exc, FileNotFoundError) else 126), lines

    def pump() -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            text = raw.decode("utf-8", errors="replace")
            lines.append((now_ns(), text.rstrip("\r\n")))
            out.write(text)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        return proc.wait(timeout=timeout_s), lines
    except subprocess.TimeoutExpired:
        return None, lines
    finally:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # the program we started and its children
            except ProcessLookupError:
                pass
            proc.wait()
        reader.join(timeout=5)


def _events(path: Path, reasons: list[str]) -> list[dict[str, Any]]:
    try:
        return read_trace(path).events
    except (OSError, TraceFormatError) as exc:
        reasons.append(f"the run's trace cannot be read: {exc}")
        return []
