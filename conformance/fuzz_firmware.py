"""One run of the robot's 8051 firmware under s51, in virtual time, under a fault schedule on
the SRF02's serial line: the campaign's second runner (conformance/fuzz_external.py runs a
program against the served rig; this one co-simulates a firmware image, docs/firmware.md).

`FirmwareTarget(schedule, run_dir)` builds a `FirmwareSession` (emulators/cosim) in the
scenario with the schedule's plans on the rig's fault targets, waits for the firmware's
boot, asks for ``sweeps`` sweeps over the link and judges the run. It fails when:

- the firmware does not boot, or stops reporting: a report does not arrive within
  ``timeout_s`` of virtual time after the base station's ``S`` (a hang), or arrives broken;
- a reported range differs from what the SRF02 presented for it (`pair_ranges`: each
  get-range command the firmware sent, paired with the SRF02's result at that time, the
  reply before any fault); a 0 ("no echo", the firmware's value when no complete reply came
  within its reply timeout) is right where a fault hit the line;
- a rule of severity error has a finding no injected fault explains (the campaign's policy:
  `conformance.fuzz_external.rule_reasons`).

The run directory gets ``trace.jsonl``. Counts, not times, place the faults (the n-th reply
byte), so a schedule replays byte for byte: the co-simulation is deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from conformance.fuzz import Outcome
from conformance.fuzz_external import rule_reasons
from emulators.faults import FaultSchedule, injected_faults
from protocol import srf02
from protocol.robot_link import POSITIONS, REPORT_LEN, Report, ReportError, decode_report

# the SRF02 serial faults a firmware meets: `reopen` is a host closing its tty (none here)
FIRMWARE_FAULTS = ("drop", "corrupt", "duplicate", "delay", "truncate", "noise", "reset")
FIRMWARE_TARGET = "srf02"  # the fault target: the SRF02's serial line to the 8051's UART
REPLY_BYTES_A_SWEEP = 2 * (POSITIONS + 1)  # 12 ranges and the minimum (the opportunities)


def firmware_targets(faults: Sequence[str] | None = None) -> dict[str, tuple[str, ...]]:
    """The fault space of a firmware run: the SRF02's serial line, narrowed to ``faults``
    (ValueError for a kind that does not apply to it)."""
    if faults is None:
        return {FIRMWARE_TARGET: FIRMWARE_FAULTS}
    missing = [k for k in faults if k not in FIRMWARE_FAULTS]
    if missing:
        raise ValueError(
            f"fault kind(s) {', '.join(missing)} do not apply to the firmware's SRF02 line; "
            f"it takes: {', '.join(FIRMWARE_FAULTS)}"
        )
    return {FIRMWARE_TARGET: tuple(dict.fromkeys(faults))}


def _bytes_of(ev: dict[str, Any]) -> bytes:
    return bytes.fromhex(str(ev.get("data", "")))


def get_range_times(events: Sequence[dict[str, Any]], since_ns: int, port: str = FIRMWARE_TARGET) -> list[int]:
    """When the firmware sent each get-range command (address, 0x5E: SRF02-CMD-5) after
    ``since_ns``, in order: one a position."""
    out: list[int] = []
    previous: int | None = None
    for ev in events:
        if ev.get("kind") != "serial" or ev.get("port") != port or ev.get("dir") != "host>dev" or ev.get("src"):
            continue
        for b in _bytes_of(ev):
            if b == srf02.GET_RANGE and previous is not None and previous < 0x10 and ev["t_ns"] >= since_ns:
                out.append(int(ev["t_ns"]))
            previous = b
    return out


def results(events: Sequence[dict[str, Any]], port: str = FIRMWARE_TARGET) -> list[tuple[int, int]]:
    """(time the result is ready, the result) of each ranging the SRF02 did: its ``truth``
    event's ``reading``, the value its result register holds and a get-range returns
    (SRF02-CMD-5) until the next ranging, whatever a fault then does to the reply bytes. A
    ranging command a fault garbled makes no ranging: the register keeps the previous one."""
    return sorted(
        (int(ev.get("ready_ns", ev["t_ns"])), int(ev["reading"]))
        for ev in events
        if ev.get("kind") == "truth" and ev.get("port") == port and isinstance(ev.get("reading"), int)
    )


def pair_ranges(events: Sequence[dict[str, Any]], report: Report, since_ns: int, *, reverse: bool) -> list[str]:
    """The readings criterion for one report: each reported range (index order; ``reverse``:
    the sweep measured 11..0) against the SRF02's result when the firmware asked for it (its
    n-th get-range command of the sweep). A 0 ("no echo": what the firmware reports when no
    whole reply came within its reply timeout) is right when an injected fault hit the line
    since the previous get-range, or when the SRF02 never ranged (nothing to present). Returns one reason a mismatch.

    Why not the reply bytes (conformance/readings.py's reading of the wire): a reply a fault
    delayed lands in the next position's window, and line noise on a command shifts a
    byte-stream parser; the device's result register is what the wire carried before faults."""
    times = get_range_times(events, since_ns)
    if len(times) != POSITIONS:
        return [f"sweep {report.sweep}: the firmware sent {len(times)} get-range commands, not {POSITIONS}"]
    ready = results(events)
    faulted = [int(e["t_ns"]) for e in injected_faults(events) if str(e.get("port")) == FIRMWARE_TARGET]
    order = list(range(POSITIONS))[::-1] if reverse else list(range(POSITIONS))
    reasons = []
    for n, t in enumerate(times):
        before = times[n - 1] if n else since_ns
        value = next((v for r, v in reversed(ready) if r <= t), None)
        k = order[n]
        reported = report.ranges_cm[k]
        hit = any(before <= f <= t + 1_000_000_000 for f in faulted)
        if reported == value or (reported == 0 and (hit or value is None)):
            continue
        reasons.append(
            f"reading: sweep {report.sweep} position {k} ({k * 30} deg): the firmware reported {reported} cm, "
            f"the SRF02's result was {value} cm at its get-range at {t / 1e6:.3f} ms (SRF02-CMD-5)"
        )
    return reasons


@dataclass(frozen=True)
class FirmwareTarget:
    """``ihx`` co-simulated in ``scenario`` (its first stop), ``sweeps`` sweeps a run, a hang
    after ``timeout_s`` virtual seconds without a report. The image's path is kept as given
    (a reproduction file names it; rebuild it with `make firmware`)."""

    ihx: str
    scenario: str = "paper-fig3"
    sweeps: int = 2
    seed: int | None = None
    timeout_s: float = 6.0

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "firmware",
            "firmware": self.ihx,
            "scenario": self.scenario,
            "sweeps": self.sweeps,
            "seed": self.seed,
            "timeout_s": self.timeout_s,
        }

    @classmethod
    def from_dict(cls, desc: dict[str, Any]) -> FirmwareTarget:
        return cls(
            str(desc["firmware"]),
            str(desc.get("scenario", "paper-fig3")),
            int(desc.get("sweeps", 2)),
            desc.get("seed"),
            float(desc.get("timeout_s", 6.0)),
        )

    def max_at(self) -> int:
        """Reply bytes a run: the opportunities a serial fault can be placed at."""
        return REPLY_BYTES_A_SWEEP * self.sweeps

    def __call__(self, schedule: FaultSchedule, run_dir: Path) -> Outcome:
        from emulators.cosim.session import FirmwareSession
        from emulators.world.scenario import load_scenario

        started = time.monotonic()
        trace_path = run_dir / "trace.jsonl"
        header = {"command": "fuzz", "argv": ["--firmware", self.ihx], "schedule": schedule.as_dict()}
        reasons: list[str] = []
        detail: dict[str, Any] = {"reports": []}
        with FirmwareSession(
            self.ihx,
            load_scenario(self.scenario),
            seed=self.seed,
            trace_path=trace_path,
            header=header,
            faults=dict(schedule.plans),
        ) as session:
            try:
                session.boot()
            except ReportError as exc:
                reasons.append(f"no boot: {exc}")
            for n in range(self.sweeps if not reasons else 0):
                since = session.clock.now_ns()
                session.link.write(b"S")
                session.link.timeout = self.timeout_s
                frame = session.link.read(REPORT_LEN)
                if len(frame) < REPORT_LEN:
                    reasons.append(
                        f"hang: sweep {n}: {len(frame)} of {REPORT_LEN} report bytes {self.timeout_s:g} s "
                        f"(virtual) after the base station's 'S' at {since / 1e6:.3f} ms"
                    )
                    break
                try:
                    report = decode_report(frame)
                except ReportError as exc:
                    reasons.append(f"bad report: sweep {n}: {exc}")
                    break
                detail["reports"].append(list(report.ranges_cm))
                reasons += pair_ranges(session.trace.events or [], report, since, reverse=bool(report.sweep & 1))
            events = sorted(session.trace.events or [], key=lambda e: e["t_ns"])  # s51 writes ahead (docs/firmware.md)
        reasons += rule_reasons(events, detail)
        return Outcome(
            bool(reasons), reasons, len(injected_faults(events)), time.monotonic() - started, str(trace_path), detail
        )
