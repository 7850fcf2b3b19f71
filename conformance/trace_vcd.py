"""A trace drawn as line-level waveforms in a VCD file (GTKWave, PulseView, sigrok-cli).

Signals are ``<port>_<signal>`` with every non-alphanumeric character replaced by ``_``:

- serial port P: ``P_h2d`` (host to device) and ``P_d2h``, each a UART wire idling high, drawn
  with the recorded line settings (`protocol.uart.encode`: start bit, data LSB first, parity,
  stop bits); a ``line`` event with ``why: break`` holds ``P_h2d`` low for its ``duration_ns``.
  host>dev uses the event's ``line`` (else the last ``line`` event's host settings), dev>host
  the last ``line`` event's ``device`` settings; with none recorded, the device's own (SRF02
  9600 8N2, Tic 9600 8N1: SRF02-SER-1, TIC-LINK-1).
- I2C port P: ``P_scl``, ``P_sda`` at ``--i2c-khz``: START, 7-bit address and R/W, ACK/NAK
  from the receiver (a read's last byte NAKed by the master), repeated START between messages,
  STOP; a message with ``nak`` is its address NAKed, then STOP.
- SPI port P: ``P_sck``, ``P_mosi``, ``P_miso``, ``P_cs`` in the recorded ``mode`` (CPOL: idle
  clock level; CPHA: 0 samples on a bit's leading edge (the edge out of idle), 1 on its trailing
  edge), MSB first, at the recorded ``speed_hz`` (or ``--spi-mhz``), bytes ``byte_ns`` apart,
  ``delay_us`` before CS is released; CS active low (``cs`` 1: active high; null: CS not driven).
  **Data timing**: MOSI and MISO never change at an SCK edge. They change a skew of a quarter of
  the SCK half-period (``half // 4``, at least 1 ns; 125 ns at 1 MHz) after a leading edge: in
  CPHA 1 the bit's own (the launching edge; setup 3/4, hold 5/4 half-period around the trailing
  sampling edge); in CPHA 0 the previous bit's (hold 1/4 half-period after that bit's sampling
  edge, setup 7/4 or more before its own), the transfer's first bit half a period before the
  first edge. A CPHA 0 device on a real bus usually launches on the trailing edge instead; drawn
  that way, the data would be just as stable at the trailing edge and the VCD would decode the
  same in CPHA 1, so the change is drawn inside the active clock half, still within setup and
  hold. So each bit's two edges see different data, and a decoder in the wrong CPHA reads other
  bytes (tests/test_trace_vcd.py checks all four modes with sigrok-cli). The SCK period is at
  least 4 ns (faster recorded speeds are drawn at 250 MHz) so the skew stays inside a half.
- gpio port P: ``P_level``.

Times are the trace's ``t_ns`` plus a lead-in of ``LEAD_NS`` (10 us, so every line is seen idle
before its first edge; timescale 1 ns). Where an event's waveform cannot be drawn at
its recorded time because the previous one on the same wires has not finished (an I2C
transaction takes longer at 100 kHz than the emulated bus took), it is **shifted later**, to
the earliest time the wires are free (one bit time / SCL period of idle after the previous
one); the header comment says how many events were shifted and lists the first ones with
their recorded and drawn times. Nothing is ever drawn earlier than recorded. Events are drawn
in time order within a window of ``REORDER_NS`` (1 s of trace time; `in_time_order`): a trace
whose ports interleave out of order in the file (a run's) is drawn at its recorded times; an
event recorded earlier than what is already written beyond that window is clamped to the time
already written (also counted as shifted).

Two passes over the trace file (the first lays out, the second writes), each streaming: memory
for one second of events, whatever the file's size.
"""

from __future__ import annotations

import heapq
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from protocol.trace_stream import TraceStream
from protocol.uart import LineConfig, encode, encode_break

Edge = tuple[int, str, int]  # (t_ns, signal, level)
DEFAULT_LINES = {"srf02": "9600 8N2", "tic": "9600 8N1"}
NOTED = 20  # shifted events listed in the header comment
REORDER_NS = 1_000_000_000  # events this much (trace time) out of file order are drawn in time order
LEAD_NS = 10_000  # VCD time = trace time + this: every line is seen idle before its first edge


def signal_name(port: str, signal: str) -> str:
    return re.sub(r"[^0-9A-Za-z]", "_", port) + "_" + signal


@dataclass
class Options:
    i2c_khz: float = 100.0
    spi_mhz: float | None = None  # None: each transfer's recorded speed_hz (1 MHz if none)


@dataclass
class Layout:
    """What the first pass learns: the signals and their idle levels, and the shifts."""

    init: dict[str, int] = field(default_factory=dict)
    shifted: int = 0
    notes: list[str] = field(default_factory=list)
    events: int = 0
    edges: int = 0


class _Drawer:
    """Turns events into edges, keeping each wire group's busy-until time and line settings."""

    def __init__(self, options: Options, layout: Layout) -> None:
        self.o = options
        self.layout = layout
        self.free: dict[str, int] = {}  # wire group -> earliest start of the next waveform
        self.host_line: dict[str, str] = {}
        self.dev_line: dict[str, str] = {}
        self.floor = 0  # edges before this time are written already
        self.level: dict[str, int] = {}  # each signal's level after its last edge drawn

    def _start(self, group: str, ev: dict[str, Any], gap_ns: int) -> int:
        t = ev["t_ns"]
        start = max(t, self.floor, self.free.get(group, 0) + (gap_ns if group in self.free else 0))
        if start != t:
            self.layout.shifted += 1
            if len(self.layout.notes) < NOTED:
                self.layout.notes.append(f"{ev['port']} {ev['kind']} at {t} ns drawn at {start} ns")
        return start

    def _signal(self, name: str, idle: int) -> str:
        self.layout.init.setdefault(name, idle)
        self.level.setdefault(name, self.layout.init[name])
        return name

    def draw(self, ev: dict[str, Any]) -> list[Edge]:
        """The edges of one event that change a level (each signal's edges come in time order:
        within an event by construction, across events by the shift rule)."""
        out = []
        for edge in self._draw(ev):
            if self.level.get(edge[1]) != edge[2]:
                self.level[edge[1]] = edge[2]
                out.append(edge)
        return out

    def _draw(self, ev: dict[str, Any]) -> list[Edge]:
        kind = ev["kind"]
        if kind == "serial":
            return self._serial(ev)
        if kind == "line":
            return self._line(ev)
        if kind == "i2c":
            return self._i2c(ev)
        if kind == "spi":
            return self._spi(ev)
        if kind == "gpio":
            sig = self._signal(signal_name(ev["port"], "level"), 0)
            return [(max(ev["t_ns"], self.floor), sig, int(ev["level"]))]
        return []

    # --- UART ---------------------------------------------------------------------------

    def _config(self, ev: dict[str, Any], host: bool) -> LineConfig:
        port = ev["port"]
        default = next((v for k, v in DEFAULT_LINES.items() if k in port.lower()), "9600 8N1")
        if host:
            text = ev.get("line") or self.host_line.get(port) or default
        else:
            text = self.dev_line.get(port) or self.host_line.get(port) or default
        return LineConfig.parse(text)

    def _line(self, ev: dict[str, Any]) -> list[Edge]:
        port = ev["port"]
        if "baud" in ev:
            stop = ev["stop"]
            self.host_line[port] = f"{ev['baud']} {min(ev['bits'], 8)}{ev['parity']}{stop:g}"
        if isinstance(ev.get("device"), str):
            self.dev_line[port] = ev["device"]
        if ev.get("why") != "break" or not ev.get("duration_ns"):
            return []
        sig = self._signal(signal_name(port, "h2d"), 1)
        config = self._config(ev, True)
        start = self._start(sig, ev, round(config.bit_ns))
        self.free[sig] = start + ev["duration_ns"]
        return [(t, sig, lv) for t, lv in encode_break(start, ev["duration_ns"])]

    def _serial(self, ev: dict[str, Any]) -> list[Edge]:
        host = ev["dir"] == "host>dev"
        sig = self._signal(signal_name(ev["port"], "h2d" if host else "d2h"), 1)
        config = self._config(ev, host)
        data = bytes.fromhex(ev["data"])
        start = self._start(sig, ev, 0)
        # the frames' exact span, as the emulated line books it (len x the rounded byte_ns ran
        # a few ns past the next back-to-back write and counted it as shifted)
        self.free[sig] = start + round(len(data) * config.frame_bits * config.bit_ns)
        return [(t, sig, lv) for t, lv in encode(data, config, start)]

    # --- I2C ----------------------------------------------------------------------------

    def _i2c(self, ev: dict[str, Any]) -> list[Edge]:
        port = ev["port"]
        scl = self._signal(signal_name(port, "scl"), 1)
        sda = self._signal(signal_name(port, "sda"), 1)
        period = round(1e6 / self.o.i2c_khz)
        half, quarter, eighth = period // 2, period // 4, period // 8
        # A transaction takes 9 periods a byte plus 2 (start, repeated start, stop, bus free), the
        # emulated bus's own wire time (emulators.buses.i2c.transaction_ns): back-to-back recorded
        # transactions fit without a shift.
        c = self._start(port, ev, eighth)
        out: list[Edge] = [(c, sda, 0), (c + quarter, scl, 0)]  # START: SDA falls while SCL is high
        c += quarter

        def bit(level: int) -> None:
            nonlocal c
            out.extend([(c + quarter, sda, level), (c + half, scl, 1), (c + period, scl, 0)])
            c += period

        def byte(value: int, ack: bool) -> None:
            for i in range(7, -1, -1):
                bit((value >> i) & 1)
            bit(0 if ack else 1)

        for n, msg in enumerate(ev["msgs"]):
            if n:  # repeated START: SDA high, SCL high, SDA falls, SCL falls
                out.extend([(c + quarter, sda, 1), (c + half, scl, 1), (c + 3 * quarter, sda, 0), (c + period, scl, 0)])
                c += period
            addr = msg.get("addr", ev["addr"])
            read = msg["op"] == "r"
            nak = bool(msg.get("nak"))
            if addr > 0x7F:  # 10-bit: 11110 A9 A8 R/W, then A7..A0
                byte(0xF0 | ((addr >> 7) & 0x06) | read, not nak)
                if not nak:
                    byte(addr & 0xFF, True)
            else:
                byte((addr << 1) | read, not nak)
            if nak:
                break
            data = bytes.fromhex(msg.get("data", ""))
            for i, value in enumerate(data):
                byte(value, not read or i < len(data) - 1)  # the master NAKs a read's last byte
        # STOP: SDA low while SCL low, SCL rises, SDA rises
        out.extend([(c + quarter, sda, 0), (c + half, scl, 1), (c + half + eighth, sda, 1)])
        self.free[port] = c + half + eighth
        return out

    # --- SPI ----------------------------------------------------------------------------

    def _spi(self, ev: dict[str, Any]) -> list[Edge]:
        port = ev["port"]
        mode = int(ev.get("mode", 0))
        cpol, cpha = mode >> 1, mode & 1
        hz = self.o.spi_mhz * 1e6 if self.o.spi_mhz else (ev.get("speed_hz") or 1_000_000)
        period = max(4, round(1e9 / hz))  # half >= 2: the data skew stays off the edges
        half = period // 2
        edge_gap = max(period // 16, 10)  # CS setup, hold and high time: tight, as the emulated bus has none
        cs_level = ev.get("cs", 0)
        sck = self._signal(signal_name(port, "sck"), cpol)
        mosi = self._signal(signal_name(port, "mosi"), 0)
        miso = self._signal(signal_name(port, "miso"), 0)
        cs = self._signal(signal_name(port, "cs"), 1 if cs_level != 1 else 0)
        tx, rx = bytes.fromhex(ev["tx"]), bytes.fromhex(ev["rx"])
        n = max(len(tx), len(rx))
        byte_ns = max(int(ev.get("byte_ns") or 0), 8 * period)
        t0 = self._start(port, ev, edge_gap)
        out: list[Edge] = []
        if cs_level is not None:
            out.append((t0, cs, cs_level))
        skew = max(1, half // 4)  # data changes this long after an SCK edge out of idle (module docstring)
        first = t0 + edge_gap + (half if not cpha else 0)  # CPHA 0: the first bit is set half a period early
        previous = None  # the previous bit's leading edge
        for k in range(n):
            tb = first + k * byte_ns
            for i in range(8):
                edge = tb + i * period  # the bit's leading SCK edge (out of idle)
                if cpha:  # launched on its own leading edge, sampled on the trailing one
                    change = edge + skew
                elif previous is not None:  # CPHA 0: launched in the previous bit's active clock half
                    change = previous + skew
                else:  # the transfer's first bit: set up half a period before the first edge
                    change = edge - half
                previous = edge
                bit_no = 7 - i
                out.append((change, mosi, (tx[k] >> bit_no) & 1 if k < len(tx) else 0))
                out.append((change, miso, (rx[k] >> bit_no) & 1 if k < len(rx) else 0))
                out.append((edge, sck, 1 - cpol))
                out.append((edge + half, sck, cpol))
        end = first + (n - 1) * byte_ns + 8 * period if n else first
        end += int(ev.get("delay_us") or 0) * 1000
        release = end + edge_gap
        if cs_level is not None:
            out.append((release, cs, 1 - cs_level))
        self.free[port] = release
        return out


def _edges(events: Iterable[dict[str, Any]], drawer: _Drawer) -> Iterator[Edge]:
    """Every edge in time order: an edge is yielded once no later event can draw before it.

    Each event's edges are one run, sorted by time; the runs wait in a heap keyed by their
    next edge, and a run is drained for as long as it stays ahead of the others (events
    rarely overlap: about one heap operation an event, not one an edge)."""
    runs: list[tuple[int, int, list[Edge], int]] = []  # (next edge time, seq, edges, index)
    seq = 0

    def drain(horizon: int | None) -> Iterator[Edge]:
        while runs and (horizon is None or runs[0][0] < horizon):
            _t, s, run, i = heapq.heappop(runs)
            limit = runs[0][0] if runs else None
            n = len(run)
            while i < n and (limit is None or run[i][0] <= limit) and (horizon is None or run[i][0] < horizon):
                drawer.floor = run[i][0]
                yield run[i]
                i += 1
            if i < n:
                heapq.heappush(runs, (run[i][0], s, run, i))

    for ev in events:
        drawer.layout.events += 1
        yield from drain(max(ev["t_ns"], drawer.floor))
        edges = drawer.draw(ev)
        if edges:
            edges.sort(key=lambda e: e[0])  # stable: edges at one instant keep their drawing order
            heapq.heappush(runs, (edges[0][0], seq, edges, 0))
            seq += 1
    yield from drain(None)


def in_time_order(events: Iterable[dict[str, Any]], window_ns: int = REORDER_NS) -> Iterator[dict[str, Any]]:
    """The events sorted by ``t_ns`` (ties in file order) within a window: an event is let go
    once one ``window_ns`` later has been read. Recorders write per port in time order but not
    across ports (a run's trace has the Tic's start-up before the ADNS-3080's transfers at 0 ms,
    and truth events seconds late); drawn in file order, the later-read port would be clamped
    to the time already written. Memory: the events of one window. An event further out of
    order than the window is still clamped, and counted as shifted."""
    heap: list[tuple[int, int, dict[str, Any]]] = []
    newest = 0
    for seq, ev in enumerate(events):
        newest = max(newest, ev["t_ns"])
        heapq.heappush(heap, (ev["t_ns"], seq, ev))
        while heap[0][0] <= newest - window_ns:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def layout(path: str | Path, options: Options) -> Layout:
    """Pass 1: the signals, their idle levels and the shifts."""
    result = Layout()
    with TraceStream(path) as stream:
        for _ in _edges(in_time_order(stream), _Drawer(options, result)):
            result.edges += 1
    return result


def export(path: str | Path, out: IO[str], options: Options | None = None) -> Layout:
    """Write the VCD of the trace at ``path`` to ``out``; returns the layout (counts, shifts)."""
    from vcd import VCDWriter  # pyvcd: only the vcd verb needs it

    options = options or Options()
    plan = layout(path, options)
    comment = (
        f"sonarhil trace {Path(path).name}: {plan.events} events; VCD time = t_ns + {LEAD_NS} ns; "
        f"I2C {options.i2c_khz:g} kHz; SPI "
        + (f"{options.spi_mhz:g} MHz" if options.spi_mhz else "at the recorded speed_hz")
        + f"; {plan.shifted} events shifted later (their wires were still busy)"
        + "".join(f"; {note}" for note in plan.notes)
        + ("; ..." if plan.shifted > len(plan.notes) else "")
    )
    # check_values off: every value is a 0/1 int drawn here; the checks cost a third of the export
    writer = VCDWriter(out, timescale="1 ns", date="", comment=comment, version="sonarhil", check_values=False)
    variables = {
        name: writer.register_var("sonarhil", name, "wire", size=1, init=level)
        for name, level in sorted(plan.init.items())
    }
    end = 0
    with TraceStream(path) as stream:
        for t, sig, level in _edges(in_time_order(stream), _Drawer(options, Layout(init=dict(plan.init)))):
            end = t + LEAD_NS
            writer.change(variables[sig], end, level)
    writer.close(end + LEAD_NS)  # a last timestamp after the last edge: a reader sees the line settle
    return plan
