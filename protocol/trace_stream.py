"""A trace read one event at a time: constant memory on a trace of any size.

`protocol.trace.read_trace` builds the whole event list (the conformance rules want it);
the trace tools (show, diff, vcd, replay) only walk forward, so `TraceStream` checks the
header on opening and each event as it is yielded, with the same rules (`header_error`,
`event_error`) and the same torn-last-line tolerance.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from protocol.trace import TraceFormatError, event_error, header_error, iter_lines


class TraceStream:
    """``with TraceStream(path) as ts: ts.header; for ev in ts: ...``; ``ts.torn_tail`` is
    True once iteration met a cut last line. Errors are `TraceFormatError` naming the line."""

    def __init__(self, source: str | os.PathLike[str] | IO[str]) -> None:
        self._owns = isinstance(source, (str, os.PathLike))
        self.name = str(source) if self._owns else getattr(source, "name", "<stream>")
        self._file: IO[str] = (
            open(Path(source), encoding="ascii", newline="")  # type: ignore[arg-type]  # noqa: SIM115
            if self._owns
            else source  # type: ignore[assignment]
        )
        self.torn_tail = False
        self._lines = iter_lines(self._lines_of(self._file))
        try:
            first = next(self._lines, None)
        except BaseException:
            self.close()
            raise
        if first is None or first[1] is None:
            self.close()
            raise TraceFormatError("empty trace: no header line" if first is None else "line 1: header cut short")
        why = header_error(first[1])
        if why is not None:
            self.close()
            raise TraceFormatError(f"line {first[0]}: {why}")
        self.header: dict[str, Any] = first[1]

    def _lines_of(self, f: IO[str]) -> Iterator[str]:
        try:
            yield from f
        except UnicodeDecodeError as exc:
            # no file name here: the tools put it in front (it was written twice)
            bad = exc.object[exc.start : exc.start + 1].hex()
            raise TraceFormatError(f"not an ASCII JSON Lines trace (byte 0x{bad} is not ASCII)") from None

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for lineno, obj in self._lines:
            if obj is None:
                self.torn_tail = True
                return
            why = event_error(obj)
            if why is not None:
                raise TraceFormatError(f"line {lineno}: {why}")
            yield obj

    def close(self) -> None:
        if self._owns:
            self._file.close()

    def __enter__(self) -> TraceStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
