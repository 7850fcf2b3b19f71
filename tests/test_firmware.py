"""Firmware in the loop: the reference firmware and its buggy variants under s51 (docs/firmware.md).

Needs sdcc and s51 (Debian's sdcc, sdcc-ucsim; .ci/run installs them): without them these
tests fail with that message, they are not skipped.
"""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conformance.rules import check_trace
from emulators.cosim.session import FirmwareSession
from emulators.world.scenario import load_scenario
from protocol.trace import read_trace
from sonarhil import cli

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
            ranges = list(s.sweep().ranges_cm)
        else:
            s.link.write(b"S")
            s.clock.advance_to(s.clock.now_ns() + until_ns)
        events = list(s.trace.events or [])
    return ranges, events, trace.read_bytes()


def test_run_firmware_first_stop_is_clean_and_maps_like_the_host_drivers(images, tmp_path):
    """`sonarhil run paper-fig3 --firmware`: the firmware's sweep (its report over TCP) gives a
    clean verdict, the ranges the SRF02 measured (truth events, docs/devices/srf02.md
    SRF02-SER-2) at 0, 30, ..., 330 degrees, and a map like the host drivers' own sweep of
    the same stop (a differential check: the same world, the same mapper)."""
    fw, host = tmp_path / "fw", tmp_path / "host"
    common = ["paper-fig3", "--stops", "1", "--no-calibrate", "--no-progress"]
    assert cli.main(["run", *common, "--firmware", str(images / "sonar.ihx"), "--out", str(fw)]) == 0
    assert cli.main(["run", *common, "--out", str(host)]) == 0
    events = read_trace(fw / "trace.jsonl").events
    findings = check_trace(events)
    assert findings == [], [f.as_dict() for f in findings]
    pings = [e for e in events if e["kind"] == "truth" and "reading" in e]
    assert [round(p["shaft_deg"]) for p in pings] == [30 * k for k in range(12)]
    stop = next(e for e in events if e["kind"] == "truth" and e.get("stop") == 0)
    assert stop["ranges"] == [p["reading"] if p["echo"] else 0 for p in pings]
    ours, theirs = (json.loads((d / "report.json").read_text()) for d in (fw, host))
    for key in ("precision", "recall"):
        assert abs(ours["walls"][key] - theirs["walls"][key]) <= 0.1, (key, ours["walls"], theirs["walls"])
    assert abs(ours["free"]["iou"] - theirs["free"]["iou"]) <= 0.1


def test_same_firmware_same_trace_bytes(images, tmp_path):
    """Determinism: two runs (boot, the sweep command, its first reading) give identical traces."""
    a = _run(images / "sonar.ihx", 500_000_000, tmp_path, "a")[2]
    b = _run(images / "sonar.ihx", 500_000_000, tmp_path, "b")[2]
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


def test_the_base_station_gets_the_report_only_after_the_firmware_sent_it(images, tmp_path):
    """s51 runs ahead of the clock: the link device hands each byte to the TCP client when
    the clock reaches its stop bit, so the next sweep's 'S' (written as soon as the report
    was read) is on RXD after the report's last byte, and never collides with the SRF02."""
    trace = tmp_path / "two.jsonl"
    with FirmwareSession(images / "sonar.ihx", load_scenario("paper-fig3"), trace_path=trace) as s:
        s.boot()
        s.sweep()
        s.sweep()
        events = list(s.trace.events or [])
    report = [e["t_ns"] for e in events if e["port"] == "link" and e["kind"] == "serial"]
    cmds = [e["t_ns"] for e in events if e["kind"] == "serial" and e.get("src") == "link"]
    assert len(report) == 1 + 2 * 29 and len(cmds) == 2  # 'B', two reports; two 'S'
    assert report[29] < cmds[1] < report[30]  # the first report's checksum, the second's 'R'
    assert not [e for e in events if e["kind"] == "collision"]


def test_conform_firmware_reference_is_clean_and_a_buggy_variant_fails(images, tmp_path, capsys):
    """`sonarhil conform --firmware FILE.ihx`: the reference firmware in paper-fig3 passes every
    rule (exit 0, --json summary, --junit with no failure); the phase-order variant fails on
    stepper-phase-sequence (STEP-DEC-1), exit 1; a CMD with --firmware is refused (exit 2)."""
    js, xml = tmp_path / "ref.jsonl", tmp_path / "ref.xml"
    assert cli.main(["conform", "--firmware", str(images / "sonar.ihx"), "--json", str(js), "--junit", str(xml)]) == 0
    summary = json.loads(js.read_text().splitlines()[-1])["summary"]
    assert summary["findings"] == 0 and summary["events"] > 1000 and summary["program"]["status"] == 0
    assert 'failures="0"' in xml.read_text()
    bad = tmp_path / "bad.jsonl"
    assert cli.main(["conform", "--firmware", str(images / "sonar_phase_order.ihx"), "--json", str(bad)]) == 1
    rules = {json.loads(line).get("rule") for line in bad.read_text().splitlines()}
    assert "stepper-phase-sequence" in rules
    assert "FAIL" in capsys.readouterr().out
    assert cli.main(["conform", "--firmware", str(images / "sonar.ihx"), "--", "true"]) == 2
