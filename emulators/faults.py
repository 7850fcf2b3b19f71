"""Fault injection: wrappers around device models that break them on purpose, seeded.

The wrappers are sans-I/O models themselves (a `FaultySerial` is a `SerialModel`, a
`FaultyI2C` an `I2CModel`, a `FaultySpi` an `SPIModel`), so every port serves them
unchanged. Each injected fault is a ``fault`` `Note` (``injected: true``) in the wrapper's
``take_notes``, after the inner model's notes, so it reaches the trace next to the bytes it
changed. Same plan, same seed, same input: same faults.

Faults (docs/faults.md has the table with each kind's opportunity)
------------------------------------------------------------------
Serial (`FaultySerial`): ``drop``, ``corrupt``, ``duplicate`` (a reply byte), ``delay`` (a
whole reply held back ``delay_ms``), ``truncate`` (a reply cut short), ``noise`` (a byte the
device receives is garbled: line noise, a break, a framing error), ``reopen`` (the port is
closed and reopened: the line is dead for ``reopen_ms``), ``reset`` (a power glitch while a
byte arrives: the device is back in its power-up state, emulators/power_cycle.py).

I2C (`FaultyI2C`): ``nak`` (the address), ``busy`` (stuck for ``busy_ms``: reads answer
0xFF), ``corrupt`` (a read bit), ``duplicate`` (a read byte repeats the one before: the
pointer did not move), ``truncate`` (the device stops driving SDA: the rest reads 0xFF),
``drop`` (a write acknowledged but lost), ``reset`` (at an address phase).

SPI (`FaultySpi`): ``busy`` (MISO stuck high for ``busy_ms``), ``corrupt``, ``duplicate``,
``truncate`` (MISO bytes, as on I2C), ``drop`` (a transfer the device never sees, MISO
0xFF), ``reset`` (at a chip select).

A `FaultPlan` says which: per-opportunity probabilities, an explicit ``schedule`` (the
n-th opportunity, or the first at/after a time), and a ``seed``. A `FaultSchedule` is the
plans of a whole rig by target, the plain data a fuzz campaign draws, saves (JSON, or the
``[faults.<target>]`` TOML of a bench file) and replays. Parse a plan from a dict / TOML
table with `FaultPlan.from_dict`; bad input raises `FaultPlanError` naming the field. The
rig applies plans from its ``faults`` option (`apply_to_rig`).
"""

from __future__ import annotations

import dataclasses
import json
import random
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from emulators import config
from emulators.config import (
    ALL_FAULTS,
    DEFAULT_BUSY_MS,
    DEFAULT_DELAY_MS,
    DEFAULT_REOPEN_MS,
    I2C_FAULTS,
    SERIAL_FAULTS,
    SPI_FAULTS,
    FaultPlanError,
)
from emulators.devices.model import Emit, I2CModel, Note, SerialModel, SPIModel
from emulators.power_cycle import power_cycle

NS_PER_MS = 1_000_000
BYTE_FAULTS = ("drop", "corrupt", "duplicate")  # serial faults decided per reply byte, in this order
__all__ = [
    "ALL_FAULTS",
    "DEFAULT_BUSY_MS",
    "DEFAULT_DELAY_MS",
    "DEFAULT_REOPEN_MS",
    "I2C_FAULTS",
    "SERIAL_FAULTS",
    "SPI_FAULTS",
    "FaultPlan",
    "FaultPlanError",
    "FaultSchedule",
    "FaultyI2C",
    "FaultySerial",
    "FaultySpi",
    "Scheduled",
    "apply_to_rig",
    "injected_faults",
    "parse_plans",
    "plan_from",
    "plans_from",
    "plans_from_toml",
]


@dataclass(frozen=True)
class Scheduled:
    """One fault at a fixed opportunity: the ``at``-th (1-based), or the first at/after ``at_ns``."""

    fault: str
    at: int | None = None
    at_ns: int | None = None
    bit: int | None = None  # corrupt: which bit to flip (default: seeded)
    keep: int | None = None  # truncate: how many bytes get through (default: seeded, fewer than all)

    def as_dict(self) -> dict[str, Any]:
        fields = (
            ("fault", self.fault),
            ("at", self.at),
            ("at_ms", None if self.at_ns is None else self.at_ns / NS_PER_MS),
            ("bit", self.bit),
            ("keep", self.keep),
        )
        return {k: v for k, v in fields if v is not None}


@dataclass(frozen=True)
class FaultPlan:
    seed: int = 0
    rates: Mapping[str, float] = field(default_factory=dict)
    schedule: tuple[Scheduled, ...] = ()
    delay_ns: int = round(DEFAULT_DELAY_MS * NS_PER_MS)
    busy_ns: int = round(DEFAULT_BUSY_MS * NS_PER_MS)
    reopen_ns: int = round(DEFAULT_REOPEN_MS * NS_PER_MS)

    def rate(self, fault: str) -> float:
        return float(self.rates.get(fault, 0.0))

    def faults(self) -> set[str]:
        """Every fault this plan can inject."""
        return {f for f, p in self.rates.items() if p > 0} | {s.fault for s in self.schedule}

    def check_for(self, allowed: Iterable[str], what: str) -> FaultPlan:
        bad = sorted(self.faults() - set(allowed))
        if bad:
            raise FaultPlanError(f"fault(s) {bad} do not apply here; known: {list(allowed)}", path=what)
        return self

    @classmethod
    def from_dict(cls, table: FaultPlan | Mapping[str, Any], where: str = "faults") -> FaultPlan:
        """Parse ``{"seed": 1, "drop": 0.1, "delay_ms": 150, "schedule": [{"fault": "nak", "at": 3}]}``;
        ``where`` is the plan's field path in errors."""
        if isinstance(table, FaultPlan):
            return table
        return plan_from(config.from_mapping(table, None, FaultPlanError), table, config.parse_path(where))

    def as_dict(self) -> dict[str, Any]:
        """The plan as the table `from_dict` reads (for a trace header, a reproduction file)."""
        out: dict[str, Any] = {"seed": self.seed, **{f: p for f, p in self.rates.items() if p}}
        out["delay_ms"] = self.delay_ns / NS_PER_MS
        out["busy_ms"] = self.busy_ns / NS_PER_MS
        out["reopen_ms"] = self.reopen_ns / NS_PER_MS
        if self.schedule:
            out["schedule"] = [s.as_dict() for s in self.schedule]
        return out


@dataclass(frozen=True)
class FaultSchedule:
    """The fault plans of a rig by target (``{"srf02": FaultPlan, "cmps03": ...}``): plain data.

    This is what a fuzz campaign draws for each run and what a reproduction file holds.
    ``as_dict`` is the ``faults`` option of `emulators.rig.build_rig` (and `from_dict`
    reads it back); ``to_json`` / ``to_toml`` write it, the TOML being the ``[faults.<target>]``
    tables a bench file takes, so ``sonarhil exec --bench`` replays it by hand too. The
    wrappers apply it deterministically: entries by opportunity count or time, rates from
    each plan's seed.
    """

    plans: Mapping[str, FaultPlan] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, table: Mapping[str, Any]) -> FaultSchedule:
        return cls(parse_plans(table) if table else {})

    @classmethod
    def from_json(cls, text: str) -> FaultSchedule:
        try:
            table = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FaultPlanError(f"not JSON: {exc}", path="faults") from None
        return cls.from_dict(table)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {target: plan.as_dict() for target, plan in self.plans.items()}

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), sort_keys=True)

    def to_toml(self) -> str:
        """``[faults.<target>]`` tables (what `plans_from_toml` and a bench file read)."""
        out = []
        for target, table in self.as_dict().items():
            out.append(f"[faults.{_toml_key(target)}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
            out.append("")
        return "\n".join(out)

    def entries(self) -> list[tuple[str, Scheduled]]:
        """Every scheduled entry with its target, in target order."""
        return [(target, s) for target, plan in self.plans.items() for s in plan.schedule]

    def describe(self) -> str:
        """One line a person reads: ``srf02: duplicate at #3, corrupt at #10 bit 7; cmps03: nak at 2 ms``."""
        parts = []
        for target, plan in self.plans.items():
            items = [_describe_entry(s) for s in plan.schedule]
            items += [f"{f} p={p:g}" for f, p in plan.rates.items() if p]
            parts.append(f"{target}: {', '.join(items) or 'nothing'}")
        return "; ".join(parts) or "no faults"


def _describe_entry(s: Scheduled) -> str:
    where = f"#{s.at}" if s.at is not None else f"{(s.at_ns or 0) / NS_PER_MS:g} ms"
    extra = f" bit {s.bit}" if s.bit is not None else ""
    extra += f" keep {s.keep}" if s.keep is not None else ""
    return f"{s.fault} at {where}{extra}"


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return json.dumps(value)  # TOML's basic strings, integers and floats read the same
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def plan_from(doc: config.Document, table: Any, path: tuple) -> FaultPlan:
    """The plan at ``path`` of a config document (a bench file's ``faults.srf02``), checked by
    `emulators.config.FaultPlanFile`; errors are the document's (its file, the line)."""
    if isinstance(table, FaultPlan):
        return table
    f = doc.convert(config.FaultPlanFile, table, path)
    rates = {fault: p for fault in ALL_FAULTS if (p := getattr(f, fault)) is not None}
    schedule = []
    for i, e in enumerate(f.schedule):
        where = path + ("schedule", i)
        if (e.at is None) == (e.at_ms is None):
            raise doc.fail(where, "needs exactly one of 'at' (n-th opportunity) or 'at_ms' (time)")
        if e.bit is not None and e.fault != "corrupt":
            raise doc.fail(where + ("bit",), "only applies to 'corrupt'")
        if e.keep is not None and e.fault != "truncate":
            raise doc.fail(where + ("keep",), "only applies to 'truncate'")
        at_ns = None if e.at_ms is None else round(e.at_ms * NS_PER_MS)
        schedule.append(Scheduled(e.fault, e.at, at_ns, e.bit, e.keep))
    return FaultPlan(
        f.seed,
        rates,
        tuple(schedule),
        round(f.delay_ms * NS_PER_MS),
        round(f.busy_ms * NS_PER_MS),
        round(f.reopen_ms * NS_PER_MS),
    )


def plans_from_toml(text: str, source: str = "<fault plan>") -> dict[str, FaultPlan]:
    """``[faults.<target>]`` tables (or top-level ``[<target>]`` tables) of a TOML text."""
    doc = config.read_toml(text, source, FaultPlanError)
    if "faults" in doc.data:
        return plans_from(doc, doc.data["faults"], ("faults",))
    return plans_from(doc, doc.data, ())


def parse_plans(table: Mapping[str, Any]) -> dict[str, FaultPlan]:
    """``{target: plan table}`` -> ``{target: FaultPlan}``."""
    return plans_from(config.from_mapping(table, None, FaultPlanError), table, ("faults",))


def plans_from(doc: config.Document, table: Any, path: tuple) -> dict[str, FaultPlan]:
    """``{target: plan table}`` at ``path`` of a config document -> ``{target: FaultPlan}``."""
    if not isinstance(table, Mapping):
        raise doc.fail(path, f"must be a table of {{target: plan}}, got {config.show(table)}")
    return {str(name): plan_from(doc, plan, path + (str(name),)) for name, plan in table.items()}


class _Injector:
    """The decisions: one seeded RNG, opportunity counters, the schedule's unfired entries."""

    def __init__(self, plan: FaultPlan, target: str) -> None:
        self.plan = plan
        self.target = target
        self.rng = random.Random(f"sonarhil-faults:{plan.seed}:{target}")
        self.count: dict[str, int] = {}
        self.pending = list(plan.schedule)
        self.injected = 0

    def decide(self, fault: str, t_ns: int) -> Scheduled | None:
        """Count one opportunity for ``fault`` at ``t_ns``; the entry to fire, or None."""
        n = self.count[fault] = self.count.get(fault, 0) + 1
        hit = None
        for entry in self.pending:
            if entry.fault == fault and (entry.at == n or (entry.at_ns is not None and t_ns >= entry.at_ns)):
                hit = entry
                break
        if hit is not None:
            self.pending.remove(hit)
        p = self.plan.rate(fault)
        drawn = p > 0 and self.rng.random() < p  # drawn only when enabled: rate 0 touches no RNG
        if hit is None and drawn:
            hit = Scheduled(fault)
        return hit

    def postpone(self, entry: Scheduled) -> None:
        """A scheduled entry that could not apply: it fires at the next opportunity."""
        if entry.at is not None:
            self.pending.insert(0, dataclasses.replace(entry, at=self.count[entry.fault] + 1))
        elif entry.at_ns is not None:
            self.pending.insert(0, entry)

    def bit(self, entry: Scheduled) -> int:
        return entry.bit if entry.bit is not None else self.rng.randrange(8)

    def note(self, t_ns: int, fault: str, why: str, **fields: Any) -> Note:
        self.injected += 1
        return Note(t_ns, "fault", {"why": why, "fault": fault, "injected": True, "target": self.target, **fields})

    def keep(self, entry: Scheduled, length: int) -> int:
        """How many of ``length`` bytes a truncated reply keeps (always fewer than all)."""
        k = entry.keep if entry.keep is not None else self.rng.randrange(length)
        return min(k, length - 1)

    def noise(self, value: int) -> tuple[int, str]:
        """What a UART samples when noise hits a frame carrying ``value``: a break (0x00 with
        a framing error) one time in four, else a garbled byte (never ``value`` itself)."""
        if self.rng.randrange(4) == 0:
            return 0x00, "break (0x00, framing error)"
        return value ^ self.rng.randrange(1, 256), "framing error"


def _lost(value: int) -> dict[str, Any]:
    """The fields of a fault that kept a byte the host sent from the device: the trace's
    ``host>dev`` event shows it on the wire, this says the device never got it."""
    return {"dir": "host>dev", "value": value, "lost": True}


class _Wrapper:
    """What every fault wrapper shares: its plan (checked against the faults its bus can
    carry), the injector, the notes, the inner model's other attributes, and the faults on
    bytes a device drives back (I2C reads, SPI MISO): truncate, corrupt, duplicate."""

    ALLOWED: tuple[str, ...] = ()

    def __init__(self, inner: Any, plan: FaultPlan | Mapping[str, Any], target: str) -> None:
        self.inner = inner
        self.plan = FaultPlan.from_dict(plan, f"faults.{target}").check_for(self.ALLOWED, f"faults.{target}")
        self.target = target
        self._inj = _Injector(self.plan, target)
        self._notes: list[Note] = []
        self.busy_until_ns: int | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    @property
    def injected(self) -> int:
        return self._inj.injected

    def take_notes(self) -> list[Note]:
        notes, self._notes = self.inner.take_notes() + self._notes, []
        return notes

    def _read_faults(self, t_ns: int, data: bytes, what: str) -> bytes:
        out = bytearray(data)
        cut = self._inj.decide("truncate", t_ns) if data else None
        if cut is not None:
            keep = self._inj.keep(cut, len(data))
            out[keep:] = b"\xff" * (len(data) - keep)
            self._notes.append(
                self._inj.note(
                    t_ns,
                    "truncate",
                    f"{what} cut short after {keep} of {len(data)} bytes: the rest reads ff",
                    keep=keep,
                )
            )
        for i in range(len(out)):
            entry = self._inj.decide("corrupt", t_ns)
            if entry is not None:
                bit = self._inj.bit(entry)
                value = out[i]
                out[i] = value ^ (1 << bit)
                self._notes.append(
                    self._inj.note(
                        t_ns,
                        "corrupt",
                        f"{what} byte {i}: bit {bit} flipped ({value:02x} -> {out[i]:02x})",
                        byte=i,
                        bit=bit,
                    )
                )
            if i and self._inj.decide("duplicate", t_ns) is not None:
                self._notes.append(
                    self._inj.note(
                        t_ns, "duplicate", f"{what} byte {i} repeats byte {i - 1} ({out[i - 1]:02x})", byte=i
                    )
                )
                out[i] = out[i - 1]
        return bytes(out)


class FaultySerial(_Wrapper):
    """A `SerialModel` whose replies and received bytes pass through a `FaultPlan`.

    Other attributes are the inner model's. Held (delayed) replies are released through
    ``poll`` at their time, so ``next_deadline`` includes them. While the port is closed
    (``reopen``) nothing gets through either way and held replies are lost.
    """

    ALLOWED = SERIAL_FAULTS

    def __init__(self, inner: SerialModel, plan: FaultPlan | Mapping[str, Any], target: str = "serial") -> None:
        super().__init__(inner, plan, target)
        self._held: list[tuple[int, int, Emit]] = []  # (release t, seq, emit)
        self._seq = 0
        self.replies = 0  # Emits seen from the inner model; notes name theirs as ``reply_no``
        self.closed_until_ns: int | None = None  # reopen: the line is dead until then

    def _closed(self, t_ns: int) -> bool:
        return self.closed_until_ns is not None and t_ns < self.closed_until_ns

    def _note(self, t_ns: int, fault: str, why: str, **fields: Any) -> None:
        self._notes.append(self._inj.note(t_ns, fault, why, **fields))

    def _byte_faults(self, o: Emit, data: bytes, extra: dict[str, Any]) -> bytearray:
        out = bytearray()
        for i, value in enumerate(data):
            hits = [(f, e) for f in BYTE_FAULTS if (e := self._inj.decide(f, o.t_ns)) is not None]
            for _, later in hits[1:]:
                self._inj.postpone(later)  # one fault a byte; a scheduled loser fires on the next byte
            common = {"byte": i, "reply": o.data.hex(), **extra}
            for fault, entry in hits[:1]:
                if fault == "drop":
                    self._note(o.t_ns, "drop", f"reply byte {i} ({value:02x}) dropped", **common)
                elif fault == "corrupt":
                    bit = self._inj.bit(entry)
                    flipped = value ^ (1 << bit)
                    self._note(
                        o.t_ns,
                        "corrupt",
                        f"reply byte {i}: bit {bit} flipped ({value:02x} -> {flipped:02x})",
                        bit=bit,
                        **common,
                    )
                    out.append(flipped)
                else:
                    self._note(o.t_ns, "duplicate", f"reply byte {i} ({value:02x}) sent twice", **common)
                    out += bytes((value, value))
            if not hits:
                out.append(value)
        return out

    def _process(self, outputs: list[Emit]) -> list[Emit]:
        out: list[Emit] = []
        for o in outputs:
            self.replies += 1
            extra: dict[str, Any] = {"reply_no": self.replies}
            if hasattr(o, "driver"):
                extra["device"] = o.driver
            if self._closed(o.t_ns):
                self._note(o.t_ns, "reopen", "reply lost: the port is closed", reply=o.data.hex(), **extra)
                continue
            sent = o.data
            cut = self._inj.decide("truncate", o.t_ns) if o.data else None
            if cut is not None:
                keep = self._inj.keep(cut, len(o.data))
                sent = o.data[:keep]
                self._note(
                    o.t_ns,
                    "truncate",
                    f"reply cut short: {keep} of {len(o.data)} bytes sent",
                    keep=keep,
                    reply=o.data.hex(),
                    **extra,
                )
            emit = dataclasses.replace(o, data=bytes(self._byte_faults(o, sent, extra)))
            if self._inj.decide("delay", o.t_ns) is not None:
                release = o.t_ns + self.plan.delay_ns
                self._note(
                    o.t_ns,
                    "delay",
                    f"reply held back {self.plan.delay_ns / NS_PER_MS:g} ms",
                    delay_ns=self.plan.delay_ns,
                    reply=o.data.hex(),
                    **extra,
                )
                self._held.append((release, self._seq, dataclasses.replace(emit, t_ns=release)))
                self._seq += 1
            elif emit.data:
                out.append(emit)
        return out

    def _release(self, t_ns: int) -> list[Emit]:
        due = sorted(h for h in self._held if h[0] <= t_ns)
        self._held = [h for h in self._held if h[0] > t_ns]
        return [e for _, _, e in due if e.data]

    def _received(self, t_ns: int, data: bytes) -> bytes:
        """The bytes that reach the device's UART: reopen, reset and noise, per received byte."""
        kept = bytearray()
        for value in data:
            if self._closed(t_ns):
                self._note(t_ns, "reopen", f"received byte {value:02x} lost: the port is closed", **_lost(value))
                continue
            if self._inj.decide("reopen", t_ns) is not None:
                self.closed_until_ns = t_ns + self.plan.reopen_ns
                self._held.clear()
                self._note(
                    t_ns,
                    "reopen",
                    f"port closed and reopened: the line is dead for {self.plan.reopen_ns / NS_PER_MS:g} ms",
                    until_ns=self.closed_until_ns,
                    **_lost(value),
                )
                continue
            if self._inj.decide("reset", t_ns) is not None:
                names = power_cycle(self.inner, t_ns)
                self._held.clear()
                self._note(
                    t_ns,
                    "reset",
                    f"power glitch while byte {value:02x} arrived: {', '.join(names)} back to power-up state",
                    **_lost(value),
                )
                continue
            if self._inj.decide("noise", t_ns) is not None:
                got, what = self._inj.noise(value)
                self._note(
                    t_ns,
                    "noise",
                    f"line noise: {what}: the device received {got:02x} for {value:02x}",
                    dir="host>dev",
                    value=value,
                    got=got,
                )
                value = got
            kept.append(value)
        return bytes(kept)

    def receive(self, t_ns: int, data: bytes) -> list[Emit]:
        out = self._release(t_ns)
        got = self._received(t_ns, data)
        if got == data:
            return out + self._process(self.inner.receive(t_ns, data))
        return out + self._process(self.inner.receive(t_ns, got) if got else self.inner.poll(t_ns))

    def poll(self, t_ns: int) -> list[Emit]:
        deadline = self.inner.next_deadline()
        out = self._process(self.inner.poll(t_ns)) if deadline is not None and deadline <= t_ns else []
        return self._release(t_ns) + out

    def next_deadline(self) -> int | None:
        times = [h[0] for h in self._held]
        inner = self.inner.next_deadline()
        if inner is not None:
            times.append(inner)
        return min(times) if times else None


class FaultyI2C(_Wrapper):
    """An `I2CModel` behind a `FaultPlan`: address NAKs, a stuck-busy spell, damaged reads,
    lost writes and power glitches."""

    ALLOWED = I2C_FAULTS

    def __init__(self, inner: I2CModel, plan: FaultPlan | Mapping[str, Any], target: str = "i2c") -> None:
        super().__init__(inner, plan, target)

    def _busy(self, t_ns: int) -> bool:
        return self.busy_until_ns is not None and t_ns < self.busy_until_ns

    def ack_address(self, t_ns: int, read: bool) -> bool:
        if self._inj.decide("reset", t_ns) is not None:
            names = power_cycle(self.inner, t_ns)
            self.busy_until_ns = None
            self._notes.append(
                self._inj.note(
                    t_ns, "reset", f"power glitch at the address phase: {', '.join(names)} back to power-up state"
                )
            )
        if self._inj.decide("nak", t_ns) is not None:
            self._notes.append(self._inj.note(t_ns, "nak", "address not acknowledged", op="r" if read else "w"))
            return False
        if not self._busy(t_ns) and self._inj.decide("busy", t_ns) is not None:
            self.busy_until_ns = t_ns + self.plan.busy_ns
            self._notes.append(
                self._inj.note(
                    t_ns,
                    "busy",
                    f"stuck busy for {self.plan.busy_ns / NS_PER_MS:g} ms: reads answer 0xff",
                    until_ns=self.busy_until_ns,
                )
            )
        return self.inner.ack_address(t_ns, read)

    def write(self, t_ns: int, data: bytes) -> None:
        if self._inj.decide("drop", t_ns) is not None:
            self._notes.append(
                self._inj.note(t_ns, "drop", f"write of {data.hex() or 'nothing'} acknowledged but lost")
            )
            return
        self.inner.write(t_ns, data)

    def read(self, t_ns: int, length: int) -> bytes:
        if self._busy(t_ns):
            self._notes.append(
                self._inj.note(
                    t_ns,
                    "busy",
                    f"read of {length} answered 0xff (stuck busy)",
                    until_ns=self.busy_until_ns,
                    length=length,
                )
            )
            return b"\xff" * length
        return self._read_faults(t_ns, self.inner.read(t_ns, length), "read")


class FaultySpi(_Wrapper):
    """An `SPIModel` behind a `FaultPlan`: MISO stuck high, damaged MISO bytes, lost transfers,
    power glitches at a chip select. Other attributes (``spi_mode``, ...) are the inner model's."""

    ALLOWED = SPI_FAULTS

    def __init__(self, inner: SPIModel, plan: FaultPlan | Mapping[str, Any], target: str = "spi") -> None:
        super().__init__(inner, plan, target)

    def select(self, t_ns: int) -> None:
        if self._inj.decide("reset", t_ns) is not None:
            names = power_cycle(self.inner, t_ns)
            self._notes.append(
                self._inj.note(t_ns, "reset", f"power glitch at chip select: {', '.join(names)} back to power-up state")
            )
        if (
            not (self.busy_until_ns is not None and t_ns < self.busy_until_ns)
            and self._inj.decide("busy", t_ns) is not None
        ):
            self.busy_until_ns = t_ns + self.plan.busy_ns
            self._notes.append(
                self._inj.note(
                    t_ns,
                    "busy",
                    f"MISO stuck high for {self.plan.busy_ns / NS_PER_MS:g} ms",
                    until_ns=self.busy_until_ns,
                )
            )
        self.inner.select(t_ns)

    def deselect(self, t_ns: int) -> None:
        self.inner.deselect(t_ns)

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        if self._inj.decide("drop", t_ns) is not None:
            self._notes.append(self._inj.note(t_ns, "drop", f"transfer of {tx.hex()} lost: the device saw nothing"))
            return b"\xff" * len(tx)
        rx = self.inner.transfer(t_ns, tx, byte_ns)
        if self.busy_until_ns is not None and t_ns < self.busy_until_ns:
            self._notes.append(self._inj.note(t_ns, "busy", f"MISO read ff for {len(tx)} bytes (stuck high)"))
            return b"\xff" * len(rx)
        return self._read_faults(t_ns, rx, "MISO")


def injected_faults(events: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The trace events of injected faults (not faults a model simulates, like missed steps)."""
    return [ev for ev in events if ev.get("kind") == "fault" and ev.get("injected") is True]


def apply_to_rig(rig: Any, table: Mapping[str, Any] | None) -> dict[str, FaultySerial | FaultyI2C | FaultySpi]:
    """Wrap the rig's devices per ``{target: plan}``; returns the wrappers by target.

    A target is a serial endpoint name (``"srf02"``: the whole SRF02 bus, ``"tic"``), an SPI
    device (``"adns3080"``), the name of an I2C device in ``rig.devices`` (``"cmps03"``,
    ``"srf02@0xe0"``), or an I2C address ``"i2c@0x0e"``. Decision: an SRF02 in I2C mode that changes its address is
    re-attached unwrapped (its address change goes around the wrapper).
    """
    if not table:
        return {}
    plans = parse_plans(table)
    wrapped: dict[str, Any] = {}
    bus = rig.i2c_bus
    for target, plan in plans.items():
        if target in rig.serial_endpoints:
            ep = rig.serial_endpoints[target]
            ep.model = wrapped[target] = FaultySerial(ep.model, plan, target)
            continue
        if target in rig.spi_devices:
            rig.spi_devices[target] = wrapped[target] = FaultySpi(rig.spi_devices[target], plan, target)
            continue
        addr = _i2c_address(rig, target)
        if addr is None:
            known = sorted(rig.serial_endpoints) + sorted(rig.spi_devices)
            known += [n for n in rig.devices if _i2c_address(rig, n) is not None]
            why = f"no such serial endpoint or I2C device, nor SPI device; known: {known} (or i2c@0xNN)"
            raise FaultPlanError(why, path=f"faults.{target}")
        if isinstance(bus.devices[addr], FaultyI2C):
            raise FaultPlanError(
                f"0x{addr:02x} already has a plan (faults.{bus.devices[addr].target}); give one plan per device",
                path=f"faults.{target}",
            )
        bus.devices[addr] = wrapped[target] = FaultyI2C(bus.devices[addr], plan, target)
    return wrapped


def _i2c_address(rig: Any, target: str) -> int | None:
    bus = rig.i2c_bus
    if bus is None:
        return None
    if target.startswith("i2c@"):
        try:
            addr = int(target[4:], 0)
        except ValueError:
            raise FaultPlanError("address must look like i2c@0x60", path=f"faults.{target}") from None
        return addr if addr in bus.devices else None
    dev = rig.devices.get(target)
    for addr, attached in bus.devices.items():
        if dev is not None and (attached is dev or getattr(attached, "inner", None) is dev):
            return addr
    return None
