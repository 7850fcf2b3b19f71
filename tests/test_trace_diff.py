"""`sonarhil trace diff`: a single changed byte, a 1 ms shift beyond the tolerance, a missing
transaction, equal traces equal; rechunked serial bytes are the same bytes; exit 2 unreadable."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conformance.trace_diff import diff_items, items_by_port
from protocol.trace import dumps
from sonarhil import cli

TRACES = Path(__file__).resolve().parent.parent / "traces"
GOLDEN = sorted(TRACES.glob("*.jsonl"))


def lines_of(path: Path) -> tuple[str, list[dict]]:
    text = path.read_text().splitlines()
    return text[0], [json.loads(line) for line in text[1:]]


def write(path: Path, head: str, events: list[dict]) -> Path:
    path.write_text("\n".join([head, *map(dumps, events)]) + "\n")
    return path


def run_diff(capsys, a: Path, b: Path, *opts: str) -> tuple[int, str]:
    code = cli.main(["trace", "diff", str(a), str(b), *opts])
    return code, capsys.readouterr().out


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
def test_equal_traces_are_equal(capsys, path):
    code, out = run_diff(capsys, path, path)
    assert code == 0 and out.startswith("equal:")


def test_a_single_changed_byte_is_found_at_its_transaction(capsys, tmp_path):
    head, events = lines_of(TRACES / "tic-sweep.jsonl")
    k = 100
    msg = events[k]["msgs"][-1]
    data = bytearray.fromhex(msg["data"])
    data[-1] ^= 0x01
    msg["data"] = data.hex()
    code, out = run_diff(capsys, TRACES / "tic-sweep.jsonl", write(tmp_path / "b.jsonl", head, events))
    assert code == 1
    assert f"content differs, item {k}" in out and "1 differences" in out
    t_ms = events[k]["t_ns"] / 1e6
    assert out.startswith(f"first divergence at {t_ms:.6f} ms on port i2c")


def test_a_1ms_shift_beyond_the_tolerance_and_within_it(capsys, tmp_path):
    head, events = lines_of(TRACES / "srf02-serial.jsonl")
    for e in events[10:]:
        e["t_ns"] += 1_000_000
    b = write(tmp_path / "b.jsonl", head, events)
    code, out = run_diff(capsys, TRACES / "srf02-serial.jsonl", b, "--tolerance-us", "999")
    assert code == 1 and "time beyond the tolerance" in out and "time differs by +1000 us" in out
    assert run_diff(capsys, TRACES / "srf02-serial.jsonl", b, "--tolerance-us", "1000")[0] == 0  # the boundary


def test_a_missing_and_an_extra_transaction_are_aligned_not_cascaded(capsys, tmp_path):
    head, events = lines_of(TRACES / "tic-sweep.jsonl")
    b = write(tmp_path / "b.jsonl", head, events[:50] + events[51:])
    code, out = run_diff(capsys, TRACES / "tic-sweep.jsonl", b)
    assert code == 1 and "missing in B, item 50" in out and out.rstrip().endswith("1 differences")
    code, out = run_diff(capsys, b, TRACES / "tic-sweep.jsonl")
    assert code == 1 and "extra in B" in out and out.rstrip().endswith("1 differences")


def test_rechunked_serial_bytes_are_the_same_bytes():
    ev = {"t_ns": 5, "port": "srf02", "kind": "serial", "dir": "host>dev", "data": "0051"}
    split = [{**ev, "data": "00"}, {**ev, "data": "51"}]
    result = diff_items(items_by_port([ev]), items_by_port(split), 0)
    assert result.equal


def test_ignore_a_field_and_a_kind_and_select_a_port(capsys, tmp_path):
    head, events = lines_of(TRACES / "srf02-serial.jsonl")
    for e in events:
        if e["kind"] == "truth":
            e["true_cm"] = 1.0
        if e["kind"] == "line":
            e["why"] = "changed"
    b = write(tmp_path / "b.jsonl", head, events)
    assert run_diff(capsys, TRACES / "srf02-serial.jsonl", b)[0] == 1
    assert run_diff(capsys, TRACES / "srf02-serial.jsonl", b, "--ignore", "kind=truth", "--ignore", "why")[0] == 0
    assert run_diff(capsys, TRACES / "srf02-serial.jsonl", b, "--port", "nowhere")[0] == 0


def test_unreadable_is_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format":"sonarhil-trace","version":1}\n{"t_ns":0}\n')
    assert cli.main(["trace", "diff", str(TRACES / "srf02-i2c.jsonl"), str(bad)]) == 2
    assert "line 2: event needs 'port'" in capsys.readouterr().err
