"""The campaign engine (conformance/fuzz.py, fuzz_campaign.py, fuzz_space.py): drawn schedules
stay inside their space, a failure is shrunk to the minimal schedule, saved and read back,
budgets are kept, and the self-check target runs the project's drivers deterministically.

The targets here are written in the test: a rule over the schedule decides the outcome, so
the minimal failing schedule is known without running anything.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given

from conformance.fuzz import Outcome, read_reproduction, run_chunk, save_found
from conformance.fuzz_campaign import InProcess, run_campaign
from conformance.fuzz_space import FuzzSpace, device_targets, schedules
from emulators.faults import I2C_FAULTS, SERIAL_FAULTS, SPI_FAULTS, FaultSchedule
from sonarhil.fuzz_drivers import DriverTarget

SPACE = FuzzSpace({"srf02": SERIAL_FAULTS, "cmps03": ("nak", "busy")}, max_entries=4, max_at=50)


@dataclass(frozen=True)
class ResetLate:
    """Fails when the schedule resets the srf02 at its 10th opportunity or later."""

    runs: list | None = None

    def describe(self):
        return {"kind": "test", "rule": "reset at >= 10"}

    def __call__(self, schedule: FaultSchedule, run_dir: Path) -> Outcome:
        (run_dir / "trace.jsonl").write_text("{}\n")
        hit = [s for t, s in schedule.entries() if t == "srf02" and s.fault == "reset" and s.at >= 10]
        return Outcome(bool(hit), ["reset at >= 10"] if hit else [], injected=len(schedule.entries()))


class Never:
    def describe(self):
        return {"kind": "test", "rule": "never"}

    def __call__(self, schedule, run_dir):
        return Outcome(False, [], injected=1)


@given(schedules(SPACE))
def test_drawn_schedules_stay_in_their_space(schedule):
    entries = schedule.entries()
    assert 1 <= len(entries) <= SPACE.max_entries
    for target, s in entries:
        assert s.fault in SPACE.targets[target] and 1 <= s.at <= SPACE.max_at
        assert (s.bit is not None) == (s.fault == "corrupt") and (s.keep is not None) == (s.fault == "truncate")


def test_a_failure_is_shrunk_to_the_minimal_schedule(tmp_path):
    report = run_chunk(ResetLate(), SPACE, 3, 200, tmp_path / "work", database=None)
    assert report.found is not None
    assert report.found.schedule["srf02"]["schedule"] == [{"fault": "reset", "at": 10}]
    assert set(report.found.schedule) == {"srf02"}
    assert [p.name for p in (tmp_path / "work").iterdir()] == [Path(report.found.run_dir).name]  # only its run kept


def test_a_saved_failure_reads_back_and_names_its_parts(tmp_path):
    report = run_chunk(ResetLate(), SPACE, 3, 200, tmp_path / "work", database=None)
    path = save_found(report.found, ResetLate(), tmp_path / "out")
    doc = read_reproduction(path)
    assert FaultSchedule.from_dict(doc["schedule"]).describe() == "srf02: reset at #10"
    assert doc["target"] == {"kind": "test", "rule": "reset at >= 10"} and doc["seed"] == 3
    summary = (tmp_path / "out" / "summary.txt").read_text()
    assert "srf02: reset at #10" in summary and "reset at >= 10" in summary
    assert "[faults.srf02]" in (tmp_path / "out" / "faults.toml").read_text()


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("[]", "not a reproduction file"),
        ('{"format": "sonarhil-fuzz", "version": 2}', "version 2"),
        ('{"format": "sonarhil-fuzz", "version": 1, "target": {}, "schedule": {}, "seed": true}', "'seed'"),
        ('{"format": "sonarhil-fuzz", "version": 1, "target": {}, "schedule": {"x": {"nak": 2}}, "seed": 1}', "nak"),
        ("{", "not JSON"),
    ],
)
def test_bad_reproduction_files_are_refused_naming_the_file(tmp_path, text, why):
    path = tmp_path / "r.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=why) as info:
        read_reproduction(path)
    assert str(path) in str(info.value)


def test_a_runs_budget_is_kept_exactly_and_a_clean_campaign_finds_nothing(tmp_path):
    result = run_campaign(Never(), SPACE, InProcess(), tmp_path, runs=23, chunk_runs=5)
    assert result.found is None and result.totals.runs == 23 and result.totals.injected == 23
    assert [r.chunk_seed for r in result.reports] == [0, 1, 2, 3, 4]


def test_the_campaign_stops_at_the_first_failure(tmp_path):
    result = run_campaign(ResetLate(), SPACE, InProcess(), tmp_path, runs=10_000, chunk_runs=50, seed=5)
    assert result.found is not None and result.totals.failures == 1 and result.totals.runs < 10_000


def test_a_failure_in_the_database_is_replayed_first_by_a_later_chunk(tmp_path):
    db = str(tmp_path / "db")
    alone = run_chunk(ResetLate(), SPACE, 11, 1, tmp_path / "a", database=None)
    assert alone.found is None  # one drawn run of seed 11 does not fail on its own
    run_chunk(ResetLate(), SPACE, 3, 200, tmp_path / "b", database=db)
    replayed = run_chunk(ResetLate(), SPACE, 11, 1, tmp_path / "c", database=db)
    assert replayed.found is not None and replayed.found.schedule["srf02"]["schedule"] == [{"fault": "reset", "at": 10}]


def test_exactly_one_budget():
    with pytest.raises(ValueError, match="exactly one budget"):
        run_campaign(Never(), SPACE, InProcess(), "/nonexistent", runs=1, seconds=1.0)


def test_device_targets_follow_the_bench():
    assert device_targets("srf02") == {"srf02": SERIAL_FAULTS}
    assert device_targets("srf02", {"srf02_addresses": [], "srf02_i2c": [0xE2]}) == {"srf02@0xe2": I2C_FAULTS}
    assert device_targets("tic", faults=["nak", "drop"]) == {"tic": ("drop",), "i2c@0x0e": ("nak", "drop")}
    assert device_targets("adns3080") == {"adns3080": SPI_FAULTS}
    with pytest.raises(ValueError, match="do not apply to the cmps03"):
        device_targets("cmps03", faults=["noise"])
    with pytest.raises(ValueError, match="builds no adns3080"):
        device_targets("adns3080", {"adns3080": False})
    with pytest.raises(ValueError, match="unknown fault kind"):
        device_targets("tic", faults=["jam"])


def test_the_self_check_target_is_deterministic(tmp_path):
    schedule = FaultSchedule.from_dict(
        {"cmps03": {"schedule": [{"fault": "busy", "at": 3}, {"fault": "nak", "at": 9}]}}
    )
    target = DriverTarget("cmps03", calls=20)
    (tmp_path / "1").mkdir()
    (tmp_path / "2").mkdir()
    one, two = target(schedule, tmp_path / "1"), target(schedule, tmp_path / "2")
    assert not one.failed and one.injected == two.injected > 0 and one.detail == two.detail
    assert (tmp_path / "1" / "trace.jsonl").read_bytes() == (tmp_path / "2" / "trace.jsonl").read_bytes()
    assert json.loads((tmp_path / "1" / "trace.jsonl").read_text().splitlines()[0])["rig"] == {"fuzz": "cmps03"}


def test_the_cli_names_the_same_devices():
    from conformance.fuzz_space import DEVICES
    from sonarhil import fuzz

    assert fuzz.DEVICES == DEVICES


def test_findings_after_an_injected_fault_on_their_port_are_explained_by_it():
    from conformance.fuzz_external import explained_by_faults

    events = [{"t_ns": 1_000_000_000, "port": "srf02", "kind": "fault", "injected": True, "fault": "drop"}]
    findings = [
        {"t_ns": 999_999_999, "port": "srf02", "rule": "r"},  # before the fault
        {"t_ns": 1_000_000_000, "port": "srf02", "rule": "r"},
        {"t_ns": 3_000_000_000, "port": "srf02", "rule": "r"},  # 2 s after: the window's edge
        {"t_ns": 3_000_000_001, "port": "srf02", "rule": "r"},
        {"t_ns": 1_500_000_000, "port": "tic", "rule": "r"},  # another port
    ]
    assert [f["t_ns"] for f in explained_by_faults(findings, events)] == [1_000_000_000, 3_000_000_000]
