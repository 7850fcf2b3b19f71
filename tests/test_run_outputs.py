"""`sonarhil run` stopped by a signal mid-tour (issue 15): the output directory never mixes two
runs' files, report.json says "status": "interrupted" with what was mapped so far, exit 130.
A real subprocess, a real signal."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.evaluation import heading180
from sonarhil import run as run_cmd
from sonarhil.run_outputs import OUTPUTS, RunDirectory


def _start(out: Path) -> subprocess.Popen:
    """The run as from a terminal, SIGINT at its default. An ignored signal stays ignored across
    exec, and Python then never turns SIGINT into KeyboardInterrupt: a suite started in the
    background of a non-interactive shell (`make test &`, some CI runners) has SIGINT ignored,
    and the run would ignore it too and finish (exit 0), as a background job should. Handled
    signals are reset to the default on exec, so a handler in this process for the Popen is
    enough; SIG_IGN comes back after."""
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "sonarhil", "run", "arena", "--no-progress", "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _wait_mid_tour(proc: subprocess.Popen, out: Path, timeout_s: float = 60.0) -> None:
    """Until the trace being written holds a few stops' worth (about 1/8 of a whole tour's)."""
    part = RunDirectory(out).partial("trace.jsonl")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if part.exists() and part.stat().st_size > 1_800_000:
            return
        time.sleep(0.02)
    raise AssertionError("the run never got going")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_run_writes_what_was_mapped_and_exits_130(tmp_path, sig):
    out = tmp_path / "out"
    out.mkdir()
    # an earlier run's files, one this run does not write (compare.png): none may survive
    for name in OUTPUTS:
        (out / name).write_text("earlier run\n")
    (out / "notes.txt").write_text("not ours\n")
    proc = _start(out)
    _wait_mid_tour(proc, out)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "interrupted" and report["scenario"] == "arena"
    assert 1 <= report["stops"] < 24, report["stops"]
    assert len(report["pose"]["per_stop"]) == report["stops"]
    assert "(interrupted)" in stdout
    assert not (out / "compare.png").exists()  # the earlier run's, removed before this run wrote
    names = sorted(p.name for p in out.iterdir())
    assert names == ["map.npz", "map.png", "notes.txt", "report.json", "trace.jsonl"], names
    for name in ("map.png", "map.npz", "trace.jsonl"):
        assert (out / name).read_bytes()[:12] != b"earlier run\n", name
    truths = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines() if '"truth"' in line]
    assert sum("stop" in t for t in truths) >= report["stops"]


def test_a_complete_run_says_so_and_normalises_headings(tmp_path):
    out = tmp_path / "out"
    args = run_cmd_args(["paper-fig3", "--stops", "3", "--no-calibrate", "--no-progress", "--out", str(out)])
    assert run_cmd.run(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "complete"
    for stop in report["pose"]["per_stop"]:
        for pose in (stop["est"], stop["true"]):
            assert -180.0 < pose[2] <= 180.0, pose
    assert report["time"]["wall_s"] > 0


def run_cmd_args(argv: list[str]):
    from sonarhil import cli

    return cli.build_parser().parse_args(["run", *argv])


@pytest.mark.parametrize(
    ("deg", "want"), [(180.0, 180.0), (-180.0, 180.0), (540.0, 180.0), (-190.0, 170.0), (190.0, -170.0), (0.0, 0.0)]
)
def test_report_headings_are_in_minus_180_exclusive_to_180(deg, want):
    assert heading180(deg) == want


@given(st.floats(-1e6, 1e6, allow_nan=False))
@settings(max_examples=examples(200))
def test_heading180_is_the_same_direction_in_range(deg):
    h = heading180(deg)
    assert -180.0 < h <= 180.0
    r = heading180(deg, 2)
    assert -180.0 < r <= 180.0 and r == round(r, 2)
    assert math.isclose((h - deg) % 360.0, 0.0, abs_tol=1e-6) or math.isclose((h - deg) % 360.0, 360.0, abs_tol=1e-6)


def test_default_out_differs_per_scenario_and_method():
    assert run_cmd.default_out("arena", "grid") == Path("out/arena-grid")
    assert run_cmd.default_out("paper-fig3", "paper") == Path("out/paper-fig3-paper")
    assert run_cmd.default_out("../x y", "grid") == Path("out/x_y-grid")  # never outside out/


@pytest.mark.parametrize(("deg", "ndigits"), [(0.0, None), (-0.0, None), (360.0, None), (-0.001, 2), (0.004, 2)])
def test_a_zero_heading_is_written_0_not_minus_0(deg, ndigits):
    """Found in review: report.json said "est": [0.0, 0.0, -0.0] and "err_deg": -0.0 for every
    heading of 0 (the modulo formula's sign), which reads as a tiny negative angle."""
    h = heading180(deg, ndigits)
    assert h == 0.0 and math.copysign(1.0, h) == 1.0
    assert json.dumps(h) == "0.0"
