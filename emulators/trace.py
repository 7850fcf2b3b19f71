"""The trace writer shared by all ports of a rig; the format is `protocol.trace`'s.

A line is ``protocol.trace.dumps(event(...))`` byte for byte (`line_of`; tests/test_speed_trace.py).
Most of a run's events repeat one another except for their time (86 k lines of the default run
have 1.7 k distinct bodies: the same mouse polls and Tic requests), so a line's body after its
``t_ns`` is kept by the event's port, kind, field names, values and value types, and a repeat
costs one dict look-up and one integer formatting instead of a dict build and a JSON encoding
(measured per event kind in bench/bench_trace_writer.py). Only values whose text is fixed by their
type and equality are kept (int, str, bytes, bool, None: not floats, where 0.0 == -0.0, nor
containers); the rest goes through the JSON encoder each time.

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


def _kept_encoder() -> Callable[[dict[str, Any]], str]:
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

    def encode(obj: dict[str, Any]) -> str:
        return "".join(chunks(obj, 0))

    return encode


_ENCODE = _kept_encoder()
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
