"""A tape of everything the mapper asked of the world in one run, and its replay.

bench/bench_ceiling.py's instrument. The mapper (mapper/mission.py `run_mission`) reaches the
world only through the objects it is handed: the four host ports (``srf02``, ``tic``: pyserial
ports; ``smbus``: an smbus2-like bus; ``spi``: a spidev-like device), the clock it waits on,
the operator who moves the robot and the observer who sees each stop. `Recorder` wraps each
of them and writes every method call (arguments, the value returned or the exception
raised), attribute read and attribute write onto one `Tape`, in the order they happen.

Two replays of a tape, both without a device, a line model or a clock behind them:

- `checked_objects`: every access must be the tape's next entry (the same object, kind, name
  and arguments; anything else raises `Divergence`), and it returns what was recorded. This
  proves a replayed run is the recorded run, call for call.
- `fast_objects`: what costs the least Python allows. Each method hands out the values it
  returned, in order, through a built-in where one fits (an iterator's ``__next__``,
  ``partial(next, it)``; ``set().discard`` for one that only ever returned None: see
  `_method`), each attribute read a property over its values; no argument is looked at. The
  same values in the same order per method, which the checked replay proves is enough: a run
  that makes the recorded calls in the recorded order gets the recorded values.

Values are stored as JSON (`encode`/`decode`: bytes, bytearrays, tuples and dicts tagged so
they come back as the same type); nothing here unpickles or evaluates anything. Only the standard
library is imported, so a replay process imports the mapper and what it needs, not the
emulators.
"""

from __future__ import annotations

import builtins
import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

CALL, GET, SET = "call", "get", "set"
OBJECTS = ("srf02", "tic", "smbus", "spi", "clock", "operator", "observer")
PORTS = ("srf02", "tic", "smbus", "spi")


class Divergence(AssertionError):
    """The replayed run asked for something other than the tape's next entry."""


def encode(value: Any) -> Any:
    """``value`` as JSON data that `decode` turns back into an equal value of the same type."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, float):
        return float(value)
    if isinstance(value, int):
        return int(value)  # an IntEnum member or an int subclass: its value
    if isinstance(value, bytes):
        return {"b": value.hex()}
    if isinstance(value, bytearray):
        return {"ba": bytes(value).hex()}
    if isinstance(value, tuple):
        return {"t": [encode(v) for v in value]}
    if isinstance(value, list):
        return [encode(v) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"d": {k: encode(v) for k, v in value.items()}}
    raise TypeError(f"the tape cannot hold a {type(value).__name__} ({value!r})")


def decode(data: Any) -> Any:
    if isinstance(data, list):
        return [decode(v) for v in data]
    if isinstance(data, dict):
        if "b" in data:
            return bytes.fromhex(data["b"])
        if "ba" in data:
            return bytearray.fromhex(data["ba"])
        if "d" in data:
            return {k: decode(v) for k, v in data["d"].items()}
        return tuple(decode(v) for v in data["t"])
    return data


class Tape:
    """The entries of one run, in order: ``[object, kind, name, args, outcome]`` with ``args``
    the encoded positional and keyword arguments (a SET's: the value written; a GET's: None)
    and ``outcome`` ``["ret", encoded value]`` or ``["raise", exception type name, message]``."""

    def __init__(self, entries: list[list[Any]] | None = None) -> None:
        self.entries: list[list[Any]] = [] if entries is None else entries

    def add(self, obj: str, kind: str, name: str, args: Any, outcome: list[Any]) -> None:
        self.entries.append([obj, kind, name, args, outcome])

    def streams(self) -> dict[str, dict[str, Any]]:
        """Per object: its methods' and attributes' values in order, what the fast replay needs
        (``{obj: {"call": {name: [values]}, "get": {name: [values]}, "set": [names],
        "missing": [names]}}``; a call that raised is kept as its outcome, tagged)."""
        out: dict[str, dict[str, Any]] = {o: {CALL: {}, GET: {}, SET: [], "missing": []} for o in OBJECTS}
        for obj, kind, name, _args, outcome in self.entries:
            s = out[obj]
            if kind == SET:
                if name not in s[SET]:
                    s[SET].append(name)
            elif kind == GET and outcome[0] == "raise":
                if name not in s["missing"]:
                    s["missing"].append(name)
            else:
                s[kind].setdefault(name, []).append(outcome[1] if outcome[0] == "ret" else {"raise": outcome[1:]})
        return out

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.entries, separators=(",", ":")))

    @classmethod
    def load(cls, path: Path) -> Tape:
        return cls(json.loads(path.read_text()))


def _call_args(args: tuple[Any, ...], kwargs: dict[str, Any]) -> list[Any]:
    return [encode(list(args)), sorted((k, encode(v)) for k, v in kwargs.items())]


def _exception(kind: str, message: str) -> BaseException:
    """An exception the tape names: a built-in type (the ports' own raise OSError and the like)."""
    exc_type = getattr(builtins, kind, None)
    if not (isinstance(exc_type, type) and issubclass(exc_type, BaseException)):
        raise TypeError(f"the tape replays built-in exceptions only, not {kind}")
    return exc_type(message)


class Recorder:
    """``target`` seen through a recorder: every call, attribute read and write on it goes
    onto ``tape`` under ``name`` with what it returned or raised (so the tape is complete
    only if the mapper reaches the world through these objects alone)."""

    __slots__ = ("_rec_name", "_rec_tape", "_rec_target")

    def __init__(self, target: Any, name: str, tape: Tape) -> None:
        object.__setattr__(self, "_rec_target", target)
        object.__setattr__(self, "_rec_name", name)
        object.__setattr__(self, "_rec_tape", tape)

    def __getattr__(self, attr: str) -> Any:
        target, name, tape = self._rec_target, self._rec_name, self._rec_tape
        try:
            value = getattr(target, attr)
        except AttributeError as exc:
            tape.add(name, GET, attr, None, ["raise", "AttributeError", str(exc)])
            raise
        if not callable(value):
            tape.add(name, GET, attr, None, ["ret", encode(value)])
            return value

        def call(*args: Any, **kwargs: Any) -> Any:
            entry = _call_args(args, kwargs)
            try:
                result = value(*args, **kwargs)
            except Exception as exc:
                tape.add(name, CALL, attr, entry, ["raise", type(exc).__name__, str(exc)])
                raise
            tape.add(name, CALL, attr, entry, ["ret", encode(result)])
            return result

        return call

    def __setattr__(self, attr: str, value: Any) -> None:
        self._rec_tape.add(self._rec_name, SET, attr, encode(value), ["ret", None])
        setattr(self._rec_target, attr, value)


class Ports:
    """The ports a mission is handed (mapper.mission.HostPorts): the four named ones, no robot link."""

    def __init__(self, objects: dict[str, Any]) -> None:
        self.srf02, self.tic, self.smbus, self.spi = (objects[p] for p in PORTS)


def recorders(tape: Tape, **targets: Any) -> dict[str, Recorder]:
    return {name: Recorder(target, name, tape) for name, target in targets.items()}


# -- the checked replay ------------------------------------------------------------------------


class _Cursor:
    """The tape's position, shared by every checked object of one replay."""

    def __init__(self, tape: Tape) -> None:
        self.entries = tape.entries
        self.i = 0

    def take(self, obj: str, kind: str, name: str, args: Any) -> Any:
        """The next entry's outcome if it is this access; `Divergence` otherwise."""
        if self.i >= len(self.entries):
            raise Divergence(f"entry {self.i}: {obj}.{name} ({kind}) after the tape's end")
        want = self.entries[self.i]
        got = [obj, kind, name, args]
        if want[:4] != got:
            raise Divergence(f"entry {self.i}: recorded {want[:4]!r}, replayed {got!r}")
        self.i += 1
        outcome = want[4]
        if outcome[0] == "raise":
            raise _exception(outcome[1], outcome[2])
        return decode(outcome[1])

    def finished(self) -> None:
        if self.i != len(self.entries):
            raise Divergence(f"the replay made {self.i} of the tape's {len(self.entries)} entries")


class _Checked:
    __slots__ = ("_chk_cursor", "_chk_data", "_chk_methods", "_chk_name")

    def __init__(self, name: str, cursor: _Cursor, methods: set[str], data: set[str]) -> None:
        object.__setattr__(self, "_chk_name", name)
        object.__setattr__(self, "_chk_cursor", cursor)
        object.__setattr__(self, "_chk_methods", methods)
        object.__setattr__(self, "_chk_data", data)

    def __getattr__(self, attr: str) -> Any:
        name, cursor = self._chk_name, self._chk_cursor
        if attr in self._chk_methods:
            return lambda *args, **kwargs: cursor.take(name, CALL, attr, _call_args(args, kwargs))
        if attr in self._chk_data:  # read (or recorded as missing: the take raises AttributeError)
            return cursor.take(name, GET, attr, None)
        raise Divergence(f"entry {cursor.i}: {name}.{attr} was never asked for in the recorded run")

    def __setattr__(self, attr: str, value: Any) -> None:
        self._chk_cursor.take(self._chk_name, SET, attr, encode(value))


def checked_objects(tape: Tape) -> tuple[dict[str, Any], Callable[[], None]]:
    """Objects that replay ``tape`` entry by entry, checking each access, and a function that
    raises `Divergence` unless the whole tape was replayed."""
    cursor = _Cursor(tape)
    methods: dict[str, set[str]] = {o: set() for o in OBJECTS}
    data: dict[str, set[str]] = {o: set() for o in OBJECTS}
    for obj, kind, name, _args, _outcome in tape.entries:
        (methods if kind == CALL else data)[obj].add(name)
    objects = {o: _Checked(o, cursor, methods[o], data[o]) for o in OBJECTS}
    return objects, cursor.finished


# -- the fast replay ---------------------------------------------------------------------------


def _returns_none(*args: Any, **kwargs: Any) -> None:
    return None


def _raising(values: list[Any]) -> Callable[..., Any]:
    """A method whose recorded calls raised now and then (not in the default run)."""
    it = iter(values)

    def call(*args: Any, **kwargs: Any) -> Any:
        v = next(it)
        if isinstance(v, dict) and "raise" in v:
            raise _exception(*v["raise"])
        return v

    return call


def _method(values: list[Any], arity: int | None) -> Callable[..., Any]:
    """The cheapest callable that gives ``values`` in order to calls of ``arity`` positional
    arguments (None: varying, or keywords). Built-ins where one fits, as a Python function
    costs about 60-110 ns a call here and these are called 300 k times a default run:

    - always None, one argument (``clock.sleep_ns``): an empty set's ``discard``;
    - values, no argument (``clock.now_ns``): the iterator's ``__next__``;
    - values, one argument (``spi.xfer2``, ``port.read``): ``partial(next, it)``, that is
      ``next(it, arg)``, which would return the argument once the values ran out; a run the
      checked replay proved the recorded one never asks for more than there are."""
    if any(isinstance(v, dict) and "raise" in v for v in values):
        return _raising(values)
    if all(v is None for v in values):
        return set().discard if arity == 1 else _returns_none
    it = iter(values)
    if arity == 0:
        return it.__next__
    if arity == 1:
        return functools.partial(next, it)
    nxt = it.__next__
    return lambda *args, **kwargs: nxt()


def fast_objects(streams: dict[str, dict[str, Any]], arities: dict[str, dict[str, int | None]]) -> dict[str, Any]:
    """Objects that hand out ``streams``' values (`Tape.streams`, values decoded) in order,
    checking nothing. ``arities``: per object and method, how many positional arguments its
    calls always had (None: not always the same, or keywords)."""
    objects: dict[str, Any] = {}
    for obj, s in streams.items():
        ns: dict[str, Any] = {}
        for attr, values in s[GET].items():
            nxt = iter(values).__next__
            ns[attr] = property(lambda self, nxt=nxt: nxt(), lambda self, v: None)
        for attr in s[SET]:
            ns.setdefault(attr, property(lambda self: None, lambda self, v: None))
        cls = type(f"Replay_{obj}", (), ns)
        inst = cls()
        for attr, values in s[CALL].items():
            inst.__dict__[attr] = _method(values, arities[obj][attr])
        objects[obj] = inst
    return objects


def save_streams(tape: Tape, path: Path) -> None:
    """What the fast replay needs, smaller than the tape: each stream's distinct values once
    and the sequence of their indices, and each method's arity (see `fast_objects`)."""
    packed: dict[str, Any] = {}
    arity: dict[str, dict[str, int | None]] = {o: {} for o in OBJECTS}
    for obj, kind, name, args, _outcome in tape.entries:
        if kind == CALL:
            n = None if args[1] else len(args[0])
            arity[obj][name] = n if arity[obj].get(name, n) == n else None
    for obj, s in tape.streams().items():
        packed[obj] = {"set": s[SET], "missing": s["missing"]}
        for kind in (CALL, GET):
            packed[obj][kind] = {name: _pack(values) for name, values in s[kind].items()}
    path.write_text(json.dumps({"streams": packed, "arity": arity}, separators=(",", ":")))


def _pack(values: list[Any]) -> dict[str, Any]:
    table: list[Any] = []
    index: dict[str, int] = {}
    seq = []
    for v in values:
        key = json.dumps(v)
        if key not in index:
            index[key] = len(table)
            table.append(v)
        seq.append(index[key])
    return {"table": table, "seq": seq}


def load_streams(path: Path) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, int | None]]]:
    """`save_streams`'s file: (streams with the values decoded and in order, the arities)."""
    data = json.loads(path.read_text())
    streams: dict[str, dict[str, Any]] = {}
    for obj, s in data["streams"].items():
        out: dict[str, Any] = {"set": s["set"], "missing": s["missing"]}
        for kind in (CALL, GET):
            out[kind] = {}
            for name, packed in s[kind].items():
                table = [decode(v) for v in packed["table"]]
                out[kind][name] = [table[i] for i in packed["seq"]]
        streams[obj] = out
    return streams, data["arity"]
