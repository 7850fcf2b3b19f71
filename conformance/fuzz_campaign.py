"""A campaign's budget: chunks (conformance/fuzz.py `run_chunk`) handed to an executor until
the runs or the seconds are spent or a failure is found.

The executor is `InProcess` (one rig at a time, with per-run progress) or a Dask client's
(conformance/fuzz_cluster.py: ``--workers N`` on a local cluster, ``--cluster ADDRESS`` on
an existing one). Dask does the scheduling; this module only keeps ``slots`` chunks in
flight, one a worker, and adds up what comes back. Chunk ``i`` is seeded ``seed + i``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from conformance.fuzz import ChunkReport, Found, Outcome, Target, run_chunk
from conformance.fuzz_space import FuzzSpace


class Executor(Protocol):
    local: bool  # chunks run in this process (so a per-run callback can be passed)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any: ...

    def first_done(self, futures: Iterable[Any]) -> Any: ...

    def cancel(self, futures: Iterable[Any]) -> None: ...


class InProcess:
    """Runs each chunk at once, here: the campaign of ``--workers 1``."""

    local = True

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            fut.set_exception(exc)
        return fut

    def first_done(self, futures: Iterable[Any]) -> Any:
        return next(iter(futures))

    def cancel(self, futures: Iterable[Any]) -> None:
        pass


@dataclass
class Totals:
    """What the campaign did so far (the progress line and the summary)."""

    started: float = field(default_factory=time.monotonic)
    runs: int = 0
    chunks: int = 0
    injected: int = 0
    failures: int = 0  # failures found (each shrunk: its runs count among ``runs``)
    failing_runs: int = 0  # in-process only: runs that failed, shrinking included
    first_failure: tuple[int, float] | None = None  # (runs, seconds) when the first failing run ended

    @property
    def seconds(self) -> float:
        return time.monotonic() - self.started

    def line(self) -> str:
        s = max(self.seconds, 1e-9)
        return (
            f"runs {self.runs}, faults injected {self.injected}, failures {self.failures}, "
            f"{self.runs / s:.2f} runs/s ({self.runs * 60 / s:.0f}/min), {self.injected / s:.1f} faults/s, {s:.1f} s"
        )


@dataclass
class CampaignResult:
    totals: Totals
    found: Found | None
    reports: list[ChunkReport]


def run_campaign(
    target: Target,
    space: FuzzSpace,
    executor: Executor,
    work_dir: str | Path,
    *,
    runs: int | None = None,
    seconds: float | None = None,
    seed: int = 0,
    slots: int = 1,
    chunk_runs: int = 10,
    shrink_s: float = 120.0,
    database: Any = None,
    progress: Callable[[Totals], None] | None = None,
) -> CampaignResult:
    """Run the campaign until ``runs`` runs (or ``seconds``) are spent, or a failure is found."""
    if (runs is None) == (seconds is None):
        raise ValueError("give exactly one budget: runs or seconds")
    totals = Totals()
    stop_at = None if seconds is None else time.time() + seconds
    planned, index = 0, 0
    pending: list[Any] = []
    reports: list[ChunkReport] = []
    found: Found | None = None

    def on_run(outcome: Outcome) -> None:  # in-process only: progress after every run
        totals.runs += 1
        totals.injected += outcome.injected
        totals.failing_runs += int(outcome.failed)
        if outcome.failed and totals.first_failure is None:
            totals.first_failure = (totals.runs, totals.seconds)
        if progress is not None:
            progress(totals)

    def more() -> bool:
        if found is not None:
            return False
        return planned < runs if runs is not None else time.time() < (stop_at or 0)

    while True:
        while len(pending) < slots and more():
            n = chunk_runs if runs is None else min(chunk_runs, runs - planned)
            kwargs: dict[str, Any] = {"database": database, "stop_at": stop_at, "shrink_s": shrink_s}
            if executor.local:
                kwargs["on_run"] = on_run
            pending.append(executor.submit(run_chunk, target, space, seed + index, n, str(work_dir), **kwargs))
            planned += n
            index += 1
        if not pending:
            break
        done = executor.first_done(pending)
        pending.remove(done)
        report: ChunkReport = done.result()
        reports.append(report)
        totals.chunks += 1
        totals.failures += int(report.found is not None)
        if not executor.local:
            totals.runs += report.runs
            totals.injected += report.injected
            if progress is not None:
                progress(totals)
        if report.found is not None and found is None:
            found = report.found
            if totals.first_failure is None:  # from a worker: known when its chunk came back
                totals.first_failure = (totals.runs, totals.seconds)
            executor.cancel(pending)
            pending = []
    return CampaignResult(totals, found, reports)
