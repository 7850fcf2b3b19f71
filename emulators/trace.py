"""The trace writer shared by all ports of a rig; the format is `protocol.trace`'s.

Lines are encoded by one kept JSON encoder (`line_of`: the same bytes as
`protocol.trace.dumps(event(...))`; a hand-built line was measured slower than the C
encoder) and written to a buffered
file that is flushed at most `FLUSH_INTERVAL_S` after an event (a daemon timer), at
`flush`/`close`, at interpreter exit (atexit, also after an uncaught KeyboardInterrupt:
SIGINT) and on SIGTERM (a handler installed while a trace file is open and SIGTERM has its
default action: it flushes every open trace, then dies of SIGTERM as before). A SIGKILL
(or a crash of the interpreter) loses what was not yet flushed: at most the last
`FLUSH_INTERVAL_S` of wall time of events, or what the file's buffer held; the file may then
end in a torn line, which the reader (`protocol.trace.read_trace`) reports as ``torn_tail``
and leaves out.
"""

from __future__ import annotations

import atexit
import json
import os
import signal
import threading
import weakref
from typing import IO, Any

from protocol.trace import dumps, event, header

FLUSH_INTERVAL_S = 0.25  # a trace file is at most this far behind its events (wall time)
FILE_BUFFER = 1 << 16
_OPEN: weakref.WeakSet[Trace] = weakref.WeakSet()  # traces with a file, for atexit and SIGTERM
_SIGTERM_INSTALLED = False
# `protocol.trace.dumps` makes a new encoder per call; one kept encoder with the same
# settings (the C encoder) writes the same text
_ENCODE = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True).encode


def line_of(t_ns: int, port: str, kind: str, fields: dict[str, Any]) -> str:
    """One event's trace line (no newline): ``dumps(event(t_ns, port, kind, fields))``,
    byte for byte (tests/test_speed_trace.py)."""
    return _ENCODE(event(t_ns, port, kind, fields))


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
            text = line_of(t_ns, port, kind, fields) + "\n"
            with self._lock:
                if self._file is not None:
                    self._file.write(text)
                    self._dirty = True
            return None
        ev = event(t_ns, port, kind, fields)
        with self._lock:
            self.events.append(ev)
            if self._file is not None:
                self._file.write(_ENCODE(ev) + "\n")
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
