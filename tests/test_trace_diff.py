"""`sonarhil trace diff`: a single changed byte, a 1 ms shift beyond the tolerance, a missing
transaction, equal traces equal; rechunked serial bytes are the same bytes; exit 2 unreadable."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.trace_diff import diff_items, items_by_port
from examples_budget import examples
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
    assert run_diff(capsys, TRACES / "srf02-serial.jsonl", b, "--port", "srf02", "--ignore", "kind=truth")[0] == 1


def test_a_port_in_neither_trace_is_an_error_not_equal(capsys):
    """A misspelt --port compared nothing and passed as "equal" (exit 0): a regression test
    that could never fail. It is bad input: exit 2 with the ports the traces have."""
    a = TRACES / "srf02-serial.jsonl"
    assert cli.main(["trace", "diff", str(a), str(a), "--port", "srf2"]) == 2
    err = capsys.readouterr().err
    assert "--port srf2: in neither trace (ports: srf02)" in err and len(err.strip().splitlines()) == 1
    # a port that is there but whose every event is ignored still compares (nothing differs)
    assert cli.main(["trace", "diff", str(a), str(a), "--port", "srf02", "--ignore", "kind=serial"]) == 0


def test_unreadable_is_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format":"sonarhil-trace","version":1}\n{"t_ns":0}\n')
    assert cli.main(["trace", "diff", str(TRACES / "srf02-i2c.jsonl"), str(bad)]) == 2
    assert "line 2: event needs 'port'" in capsys.readouterr().err


def test_time_differences_are_written_in_plain_microseconds(capsys, tmp_path):
    """A shift of 200 s was printed as 2e+08 us; shifts read as plain numbers to the ns."""
    head, events = lines_of(TRACES / "srf02-serial.jsonl")
    for e in events[10:]:
        e["t_ns"] += 200_000_000_001
    code, out = run_diff(capsys, TRACES / "srf02-serial.jsonl", write(tmp_path / "b.jsonl", head, events))
    assert code == 1 and "e+" not in out
    assert "time differs by +200000000.001 us (tolerance 0 us)" in out
    assert out.splitlines()[-2].endswith("  200000000.001")


def test_a_torn_trace_is_compared_up_to_the_cut_and_says_so(capsys, tmp_path):
    """A killed run's trace ends in a torn line; show says so, diff said nothing and the
    missing tail read as missing transactions only."""
    a = TRACES / "srf02-serial.jsonl"
    torn = tmp_path / "torn.jsonl"
    torn.write_bytes(a.read_bytes()[:1500])
    code, out = run_diff(capsys, a, torn)
    assert code == 1 and out.splitlines()[-1] == f"note: {torn}: the last line was cut short (compared up to it)"
    code, out = run_diff(capsys, torn, torn)
    assert code == 0 and out.count("the last line was cut short") == 2


def _spi_port(n: int, changed_every: int = 0) -> dict:
    evs = [
        {"t_ns": 4_000_000 * k, "port": "spi0.0", "kind": "spi", "tx": "50", "rx": f"{(k * 7) % 256:02x}"}
        for k in range(n)
    ]
    if changed_every:
        for k in range(0, n, changed_every):
            evs[k]["rx"] = f"{(k * 7 + 1) % 256:02x}"
    return items_by_port(evs)


def test_two_runs_that_differ_all_through_are_aligned_in_windows(monkeypatch):
    """Every other mouse report changed over a whole run: difflib was handed the whole middle
    (71,447 items; worse than quadratic, `trace diff` did not finish in 5 minutes). Now no
    SequenceMatcher sees more than trace_diff.WHOLE items a side, and the counts are exact."""
    import difflib

    import conformance.trace_diff as td

    sizes: list[int] = []
    real = difflib.SequenceMatcher

    def recording(isjunk, a, b, autojunk=True):
        sizes.append(max(len(a), len(b)))
        return real(isjunk, a, b, autojunk=autojunk)

    monkeypatch.setattr(td.difflib, "SequenceMatcher", recording)
    a, b = _spi_port(6000), _spi_port(6000, changed_every=2)
    result = diff_items(a, b, 0)
    s = result.ports["spi0.0"]
    assert (s.equal, s.changed, s.missing, s.extra) == (3000, 3000, 0, 0)
    assert sizes and max(sizes) <= td.WHOLE


@settings(max_examples=examples(60), deadline=None)
@given(st.lists(st.sampled_from("abc"), max_size=60), st.lists(st.sampled_from("abc"), max_size=60))
def test_windowed_opcodes_are_an_edit_script_from_a_to_b(a, b):
    """Windows of 8 items: the ops are contiguous, cover both sides and their 'equal' runs are equal."""
    import conformance.trace_diff as td

    old = td.WINDOW
    td.WINDOW = 8
    try:
        ops = td._windowed(a, b)
    finally:
        td.WINDOW = old
    i = j = 0
    for op, i1, i2, j1, j2 in ops:
        assert (i1, j1) == (i, j) and (i2 > i1 or j2 > j1)
        if op == "equal":
            assert a[i1:i2] == b[j1:j2]
        i, j = i2, j2
    assert (i, j) == (len(a), len(b))


def test_a_missing_transaction_in_a_long_changed_middle_is_one_missing_item():
    """Beyond WHOLE items the windows still align a missing transaction (not a cascade)."""
    a = _spi_port(3000, changed_every=3)
    b_items = _spi_port(3000)["spi0.0"]
    del b_items[1500]
    s = diff_items(a, {"spi0.0": b_items}, 10**12).ports["spi0.0"]
    assert s.missing == 1 and s.extra == 0 and s.changed == 1000 - (1500 % 3 == 0)
