"""The pytest plugin's virtual-time fixture and marker (sonarhil/pytest_plugin.py, docs/plugin.md),
run as a user runs them: test files written by `pytester` and collected by an inner pytest.

The expected verdicts come from the device facts, not from the plugin: a get-range 10 ms after a
ranging command breaks docs/devices/srf02.md SRF02-TIMING-1 (the rule srf02-serial-wait), one at
70 ms does not; 9600 8N1 on the SRF02's line breaks SRF02-SER-1 (serial-line-settings)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

# imported here, before pytester's in-process runs snapshot sys.modules: numpy (under the
# emulators' world) cannot be imported twice in one process
import emulators.world.world  # noqa: F401
import sonarhil.testing  # noqa: F401
from sonarhil.testing.findings import render_finding, select

pytest_plugins = ["pytester"]

RANGE_AFTER = """
import pytest

def _range_after(rig, wait_ns):
    port = rig.serial("srf02")
    port.write(bytes([0, 0x51]))  # address 0, real ranging in cm (SRF02-CMD-1)
    rig.clock.sleep_ns(wait_ns)
    port.write(bytes([0, 0x5E]))  # get range (SRF02-CMD-5)
    return port.read(2)
"""


def run(pytester: pytest.Pytester, body: str, *args: str) -> pytest.RunResult:
    pytester.makepyfile(test_user=RANGE_AFTER + body)
    return pytester.runpytest("-p", "no:cacheprovider", *args)


def test_a_marked_test_that_waits_passes_and_one_that_does_not_fails_with_the_rule(pytester):
    result = run(
        pytester,
        """
@pytest.mark.sonarhil
def test_waits(sonarhil_rig):
    assert _range_after(sonarhil_rig, 70_000_000) == bytes([0, 100])  # the bench's 100 cm target

@pytest.mark.sonarhil
def test_hurries(sonarhil_rig):
    _range_after(sonarhil_rig, 10_000_000)
""",
    )
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "test_hurries" in out and "srf02-serial-wait" in out and "at 10.000 ms on srf02" in out
    assert "[error]" in out and "SRF02-TIMING-1" in out  # severity and the rule's fact (docs/devices/srf02.md)
    assert "sonarhil trace" in out and "test_hurries.rig.jsonl" in out


def test_the_boundary_65_ms_passes_and_64_ms_fails(pytester):
    """SRF02-TIMING-1: up to 65 ms busy, so asking at exactly 65 ms is allowed."""
    result = run(
        pytester,
        """
@pytest.mark.sonarhil
def test_at_65(sonarhil_rig):
    _range_after(sonarhil_rig, 65_000_000)

@pytest.mark.sonarhil
def test_at_64(sonarhil_rig):
    _range_after(sonarhil_rig, 64_000_000)
""",
    )
    result.assert_outcomes(passed=1, failed=1)
    assert "test_at_64" in result.stdout.str() and "64.000 ms after ranging started" in result.stdout.str()


def test_without_the_marker_no_rule_runs(pytester):
    result = run(
        pytester,
        """
def test_hurries_unjudged(sonarhil_rig):
    _range_after(sonarhil_rig, 10_000_000)
""",
    )
    result.assert_outcomes(passed=1)
    assert "srf02-serial-wait" not in result.stdout.str()


def test_fail_on_never_reports_and_a_bad_fail_on_or_rule_fails(pytester):
    result = run(
        pytester,
        """
@pytest.mark.sonarhil(fail_on="never")
def test_reported(sonarhil_rig):
    _range_after(sonarhil_rig, 10_000_000)
    assert False, "show the sections"

@pytest.mark.sonarhil(fail_on="sometimes")
def test_bad_fail_on(sonarhil_rig):
    pass

@pytest.mark.sonarhil(rules=["no-such-rule"])
def test_bad_rule(sonarhil_rig):
    pass

@pytest.mark.sonarhil(rules="srf02-i2c-wait")
def test_other_rule_only(sonarhil_rig):
    _range_after(sonarhil_rig, 10_000_000)
""",
    )
    result.assert_outcomes(passed=1, failed=1, errors=2)  # a bad fail_on or rule: refused at set-up
    out = result.stdout.str()
    assert "sonarhil findings" in out and "srf02-serial-wait" in out  # reported beside the test's own failure
    assert "fail_on must be one of" in out and "'sometimes'" in out
    assert "unknown rule(s) no-such-rule" in out


def test_ports_open_at_the_device_line_and_other_settings_are_judged(pytester):
    result = run(
        pytester,
        """
@pytest.mark.sonarhil
def test_default_line(sonarhil_rig):
    srf, tic = sonarhil_rig.serial("srf02"), sonarhil_rig.serial("tic")
    assert (srf.baudrate, srf.bytesize, srf.parity, srf.stopbits) == (9600, 8, "N", 2)  # SRF02-SER-1
    assert (tic.baudrate, tic.bytesize, tic.parity, tic.stopbits) == (9600, 8, "N", 1)  # TIC-LINK-1

@pytest.mark.sonarhil
def test_wrong_line(sonarhil_rig):
    # settings are judged on the bytes sent at them (docs/conformance.md): send one
    sonarhil_rig.serial("srf02", stopbits=1).write(bytes([0, 0x51]))

def test_unknown_endpoint(sonarhil_rig):
    with pytest.raises(ValueError, match="no serial endpoint 'gps'"):
        sonarhil_rig.serial("gps")
""",
    )
    result.assert_outcomes(passed=2, failed=1)
    assert "serial-line-settings" in result.stdout.str() and "9600 8N1" in result.stdout.str()


def test_i2c_and_spi_ports_and_a_bench_from_the_marker_or_the_command_line(pytester):
    pytester.makefile(".toml", bench='[srf02]\nmode = "i2c"\n')
    body = """
def _check_i2c_ranger(rig):
    bus = rig.smbus()
    assert bus.read_byte_data(0x60, 0) == 14  # CMPS03-DEC-1 revision
    assert bus.read_byte_data(0x70, 1) == 0x80  # SRF02-I2C-2: register 1 reads 0x80
    spi = rig.spi()
    assert (spi.mode, spi.max_speed_hz) == (3, 2_000_000)  # ADNS-SPI-1
    spi.xfer2([0x00]); rig.clock.sleep_ns(50_000)  # tSRAD, ADNS-TIME-1
    assert spi.xfer2([0])[0] == 0x17  # ADNS-REG-2
    with pytest.raises(ValueError, match="no serial endpoint 'srf02'"):
        rig.serial("srf02")

@pytest.mark.sonarhil(bench={"srf02": {"mode": "i2c"}})
def test_marker_bench(sonarhil_rig):
    _check_i2c_ranger(sonarhil_rig)

def test_option_bench(sonarhil_rig):
    _check_i2c_ranger(sonarhil_rig)
"""
    run(pytester, body, "--sonarhil-bench", "bench.toml").assert_outcomes(passed=2)
    run(pytester, body).assert_outcomes(passed=1, failed=1)  # without the option: a serial ranger


def test_a_scenario_gives_a_world_and_the_sonar_sees_it(pytester):
    result = run(
        pytester,
        """
@pytest.mark.sonarhil(scenario="paper-fig3")
def test_world(sonarhil_rig):
    assert sonarhil_rig.world is not None and sonarhil_rig.scenario.name == "paper-fig3"
    assert sonarhil_rig.trace.header["rig"]["scenario"] == "paper-fig3"
    cm = int.from_bytes(_range_after(sonarhil_rig, 70_000_000), "big")
    assert cm != 100  # not the bench's flat target: the scenario's walls

def test_no_world(sonarhil_rig):
    assert sonarhil_rig.world is None
""",
    )
    result.assert_outcomes(passed=2)


def test_the_rig_stays_open_for_the_tests_own_fixture_teardown(pytester):
    """The rules judge the trace after the call; a user fixture built on the rig still talks to
    the devices in its teardown (a driver's closing command), and that is not an error."""
    result = run(
        pytester,
        """
@pytest.fixture
def ranger(sonarhil_rig):
    port = sonarhil_rig.serial("srf02")
    yield port
    port.write(bytes([0, 0x5D]))  # get version on the way out (SRF02-CMD-5)
    assert len(port.read(1)) == 1

@pytest.mark.sonarhil
def test_uses_the_fixture(ranger):
    ranger.write(bytes([0, 0x5D]))
    assert len(ranger.read(1)) == 1
""",
    )
    result.assert_outcomes(passed=1)


def test_the_marker_alone_brings_a_rig_whose_plain_url_user_code_can_open(pytester):
    result = run(
        pytester,
        """
import serial

@pytest.mark.sonarhil
def test_own_port():
    port = serial.serial_for_url("sonarhil://srf02", baudrate=9600, stopbits=2, timeout=0.2)
    port.write(bytes([0, 0x51, 0, 0x5E]))
""",
    )
    result.assert_outcomes(failed=1)
    assert "srf02-serial-wait" in result.stdout.str()


def test_traces_of_passing_tests_go_unless_kept(pytester):
    body = """
@pytest.mark.sonarhil
def test_passes(sonarhil_rig):
    _range_after(sonarhil_rig, 70_000_000)

@pytest.mark.sonarhil
def test_fails(sonarhil_rig):
    _range_after(sonarhil_rig, 1_000_000)
"""
    out = pytester.path / "traces"
    run(pytester, body, "--sonarhil-trace-dir", str(out)).assert_outcomes(passed=1, failed=1)
    assert sorted(p.name for p in out.iterdir()) == ["test_user.py_test_fails.rig.jsonl"]
    events = [json.loads(line) for line in (out / "test_user.py_test_fails.rig.jsonl").read_text().splitlines()]
    assert events[0]["rig"]["test"] == "test_user.py::test_fails"  # the header names the test
    assert [bytes.fromhex(e["data"]) for e in events if e.get("kind") == "serial" and e["dir"] == "host>dev"][:1] == [
        bytes([0, 0x51])
    ]
    run(pytester, body, "--sonarhil-trace-dir", str(out), "--sonarhil-keep-traces").assert_outcomes(passed=1, failed=1)
    assert sorted(p.name for p in out.iterdir()) == [
        "test_user.py_test_fails.rig.jsonl",
        "test_user.py_test_passes.rig.jsonl",
    ]


def test_marker_usage_errors_name_the_keywords(pytester):
    result = run(
        pytester,
        """
@pytest.mark.sonarhil(benchh="x.toml")
def test_typo(sonarhil_rig):
    pass
""",
    )
    assert "unknown keyword(s) benchh" in result.stdout.str() + result.stderr.str()
    assert result.ret != 0


# --- the verdict, on its own --------------------------------------------------------------

LEVELS = {"info": 0, "warning": 1, "error": 2}  # written from docs/plugin.md, not from the code


@given(
    st.lists(st.sampled_from(["info", "warning", "error", None, "loud"]), max_size=8),
    st.sampled_from(["info", "warning", "error", "never"]),
)
def test_fail_on_selects_the_findings_at_or_above_it(severities, fail_on):
    found = [{"rule": "r", "t_ns": i, "severity": s} for i, s in enumerate(severities)]
    want = [] if fail_on == "never" else [f for f in found if LEVELS.get(f["severity"], 2) >= LEVELS[fail_on]]
    assert select(found, fail_on) == want


def test_a_finding_reads_with_its_rule_fact_time_port_and_evidence():
    line = render_finding(
        {"rule": "srf02-serial-wait", "t_ns": 12_345_678, "port": "srf02", "message": "early", "severity": "warning",
         "fact": "SRF02-TIMING-1", "evidence": {"waited_ns": 10}}
    )  # fmt: skip
    assert (
        line == '[warning] srf02-serial-wait (SRF02-TIMING-1) at 12.346 ms on srf02: early; evidence: {"waited_ns": 10}'
    )


DOC = Path(__file__).resolve().parents[1] / "docs" / "plugin.md"


def test_the_documented_user_test_file_passes_and_fails_as_the_page_says(pytester):
    """docs/plugin.md's (and the README's) complete test file, as written; then with 10 ms."""
    code = re.search(r"```python\n(# test_ranger.py.*?)```", DOC.read_text(), re.S).group(1)
    pytester.makepyfile(test_ranger=code)
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)
    pytester.makepyfile(test_ranger=code.replace("sleep_ns(70_000_000)", "sleep_ns(10_000_000)"))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    out = result.stdout.str()
    assert "assert 0 == 100" in out and "sonarhil findings" in out
    assert "srf02-serial-wait" in out and "only 10.000 ms after ranging started" in out
