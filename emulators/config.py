"""One typed configuration per file kind, validated in one place.

The file kinds: scenarios (`emulators.world.scenario`), bench files (`emulators.bench`),
fault plans (`emulators.faults`) and the rig options they feed (`emulators.rig`). Each is a
`msgspec.Struct` model below: types, defaults, bounds, unknown keys refused. Every problem
is a `ConfigError` (one subclass per file kind) whose message reads
``file.toml:42: stops[3].x_cm: must be a number between -100000 and 100000, got "abc"``
and whose ``source``, ``line``, ``path`` and ``reason`` say the same in parts.

Reading a TOML text (`read_toml`) is bounded before tomllib sees it:

- a file over `MAX_FILE_BYTES` (1 MiB) is refused before it is read;
- one linear scan (`scan`) finds the line of every key path and refuses arrays / inline
  tables nested deeper than `MAX_NESTING`, dotted keys of more parts than that, and bare
  values (numbers, dates) longer than `MAX_SCALAR_CHARS` (tomllib would choke on a
  5,000-digit integer with a ValueError that names no line);
- then tomllib parses; numbers are bounded by the models (no OverflowError: a 400-digit
  integer or ``1e308`` where an integer is due is a range error naming the field).

Long lines are harmless (the scan is linear), so lines have no limit of their own.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

MAX_FILE_BYTES = 1 << 20  # 1 MiB: far past any hand-written config (the arena is 5 KiB)
MAX_NESTING = 32  # arrays / inline tables inside each other; parts of one dotted key
MAX_SCALAR_CHARS = 1000  # one bare value (a number, a date)
INT64_MAX = 2**63 - 1

# ---------------------------------------------------------------- errors


class ConfigError(ValueError):
    """A configuration that cannot be used: ``source`` (file), ``line`` (1-based, when it can
    be found), ``path`` (the field, ``stops[3].x_cm``) and ``reason``."""

    def __init__(
        self, reason: str, *, source: str | None = None, path: str | None = None, line: int | None = None
    ) -> None:
        self.source, self.path, self.line, self.reason = source, path, line, reason
        parts = []
        if source is not None:
            parts.append(source + (f":{line}" if line else ""))
        if path:
            parts.append(path)
        parts.append(reason)
        super().__init__(": ".join(parts))


class ScenarioError(ConfigError):
    """A scenario file that cannot be used."""


class BenchError(ConfigError):
    """A bench file that cannot be used."""


class FaultPlanError(ConfigError):
    """A fault plan that cannot be honoured."""


class RigError(ConfigError):
    """A rig option that cannot be honoured."""


# ---------------------------------------------------------------- paths

Path_ = tuple[str | int, ...]
_BARE = re.compile(r"[A-Za-z0-9_-]+\Z")


def format_path(path: Path_) -> str:
    """``("stops", 3, "x_cm")`` -> ``stops[3].x_cm``; keys that are not bare are quoted."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            key = p if _BARE.match(p) else json.dumps(p)
            out += f".{key}" if out else key
    return out


def parse_path(text: str) -> Path_:
    """The inverse of `format_path` for bare keys: ``faults.srf02.schedule[0]``."""
    out: list[str | int] = []
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", text):
        out.append(int(index) if index else name)
    return tuple(out)


# ---------------------------------------------------------------- the key -> line scan


class _Malformed(Exception):
    """Not TOML; tomllib will say where."""


_DATE = re.compile(r"\d{4}-\d{2}-\d{2}\Z")
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\", "e": "\x1b"}


class _Scanner:
    """A TOML-aware scan in one pass (linear in the text): records the first line of every
    key path and array element, and enforces the nesting and value-length limits."""

    def __init__(self, text: str, fail) -> None:
        self.s, self.n, self.i = text, len(text), 0
        self.fail = fail
        self.newlines = [m.start() for m in re.finditer("\n", text)]
        self.lines: dict[Path_, int] = {}
        self.aot: dict[Path_, int] = {}  # array-of-tables path -> tables so far

    def line_at(self, pos: int) -> int:
        return bisect.bisect_left(self.newlines, pos) + 1

    def note(self, path: Path_, pos: int) -> None:
        self.lines.setdefault(path, self.line_at(pos))

    # -- lexing
    def ws(self) -> None:
        s, i, n = self.s, self.i, self.n
        while i < n and s[i] in " \t":
            i += 1
        self.i = i

    def ws_nl(self) -> None:
        """Whitespace, newlines and comments."""
        s, n = self.s, self.n
        while self.i < n:
            c = s[self.i]
            if c in " \t\r\n":
                self.i += 1
            elif c == "#":
                j = s.find("\n", self.i)
                self.i = n if j < 0 else j
            else:
                return

    def end_of_line(self) -> None:
        self.ws()
        if self.i < self.n and self.s[self.i] == "#":
            j = self.s.find("\n", self.i)
            self.i = self.n if j < 0 else j
        if self.i < self.n and self.s[self.i] not in "\r\n":
            raise _Malformed

    def basic_string(self, multi: bool) -> str:
        """From after the opening quote(s) past the closing one(s); the decoded value."""
        s, n = self.s, self.n
        i, out, start = self.i, [], self.i
        while True:
            if i >= n:
                raise _Malformed
            c = s[i]
            if c == "\\":
                out.append(s[start:i])
                nxt = s[i + 1 : i + 2]
                if nxt in _ESCAPES:
                    out.append(_ESCAPES[nxt])
                    i += 2
                elif nxt in ("u", "U"):
                    width = 4 if nxt == "u" else 8
                    try:
                        out.append(chr(int(s[i + 2 : i + 2 + width], 16)))
                    except ValueError:
                        raise _Malformed from None
                    i += 2 + width
                elif multi and nxt in " \t\r\n":  # line-ending backslash: trims up to the next text
                    j = i + 1
                    while j < n and s[j] in " \t\r\n":
                        j += 1
                    i = j
                else:
                    raise _Malformed
                start = i
            elif c == '"' and (not multi or s.startswith('"""', i)):
                if not multi:
                    out.append(s[start:i])
                    self.i = i + 1
                    return "".join(out)
                extra = 0
                while extra < 2 and s.startswith('"', i + 3 + extra):
                    extra += 1
                out.append(s[start : i + extra])
                self.i = i + 3 + extra
                return "".join(out)
            elif c == "\n" and not multi:
                raise _Malformed
            else:
                i += 1

    def literal_string(self, multi: bool) -> str:
        s = self.s
        if multi:
            j = s.find("'''", self.i)
            if j < 0:
                raise _Malformed
            extra = 0
            while extra < 2 and s.startswith("'", j + 3 + extra):
                extra += 1
            value, self.i = s[self.i : j + extra], j + 3 + extra
            return value
        j = s.find("'", self.i)
        k = s.find("\n", self.i)
        if j < 0 or 0 <= k < j:
            raise _Malformed
        value, self.i = s[self.i : j], j + 1
        return value

    def key(self) -> list[str]:
        parts: list[str] = []
        s = self.s
        while True:
            self.ws()
            if self.i >= self.n:
                raise _Malformed
            c = s[self.i]
            if c == '"':
                self.i += 1
                parts.append(self.basic_string(False))
            elif c == "'":
                self.i += 1
                parts.append(self.literal_string(False))
            else:
                m = _BARE_AT.match(s, self.i)
                if not m:
                    raise _Malformed
                parts.append(m.group())
                self.i = m.end()
            if len(parts) > MAX_NESTING:
                raise self.fail(self.line_at(self.i), f"a dotted key of more than {MAX_NESTING} parts")
            self.ws()
            if self.i < self.n and s[self.i] == ".":
                self.i += 1
                continue
            return parts

    # -- values
    def value(self, path: Path_, depth: int) -> None:
        s = self.s
        if self.i >= self.n:
            raise _Malformed
        c = s[self.i]
        if c == '"':
            multi = s.startswith('"""', self.i)
            self.i += 3 if multi else 1
            self.basic_string(multi)
        elif c == "'":
            multi = s.startswith("'''", self.i)
            self.i += 3 if multi else 1
            self.literal_string(multi)
        elif c in "[{":
            if depth >= MAX_NESTING:
                raise self.fail(self.line_at(self.i), f"arrays and inline tables nested more than {MAX_NESTING} deep")
            self.i += 1
            (self.array if c == "[" else self.inline_table)(path, depth + 1)
        else:
            start, i, n = self.i, self.i, self.n
            while True:
                while i < n and s[i] not in " \t\r\n,]}#":
                    i += 1
                # a date-time may have a space between date and time
                if i + 1 < n and s[i] == " " and s[i + 1].isdigit() and _DATE.match(s, start, i):
                    i += 1
                    continue
                break
            if i == start:
                raise _Malformed
            if i - start > MAX_SCALAR_CHARS:
                raise self.fail(
                    self.line_at(start),
                    f"a value of {i - start} characters (at most {MAX_SCALAR_CHARS}; no number needs that many digits)",
                    path,
                )
            self.i = i

    def array(self, path: Path_, depth: int) -> None:
        index = 0
        while True:
            self.ws_nl()
            if self.i < self.n and self.s[self.i] == "]":
                self.i += 1
                return
            self.note(path + (index,), self.i)
            self.value(path + (index,), depth)
            index += 1
            if self.closed_after_item("]"):
                return

    def inline_table(self, path: Path_, depth: int) -> None:
        self.ws_nl()
        if self.i < self.n and self.s[self.i] == "}":
            self.i += 1
            return
        while True:
            self.ws_nl()
            start = self.i
            parts = self.key()
            for k in range(1, len(parts) + 1):
                self.note(path + tuple(parts[:k]), start)
            self.expect("=")
            self.ws()
            self.value(path + tuple(parts), depth)
            if self.closed_after_item("}"):
                return

    def closed_after_item(self, close: str) -> bool:
        """After an array element or inline-table entry: past a ``,`` (False) or ``close`` (True)."""
        self.ws_nl()
        c = self.s[self.i] if self.i < self.n else ""
        if c not in (",", close):
            raise _Malformed
        self.i += 1
        return c == close

    def expect(self, text: str) -> None:
        self.ws()
        if not self.s.startswith(text, self.i):
            raise _Malformed
        self.i += len(text)

    # -- the document
    def document(self) -> None:
        table: Path_ = ()
        s = self.s
        while True:
            self.ws_nl()
            if self.i >= self.n:
                return
            start = self.i
            if s[self.i] == "[":
                many = s.startswith("[[", self.i)
                self.i += 2 if many else 1
                parts = self.key()
                self.expect("]]" if many else "]")
                self.end_of_line()
                path: Path_ = ()
                for p in parts[:-1]:
                    path += (p,)
                    self.note(path, start)
                    if path in self.aot:
                        path += (self.aot[path] - 1,)
                path += (parts[-1],)
                self.note(path, start)
                if many:
                    count = self.aot.get(path, 0)
                    self.aot[path] = count + 1
                    path += (count,)
                    self.note(path, start)
                table = path
            else:
                parts = self.key()
                for k in range(1, len(parts) + 1):
                    self.note(table + tuple(parts[:k]), start)
                self.expect("=")
                self.ws()
                self.value(table + tuple(parts), 0)
                self.end_of_line()


_BARE_AT = re.compile(r"[A-Za-z0-9_-]+")


@dataclass
class Located:
    """Where each key path of a TOML text is: ``lines[("stops", 3, "x_cm")] == 42``.
    ``complete`` is False when the scan stopped at text it could not read (not TOML)."""

    lines: dict[Path_, int] = field(default_factory=dict)
    complete: bool = True

    def line_of(self, path: Path_) -> int | None:
        """The line of ``path``, or of its nearest parent that was written down."""
        for k in range(len(path), 0, -1):
            line = self.lines.get(path[:k])
            if line is not None:
                return line
        return None


def scan(text: str, fail=None) -> Located:
    """Locate every key path of a TOML text in one linear pass (see `_Scanner`).

    ``fail(line, reason, path=None)`` makes the exception raised for a limit (nesting,
    value length); by default a `ConfigError`."""
    if fail is None:

        def fail(line: int, reason: str, path: Path_ | None = None) -> ConfigError:
            return ConfigError(reason, line=line, path=format_path(path) if path else None)

    scanner = _Scanner(text, fail)
    try:
        scanner.document()
    except _Malformed:
        return Located(scanner.lines, complete=False)
    return Located(scanner.lines)


# ---------------------------------------------------------------- documents


@dataclass
class Document:
    """A parsed config (``data``) with where it came from, to raise located errors."""

    data: Any
    source: str | None
    error: type[ConfigError]
    where: Located = field(default_factory=Located)

    def fail(self, path: Path_ | str, reason: str) -> ConfigError:
        if isinstance(path, str):
            path = parse_path(path)
        return self.error(reason, source=self.source, path=format_path(path) or None, line=self.where.line_of(path))

    def convert(self, model: Any, value: Any = ..., path: Path_ = ()) -> Any:
        """``value`` (default: the whole document) as a ``model``; errors name the field."""
        return convert(model, self.data if value is ... else value, self, path)


def from_mapping(data: Any, source: str | None, error: type[ConfigError]) -> Document:
    """A `Document` for a config given as Python values (no text, so no lines)."""
    return Document(data, source, error)


def read_toml(text: str, source: str, error: type[ConfigError]) -> Document:
    """Parse a TOML config text within the bounds (module docstring)."""
    if len(text) > MAX_FILE_BYTES:
        raise error(f"{len(text)} characters: a config file may have at most {MAX_FILE_BYTES} bytes", source=source)

    def fail(line: int, reason: str, path: Path_ | None = None) -> ConfigError:
        return error(reason, source=source, line=line, path=format_path(path) if path else None)

    where = scan(text, fail)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        raise error(f"TOML syntax: {exc}", source=source, line=int(m.group(1)) if m else None) from None
    except (ValueError, RecursionError) as exc:  # a safety net: the scan refuses these first
        raise error(f"cannot be read: {exc}", source=source) from None
    return Document(data, source, error, where)


def read_file(path: str | os.PathLike[str], error: type[ConfigError], *, source: str | None = None) -> Document:
    """Read and parse a TOML config file, refusing one over `MAX_FILE_BYTES` before reading it."""
    p = Path(path)
    source = str(p) if source is None else source
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise error(f"{size} bytes: a config file may have at most {MAX_FILE_BYTES} bytes (1 MiB)", source=source)
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise error("no such file", source=source) from None
    except IsADirectoryError:
        raise error("is a directory, not a config file", source=source) from None
    except OSError as exc:
        raise error(f"cannot read: {exc.strerror or exc}", source=source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"a config file may have at most {MAX_FILE_BYTES} bytes (1 MiB)", source=source)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"not UTF-8 text ({exc.reason} at byte {exc.start})", source=source) from None
    return read_toml(text, source, error)


# ---------------------------------------------------------------- msgspec errors in words

_AT = re.compile(r"^(.*?)(?: - at `\$(.*)`)?$", re.S)
_STEP = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def convert(model: Any, value: Any, doc: Document, prefix: Path_ = ()) -> Any:
    """``value`` as a ``model`` (strict: no strings for numbers, no floats for integers)."""
    try:
        return msgspec.convert(value, model)
    except msgspec.ValidationError as exc:
        path, reason = _explain(str(exc), model, value)
        raise doc.fail(prefix + path, reason) from None


def _explain(message: str, model: Any, value: Any) -> tuple[Path_, str]:
    m = _AT.match(message)
    assert m is not None
    what, where = m.group(1), m.group(2) or ""
    path: Path_ = tuple(int(i) if i else k for k, i in _STEP.findall(where))
    info = _type_at(msgspec.inspect.type_info(model), path)
    got = _value_at(value, path)
    unknown = re.match(r"Object contains unknown field `(.*)`", what)
    if unknown:
        known = [f.encode_name for f in info.fields] if isinstance(info, msgspec.inspect.StructType) else []
        return path + (unknown.group(1),), f"unknown field (known: {', '.join(known)})"
    missing = re.match(r"Object missing required field `(.*)`", what)
    if missing:
        return path + (missing.group(1),), "required"
    want = describe(info)
    if isinstance(got, float) and not math.isfinite(got):
        want = want.replace("a number", "a finite number", 1)
    return path, f"must be {want}, got {show(got)}"


def _unwrap(t: Any) -> Any:
    while isinstance(t, msgspec.inspect.Metadata) and not (t.extra_json_schema or {}).get("description"):
        t = t.type
    return t


def _type_at(t: Any, path: Path_) -> Any:
    for step in path:
        t = _unwrap(t)
        if isinstance(t, msgspec.inspect.Metadata):
            t = _unwrap(t.type)
        if isinstance(t, msgspec.inspect.UnionType):
            want = (
                msgspec.inspect.StructType
                if isinstance(step, str)
                else (msgspec.inspect.ListType, msgspec.inspect.TupleType)
            )
            t = next((_unwrap(u) for u in t.types if isinstance(_strip(u), want)), None)
            t = _strip(t) if t is not None else None
        if isinstance(t, msgspec.inspect.StructType):
            t = next((f.type for f in t.fields if f.encode_name == step), None)
        elif isinstance(t, msgspec.inspect.ListType):
            t = t.item_type
        elif isinstance(t, msgspec.inspect.TupleType) and isinstance(step, int) and step < len(t.item_types):
            t = t.item_types[step]
        elif isinstance(t, msgspec.inspect.DictType):
            t = t.value_type
        else:
            return None
    return t


def _strip(t: Any) -> Any:
    while isinstance(t, msgspec.inspect.Metadata):
        t = t.type
    return t


def _value_at(value: Any, path: Path_) -> Any:
    for step in path:
        try:
            value = value[step]
        except (KeyError, IndexError, TypeError):
            return ...
    return value


def _num(x: Any) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return f"{x:g}" if isinstance(x, float) else str(x)


def _bounds(t: Any) -> str:
    lo = ("", None) if t.ge is None and t.gt is None else ((">=", t.ge) if t.ge is not None else (">", t.gt))
    hi = ("", None) if t.le is None and t.lt is None else (("<=", t.le) if t.le is not None else ("<", t.lt))
    if lo[0] == ">=" and hi[0] == "<=":
        return f" between {_num(lo[1])} and {_num(hi[1])}"
    parts = [f"{op} {_num(v)}" for op, v in (lo, hi) if op]
    return (" " + " and ".join(parts)) if parts else ""


def describe(t: Any) -> str:
    """What a value of msgspec type info ``t`` must be, in words."""
    i = msgspec.inspect
    if isinstance(t, i.Metadata):
        desc = (t.extra_json_schema or {}).get("description")
        return desc if desc else describe(t.type)
    if isinstance(t, i.IntType):
        return "an integer" + _bounds(t)
    if isinstance(t, i.FloatType):
        return "a number" + _bounds(t)
    if isinstance(t, i.BoolType):
        return "true or false"
    if isinstance(t, i.StrType):
        return "a string" + (f" of at most {t.max_length} characters" if t.max_length is not None else "")
    if isinstance(t, i.LiteralType):
        return "one of " + ", ".join(json.dumps(v) for v in t.values)
    if isinstance(t, i.ListType):
        size = ""
        if t.min_length is not None and t.max_length is not None:
            size = f"{t.min_length} to {t.max_length} "
        elif t.max_length is not None:
            size = f"at most {t.max_length} "
        return f"an array of {size}{_plural(describe(t.item_type))}"
    if isinstance(t, i.TupleType):
        return f"an array of {len(t.item_types)} items"
    if isinstance(t, (i.StructType, i.DictType)):
        return "a table"
    if isinstance(t, i.UnionType):
        return " or ".join(describe(u) for u in t.types if not isinstance(u, i.NoneType))
    return "a value"


def _plural(text: str) -> str:
    """``an integer between 0 and 15`` -> ``integers between 0 and 15``."""
    for article in ("an ", "a "):
        if text.startswith(article):
            head, _, rest = text[len(article) :].partition(" ")
            return f"{head}s {rest}".strip()
    return f"items: {text}"


def show(value: Any) -> str:
    """A value as the file would have it, short."""
    if value is ...:
        return "nothing"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        text = str(value) if abs(value) < 10**30 else f"an integer of {len(str(abs(value)))} digits"
        return text
    if isinstance(value, float):
        return (
            "nan"
            if math.isnan(value)
            else ("inf" if value == math.inf else "-inf" if value == -math.inf else repr(value))
        )
    if isinstance(value, str):
        text = json.dumps(value)
        return text if len(text) <= 60 else text[:57] + '..."'
    if isinstance(value, (list, tuple)):
        text = json.dumps(value, default=str) if len(value) <= 8 else ""
        return text if text and len(text) <= 60 else f"an array of {len(value)} items"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


# ---------------------------------------------------------------- the models


def _float(lo: float, hi: float, *, open_lo: bool = False) -> Any:
    return Annotated[float, msgspec.Meta(gt=lo, le=hi) if open_lo else msgspec.Meta(ge=lo, le=hi)]


def _int(lo: int, hi: int) -> Any:
    return Annotated[int, msgspec.Meta(ge=lo, le=hi)]


class _Model(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    pass


# --- scenario (docs/world.md) ---

COORD_LIMIT_CM = 100_000.0  # 1 km: anything beyond is a unit mistake
ANGLE_LIMIT_DEG = 360.0  # angles are given within one turn either way (-360..360)
SQUAL_MAX = 169
MAX_POINTS = 1000  # per polyline / polygon
MAX_SHAPES = 1000  # walls, obstacles, floor patches, zones: each
MAX_STOPS = 1000

Coord = _float(-COORD_LIMIT_CM, COORD_LIMIT_CM)
Angle = _float(-ANGLE_LIMIT_DEG, ANGLE_LIMIT_DEG)
MountOffset = _float(-500.0, 500.0)
Speed = _float(0.0, 1000.0, open_lo=True)
TurnRate = _float(0.0, 3600.0, open_lo=True)
Squal = _int(0, SQUAL_MAX)
Seed = _int(0, INT64_MAX)
Point = Annotated[
    tuple[Coord, Coord],
    msgspec.Meta(description=f"a point [x_cm, y_cm], each between {-COORD_LIMIT_CM:g} and {COORD_LIMIT_CM:g}"),
]
Points = Annotated[list[Point], msgspec.Meta(max_length=MAX_POINTS)]


class ShapeFile(_Model):
    points: Points
    closed: bool | None = None  # walls: false, obstacles: true
    name: str = ""


class FloorFile(_Model):
    points: Points
    squal: Squal = 100
    name: str = ""


class ZoneFile(_Model):
    offset_deg: _float(-180.0, 180.0)
    center: Point | None = None
    radius_cm: _float(0.0, COORD_LIMIT_CM, open_lo=True) | None = None
    points: Points | None = None
    name: str = ""


class ArenaFile(_Model):
    default_squal: Squal = 100


class MagneticFile(_Model):
    north_deg: Angle = 90.0
    disturbances: Annotated[list[ZoneFile], msgspec.Meta(max_length=MAX_SHAPES)] = []


class RobotFile(_Model):
    speed_cm_s: Speed = 20.0
    turn_rate_deg_s: TurnRate = 45.0
    radius_cm: _float(0.0, 500.0) = 15.0


class SonarMountFile(_Model):
    x_cm: MountOffset = 0.0
    y_cm: MountOffset = 0.0
    zero_deg: Angle = 0.0


class MouseMountFile(_Model):
    x_cm: MountOffset = 0.0
    y_cm: MountOffset = 0.0
    angle_deg: Angle = 0.0


class CompassMountFile(_Model):
    x_cm: MountOffset = 0.0
    y_cm: MountOffset = 0.0


class MountsFile(_Model):
    sonar: SonarMountFile = SonarMountFile()
    mouse: MouseMountFile = MouseMountFile()
    compass: CompassMountFile = CompassMountFile()


class SonarFile(_Model):
    cone_deg: _float(0.0, 90.0) = 27.0
    critical_deg: _float(0.0, 90.0) = 40.0
    rays: _int(1, 181) = 9
    noise_cm: _float(0.0, 100.0) = 1.0
    max_range_cm: _float(0.0, COORD_LIMIT_CM, open_lo=True) = 600.0
    corner_echoes: bool = True


class StopFile(_Model):
    x_cm: Coord
    y_cm: Coord
    heading_deg: Angle | None = None
    speed_cm_s: Speed | None = None
    turn_rate_deg_s: TurnRate | None = None
    name: str = ""


# [devices.NAME] in a scenario: the settings of the emulated part the world's robot carries
# (docs/world.md); each field is the device model's config field of the same name
# (CMPS03Config, SRF02Config, ADNS3080Config). The echo's noise is the world's ([sonar] noise_cm).
class Cmps03Options(_Model):
    noise_sigma_deg: _float(0.0, 180.0) | None = None
    deviation_deg: _float(0.0, 180.0) | None = None
    deviation_phase_deg: Angle | None = None
    calibrated_deviation_deg: _float(0.0, 180.0) | None = None
    calibration_tolerance_deg: _float(0.0, 45.0) | None = None


class Srf02Options(_Model):
    temperature_c: _float(-40.0, 85.0) | None = None
    busy: Literal["fixed", "echo"] | None = None


class Adns3080Options(_Model):
    min_squal: _int(0, 255) | None = None
    frame_rate_hz: _int(100, 10_000) | None = None


class DevicesFile(_Model):
    cmps03: Cmps03Options = Cmps03Options()
    srf02: Srf02Options = Srf02Options()
    adns3080: Adns3080Options = Adns3080Options()

    def config_fields(self) -> dict[str, dict[str, Any]]:
        """Per device the model config fields set (unset ones keep the model's default)."""
        out: dict[str, dict[str, Any]] = {}
        for device in self.__struct_fields__:
            opts = getattr(self, device)
            fields = {k: getattr(opts, k) for k in opts.__struct_fields__ if getattr(opts, k) is not None}
            if fields:
                out[device] = fields
        return out


class ScenarioFile(_Model):
    name: str | None = None
    description: str = ""
    seed: Seed = 0
    arena: ArenaFile = ArenaFile()
    walls: Annotated[list[ShapeFile], msgspec.Meta(max_length=MAX_SHAPES)] = []
    obstacles: Annotated[list[ShapeFile], msgspec.Meta(max_length=MAX_SHAPES)] = []
    floor: Annotated[list[FloorFile], msgspec.Meta(max_length=MAX_SHAPES)] = []
    magnetic: MagneticFile = MagneticFile()
    robot: RobotFile = RobotFile()
    mounts: MountsFile = MountsFile()
    sonar: SonarFile = SonarFile()
    devices: DevicesFile = DevicesFile()
    stops: Annotated[list[StopFile], msgspec.Meta(max_length=MAX_STOPS)] = []


# --- fault plans (docs/faults.md) ---

SERIAL_FAULTS = ("drop", "corrupt", "duplicate", "delay", "truncate", "noise", "reopen", "reset")
I2C_FAULTS = ("nak", "busy", "corrupt", "drop", "duplicate", "truncate", "reset")
SPI_FAULTS = ("busy", "corrupt", "drop", "duplicate", "truncate", "reset")
ALL_FAULTS = tuple(dict.fromkeys(SERIAL_FAULTS + I2C_FAULTS + SPI_FAULTS))
DEFAULT_DELAY_MS = 150.0  # longer than the drivers' 100 ms reply timeout: a late reply
DEFAULT_BUSY_MS = 150.0
DEFAULT_REOPEN_MS = 50.0  # a port closed and reopened: the line is dead this long
MAX_FAULT_MS = 3_600_000.0  # a delay or busy spell of at most an hour
MAX_AT_MS = 1e10  # a scheduled time within 115 days (and int64 nanoseconds)
Probability = _float(0.0, 1.0)
FaultMs = _float(0.0, MAX_FAULT_MS, open_lo=True)


class ScheduledFile(_Model):
    fault: Literal[ALL_FAULTS]
    at: _int(1, INT64_MAX) | None = None
    at_ms: _float(0.0, MAX_AT_MS) | None = None
    bit: _int(0, 7) | None = None
    keep: _int(0, 1_000_000) | None = None  # truncate: how many bytes of the reply get through


class FaultPlanFile(_Model):
    seed: _int(-INT64_MAX - 1, INT64_MAX) = 0
    drop: Probability | None = None
    corrupt: Probability | None = None
    duplicate: Probability | None = None
    delay: Probability | None = None
    nak: Probability | None = None
    busy: Probability | None = None
    truncate: Probability | None = None
    noise: Probability | None = None
    reopen: Probability | None = None
    reset: Probability | None = None
    delay_ms: FaultMs = DEFAULT_DELAY_MS
    busy_ms: FaultMs = DEFAULT_BUSY_MS
    reopen_ms: FaultMs = DEFAULT_REOPEN_MS
    schedule: Annotated[list[ScheduledFile], msgspec.Meta(max_length=100_000)] = []


# --- rig options (emulators/rig.py) ---

SerialAddress = _int(0, 15)
I2CAddress8 = Annotated[
    int, msgspec.Meta(ge=0xE0, le=0xFE, multiple_of=2, description="an even 8-bit I2C address 0xE0..0xFE")
]


class RigOptions(_Model):
    """What `build_rig` builds (its ``options``); a bench file fills one in."""

    # no serial address: no serial SRF02 and no "srf02" endpoint (a ranger wired for I2C mode)
    srf02_addresses: Annotated[list[SerialAddress], msgspec.Meta(max_length=16)] = msgspec.field(
        default_factory=lambda: [0]
    )
    srf02_i2c: I2CAddress8 | Annotated[list[I2CAddress8], msgspec.Meta(max_length=16)] = []
    srf02: dict[str, Any] = {}  # SRF02Config fields for every SRF02 (checked by SRF02Config)
    cmps03_config: dict[str, Any] = {}  # CMPS03Config fields (checked by CMPS03Config)
    adns3080_config: dict[str, Any] = {}  # ADNS3080Config fields (checked by ADNS3080Config)
    tic: bool = True
    cmps03: bool = True
    adns3080: bool = True
    tic_serial: bool = True
    drop_errors: bool = False
    faults: dict[str, Any] = {}  # target -> plan table or FaultPlan; checked by emulators.faults


# --- bench files (docs/shim.md) ---

AbsPath = Annotated[str, msgspec.Meta(pattern="^/", max_length=4096, description="an absolute path")]


class BenchSrf02(_Model):
    mode: Literal["serial", "i2c"] = "serial"
    addresses: Annotated[list[int], msgspec.Meta(min_length=1, max_length=16)] | None = None  # checked per mode
    i2c_busy: Literal["nak", "ack"] | None = None  # I2C while ranging: NAK the address (the part) or ACK and 0xFF
    busy: Literal["fixed", "echo"] | None = None  # ranging time: the fixed 65 ms window (the part) or echo-dependent
    version: _int(1, 254) | None = None  # software version (SRF02-DEC-10); `sonarhil selftest --write-bench` fills it
    busy_ms: _float(0.001, 70.0) | None = None  # every ranging this long (overrides busy; SRF02Config.busy_ns)


class BenchDevices(_Model):
    cmps03: bool = True
    tic: bool = True
    adns3080: bool = True


class BenchI2C(_Model):
    path: AbsPath = "/dev/i2c-1"
    bus_hz: _int(1_000, 5_000_000) | None = None


class BenchSpi(_Model):
    path: AbsPath = "/dev/spidev0.0"


class BenchFile(_Model):
    seed: Seed = 0
    target_cm: _float(0.0, 1e6) = 100.0  # 10 km: the SRF02 model's farthest echo
    timeout_ms: _int(1, 3_600_000) | None = None
    srf02: BenchSrf02 = BenchSrf02()
    devices: BenchDevices = BenchDevices()
    i2c: BenchI2C = BenchI2C()
    spi: BenchSpi = BenchSpi()
    faults: dict[str, Any] = {}  # target -> FaultPlanFile, converted per target (names in errors)
