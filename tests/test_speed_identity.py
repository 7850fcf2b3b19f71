"""The fast paths give the exact models' trace bytes (emulators/fastpath.py).

Each golden session and a shortened default run (the embedded arena, seed 0, the compass
calibration and three stops: turns, drives, sweeps, keep-alives) are recorded twice, with
``SONARHIL_EXACT=1`` (the bit-level serial line, the per-frame floor from the drive's
phases) and without it, and the trace files must be equal byte for byte. The whole default
run both ways: bench/bench_speed.py (it asserts the same equality).
"""

from __future__ import annotations

import pytest

from conformance import golden, golden_sessions  # noqa: F401  (registers the sessions)
from emulators import fastpath
from sonarhil.cli import main as cli_main


def _record_golden(name: str, monkeypatch: pytest.MonkeyPatch, exact: bool) -> str:
    monkeypatch.setenv(fastpath.EXACT_ENV, "1" if exact else "0")
    return golden.record(name)


@pytest.mark.parametrize("name", list(golden.GOLDENS))
def test_golden_session_same_bytes_exact_and_fast(name, monkeypatch):
    exact = _record_golden(name, monkeypatch, True)
    fast = _record_golden(name, monkeypatch, False)
    assert golden.first_difference(exact, fast) is None
    assert exact == fast


def _run(tmp_path, monkeypatch, exact: bool) -> bytes:
    monkeypatch.setenv(fastpath.EXACT_ENV, "1" if exact else "0")
    out = tmp_path / ("exact" if exact else "fast")
    assert cli_main(["run", "--out", str(out), "--stops", "3", "--no-progress"]) == 0
    return (out / "trace.jsonl").read_bytes()


def test_default_run_same_trace_bytes_exact_and_fast(tmp_path, monkeypatch, capsys):
    exact = _run(tmp_path, monkeypatch, True)
    fast = _run(tmp_path, monkeypatch, False)
    lines = exact.count(b"\n")
    assert lines > 5000  # serial, spi, i2c and truth events of three stops and the calibration
    diff = golden.first_difference(exact.decode("ascii"), fast.decode("ascii"))
    assert diff is None, diff.message("exact vs fast")


def test_the_switch_reads_the_environment(monkeypatch):
    monkeypatch.setenv(fastpath.EXACT_ENV, "1")
    assert fastpath.exact()
    monkeypatch.setenv(fastpath.EXACT_ENV, "0")
    assert not fastpath.exact()
    monkeypatch.delenv(fastpath.EXACT_ENV)
    assert not fastpath.exact()
