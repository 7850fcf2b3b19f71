"""Fault campaigns: a target run again and again under Hypothesis-drawn fault schedules; the
first failure shrunk to a minimal schedule and saved so it replays.

A *target* is a picklable callable ``target(schedule, run_dir) -> Outcome`` with a
``describe()`` dict (what a reproduction file needs to rebuild it):
`conformance.fuzz_external.ExternalTarget` runs an unmodified program against the served
emulators; `sonarhil.fuzz_drivers.DriverTarget` runs one of the project's own drivers in
virtual time. A campaign is a series of *chunks* (`run_chunk`): one Hypothesis search of a
few runs each, with its own seed, so chunks can run anywhere (in this process, on local
workers, on a Dask cluster: conformance/fuzz_cluster.py) and one example database lets a
failure found by any chunk be replayed first by every later one.

Shrinking: Hypothesis shrinks a failing schedule (fewer entries, earlier opportunities,
lower bits) by re-running the target. Each chunk gives it ``shrink_s`` seconds of wall time;
after that every new candidate counts as passing without being run, so Hypothesis settles
on the smallest failure it has, which it then replays once more. A target that fails on one
run and not on the next (a flaky program) still yields its smallest recorded failure.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from conformance.fuzz_space import FuzzSpace, schedules
from emulators.faults import FaultSchedule

if TYPE_CHECKING:
    from hypothesis.database import ExampleDatabase

FORMAT = "sonarhil-fuzz"
VERSION = 1
__all__ = ["FORMAT", "ChunkReport", "Found", "Outcome", "Target", "read_reproduction", "run_chunk", "save_found"]


@dataclass
class Outcome:
    """One run: whether it failed and why (each reason one line), faults injected, wall time."""

    failed: bool
    reasons: list[str] = field(default_factory=list)
    injected: int = 0
    seconds: float = 0.0
    trace: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)


class Target(Protocol):
    def __call__(self, schedule: FaultSchedule, run_dir: Path) -> Outcome: ...

    def describe(self) -> dict[str, Any]: ...


@dataclass
class Found:
    """A failure after shrinking: the minimal schedule (as plain data) and its run."""

    schedule: dict[str, Any]
    outcome: Outcome
    chunk_seed: int
    run_dir: str


@dataclass
class ChunkReport:
    chunk_seed: int
    runs: int = 0
    injected: int = 0
    seconds: float = 0.0
    found: Found | None = None


def _size(schedule: FaultSchedule) -> tuple[int, int]:
    entries = schedule.entries()
    return len(entries), sum(s.at or 0 for _, s in entries)


def database_key(target: Target, space: FuzzSpace) -> bytes:
    """One key per campaign question (the target and what is drawn), so two campaigns that
    share a database never replay each other's failures."""
    text = json.dumps({"target": target.describe(), "space": space.as_dict()}, sort_keys=True)
    return hashlib.sha256(text.encode()).digest()


def run_chunk(
    target: Target,
    space: FuzzSpace,
    chunk_seed: int,
    runs: int,
    work_dir: str | Path,
    *,
    database: ExampleDatabase | str | None = None,
    stop_at: float | None = None,
    shrink_s: float = 120.0,
    on_run: Callable[[Outcome], None] | None = None,
) -> ChunkReport:
    """Up to ``runs`` runs of ``target`` under drawn schedules (Hypothesis seeded with
    ``chunk_seed``); stops generating at wall time ``stop_at`` (``time.time()``), but never
    in the middle of shrinking. ``database``: an `ExampleDatabase` or a directory for one.
    Run directories go under ``work_dir``; only the reported failure's is kept. Hypothesis
    (the ``fuzz`` extra) is imported here, so the rest of the module works without it."""
    from hypothesis import HealthCheck, Phase, Verbosity, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis.database import DirectoryBasedExampleDatabase
    from hypothesis.errors import HypothesisDeprecationWarning

    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    if isinstance(database, (str, Path)):
        database = DirectoryBasedExampleDatabase(str(database))
    report = ChunkReport(chunk_seed)
    failures: list[tuple[FaultSchedule, Outcome, Path]] = []
    shrink_until: list[float] = []
    started = time.time()

    def one(schedule: FaultSchedule) -> None:
        best = min(failures, key=lambda f: _size(f[0]), default=None)
        if failures and time.time() > shrink_until[0] and (best is None or schedule != best[0]):
            return  # the shrinking budget is spent: only the best failure is run again
        if not failures and stop_at is not None and time.time() > stop_at:
            return  # the campaign's time is up
        run_dir = work / f"run-{chunk_seed}-{report.runs}"
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        outcome = target(schedule, run_dir)
        report.runs += 1
        report.injected += outcome.injected
        if on_run is not None:
            on_run(outcome)
        if not outcome.failed:
            shutil.rmtree(run_dir, ignore_errors=True)
            return
        if not failures:
            shrink_until.append(time.time() + shrink_s)
        failures.append((schedule, outcome, run_dir))
        raise AssertionError("; ".join(outcome.reasons))

    one_test = given(schedules(space))(one)
    one_test.hypothesis.inner_test._hypothesis_internal_add_digest = database_key(target, space)  # type: ignore[attr-defined]
    configured = settings(
        max_examples=max(1, runs),
        database=database,
        deadline=None,
        derandomize=False,
        suppress_health_check=list(HealthCheck),
        phases=(Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink),
        report_multiple_bugs=False,
        print_blob=False,
        verbosity=Verbosity.quiet,
    )(hypothesis_seed(chunk_seed)(one_test))
    try:
        with warnings.catch_warnings():
            # on a Dask worker, the worker's own threads touch the global `random` while a
            # schedule is drawn; Hypothesis takes that for a strategy using it (it does not)
            warnings.simplefilter("ignore", HypothesisDeprecationWarning)
            configured()
    except Exception:  # the failure (or Hypothesis calling it flaky): judged from `failures`
        if not failures:
            raise
    report.seconds = time.time() - started
    if failures:
        schedule, outcome, run_dir = min(failures, key=lambda f: _size(f[0]))
        report.found = Found(schedule.as_dict(), outcome, chunk_seed, str(run_dir))
        for _, _, other in failures:
            if other != run_dir:
                shutil.rmtree(other, ignore_errors=True)
    return report


# --- reproduction files ---------------------------------------------------------------------


def save_found(found: Found, target: Target, out_dir: str | Path, *, extra: dict[str, Any] | None = None) -> Path:
    """Write ``repro.json`` (target, schedule, seed, reasons), the failing run's ``trace.jsonl``,
    ``summary.txt`` for a person, and ``faults.toml`` (the schedule as ``[faults.*]`` tables)
    into ``out_dir``; returns the reproduction file's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    schedule = FaultSchedule.from_dict(found.schedule)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "target": target.describe(),
        "schedule": found.schedule,
        "seed": found.chunk_seed,
        "reasons": found.outcome.reasons,
        "injected": found.outcome.injected,
        **(extra or {}),
    }
    path = out / "repro.json"
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    run_dir = Path(found.run_dir)
    for name in ("trace.jsonl", "stdout.txt", "stderr.txt"):
        if (run_dir / name).exists():
            shutil.copyfile(run_dir / name, out / name)
    (out / "faults.toml").write_text(schedule.to_toml(), encoding="utf-8")
    (out / "summary.txt").write_text(summary(doc, schedule, found.outcome), encoding="utf-8")
    return path


def summary(doc: dict[str, Any], schedule: FaultSchedule, outcome: Outcome) -> str:
    what = doc["target"]
    lines = [
        f"sonarhil fuzz: a failure of {what.get('command') or what.get('driver') or what.get('firmware')}",
        "",
        f"minimal fault schedule ({len(schedule.entries())} fault(s)): {schedule.describe()}",
        f"faults injected in the failing run: {outcome.injected}",
        "why it failed:",
        *[f"  - {r}" for r in outcome.reasons],
        "",
        "files: repro.json (replay with: sonarhil fuzz --replay repro.json -- CMD ...), trace.jsonl (the",
        "failing run; sonarhil check trace.jsonl), faults.toml (the schedule as [faults.*] bench tables)",
    ]
    for key in ("stderr_tail", "stdout_tail"):
        tail = outcome.detail.get(key)
        if tail:
            lines += ["", f"{key.replace('_', ' ')}:", *[f"  {t}" for t in tail.splitlines()]]
    return "\n".join(lines) + "\n"


def read_reproduction(path: str | Path) -> dict[str, Any]:
    """A reproduction file, checked: ValueError naming the file and what is wrong."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a reproduction file (not JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f'{path}: not a reproduction file (no "format": "{FORMAT}")')
    if doc.get("version") != VERSION:
        raise ValueError(f"{path}: version {doc.get('version')!r} is not {VERSION}")
    for key, kind in (("target", dict), ("schedule", dict), ("seed", int)):
        if not isinstance(doc.get(key), kind) or isinstance(doc.get(key), bool):
            raise ValueError(f"{path}: {key!r} must be a {kind.__name__}")
    try:
        FaultSchedule.from_dict(doc["schedule"])
    except ValueError as exc:
        raise ValueError(f"{path}: schedule: {exc}") from None
    return doc


def outcome_dict(outcome: Outcome) -> dict[str, Any]:
    return asdict(outcome)
