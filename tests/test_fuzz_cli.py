"""`sonarhil fuzz` end to end: the naive external driver (tests/fuzz_dut_naive.py) is found,
shrunk to one fault and replayed; the careful one survives; a hang is a failure; the
self-check runs the project's drivers; bad input is one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from emulators.faults import FaultSchedule

HERE = Path(__file__).parent
NAIVE = [sys.executable, str(HERE / "fuzz_dut_naive.py"), "{srf02_tty}"]
CAREFUL = [sys.executable, str(HERE / "fuzz_dut_careful.py"), "{srf02_tty}"]


def fuzz(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sonarhil", "fuzz", "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=HERE.parent,
    )


def test_the_naive_driver_is_found_shrunk_and_replays(tmp_path):
    out = tmp_path / "out"
    got = fuzz("--device", "srf02", "--runs", "8", "--out", str(out), "--", *NAIVE)
    assert got.returncode == 1, got.stdout + got.stderr
    doc = json.loads((out / "repro.json").read_text())
    schedule = FaultSchedule.from_dict(doc["schedule"])
    # one reply byte lost or cut off is enough to crash it (it indexes data[1] of a short read)
    assert len(schedule.entries()) == 1 and schedule.entries()[0][1].fault in ("drop", "truncate", "reopen", "delay")
    assert any("exit status 1" in r for r in doc["reasons"])
    assert "IndexError" in (out / "summary.txt").read_text()
    assert (out / "trace.jsonl").read_text().count('"injected":true') >= 1
    assert "minimal schedule (1 fault(s))" in got.stdout

    again = fuzz("--replay", str(out / "repro.json"), "--out", str(tmp_path / "r1"))
    assert again.returncode == 1 and "the failure reproduces" in again.stdout, again.stdout + again.stderr
    careful = fuzz("--replay", str(out / "repro.json"), "--out", str(tmp_path / "r2"), "--", *CAREFUL)
    assert careful.returncode == 0 and "no failure" in careful.stdout, careful.stdout + careful.stderr


def test_the_careful_driver_survives_the_same_budget(tmp_path):
    # kinds whose damage a driver can see on a line without checksum (a flipped bit or a garbled
    # command byte is a wrong reading no driver catches, which the readings check rightly
    # reports) and whose replies the readings check reconstructs today; a duplicate in real
    # time can arrive after the driver's 2-frame quiet window on a loaded machine (README)
    kinds = "drop,delay"
    got = fuzz("--device", "srf02", "--faults", kinds, "--runs", "4", "--out", str(tmp_path), "--", *CAREFUL)
    assert got.returncode == 0, got.stdout + got.stderr
    assert "runs 4," in got.stdout and "failures 0" in got.stdout
    assert not (tmp_path / "repro.json").exists()


def test_a_program_that_hangs_fails_and_is_killed(tmp_path):
    args = ["--device", "cmps03", "--runs", "1", "--timeout", "0.5", "--shrink-seconds", "1", "--out", str(tmp_path)]
    got = fuzz(*args, "--", sys.executable, "-c", "import time; time.sleep(60)")
    assert got.returncode == 1, got.stdout + got.stderr
    assert "hang: still running after 0.5 s" in got.stdout


def test_the_self_check_fuzzes_the_projects_drivers(tmp_path):
    got = fuzz("--device", "cmps03", "--runs", "20", "--out", str(tmp_path))
    assert got.returncode == 0, got.stdout + got.stderr
    assert got.stdout.startswith("driver cmps03: runs 20, faults injected ")


@pytest.mark.parametrize(
    ("args", "why"),
    [
        (["--faults", "jam"], "must be fault kinds from"),
        (["--device", "cmps03", "--faults", "noise", "--", "true"], "do not apply to the cmps03"),
        (["--", "true"], "--device is needed"),
        (["--runs", "0"], "--runs: must be"),
        (["--replay", "/nonexistent/repro.json"], "No such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, why, tmp_path):
    got = fuzz(*args, "--out", str(tmp_path), timeout=60) if "--" not in args else fuzz("--out", str(tmp_path), *args)
    assert got.returncode == 2, got.stdout + got.stderr
    assert why in got.stderr and got.stderr.strip().count("\n") <= 1 + got.stderr.count("usage:") * 3
