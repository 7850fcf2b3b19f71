"""`sonarhil check`: the report by rule, --json with its summary line, --junit, --fail-on and the
torn-trace note, run in-process through the CLI's entry point."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from protocol.trace import dumps, header
from sonarhil.cli import main
from trace_builder import MS, TraceBuilder


def write_trace(path, b: TraceBuilder, *, torn: bool = False, rig: dict | None = None) -> str:
    lines = [dumps(header(rig or {}, 0))] + [dumps(ev) for ev in b.events]
    text = "\n".join(lines) + "\n"
    if torn:
        text += '{"t_ns": 99, "port": "srf02", "ki'  # a recording killed mid-line
    path.write_text(text)
    return str(path)


def early_get_and_fast_compass() -> TraceBuilder:
    b = TraceBuilder().host(1 * MS, "srf02", "0051").host(10 * MS, "srf02", "005e")  # error (SRF02-TIMING-1)
    for i in range(3):  # info (CMPS03-DEC-4)
        b.i2c(20 * MS + i * MS, 0x60, ("w", "01"), ("r", "40"))
    return b


def test_the_report_groups_by_rule_with_fact_fix_and_evidence(tmp_path, capsys):
    path = write_trace(tmp_path / "t.jsonl", early_get_and_fast_compass())
    assert main(["check", path]) == 1
    out = capsys.readouterr().out
    assert "[error] srf02-serial-wait" in out and "[info] cmps03-read-rate" in out
    assert out.index("[error]") < out.index("[info]")  # most severe first
    assert "SRF02-TIMING-1 (docs/devices/srf02.md)" in out and "fix:" in out and 'data="005e"' in out


def test_json_lines_end_with_a_summary_even_without_findings(tmp_path, capsys):
    path = write_trace(tmp_path / "t.jsonl", early_get_and_fast_compass())
    assert main(["check", path, "--json"]) == 1
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["rule"] for r in rows[:-1]] == ["srf02-serial-wait", "cmps03-read-rate"]
    assert {"rule", "severity", "message", "t_ns", "port", "fact", "evidence"} <= set(rows[0])
    assert rows[-1]["summary"]["error"] == 1 and rows[-1]["summary"]["info"] == 1
    clean = write_trace(tmp_path / "c.jsonl", TraceBuilder().host(1 * MS, "srf02", "0051"))
    assert main(["check", clean, "--json"]) == 0
    (only,) = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert only["summary"]["findings"] == 0 and only["summary"]["failed"] is False


@pytest.mark.parametrize(("fail_on", "status"), [("error", 0), ("warning", 1), ("info", 1)])
def test_fail_on_sets_the_exit_status_by_severity(tmp_path, capsys, fail_on, status):
    b = TraceBuilder().i2c(1 * MS, 0x60, ("w", "02"), ("r", "0e")).i2c(2 * MS, 0x60, ("w", "03"), ("r", "10"))
    path = write_trace(tmp_path / "w.jsonl", b)  # two cmps03-word-read warnings
    assert main(["check", path, "--fail-on", fail_on]) == status


def test_junit_has_a_case_per_rule_and_fails_those_at_fail_on(tmp_path, capsys):
    path = write_trace(tmp_path / "t.jsonl", early_get_and_fast_compass(), torn=True)
    report = tmp_path / "r.xml"
    assert main(["check", path, "--junit", str(report)]) == 1
    suite = ET.parse(report).getroot()
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert len(cases) == int(suite.get("tests")) >= 24
    assert cases["srf02-serial-wait"].find("failure") is not None
    assert (
        cases["cmps03-read-rate"].find("failure") is None and cases["cmps03-read-rate"].find("system-out") is not None
    )
    assert suite.get("failures") == "1" and suite.find("properties/property").get("value") == "true"
    assert "cut short" in capsys.readouterr().out


def test_a_torn_trace_is_reported_with_or_without_findings(tmp_path, capsys):
    path = write_trace(tmp_path / "t.jsonl", TraceBuilder().host(1 * MS, "srf02", "0051"), torn=True)
    assert main(["check", path]) == 0
    assert "cut short" in capsys.readouterr().out
    assert main(["check", path, "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out.splitlines()[-1])["summary"]["torn_tail"] is True and "cut short" in captured.err


def test_the_header_reaches_the_rules(tmp_path, capsys):
    # docs/devices/srf02.md SRF02-SER-3: the header lists the rangers on the bus
    b = TraceBuilder().host(1 * MS, "srf02", "0351")
    rig = {"serial": {"srf02": {"line": "9600 8N2", "device": "srf02", "addresses": [0]}}}
    assert main(["check", write_trace(tmp_path / "h.jsonl", b, rig=rig)]) == 1
    assert "srf02-serial-frame" in capsys.readouterr().out
    assert main(["check", write_trace(tmp_path / "n.jsonl", b)]) == 0


def test_list_shows_severity_and_facts(capsys):
    assert main(["check", "--list"]) == 0
    out = capsys.readouterr().out
    assert "srf02-busy-command" in out and "error" in out and "SRF02-DEC-5" in out
