"""The trace format: every port's events as JSON Lines. This module owns the schema; the
writer (`emulators.trace.Trace`) and every reader (conformance rules, the CLI) use it.

Line 1 is a header::

    {"format": "sonarhil-trace", "version": 1, "rig": {...}, "seed": 7}

then one event a line, each with at least ``t_ns`` (int), ``port`` and ``kind``:

- ``serial``: ``dir`` ("host>dev" | "dev>host"), ``data`` (hex)
- ``line``: the host's settings on a serial port (``baud``, ``bits``, ``parity``, ``stop``; pty bridge:
  ``source`` "termios" | "shim", where they were learnt)
- ``i2c``: ``addr`` (7-bit), ``msgs`` (list of {"op": "w"|"r", "data": hex}), ``ack`` (bool)
- ``spi``: ``tx``, ``rx`` (hex), ``speed_hz``; from VirtualSpiDev also ``op`` (xfer|xfer2|xfer3|read|write),
  ``byte_ns``, ``delay_us`` (after the last byte, before CS release), ``mode``, ``cs_change`` (the
  transfer's flag), ``cs`` (the chip-select level while selected: 0, 1 with SPI_CS_HIGH, null with SPI_NO_CS)
- ``gpio``: ``level`` (0|1) of an emulated output line (a reset pin)
- ``ignored`` / ``violation`` / ``fault`` / ``collision``: annotations with a ``why``
  (an injected ``fault`` from emulators.faults also has ``injected`` true, ``fault`` (its name),
  ``target``, and per fault ``byte``/``bit``/``reply``/``reply_no``/``delay_ns``/``until_ns``)
- ``truth``: ground truth (a ping's true distance, echo or none; a pose)

The writer buffers and flushes within a quarter second, at close, at exit and on SIGTERM, so a
SIGKILL loses at most the last moments of a run; the reader tolerates a torn last line and says so.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

FORMAT = "sonarhil-trace"
VERSION = 1
DIRS = ("host>dev", "dev>host")


class TraceFormatError(ValueError):
    """A trace file that is not a sonarhil trace, or a line that is not an event."""


@contextlib.contextmanager
def file_errors_named(path: str | os.PathLike[str]) -> Iterator[None]:
    """Turn the errors of opening or reading the trace file at ``path`` into one ValueError
    that names the file once (what every command that reads a trace prints)."""
    try:
        yield
    except FileNotFoundError:
        raise ValueError(f"{path}: no such trace file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a trace file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None


def dumps(obj: dict[str, Any]) -> str:
    """One trace line (without the newline): compact, ASCII-only JSON."""
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=True)


def header(rig: dict[str, Any] | None, seed: int | None) -> dict[str, Any]:
    """The first line of every trace."""
    return {"format": FORMAT, "version": VERSION, "rig": rig or {}, "seed": seed}


def event(t_ns: int, port: str, kind: str, fields: dict[str, Any]) -> dict[str, Any]:
    """One event; bytes values become hex."""
    out: dict[str, Any] = {"t_ns": int(t_ns), "port": port, "kind": kind}
    for key, value in fields.items():
        out[key] = value.hex() if isinstance(value, (bytes, bytearray)) else value
    return out


@dataclass
class TraceFile:
    header: dict[str, Any]
    events: list[dict[str, Any]]
    torn_tail: bool  # the last line was cut (a killed run); it is not in `events`


SCHEMA_PATH = Path(__file__).with_name("trace.schema.json")  # the same rules as JSON Schema, for other tools

_HEX_DIGITS = frozenset("0123456789abcdefABCDEF")
_PARITIES = ("N", "E", "O", "M", "S")
_STOPS = (1, 1.5, 2)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_hex(value: Any) -> bool:
    return isinstance(value, str) and len(value) % 2 == 0 and _HEX_DIGITS.issuperset(value)


def _int_in(lo: int, hi: int | None = None) -> Any:
    def check(value: Any) -> bool:
        return _is_int(value) and value >= lo and (hi is None or value <= hi)

    check.__doc__ = f"an integer >= {lo}" + (f" and <= {hi}" if hi is not None else "")
    return check


def _one_of(*choices: Any) -> Any:
    def check(value: Any) -> bool:
        return not isinstance(value, bool) and isinstance(value, (int, float, str)) and value in choices

    check.__doc__ = "one of " + ", ".join(map(repr, choices))
    return check


def _typed(kind: type) -> Any:
    def check(value: Any) -> bool:
        return isinstance(value, kind) and (kind is bool or not isinstance(value, bool))

    check.__doc__ = {str: "a string", bool: "true or false", dict: "an object", list: "an array"}[kind]
    return check


def _hex(value: Any) -> bool:
    """hex digits, two per byte"""
    return _is_hex(value)


def _cs_level(value: Any) -> bool:
    """0, 1 or null (no chip select: SPI_NO_CS)"""
    return value is None or (_is_int(value) and value in (0, 1))


def _i2c_msgs(value: Any) -> bool:
    """a non-empty array of {"op": "w"|"r", "data": hex} or {"op", "nak": true}"""
    if not isinstance(value, list) or not value:
        return False
    for msg in value:
        if not isinstance(msg, dict) or msg.get("op") not in ("w", "r"):
            return False
        if "addr" in msg and not _int_in(0, 1023)(msg["addr"]):
            return False
        if "data" in msg and not _is_hex(msg["data"]):
            return False
        if "nak" in msg and not isinstance(msg["nak"], bool):
            return False
        if "data" not in msg and msg.get("nak") is not True:
            return False
    return True


_LINE_SETTINGS = ("baud", "bits", "parity", "stop")
# kind -> (required fields, {field: check}); trace.schema.json states the same rules
_KINDS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "serial": (("dir", "data"), {"dir": _one_of(*DIRS), "data": _hex, "line": _typed(str), "src": _typed(str)}),
    "line": (
        (),
        {
            "baud": _int_in(1),
            "bits": _int_in(5, 9),
            "parity": _one_of(*_PARITIES),
            "stop": _one_of(*_STOPS),
            "source": _typed(str),
            "duration_ns": _int_in(0),
        },
    ),
    "i2c": (("addr", "msgs", "ack"), {"addr": _int_in(0, 1023), "msgs": _i2c_msgs, "ack": _typed(bool)}),
    "spi": (
        ("tx", "rx"),
        {
            "tx": _hex,
            "rx": _hex,
            "speed_hz": _int_in(0),
            "op": _typed(str),
            "byte_ns": _int_in(0),
            "delay_us": _int_in(0),
            "mode": _int_in(0, 3),
            "cs_change": _typed(bool),
            "cs": _cs_level,
        },
    ),
    "gpio": (("level",), {"level": _one_of(0, 1)}),
    "fault": ((), {"injected": _typed(bool), "fault": _typed(str), "target": _typed(str)}),
}


def _why(value: Any) -> bool:
    """a string or null"""
    return value is None or isinstance(value, str)


_BASE: dict[str, Any] = {
    "t_ns": _int_in(0),
    "port": _typed(str),
    "kind": _typed(str),
    "why": _why,
    "device": _typed(str),
}


def event_error(obj: Any) -> str | None:
    """Why ``obj`` is not a valid event (None if it is): the fields a reader relies on, typed."""
    if not isinstance(obj, dict):
        return "an event must be a JSON object"
    for key in ("t_ns", "port", "kind"):
        if key not in obj:
            return f"event needs {key!r}"
    for key in ("port", "kind"):
        if obj[key] == "":
            return f"{key!r} must not be empty"
    required, checks = _KINDS.get(obj["kind"], ((), {})) if isinstance(obj["kind"], str) else ((), {})
    for key in required:
        if key not in obj:
            return f"{obj['kind']} event needs {key!r}"
    if obj["kind"] == "line" and any(key in obj for key in _LINE_SETTINGS):
        missing = [key for key in _LINE_SETTINGS if key not in obj]
        if missing:  # settings come as a whole; a line event without any is a state change (port closed)
            return f"line event with settings needs {missing[0]!r}"
    for table in (_BASE, checks):
        for key, check in table.items():
            if key in obj and not check(obj[key]):
                return f"{key!r} must be {check.__doc__}, got {_short(obj[key])}"
    return None


def header_error(obj: Any) -> str | None:
    """Why ``obj`` is not a trace header of this version (None if it is)."""
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        return f"not a {FORMAT} header"
    if not _is_int(obj.get("version")) or obj["version"] != VERSION:  # true == 1 in Python, not in JSON
        return f"trace version {_short(obj.get('version'))}, this reader knows {VERSION}"
    if "rig" in obj and not isinstance(obj["rig"], dict):  # a capture of real hardware may have no rig
        return "header 'rig' must be an object"
    if obj.get("seed") is not None and not _is_int(obj["seed"]):
        return "header 'seed' must be an integer or null"
    return None


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_event(obj: Any, lineno: int) -> dict[str, Any]:
    why = event_error(obj)
    if why is not None:
        raise TraceFormatError(f"line {lineno}: {why}")
    return obj  # type: ignore[no-any-return]


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def iter_lines(lines: Iterable[str]) -> Iterator[tuple[int, dict[str, Any] | None]]:
    """Yield (line number, parsed object); None marks a torn final line."""
    pending: tuple[int, str] | None = None
    for lineno, line in enumerate(lines, 1):
        if pending is not None:
            raise TraceFormatError(f"line {pending[0]}: not valid JSON")
        if not line.strip():
            continue
        try:
            obj = json.loads(line, parse_constant=_refuse_constant)
        except json.JSONDecodeError:
            if line.endswith("\n"):
                raise TraceFormatError(f"line {lineno}: not valid JSON") from None
            pending = (lineno, line)
            continue
        except (ValueError, RecursionError) as exc:  # NaN/Infinity, a 5000-digit integer, nesting too deep
            raise TraceFormatError(f"line {lineno}: not valid trace JSON ({type(exc).__name__}: {exc})"[:200]) from None
        yield lineno, obj
    if pending is not None:
        yield pending[0], None


def read_trace(source: str | os.PathLike[str] | IO[str]) -> TraceFile:
    """Read a whole trace, checking the header and every event's required fields."""
    if isinstance(source, (str, os.PathLike)):
        try:
            text = Path(source).read_text(encoding="ascii")
        except UnicodeDecodeError as exc:
            raise TraceFormatError(f"{source}: not an ASCII JSON Lines trace ({exc})") from None
        stream: IO[str] = io.StringIO(text)
    else:
        stream = source
    header: dict[str, Any] | None = None
    events: list[dict[str, Any]] = []
    torn = False
    for lineno, obj in iter_lines(stream):
        if obj is None:
            torn = True
            break
        if header is None:
            why = header_error(obj)
            if why is not None:
                raise TraceFormatError(f"line {lineno}: {why}")
            header = obj
            continue
        events.append(_check_event(obj, lineno))
    if header is None:
        raise TraceFormatError("empty trace: no header line")
    return TraceFile(header, events, torn)
