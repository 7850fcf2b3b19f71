"""A run's output directory and its signals: never two runs' files side by side, never half a file.

`RunDirectory` owns the files `sonarhil run` writes (``OUTPUTS``). Before a run writes
anything it removes an earlier run's (report.json first, so no directory holds an earlier
report beside this run's files), and every file is written as ``.NAME.part`` and renamed into
place; report.json comes last, so a directory with a report.json holds one run's outputs.
Files of other names in the directory are left alone (``--out .`` must not empty a folder).

SIGINT is Python's KeyboardInterrupt; `interrupts_as_keyboard_interrupt` makes SIGTERM one too,
so ``kill`` stops a run the way Ctrl-C does: the tour ends where it is, what it mapped is
written with ``"status": "interrupted"`` and the command exits 130. While the outputs are
written (`signals_deferred`) a signal is only noted, then acted on.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

OUTPUTS = ("report.json", "map.png", "compare.png", "map.npz", "trace.jsonl")
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class RunDirectory:
    def __init__(self, path: Path) -> None:
        self.path = path

    def partial(self, name: str) -> Path:
        """Where ``name`` is written before it is complete."""
        return self.path / f".{name}.part"

    def clear(self) -> None:
        """Remove an earlier run's outputs and any partial files (report.json first)."""
        for name in OUTPUTS:
            for p in (self.path / name, self.partial(name)):
                try:
                    p.unlink(missing_ok=True)
                except IsADirectoryError:
                    raise ValueError(f"--out {self.path}: {name} is a directory, where the run writes a file") from None

    def commit(self, name: str) -> None:
        """Rename the partial ``name`` into place, if this run wrote one."""
        part = self.partial(name)
        if part.exists():
            os.replace(part, self.path / name)

    def write_text(self, name: str, text: str) -> None:
        part = self.partial(name)
        part.write_text(text)
        os.replace(part, self.path / name)


def interrupted_report(scenario: str, method: str, seed: int | None, started: float) -> dict[str, Any]:
    """report.json of a run stopped before its first sweep: nothing was mapped."""
    return {
        "status": "interrupted",
        "scenario": scenario,
        "method": method,
        "seed": seed,
        "stops": 0,
        "time": {"wall_s": round(time.perf_counter() - started, 3)},
    }


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def interrupts_as_keyboard_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt as SIGINT does (the previous handlers come back after)."""
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class Deferred:
    fired: bool = False


@contextlib.contextmanager
def signals_deferred() -> Iterator[Deferred]:
    """SIGINT and SIGTERM only noted (``.fired``) while the block runs: outputs are written whole."""
    state = Deferred()

    def note(signum: int, frame: object) -> None:
        state.fired = True

    old = {s: signal.signal(s, note) for s in SIGNALS}
    try:
        yield state
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
