"""`sonarhil fuzz --firmware`: the fault campaign with the co-simulated 8051 as its runner
(conformance/fuzz_firmware.py, docs/firmware.md "Under faults").

The reference firmware cannot detect a flipped bit in an SRF02 reply (SRF02 serial replies
carry no checksum): the campaign must find that, shrink it to one fault and replay it. A lost,
cut or late reply it must survive: its 20 ms reply timeout reports 0 (no echo) for that
position and the sweep goes on, so a campaign of those kinds finds nothing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conformance.fuzz_firmware import FirmwareTarget, firmware_targets, pair_ranges
from emulators.faults import FaultPlan, FaultSchedule, Scheduled
from protocol.robot_link import Report
from sonarhil import cli

ROOT = Path(__file__).resolve().parents[1]
IHX = ROOT / "firmware" / "build" / "sonar.ihx"


@pytest.fixture(scope="module")
def ihx() -> Path:
    missing = [tool for tool in ("sdcc", "s51") if shutil.which(tool) is None]
    assert not missing, f"{', '.join(missing)} not installed: apt-get install sdcc sdcc-ucsim (see .ci/run)"
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware")], check=True, capture_output=True)
    return IHX


def test_an_undetectable_corrupt_reply_is_found_shrunk_to_one_fault_and_replays(ihx, tmp_path, capsys):
    out = tmp_path / "fuzz"
    argv = ["fuzz", "--firmware", str(ihx), "--faults", "corrupt", "--runs", "4", "--out", str(out), "--quiet"]
    assert cli.main(argv) == 1
    doc = json.loads((out / "repro.json").read_text())
    assert doc["target"]["kind"] == "firmware"
    schedule = FaultSchedule.from_dict(doc["schedule"])
    assert [s.fault for _, s in schedule.entries()] == ["corrupt"]
    assert not any(p.rates for p in schedule.plans.values())
    assert any("the firmware reported" in r and "SRF02-CMD-5" in r for r in doc["reasons"])
    assert (out / "trace.jsonl").stat().st_size > 0 and "corrupt" in (out / "summary.txt").read_text()
    capsys.readouterr()
    assert cli.main(["fuzz", "--replay", str(out / "repro.json"), "--out", str(tmp_path / "r")]) == 1
    assert "the failure reproduces" in capsys.readouterr().out


def test_lost_cut_and_late_replies_are_survived_by_the_reply_timeout(ihx, tmp_path):
    argv = ["fuzz", "--firmware", str(ihx), "--faults", "drop,truncate,delay", "--runs", "6", "--seed", "1"]
    assert cli.main([*argv, "--out", str(tmp_path / "fuzz"), "--quiet"]) == 0
    assert not (tmp_path / "fuzz" / "repro.json").exists()


def test_one_truncated_reply_reports_no_echo_at_that_position_and_the_next_sweep_comes(ihx, tmp_path):
    target = FirmwareTarget(str(ihx), sweeps=2)
    plan = FaultPlan(seed=0, rates={}, schedule=(Scheduled("truncate", 2, keep=1),))  # the 2nd reply: 1 byte of 2
    outcome = target(FaultSchedule({"srf02": plan}), tmp_path)
    assert not outcome.failed, outcome.reasons
    assert outcome.injected == 1
    first, second = outcome.detail["reports"]
    assert first[1] == 0 and all(first[k] > 0 for k in range(12) if k != 1)
    assert second[1] > 0  # the next sweep's reply at 30 deg is whole again


def test_pairing_flags_a_wrong_range_and_accepts_a_right_one():
    """The readings criterion alone: get-range commands and the SRF02's results (truth)."""
    events = []
    for n in range(12):
        t = 100_000_000 + n * 200_000_000
        events.append({"t_ns": t - 70_000_000, "port": "srf02", "kind": "truth", "reading": 100 + n, "ready_ns": t - 5})
        events.append({"t_ns": t, "port": "srf02", "kind": "serial", "dir": "host>dev", "data": "005e"})
    right = Report(0, tuple(100 + n for n in range(12)), 16)
    assert pair_ranges(events, right, 0, reverse=False) == []
    wrong = Report(0, tuple(100 + n + (n == 5) for n in range(12)), 16)
    (reason,) = pair_ranges(events, wrong, 0, reverse=False)
    assert "position 5" in reason and "reported 106 cm" in reason and "was 105 cm" in reason
    assert pair_ranges(events, Report(1, tuple(111 - n for n in range(12)), 16), 0, reverse=True) == []
    # a 0 without a fault near it is a wrong reading (the SRF02 had a result)
    zero = Report(0, tuple(0 if n == 3 else 100 + n for n in range(12)), 16)
    assert len(pair_ranges(events, zero, 0, reverse=False)) == 1


def test_fault_kinds_that_do_not_apply_to_the_firmware_line_are_refused(ihx, capsys):
    with pytest.raises(ValueError, match="reopen"):
        firmware_targets(["reopen"])
    assert cli.main(["fuzz", "--firmware", str(ihx), "--faults", "nak"]) == 2
    assert cli.main(["fuzz", "--firmware", str(ihx), "--runs", "1", "--", "true"]) == 2
    assert "give no CMD" in capsys.readouterr().err
