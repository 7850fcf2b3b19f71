"""Firmware in the loop: the reference firmware and its buggy variants under s51 (docs/firmware.md).

Needs sdcc and s51 (Debian's sdcc, sdcc-ucsim; .ci/run installs them): without them these
tests fail with that message, they are not skipped.
"""

import shutil
import subprocess
from pathlib import Path

import pytest

import conformance.rules_firmware  # noqa: F401  (registers stepper-phase-sequence)
from conformance.rules import check_trace
from emulators.cosim.session import FirmwareSession
from emulators.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "firmware" / "build"


@pytest.fixture(scope="module")
def images() -> Path:
    missing = [tool for tool in ("sdcc", "s51") if shutil.which(tool) is None]
    assert not missing, f"{', '.join(missing)} not installed: apt-get install sdcc sdcc-ucsim (see .ci/run)"
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware")], check=True, capture_output=True)
    return BUILD


def _run(ihx: Path, until_ns: int | None, tmp_path: Path, name: str):
    trace = tmp_path / f"{name}.jsonl"
    with FirmwareSession(ihx, load_scenario("paper-fig3"), trace_path=trace) as s:
        s.boot()
        ranges = None
        if until_ns is None:
            ranges = s.sweep()
        else:
            s.link.write(b"S")
            s.clock.advance_to(s.clock.now_ns() + until_ns)
        events = list(s.trace.events or [])
    return ranges, events, trace.read_bytes()


def test_reference_sweep_is_clean_and_reports_what_the_srf02_measured(images, tmp_path):
    """The whole sweep: a clean verdict, and the 12 ranges on the link are the SRF02's readings
    (truth events, docs/devices/srf02.md SRF02-SER-2) at 0, 30, ..., 330 degrees."""
    ranges, events, _ = _run(images / "sonar.ihx", None, tmp_path, "ref")
    findings = check_trace(events)
    assert findings == [], [f.as_dict() for f in findings]
    pings = [e for e in events if e["kind"] == "truth" and "reading" in e]
    assert [round(p["shaft_deg"]) for p in pings] == [30 * k for k in range(12)]
    assert ranges == [p["reading"] if p["echo"] else 0 for p in pings]


def test_same_firmware_same_trace_bytes(images, tmp_path):
    """Determinism: two runs (boot, the sweep command, its first reading) give identical traces."""
    a = _run(images / "sonar.ihx", 300_000_000, tmp_path, "a")[2]
    b = _run(images / "sonar.ihx", 300_000_000, tmp_path, "b")[2]
    assert a == b and b'"data":"00f5"' in a  # the SRF02's first reply is in it


@pytest.mark.parametrize(
    ("variant", "rule", "until_ns"),
    [
        ("short_wait", "srf02-serial-wait", 600_000_000),  # get range 40 ms after ranging: < 65 ms
        ("mode1", "serial-line-settings", 600_000_000),  # 8N1 frames to a 9600 8N2 ranger
        ("step_ranging", "still-while-ranging", 400_000_000),  # the shaft turns while it pings
        ("phase_order", "stepper-phase-sequence", 400_000_000),  # A, A', B, B': 180-degree jumps
    ],
)
def test_buggy_firmware_is_caught_by_its_rule(images, tmp_path, variant, rule, until_ns):
    _, events, _ = _run(images / f"sonar_{variant}.ihx", until_ns, tmp_path, variant)
    found = {f.rule for f in check_trace(events)}
    assert rule in found, found
