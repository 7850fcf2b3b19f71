"""Properties of the trace tools, against references that do not share their code:

- any serial bytes at any line settings, drawn by `trace vcd` and read back from the VCD (pyvcd's
  reader) by protocol.uart's sampling receiver with the same settings, are the same bytes at the
  recorded frame starts;
- any SPI transfer in any mode, read back by a reference sampler written from the SPI modes
  (sample on the leading edge for CPHA 0, the trailing edge for CPHA 1, MSB first), is its tx/rx;
- a trace differs from itself with one byte changed, at that event's time, and from nothing else.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import vcd.reader
from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.trace_diff import diff_items, items_by_port
from conformance.trace_vcd import LEAD_NS, export
from examples_budget import examples
from protocol.trace import dumps, header, read_trace
from protocol.uart import LineConfig, receive

TRACES = Path(__file__).resolve().parent.parent / "traces"


def vcd_of(events: list[dict], tmp: Path) -> dict[str, list[tuple[int, int]]]:
    """The trace's VCD as per-signal timelines (time in trace ns, level)."""
    path = tmp / "t.jsonl"
    path.write_text("\n".join([dumps(header({}, 0)), *map(dumps, events)]) + "\n")
    buf = io.StringIO()
    export(path, buf)
    names: dict[str, str] = {}
    out: dict[str, list[tuple[int, int]]] = {}
    t = 0
    for tok in vcd.reader.tokenize(io.BytesIO(buf.getvalue().encode())):
        if tok.kind is vcd.reader.TokenKind.VAR:
            names[tok.data.id_code] = tok.data.reference
        elif tok.kind is vcd.reader.TokenKind.CHANGE_TIME:
            t = tok.data
        elif tok.kind is vcd.reader.TokenKind.CHANGE_SCALAR:
            out.setdefault(names[tok.data.id_code], []).append((t - LEAD_NS, int(tok.data.value)))
    return out


lines = st.builds(
    LineConfig,
    st.sampled_from([1200, 9600, 19200, 115200]),
    st.sampled_from([5, 6, 7, 8]),
    st.sampled_from(["N", "E", "O", "M", "S"]),
    st.sampled_from([1, 1.5, 2]),
)


@settings(max_examples=examples(40), deadline=None)
@given(lines, st.lists(st.binary(min_size=1, max_size=4), min_size=1, max_size=4), st.integers(0, 10**6))
def test_uart_bytes_drawn_then_sampled_are_the_bytes(tmp_path_factory, config, chunks, gap_ns):
    events, t = [], 0
    for chunk in chunks:
        events.append(
            {
                "t_ns": t,
                "port": "tic",
                "kind": "serial",
                "dir": "host>dev",
                "data": chunk.hex(),
                "line": config.describe(),
            }
        )
        t += len(chunk) * config.byte_ns + gap_ns
    timeline = [(t, lv) for t, lv in vcd_of(events, tmp_path_factory.mktemp("u"))["tic_h2d"] if t >= 0]
    want = bytes(b & config.mask for b in b"".join(chunks))
    got = receive(timeline, config)  # protocol.uart's receiver
    assert bytes(item.value for item in got) == want
    assert not any(item.framing_error or item.parity_error for item in got)
    assert reference_uart(timeline, config) == want


def reference_uart(timeline: list[tuple[int, int]], config: LineConfig) -> bytes:
    """A sampler written from the frame's definition, sharing nothing with protocol.uart: after
    each falling edge from idle, sample mid-bit: start (0), data LSB first, parity by its rule,
    the first stop bit (1)."""

    def level_at(t: float) -> int:
        lv = 1
        for tt, v in timeline:
            if tt > t:
                break
            lv = v
        return lv

    bit = 1e9 / config.baud
    out = bytearray()
    t_free = -1.0
    for t, v in timeline:
        if v != 0 or t < t_free:
            continue
        mid = lambda k: t + (k + 0.5) * bit  # noqa: B023, E731
        assert level_at(mid(0)) == 0
        value = sum(level_at(mid(1 + i)) << i for i in range(config.bits))
        k = 1 + config.bits
        ones = bin(value).count("1")
        rule = {"E": ones % 2, "O": 1 - ones % 2, "M": 1, "S": 0}.get(config.parity)
        if rule is not None:
            assert level_at(mid(k)) == rule, "parity bit"
            k += 1
        assert level_at(mid(k)) == 1, "stop bit"
        out.append(value)
        t_free = t + (k + 0.5) * bit
    return bytes(out)


def sample_spi(sig: dict[str, list[tuple[int, int]]], port: str, mode: int) -> list[tuple[bytes, bytes]]:
    """Reference SPI sampler: per CS-low period, bits on the sampling edge, MSB first."""
    cpol, cpha = mode >> 1, mode & 1
    level = {name: (cpol if name.endswith("_sck") else 1 if name.endswith("_cs") else 0) for name in sig}
    changes = sorted((t, i, name, lv) for name, tl in sig.items() for i, (t, lv) in enumerate(tl))
    transfers: list[tuple[bytes, bytes]] = []
    mosi_bits: list[int] = []
    miso_bits: list[int] = []
    by_time: dict[int, list[tuple[str, int]]] = {}
    for t, _i, name, lv in changes:
        by_time.setdefault(t, []).append((name, lv))
    for t in sorted(by_time):
        before = dict(level)
        for name, lv in by_time[t]:
            level[name] = lv
        sck_old, sck_new = before[f"{port}_sck"], level[f"{port}_sck"]
        leading = sck_old == cpol and sck_new != cpol
        trailing = sck_old != cpol and sck_new == cpol
        if level[f"{port}_cs"] == 0 and ((leading and not cpha) or (trailing and cpha)):
            # the sampling edge: data must be set up before it and held through it
            moved = [
                name for name, _ in by_time[t] if name.endswith(("_mosi", "_miso")) and before[name] != level[name]
            ]
            assert not moved, f"data changes on the sampling edge at {t} ns (mode {mode})"
            mosi_bits.append(level[f"{port}_mosi"])
            miso_bits.append(level[f"{port}_miso"])
        if before[f"{port}_cs"] == 0 and level[f"{port}_cs"] == 1:
            pack = lambda bits: bytes(int("".join(map(str, bits[i : i + 8])), 2) for i in range(0, len(bits), 8))  # noqa: E731
            transfers.append((pack(mosi_bits), pack(miso_bits)))
            mosi_bits, miso_bits = [], []
    return transfers


@settings(max_examples=examples(40), deadline=None)
@given(st.integers(0, 3), st.lists(st.binary(min_size=1, max_size=3), min_size=1, max_size=3), st.data())
def test_spi_transfers_drawn_then_sampled_are_the_transfers(tmp_path_factory, mode, txs, data):
    rxs = [data.draw(st.binary(min_size=len(tx), max_size=len(tx))) for tx in txs]
    events = [
        {
            "t_ns": 100_000 * k,
            "port": "spi0.0",
            "kind": "spi",
            "tx": tx.hex(),
            "rx": rx.hex(),
            "speed_hz": 1_000_000,
            "mode": mode,
            "cs": 0,
        }
        for k, (tx, rx) in enumerate(zip(txs, rxs))
    ]
    sig = vcd_of(events, tmp_path_factory.mktemp("s"))
    for name in ("spi0_0_sck", "spi0_0_mosi", "spi0_0_miso", "spi0_0_cs"):
        sig.setdefault(name, [])
    assert sample_spi(sig, "spi0_0", mode) == list(zip(txs, rxs))


GOLDEN = {p.stem: read_trace(p).events for p in sorted(TRACES.glob("*.jsonl"))}


@settings(max_examples=examples(60), deadline=None)
@given(st.sampled_from(sorted(GOLDEN)), st.data())
def test_one_changed_byte_is_the_one_difference(name, data):
    events = GOLDEN[name]
    bus = [i for i, e in enumerate(events) if e["kind"] in ("serial", "spi")]
    k = data.draw(st.sampled_from(bus)) if bus else None
    if k is None:  # the I2C traces: change a write byte
        bus = [i for i, e in enumerate(events) if e["kind"] == "i2c" and e["msgs"][0].get("data")]
        k = data.draw(st.sampled_from(bus))
    changed = json.loads(json.dumps(events))
    ev = changed[k]
    field = "data" if ev["kind"] == "serial" else "tx" if ev["kind"] == "spi" else None
    raw = bytearray.fromhex(ev[field] if field else ev["msgs"][0]["data"])
    raw[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
    if field:
        ev[field] = raw.hex()
    else:
        ev["msgs"][0]["data"] = raw.hex()
    result = diff_items(items_by_port(events), items_by_port(changed), 0)
    first = result.first()
    assert first is not None and first.what == "changed" and first.t_ns == events[k]["t_ns"]
    assert len(result.divergences) == 1
    assert diff_items(items_by_port(events), items_by_port(events), 0).equal
