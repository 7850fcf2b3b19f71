"""The buffered trace writer (emulators/trace.py): the same lines as `protocol.trace`'s
encoder, flushed on a timer, at close and on SIGTERM; a torn tail stays readable."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time

from hypothesis import given, settings
from hypothesis import strategies as st

from emulators import trace as T
from protocol.trace import dumps, event, read_trace
from tests.examples_budget import examples

scalars = st.one_of(
    st.integers(-(1 << 70), 1 << 70),
    st.booleans(),
    st.none(),
    st.floats(allow_nan=False),
    st.text(max_size=8),
)
nested = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner))
values = nested | st.binary(max_size=6) | st.binary(max_size=6).map(bytearray)  # bytes: top-level fields only
keys = st.sampled_from(["dir", "data", "why", "t_ns", "port", "kind", "é", 'q"'])


@settings(max_examples=examples(300))
@given(st.integers(0, 1 << 63), st.text(max_size=6), st.text(max_size=6), st.dictionaries(keys | st.text(), values))
def test_line_of_is_dumps_of_event(t_ns, port, kind, fields):
    assert T.line_of(t_ns, port, kind, fields) == dumps(event(t_ns, port, kind, fields))


def test_file_is_flushed_by_the_timer_and_complete_at_close(tmp_path):
    path = tmp_path / "t.jsonl"
    tr = T.Trace(path, keep=False)
    tr.emit(5, "srf02", "serial", dir="host>dev", data=b"\x00\x51")
    deadline = time.monotonic() + 10 * T.FLUSH_INTERVAL_S + 5
    while path.read_text().count("\n") < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert path.read_text().count("\n") == 2  # header + the event, without a close
    for i in range(1000):
        tr.emit(i, "spi0.0", "spi", tx=b"\x50", rx=b"\x00")
    tr.close()
    trace = read_trace(path)
    assert len(trace.events) == 1001 and not trace.torn_tail


def test_memory_sink_and_kept_events_unchanged():
    buf = io.StringIO()
    tr = T.Trace(buf, rig={"a": 1}, seed=3)
    ev = tr.emit(7, "i2c", "i2c", addr=0x60, msgs=[{"op": "w", "data": "01"}], ack=True)
    tr.close()
    assert ev == {"t_ns": 7, "port": "i2c", "kind": "i2c", "addr": 96, "msgs": [{"op": "w", "data": "01"}], "ack": True}
    assert buf.getvalue().splitlines()[1] == dumps(ev)


CHILD = """
import sys, time
from emulators.trace import Trace
tr = Trace(sys.argv[1], keep=False)
for i in range(500):
    tr.emit(i, "srf02", "serial", dir="dev>host", data=b"\\x01")
print("ready", flush=True)
time.sleep(60)
"""


def test_sigterm_flushes_every_event(tmp_path):
    path = tmp_path / "term.jsonl"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=30) == -signal.SIGTERM  # still dies of SIGTERM
    finally:
        if child.poll() is None:
            child.kill()
    trace = read_trace(path)
    assert len(trace.events) == 500 and not trace.torn_tail


def test_a_torn_tail_is_reported_not_read(tmp_path):
    """What a SIGKILL in the middle of a flush can leave: the reader keeps the whole lines."""
    path = tmp_path / "torn.jsonl"
    tr = T.Trace(path, keep=False)
    tr.emit(1, "srf02", "serial", dir="host>dev", data=b"\x00")
    tr.close()
    with open(path, "a", encoding="ascii") as f:
        f.write('{"t_ns":2,"port":"srf0')
    trace = read_trace(path)
    assert trace.torn_tail and len(trace.events) == 1
    assert os.path.getsize(path) > 0
