"""A semantic diff of two traces: per port, per transaction, times within a tolerance.

Two recordings of the same session are equal when every port saw the same transactions in the
same order at nearly the same times, whatever the chunking of serial bytes and the order in
which ports interleave in the file. So each trace becomes, per port, a list of *items*: one per
I2C or SPI transaction, line change, annotation or truth event, and one per serial *byte*
(``"0051"`` and ``"00"``, ``"51"`` are the same two bytes on the wire). An item's content is
the event without ``t_ns`` and ``port`` (and without the ``--ignore``\\ d fields); its time is
compared separately, within ``tolerance_ns``.

The lists are aligned with difflib (content only), so a missing or an extra transaction is
reported as such and does not make every later one "different". The first divergence is the
earliest in time over all ports, with the items before it for context.
"""

from __future__ import annotations

import difflib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from protocol.describe import Describer, hex_summary

SKIP = ("t_ns", "port")
# --bus-only: what crossed the wires, nothing a recorder adds (a capture has no op, byte_ns, src ...)
BUS_FIELDS = {"serial": ("dir", "data"), "i2c": ("addr", "msgs", "ack"), "spi": ("tx", "rx")}


@dataclass(frozen=True)
class Item:
    index: int  # position in its port's list
    t_ns: int
    key: str  # the content compared (canonical JSON)
    event: dict[str, Any]
    text: str  # decoded meaning (protocol.describe)
    byte: int | None = None  # serial: which byte of the event


@dataclass(frozen=True)
class Divergence:
    port: str
    what: str  # "changed" | "missing" | "extra" | "time"
    a: Item | None
    b: Item | None

    @property
    def t_ns(self) -> int:
        return min(i.t_ns for i in (self.a, self.b) if i is not None)


@dataclass
class PortSummary:
    a: int = 0
    b: int = 0
    equal: int = 0
    changed: int = 0
    missing: int = 0  # in B
    extra: int = 0  # in B
    late: int = 0  # equal content, time beyond the tolerance
    max_dt_ns: int = 0


@dataclass
class DiffResult:
    divergences: list[Divergence] = field(default_factory=list)
    ports: dict[str, PortSummary] = field(default_factory=dict)
    items: dict[str, tuple[list[Item], list[Item]]] = field(default_factory=dict)

    @property
    def equal(self) -> bool:
        return not self.divergences

    def first(self) -> Divergence | None:
        return min(self.divergences, key=lambda d: (d.t_ns, d.port), default=None)


def items_by_port(
    events: Iterable[dict[str, Any]],
    *,
    ignore_fields: Iterable[str] = (),
    ignore_kinds: Iterable[str] = (),
    ports: Iterable[str] | None = None,
    bus_only: bool = False,
    seen: set[str] | None = None,
) -> dict[str, list[Item]]:
    """Each port's items in recorded order (see the module doc); ``bus_only``: only serial, I2C
    and SPI events, and only their wire content (`BUS_FIELDS`). ``seen`` collects every port
    the trace has, filtered or not (a ``--port`` that names none of them is a mistake)."""
    fields, kinds = frozenset(ignore_fields), frozenset(ignore_kinds)
    wanted = None if ports is None else frozenset(ports)
    describer = Describer()
    out: dict[str, list[Item]] = {}
    for ev in events:
        text = describer.describe(ev)
        if seen is not None:
            seen.add(ev["port"])
        if ev["kind"] in kinds or (wanted is not None and ev["port"] not in wanted):
            continue
        if bus_only and ev["kind"] not in BUS_FIELDS:
            continue
        keep = BUS_FIELDS[ev["kind"]] if bus_only else None
        rest = {k: v for k, v in ev.items() if k not in SKIP and k not in fields and (keep is None or k in keep)}
        lst = out.setdefault(ev["port"], [])
        if ev["kind"] == "serial" and "data" in rest:
            data = bytes.fromhex(rest.pop("data"))
            for i, b in enumerate(data):
                key = json.dumps({**rest, "byte": b}, sort_keys=True)
                lst.append(Item(len(lst), ev["t_ns"], key, ev, text, i))
        else:
            lst.append(Item(len(lst), ev["t_ns"], json.dumps(rest, sort_keys=True), ev, text))
    return out


def diff_items(a: dict[str, list[Item]], b: dict[str, list[Item]], tolerance_ns: int) -> DiffResult:
    result = DiffResult()
    for port in sorted(set(a) | set(b)):
        la, lb = a.get(port, []), b.get(port, [])
        summary = result.ports[port] = PortSummary(len(la), len(lb))
        result.items[port] = (la, lb)
        for op, i1, i2, j1, j2 in _opcodes([i.key for i in la], [i.key for i in lb]):
            if op == "equal":
                for ia, ib in zip(la[i1:i2], lb[j1:j2]):
                    dt = abs(ia.t_ns - ib.t_ns)
                    summary.max_dt_ns = max(summary.max_dt_ns, dt)
                    if dt > tolerance_ns:
                        summary.late += 1
                        result.divergences.append(Divergence(port, "time", ia, ib))
                    else:
                        summary.equal += 1
                continue
            paired = min(i2 - i1, j2 - j1) if op == "replace" else 0
            for k in range(paired):
                summary.changed += 1
                result.divergences.append(Divergence(port, "changed", la[i1 + k], lb[j1 + k]))
            for ia in la[i1 + paired : i2]:
                summary.missing += 1
                result.divergences.append(Divergence(port, "missing", ia, None))
            for ib in lb[j1 + paired : j2]:
                summary.extra += 1
                result.divergences.append(Divergence(port, "extra", None, ib))
    return result


WHOLE = 1000  # a middle of up to this many items a side is aligned by difflib at once
WINDOW = 128  # a longer one in windows of this many items a side (difflib is worse than quadratic)


def _opcodes(a: list[str], b: list[str]) -> list[tuple[str, int, int, int, int]]:
    """difflib's opcodes, with the common head and tail taken off first: two recordings of
    one session mostly agree, and difflib is quadratic (or worse) in what it is given. A long
    middle (two runs that differ all through: every other mouse report changed) is aligned
    window by window (`_windowed`); a whole SequenceMatcher over 70,000 items did not finish."""
    n = min(len(a), len(b))
    head = next((i for i in range(n) if a[i] != b[i]), n)
    tail = 0
    while tail < n - head and a[len(a) - 1 - tail] == b[len(b) - 1 - tail]:
        tail += 1
    out: list[tuple[str, int, int, int, int]] = [("equal", 0, head, 0, head)] if head else []
    ma, mb = a[head : len(a) - tail], b[head : len(b) - tail]
    ops: list[tuple[str, int, int, int, int]]
    if len(ma) <= WHOLE and len(mb) <= WHOLE:
        ops = list(difflib.SequenceMatcher(None, ma, mb, autojunk=False).get_opcodes())
    else:
        ops = _windowed(ma, mb)
    for op, i1, i2, j1, j2 in ops:
        out.append((op, i1 + head, i2 + head, j1 + head, j2 + head))
    if tail:
        out.append(("equal", len(a) - tail, len(a), len(b) - tail, len(b)))
    return out


def _windowed(a: list[str], b: list[str]) -> list[tuple[str, int, int, int, int]]:
    """Opcodes a window at a time: a common run is taken as it comes; otherwise difflib aligns
    the next `WINDOW` items of each side and the ops that start in the window's first half are
    kept (what lies near the window's end is aligned again with what follows). Cost: linear in
    the length. A missing or extra run longer than half a window is paired as changed items."""
    out: list[tuple[str, int, int, int, int]] = []
    i = j = 0
    half = WINDOW // 2
    while i < len(a) or j < len(b):
        k = 0
        while i + k < len(a) and j + k < len(b) and a[i + k] == b[j + k]:
            k += 1
        if k:
            out.append(("equal", i, i + k, j, j + k))
            i, j = i + k, j + k
            continue
        wa, wb = a[i : i + WINDOW], b[j : j + WINDOW]
        ops: list[tuple[str, int, int, int, int]] = list(
            difflib.SequenceMatcher(None, wa, wb, autojunk=False).get_opcodes()
        )
        if i + len(wa) < len(a) or j + len(wb) < len(b):  # not the last window: keep its first half
            ops = [op for op in ops if op[1] < half and op[3] < half] or ops[:1]
        for op, i1, i2, j1, j2 in ops:
            out.append((op, i + i1, i + i2, j + j1, j + j2))
        i, j = i + ops[-1][2], j + ops[-1][4]
    return out


def _us(ns: int, sign: str = "") -> str:
    """Nanoseconds as microseconds to the ns, never in exponent form (``:g`` wrote a 192 s
    difference as 1.92449e+08)."""
    text = f"{ns / 1000:{sign}.3f}".rstrip("0").rstrip(".")
    return text if text not in ("", "+", "-") else "0"


def _line(side: str, item: Item) -> str:
    raw = hex_summary(item.event)
    if item.byte is not None:
        raw = f"{item.event['dir']} byte {item.byte} of {raw}"
    return f"  {side} #{item.index:<5} {item.t_ns / 1e6:14.6f} ms  {item.event['kind']:<8} {raw:<28} {item.text}"


def report(result: DiffResult, name_a: str, name_b: str, tolerance_ns: int, context: int = 3) -> list[str]:
    """The first divergence with ``context`` items before it, then a per-port summary."""
    first = result.first()
    lines: list[str] = []
    if first is None:
        total = sum(s.equal for s in result.ports.values())
        within = "in content" if tolerance_ns >= 1 << 62 else f"within {_us(tolerance_ns)} us"
        worst = max((s.max_dt_ns for s in result.ports.values()), default=0)
        lines.append(
            f"equal: {total} items on {len(result.ports)} ports {within} (largest time difference {_us(worst)} us)"
        )
        return lines
    anchor = first.a or first.b
    assert anchor is not None
    lines.append(
        f"first divergence at {first.t_ns / 1e6:.6f} ms on port {first.port} "
        f"({_WHAT[first.what]}, item {anchor.index}):"
    )
    la = result.items[first.port][0]
    a_at = first.a.index if first.a is not None else _before(la, first.b)
    for item in la[max(0, a_at - context) : a_at]:
        lines.append(_line(" ", item))
    if first.a is not None:
        lines.append(_line("-", first.a))
    if first.b is not None:
        lines.append(_line("+", first.b))
    if first.what == "time" and first.a is not None and first.b is not None:
        lines.append(f"  time differs by {_us(first.b.t_ns - first.a.t_ns, '+')} us (tolerance {_us(tolerance_ns)} us)")
    lines.append(f"('-' {name_a}, '+' {name_b})")
    lines.append(
        f"{'port':<10} {'A':>6} {'B':>6} {'equal':>6} {'changed':>8} {'missing':>8} {'extra':>6} {'late':>6}"
        "  max|dt| us"
    )
    for port, s in result.ports.items():
        lines.append(
            f"{port:<10} {s.a:>6} {s.b:>6} {s.equal:>6} {s.changed:>8} {s.missing:>8} {s.extra:>6} {s.late:>6}  "
            f"{_us(s.max_dt_ns)}"
        )
    lines.append(f"{len(result.divergences)} differences")
    return lines


_WHAT = {
    "changed": "content differs",
    "missing": "missing in B",
    "extra": "extra in B",
    "time": "same content, time beyond the tolerance",
}


def _before(items: list[Item], other: Item | None) -> int:
    """Where an extra item of B would sit in A: after A's items recorded before it."""
    if other is None:
        return len(items)
    return sum(1 for i in items if i.t_ns <= other.t_ns)
