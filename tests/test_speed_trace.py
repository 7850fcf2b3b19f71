"""The buffered trace writer (emulators/trace.py): the same lines as `protocol.trace`'s
encoder (also when a line's body is a kept one), flushed on a timer, at close and on SIGTERM;
a torn tail stays readable."""

from __future__ import annotations

import enum
import io
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulators import trace as T
from emulators.clock import VirtualClock
from emulators.ports.spidev import VirtualSpiDev
from protocol.trace import dumps, event, read_trace
from tests.examples_budget import examples

scalars = st.one_of(
    st.integers(-(1 << 200), 1 << 200),
    st.booleans(),
    st.none(),
    st.floats(),  # NaN and the infinities too: json writes NaN, Infinity, -Infinity
    st.text(max_size=8),
)
nested = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner))
values = nested | st.binary(max_size=6) | st.binary(max_size=6).map(bytearray)  # bytes: top-level fields only
keys = st.sampled_from(["dir", "data", "why", "t_ns", "port", "kind", "é", 'q"'])


@settings(max_examples=examples(300))
@given(st.integers(0, 1 << 63), st.text(max_size=6), st.text(max_size=6), st.dictionaries(keys | st.text(), values))
def test_line_of_is_dumps_of_event(t_ns, port, kind, fields):
    assert T.line_of(t_ns, port, kind, fields) == dumps(event(t_ns, port, kind, fields))


class Level(enum.IntEnum):
    LOW = 0
    HIGH = 1


class Tag(str):
    pass


# values that are equal but are written differently (1 == True == Level.HIGH, 0.0 == -0.0,
# 1 == 1.0, b"\x01" == bytearray(b"\x01")): a kept body must never be served for the wrong one.
# One pool a test: a shape that once holds a value whose type is not kept is never kept again,
# so a pool of kept types only (ints, bools, None, str, bytes) tests the kept bodies
KEPT_CONFUSABLE = [0, 1, -1, True, False, None, "x", "1", "", "\u00e9", 'q"\\', 1 << 64, b"", b"\x01", b"1"]
OTHER_CONFUSABLE = [0, 1, 0.0, -0.0, 1.0, math.nan, math.inf, -math.inf, 1e300, Level.HIGH, Tag("x"), "x"]
CONTAINERS = [bytearray(b"\x01"), [1], [True], {"op": "w", "data": "01"}, (1, 2), b"\x01"]
KINDS = ["serial", "line", "i2c", "spi", "gpio", "ignored", "violation", "fault", "collision", "truth"]
FIELD_NAMES = ["dir", "data", "t_ns", "port", "\u00e9"]


def events_of(pool: list, names: list[str] = FIELD_NAMES) -> st.SearchStrategy:
    return st.tuples(
        st.integers(0, 1 << 63),
        st.sampled_from(["spi0.0", "tic", "p\u00e9"]),
        st.sampled_from(KINDS[:3]),
        st.fixed_dictionaries({}, optional={k: st.sampled_from(pool) for k in names}),
    )


def dumps_line(t_ns, port, kind, fields) -> str:
    return dumps(event(t_ns, port, kind, fields))


@pytest.mark.parametrize("pool", [KEPT_CONFUSABLE, OTHER_CONFUSABLE, CONTAINERS], ids=["kept", "floats", "containers"])
@pytest.mark.parametrize("kept", [2, T.BODIES_KEPT], ids=["overflowing", "default"])
@settings(max_examples=examples(60))
@given(data=st.data())
def test_repeated_shapes_give_each_events_own_line(pool, kept, data):
    """Events of a few shapes with equal-but-differently-written values, in any order (a kept
    body is looked up by value and type), with a body cache that overflows or not."""
    evs = data.draw(st.lists(events_of(pool), max_size=40))
    saved = T.BODIES_KEPT
    T.BODIES_KEPT = kept
    T._BODIES.clear()
    try:
        for _ in range(2):  # the second pass meets every body kept
            for t_ns, port, kind, fields in evs:
                assert T.line_of(t_ns, port, kind, fields) == dumps_line(t_ns, port, kind, fields)
    finally:
        T.BODIES_KEPT = saved
        T._BODIES.clear()


emitted = st.tuples(  # what `Trace.emit` can get: t_ns, port and kind are its own parameters
    st.integers(0, 1 << 63),
    st.sampled_from(["spi0.0", "tic", "srf02", "i2c", "p\u00e9"]),
    st.sampled_from(KINDS),
    st.dictionaries(
        st.sampled_from(["dir", "data", "why", "level", "\u00e9"]),
        st.sampled_from(KEPT_CONFUSABLE) | values,
        max_size=4,
    ),
)


@settings(max_examples=examples(60))
@given(st.lists(emitted, max_size=30), st.booleans())
def test_the_file_holds_dumps_of_each_emitted_event(tmp_path_factory, evs, keep):
    """Through `Trace.emit` (kept events or not), what a run writes: line for line."""
    path = tmp_path_factory.mktemp("t") / "t.jsonl"
    tr = T.Trace(path, keep=keep)
    for t_ns, port, kind, fields in evs * 2:
        tr.emit(t_ns, port, kind, **fields)
    tr.close()
    lines = path.read_text(encoding="ascii").splitlines()
    assert lines[1:] == [dumps_line(*e) for e in evs * 2]
    if keep:
        assert tr.events == [event(*e) for e in evs * 2]


def test_a_big_int_past_the_digit_limit_is_refused_as_by_json():
    huge = 10**5000  # more digits than int's str() allows by default
    with pytest.raises(ValueError):
        json.dumps(huge)
    for _ in range(2):  # not kept the first time, so refused the second time too
        with pytest.raises(ValueError):
            T.line_of(1, "p", "truth", {"n": huge})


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


# -- Trace.shape: a fixed part written once, the varying values per line ------------------------

RESERVED = {"t_ns", "port", "kind"}
field_names = st.text(max_size=5).filter(lambda name: name not in RESERVED) | st.sampled_from(["op", "tx", "é", 'q"'])
fixed_values = st.one_of(
    st.integers(-(1 << 70), 1 << 70),
    st.text(max_size=6),
    st.booleans(),
    st.none(),
    st.floats(),  # NaN, the infinities
    st.sampled_from([0.0, -0.0, math.nan, 1.0, Level.HIGH, Tag("x")]),  # equal to others, written otherwise
    st.binary(max_size=4),
)
varying_values = st.one_of(
    st.binary(max_size=8),
    st.binary(max_size=8).map(bytearray),
    st.integers(-(1 << 70), 1 << 70),
    st.text(max_size=6),
    st.sampled_from([True, False, None, 0, 1, -0.0, math.nan, 1.5, Level.LOW, Tag("y"), [1, "a"]]),
)


@st.composite
def shapes(draw):
    """A port, a kind, varying names with a few rows of their values, and fixed fields."""
    names = draw(st.lists(field_names, unique=True, max_size=7))
    split = draw(st.integers(0, len(names)))
    varying, fixed_names = names[:split], names[split:]
    fixed = {name: draw(fixed_values) for name in fixed_names}
    rows = draw(st.lists(st.tuples(st.integers(0, 1 << 63), st.tuples(*[varying_values] * len(varying))), max_size=4))
    return draw(st.text(max_size=6)), draw(st.text(max_size=6)), varying, fixed, rows


@settings(max_examples=examples(300))
@given(shapes(), st.booleans())
def test_a_shaped_line_is_emits_line(shape, keep):
    """`Trace.shape`'s writer writes (and keeps) what `emit` with the same fields, the varying
    ones first, writes: the fixed part's field order and texts, bytes as hex."""
    port, kind, varying, fixed, rows = shape
    shaped, emitted = io.StringIO(), io.StringIO()
    a, b = T.Trace(shaped, keep=keep), T.Trace(emitted, keep=keep)
    write = a.shape(port, kind, *varying, **fixed)
    for t_ns, values in rows * 2:  # the second pass meets emit's kept bodies
        got = write(t_ns, *values)
        want = b.emit(t_ns, port, kind, **dict(zip(varying, values)), **fixed)
        assert got == want
    assert shaped.getvalue() == emitted.getvalue()
    assert a.events == b.events


def test_a_shape_refuses_what_emit_cannot_take():
    tr = T.Trace(io.StringIO(), keep=False)
    for varying, fixed in [(("tx", "tx"), {}), (("tx",), {"tx": 1}), (("t_ns",), {}), ((), {"port": "p"})]:
        with pytest.raises(ValueError, match="distinct"):
            tr.shape("spi0.0", "spi", *varying, **fixed)
    with pytest.raises(TypeError, match="takes 2 values"):
        tr.shape("spi0.0", "spi", "tx", "rx", mode=0)(1, b"\x00")


def test_a_shape_writes_nothing_after_close_and_without_a_file(tmp_path):
    path = tmp_path / "t.jsonl"
    tr = T.Trace(path, keep=False)
    write = tr.shape("spi0.0", "spi", "tx", mode=3)
    write(1, b"\x50")
    tr.close()
    assert write(2, b"\x50") is None
    assert path.read_text().splitlines()[1:] == ['{"t_ns":1,"port":"spi0.0","kind":"spi","tx":"50","mode":3}']
    assert T.Trace(None, keep=False).shape("p", "k", "v")(1, 2) is None


class _Complement:
    """A mode-0 SPI device of at most 2 MHz that answers each byte with its complement."""

    spi_mode, spi_lsb_first, spi_max_hz = 0, False, 2_000_000

    def select(self, t_ns: int) -> None: ...

    def deselect(self, t_ns: int) -> None: ...

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        return bytes(b ^ 0xFF for b in tx)

    def take_notes(self) -> list:
        return []


@settings(max_examples=examples(40), deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["mode", "cshigh", "no_cs", "lsbfirst", "max_speed_hz"]),
            st.integers(0, 3),
            st.sampled_from(["xfer", "xfer2", "xfer3", "readbytes", "writebytes"]),
            st.lists(st.integers(0, 255), min_size=1, max_size=5),
            st.sampled_from([0, 500_000]),
            st.sampled_from([0, 3]),
        ),
        max_size=12,
    )
)
def test_the_spi_port_writes_what_emit_writes(steps):
    """`VirtualSpiDev` through its plan's shape (a trace without kept events) against the
    same frames through `emit` (a trace that keeps its events takes that path)."""

    def record(keep: bool) -> str:
        buf = io.StringIO()
        spi = VirtualSpiDev(_Complement(), VirtualClock(), T.Trace(buf, keep=keep), seed=1)
        spi.open(0, 0)
        for setting, level, op, values, speed, delay in steps:
            if setting == "mode":
                spi.mode = level
            elif setting == "max_speed_hz":
                spi.max_speed_hz = 1_000_000 * (level + 1)  # up to 4 MHz: over the device's 2 MHz too
            else:
                setattr(spi, setting, level % 2 == 1)
            if op in ("readbytes", "writebytes"):
                spi.readbytes(len(values)) if op == "readbytes" else spi.writebytes(values)
            else:
                getattr(spi, op)(list(values), speed, delay)  # xfer writes the reply into its list
        return buf.getvalue()

    assert record(False) == record(True)


@pytest.mark.parametrize("first", [1, True, 1.0, Tag("p"), "p"], ids=repr)
def test_a_port_or_kind_that_is_not_a_str_is_written_as_it_is(first):
    """`emit`'s port and kind are part of a kept body's key: ports 1, True and 1.0 are equal
    but written 1, true and 1.0 (a body kept for one was served for the others)."""
    T._BODIES.clear()
    try:
        for port in [first, 1, True, 1.0, Tag("p"), "p"]:
            for kind in [port, "k"]:
                assert T.line_of(5, port, kind, {"a": 1}) == dumps_line(5, port, kind, {"a": 1})
    finally:
        T._BODIES.clear()
