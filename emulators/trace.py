"""The trace writer shared by all ports of a rig; the format is `protocol.trace`'s.

A line is ``protocol.trace.dumps(event(...))`` byte for byte (`line_of`; tests/test_speed_trace.py).
Most of a run's events repeat one another except for their time (86 k lines of the default run
have 1.7 k distinct bodies: the same mouse polls and Tic requests), so a line's body after its
``t_ns`` is kept by the event's port, kind, field names, values and value types, and a repeat
costs one dict look-up and one integer formatting instead of a dict build and a JSON encoding
(measured per event kind in bench/bench_trace_writer.py). Only values whose text is fixed by their
type and equality are kept (int, str, bytes, bool, None: not floats, where 0.0 == -0.0, nor
containers); the rest goes through the JSON encoder each time.

An event a port writes with the same fields but a few at every call (an ``spi`` frame: only
``op``, ``tx`` and ``rx`` change within a port configuration; 71 k of those 86 k lines) can skip
even the look-up: `Trace.shape` prepares the text of the line's fixed part once and returns a
writer that encodes only the varying values (bytes as hex, as `emit`; tests/test_speed_trace.py
checks the lines against `emit`'s).

Lines are written to a buffered file that is flushed at most `FLUSH_INTERVAL_S` after an
event (a daemon timer), at `flush`/`close`, at interpreter exit (atexit, also after an uncaught
KeyboardInterrupt: SIGINT) and on SIGTERM (a handler installed while a trace file is open and
SIGTERM has its default action: it flushes every open trace, then dies of SIGTERM as before). A
SIGKILL (or a crash of the interpreter) loses what was not yet flushed: at most the last
`FLUSH_INTERVAL_S` of wall time of events, or what the file's buffer held; the file may then
end in a torn line, which the reader (`protocol.trace.read_trace`) reports as ``torn_tail``
and leaves out.
"""

from __future__ import annotations

import atexit
import json
import json.encoder
import os
import signal
import threading
import weakref
from collections.abc import Callable
from typing import IO, Any

from protocol.trace import dumps, event, header

FLUSH_INTERVAL_S = 0.25  # a trace file is at most this far behind its events (wall time)
FILE_BUFFER = 1 << 16
_OPEN: weakref.WeakSet[Trace] = weakref.WeakSet()  # traces with a file, for atexit and SIGTERM
_SIGTERM_INSTALLED = False


def _kept_encoder() -> Callable[[Any], str]:
    """`protocol.trace.dumps` as one C encoder made once: ``json.dumps`` (and
    `JSONEncoder.encode`) build a new one per call, which was half the cost of a line. The same
    settings, so the same text; without the circular-reference check (events are flat kwargs:
    a cycle would raise RecursionError, not ValueError; a check would share state between the
    ports' threads)."""
    settings = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True)
    make = getattr(json.encoder, "c_make_encoder", None)  # not in typeshed: _json's Encoder, or None
    if make is None:  # pragma: no cover - an interpreter without the C accelerator
        return settings.encode
    chunks = make(None, settings.default, json.encoder.encode_basestring_ascii, None, ":", ",", False, False, True)

    def encode(obj: Any) -> str:
        return "".join(chunks(obj, 0))

    return encode


_ENCODE = _kept_encoder()
_ENCODE_STR = json.encoder.encode_basestring_ascii  # a str's JSON text (ensure_ascii), as _ENCODE writes it
# value types whose JSON text is a function of the value alone among equal values of the type
_KEPT_TYPES = frozenset((int, str, bytes, bool, type(None)))
BODIES_KEPT = 4096  # distinct bodies remembered per shape (cleared when full: a fuzz run's random bytes)
# (port, kind, field names) -> {(values, their types): the line after its t_ns}; None: a shape
# whose values are not kept (a float, a list of i2c messages, a field named t_ns)
_BODIES: dict[tuple[str, ...], dict[tuple[Any, ...], str] | None] = {}


def _line(t_ns: int, port: str, kind: str, fields: dict[str, Any]) -> str:
    """`line_of` with its newline; a repeated body is looked up, not encoded."""
    t_ns = int(t_ns)
    shape = (port, kind, *fields)
    bodies = _BODIES.get(shape)
    if bodies is not None:
        values = fields.values()
        try:  # the types are part of the key: 1 == True == 1.0 but their texts differ
            body = bodies.get((*values, *map(type, values)))
        except TypeError:  # an unhashable value: the shape is dropped below
            body = None
        if body is not None:
            return f'{{"t_ns":{t_ns}{body}'
    line = _ENCODE(event(t_ns, port, kind, fields)) + "\n"
    _keep(shape, fields, line[len(f'{{"t_ns":{t_ns}') :])
    return line


def _keep(shape: tuple[str, ...], fields: dict[str, Any], body: str) -> None:
    """Remember a new body of ``shape`` if its values' texts are fixed by equality and type."""
    bodies = _BODIES.get(shape)
    if bodies is None:
        if shape in _BODIES:
            return
        bodies = _BODIES[shape] = {}
    values = fields.values()
    # port and kind are in the shape by value only: kept for a str alone (1 == True == 1.0)
    named = type(shape[0]) is str and type(shape[1]) is str
    if "t_ns" in fields or not named or not _KEPT_TYPES.issuperset(map(type, values)):
        _BODIES[shape] = None
    else:
        if len(bodies) >= BODIES_KEPT:
            bodies.clear()
        bodies[(*values, *map(type, values))] = body


def _value_text(value: Any) -> str:
    """One field value's JSON text as `emit` writes it inside its line: bytes as hex, the
    common exact types directly, anything else through the encoder (after `event`'s hex)."""
    kind = type(value)
    if kind is bytes or kind is bytearray:
        return f'"{value.hex()}"'
    if kind is str:
        return _ENCODE_STR(value)
    if kind is int:  # not bool (true/false) nor an int subclass: those go through the encoder
        return str(value)
    return _ENCODE(value.hex() if isinstance(value, (bytes, bytearray)) else value)


def _varying_text(keys: tuple[str, ...]) -> Callable[..., str]:
    """The text of a shape's varying fields (``keys``: each one's ``,"name":``) from their
    values. Up to three values are unpacked into one f-string: Python calling `_value_text`
    is inlined, a ``map`` or a join over a zip costs more than the encoding (about twice the
    varying part's time for an ``spi`` frame's three: op, tx, rx)."""
    text = _value_text
    if len(keys) == 3:
        k0, k1, k2 = keys
        return lambda v0, v1, v2: f"{k0}{text(v0)}{k1}{text(v1)}{k2}{text(v2)}"
    if len(keys) == 2:
        k0, k1 = keys
        return lambda v0, v1: f"{k0}{text(v0)}{k1}{text(v1)}"
    if len(keys) == 1:
        (k0,) = keys
        return lambda v0: f"{k0}{text(v0)}"
    return lambda *values: "".join([key + text(value) for key, value in zip(keys, values)])


def line_of(t_ns: int, port: str, kind: str, fields: dict[str, Any]) -> str:
    """One event's trace line (no newline): ``dumps(event(t_ns, port, kind, fields))``,
    byte for byte (tests/test_speed_trace.py)."""
    return _line(t_ns, port, kind, fields)[:-1]


def flush_open_traces() -> None:
    """Flush every trace file still open (atexit, the SIGTERM handler)."""
    for trace in list(_OPEN):
        trace.flush()


def _on_sigterm(signum: int, frame: Any) -> None:
    flush_open_traces()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_sigterm() -> None:
    """Flush on SIGTERM where its action is the default (main thread only; a program that
    handles SIGTERM itself keeps its handler and should `flush` or `close` there)."""
    global _SIGTERM_INSTALLED
    if _SIGTERM_INSTALLED or threading.current_thread() is not threading.main_thread():
        return
    try:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _on_sigterm)
            _SIGTERM_INSTALLED = True
    except (ValueError, OSError):  # pragma: no cover - no signals here
        pass


atexit.register(flush_open_traces)


class Trace:
    """Trace writer shared by all ports of a rig.

    ``sink`` is a path, an open text file or None (memory only). ``keep=True`` also keeps
    the events in ``self.events`` for in-process checks. Thread-safe: real-time ports write
    from several threads.
    """

    def __init__(
        self,
        sink: str | os.PathLike[str] | IO[str] | None = None,
        *,
        rig: dict[str, Any] | None = None,
        seed: int | None = None,
        keep: bool = True,
    ) -> None:
        self._lock = threading.Lock()
        self._owns = False
        self._file: IO[str] | None
        if sink is None:
            self._file = None
        elif isinstance(sink, (str, os.PathLike)):
            self._file = open(sink, "w", encoding="ascii", newline="\n", buffering=FILE_BUFFER)
            self._owns = True
        else:
            self._file = sink
        self.header = header(rig, seed)
        self.events: list[dict[str, Any]] | None = [] if keep else None
        self._dirty = False
        self._timer: threading.Event | None = None
        if self._file is not None:
            self._file.write(dumps(self.header) + "\n")
            self._file.flush()
            _OPEN.add(self)
            _install_sigterm()
            self._start_flusher()

    def _start_flusher(self) -> None:
        """A daemon thread that flushes a dirty file every `FLUSH_INTERVAL_S` until close."""
        stop = self._timer = threading.Event()
        ref = weakref.ref(self)

        def run() -> None:
            while not stop.wait(FLUSH_INTERVAL_S):
                trace = ref()
                if trace is None:
                    return
                trace.flush()
                del trace

        threading.Thread(target=run, name="trace-flush", daemon=True).start()

    def emit(self, t_ns: int, port: str, kind: str, **fields: Any) -> dict[str, Any] | None:
        """Record one event; bytes values are written as hex. Returns the event (None when
        the trace keeps no events: the dict is then never built)."""
        if self.events is None:
            if self._file is None:
                return None
            text = _line(t_ns, port, kind, fields)
            with self._lock:
                if self._file is not None:
                    self._file.write(text)
                    self._dirty = True
            return None
        ev = event(t_ns, port, kind, fields)
        text = _line(t_ns, port, kind, fields) if self._file is not None else ""
        with self._lock:
            self.events.append(ev)
            if self._file is not None:
                self._file.write(text)
                self._dirty = True
        return ev

    def shape(self, port: str, kind: str, /, *varying: str, **fixed: Any) -> Callable[..., dict[str, Any] | None]:
        """A writer of ``kind`` events on ``port`` whose fields are the ``varying`` names (in
        that order) then the ``fixed`` ones: ``write(t_ns, *values)`` records what
        ``emit(t_ns, port, kind, **dict(zip(varying, values)), **fixed)`` records, and returns
        what it returns. The fixed part's text is made here, once (so ``fixed`` values are taken
        as they are now, and a value `emit` could not write raises here); a call encodes only
        its values and ``t_ns``. A trace that keeps its events goes through `emit`."""
        names = (*varying, *fixed)
        clash = sorted({"t_ns", "port", "kind"}.intersection(names))
        if clash or len(set(names)) != len(names):
            raise ValueError(f"event shape {kind!r}: field names must be distinct and not t_ns/port/kind: {names}")
        count = len(varying)
        head = _ENCODE({"port": port, "kind": kind})[1:-1]
        whole = _ENCODE(event(0, port, kind, fixed))  # `emit`'s text for the fixed fields, in their order
        tail = whole[len(f'{{"t_ns":0,{head}') : -1] + "}\n"
        head = "," + head
        middle = _varying_text(tuple(f",{_ENCODE_STR(name)}:" for name in varying))

        def write(t_ns: int, *values: Any) -> dict[str, Any] | None:
            if len(values) != count:
                raise TypeError(f"event shape {kind!r} takes {count} values ({', '.join(varying)}), got {len(values)}")
            if self.events is not None:
                return self.emit(t_ns, port, kind, **dict(zip(varying, values)), **fixed)
            if self._file is None:
                return None
            text = f'{{"t_ns":{int(t_ns)}{head}{middle(*values)}{tail}'
            with self._lock:
                if self._file is not None:
                    self._file.write(text)
                    self._dirty = True
            return None

        return write

    def flush(self) -> None:
        """Write out what is buffered (the timer does this within `FLUSH_INTERVAL_S`)."""
        with self._lock:
            if self._file is not None and self._dirty:
                self._dirty = False
                try:
                    self._file.flush()
                except ValueError:  # closed under us by its owner
                    pass

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                try:
                    if self._owns:
                        self._file.close()
                    else:
                        self._file.flush()
                except ValueError:
                    pass
            self._file = None
            if self._timer is not None:
                self._timer.set()
        _OPEN.discard(self)

    def __enter__(self) -> Trace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
