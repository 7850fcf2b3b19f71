"""Trace format: written line by line, read back exactly, bad files rejected clearly."""

import io
import json
import subprocess
import sys
import textwrap

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulators.trace import Trace
from protocol.trace import FORMAT, TraceFormatError, read_trace

events = st.lists(
    st.tuples(
        st.integers(min_value=0, max_value=2**62),
        st.sampled_from(["srf02", "tic", "i2c-1"]),
        st.binary(max_size=8),
        st.sampled_from(["host>dev", "dev>host"]),
    ),
    max_size=30,
)


@given(events, st.integers(0, 2**31))
def test_round_trip(evs, seed):
    buf = io.StringIO()
    trace = Trace(buf, rig={"devices": ["srf02"]}, seed=seed)
    for t, port, data, direction in evs:
        trace.emit(t, port, "serial", dir=direction, data=data)
    parsed = read_trace(io.StringIO(buf.getvalue()))
    assert parsed.header["format"] == FORMAT and parsed.header["seed"] == seed
    assert not parsed.torn_tail
    assert [(e["t_ns"], e["port"], bytes.fromhex(e["data"]), e["dir"]) for e in parsed.events] == evs
    assert parsed.events == trace.events


def test_each_event_is_on_disk_after_flush(tmp_path):
    """Events are buffered and flushed on a timer (emulators/trace.py; tests/test_speed_trace.py
    times it), or at once by `flush`, without closing."""
    path = tmp_path / "t.jsonl"
    trace = Trace(path, seed=1)
    trace.emit(5, "srf02", "serial", dir="host>dev", data=b"\x00\x51")
    trace.flush()
    lines = path.read_text().splitlines()  # not closed yet
    assert len(lines) == 2 and json.loads(lines[1])["data"] == "0051"
    trace.close()


def test_killed_writer_keeps_everything_flushed_before_the_kill(tmp_path):
    """SIGKILL loses at most what was emitted after the last flush (emulators/trace.py: the
    timer flushes within FLUSH_INTERVAL_S); what is on disk is whole lines, in order."""
    path = tmp_path / "killed.jsonl"
    script = textwrap.dedent(f"""
        import os, signal
        from emulators.trace import Trace
        t = Trace({str(path)!r}, seed=3)
        for i in range(100):
            t.emit(i, "srf02", "serial", dir="dev>host", data=bytes([i]))
        t.flush()
        for i in range(100, 150):
            t.emit(i, "srf02", "serial", dir="dev>host", data=bytes([i]))
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=60)
    assert proc.returncode == -9
    parsed = read_trace(path)
    got = [e["t_ns"] for e in parsed.events]
    assert got[:100] == list(range(100)) and got == list(range(len(got)))


def test_torn_last_line_is_reported_not_fatal():
    text = Trace(io.StringIO()).header
    body = json.dumps(text) + "\n" + '{"t_ns": 1, "port": "p", "kind": "x"}\n{"t_ns": 2, "po'
    parsed = read_trace(io.StringIO(body))
    assert parsed.torn_tail and len(parsed.events) == 1


@pytest.mark.parametrize(
    "body, message",
    [
        ("", "empty trace"),
        ('{"format": "other"}\n', "header"),
        ('{"format": "sonarhil-trace", "version": 99}\n', "version 99"),
        ('{"format": "sonarhil-trace", "version": 1}\nnot json\n{"t_ns":1,"port":"p","kind":"k"}\n', "line 2"),
        ('{"format": "sonarhil-trace", "version": 1}\n{"t_ns": "1", "port": "p", "kind": "k"}\n', "t_ns"),
        ('{"format": "sonarhil-trace", "version": 1}\n[1, 2]\n', "JSON object"),
        (
            '{"format": "sonarhil-trace", "version": 1}\n{"t_ns":1,"port":"p","kind":"serial","dir":"up","data":""}\n',
            "dir",
        ),
        (
            '{"format": "sonarhil-trace", "version": 1}\n'
            '{"t_ns":1,"port":"p","kind":"serial","dir":"host>dev","data":"zz"}\n',
            "hex",
        ),
    ],
)
def test_bad_traces_get_clear_errors(body, message):
    with pytest.raises(TraceFormatError, match=message):
        read_trace(io.StringIO(body))


def test_binary_garbage_file_is_a_format_error(tmp_path):
    path = tmp_path / "garbage.jsonl"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(TraceFormatError):
        read_trace(path)


def test_same_events_same_bytes():
    def write():
        buf = io.StringIO()
        trace = Trace(buf, rig={"a": 1}, seed=9)
        trace.emit(1, "i2c", "i2c", addr=0x70, msgs=[{"addr": 0x70, "op": "w", "data": "0051"}], ack=True)
        return buf.getvalue()

    assert write() == write()
