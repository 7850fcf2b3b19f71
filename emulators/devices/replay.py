"""Recorded devices: a trace's device side served back, with no device model behind it.

`replay_rig(clock, recording)` builds a `Rig` whose serial endpoints, I2C bus and SPI devices
answer from a recorded trace (`Recording.from_events`), as umockdev replays a recorded
ioctl stream: each host request is compared with the next one the recording has on that
port, and when it matches, the device gives the recorded reply at the recorded delay:

- serial: host bytes are matched one by one as the device's UART receives them (at the stop
  bit's sample, `protocol.uart.LineConfig.stop_sample_ns`); the recorded dev>host bytes that
  followed a host byte are sent that long after the host byte arrives as they were in the
  recording (the delay from the recorded byte's sample to the reply's first start bit);
- I2C (`ReplayI2CBus`, one whole combined transaction at a time): the same addresses, R/W,
  write bytes and read lengths in the same order; the reply is the recorded read bytes, or
  the recorded NAK;
- SPI (`ReplaySPI`): the same MOSI bytes per transfer; the reply is the recorded MISO bytes.

The first request that does not match is a `Divergence` with its position (port, request
number on the port, the recorded event's trace line and time, what was expected and what
came) kept in `ReplayState`, and traced as a ``violation``. From then on the port stops
answering as a device that is not there does (serial silent, I2C NAK, SPI MISO 0x00), so
the program fails soon and the report names the first difference. `ReplayState.unconsumed`
lists ports whose recording the program did not finish.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from emulators.buses.i2c import I2CBus, I2CMsg, I2CNak
from emulators.buses.serial_line import SerialLine
from emulators.clock import Clock
from emulators.devices.model import Emit, Note
from emulators.ports.serial_port import SerialEndpoint
from emulators.rig import Rig
from protocol.uart import LineConfig

DEFAULT_LINES = {"srf02": "9600 8N2", "tic": "9600 8N1"}
ADNS_SPI_MODE = 3
PROMPT_NS = 1_000_000  # replies due within this of a request go on the line at once (see ReplaySerial._prompt)


@dataclass(frozen=True)
class Divergence:
    port: str
    request: int  # 1-based, per port: host byte (serial), transaction, transfer
    recorded: str  # what the recording has there ("end of the recording" past its end)
    got: str
    t_ns: int  # when it came (the replay's clock)
    line: int | None = None  # the recorded event's line in the trace file

    def describe(self) -> str:
        where = f" (trace line {self.line})" if self.line is not None else ""
        return (
            f"{self.port}: request {self.request}{where}: the recording has {self.recorded}, "
            f"the program sent {self.got} at {self.t_ns / 1e6:.3f} ms"
        )


@dataclass
class ReplayState:
    """What every recorded port shares: the divergences and each port's progress."""

    divergences: list[Divergence] = field(default_factory=list)
    progress: dict[str, tuple[int, int]] = field(default_factory=dict)  # port -> (matched, recorded)

    def diverge(self, d: Divergence) -> Note:
        self.divergences.append(d)
        return Note(d.t_ns, "violation", {"why": f"replay: {d.describe()}", "replay": True})

    @property
    def unconsumed(self) -> list[str]:
        return [f"{p}: {done} of {total} requests made" for p, (done, total) in self.progress.items() if done < total]

    @property
    def ok(self) -> bool:
        return not self.divergences and not self.unconsumed


# --- the recording ----------------------------------------------------------------------------


@dataclass
class SerialStep:
    host: int | None  # a host byte expected, or None for a reply
    reply: bytes = b""
    delay_ns: int = 0  # reply: after the preceding host byte's sample (or the start)
    line: int | None = None
    t_ns: int = 0


@dataclass
class Recording:
    """Per port, the requests and replies of a trace, in order."""

    serial: dict[str, list[SerialStep]] = field(default_factory=dict)
    serial_lines: dict[str, tuple[LineConfig, LineConfig]] = field(default_factory=dict)  # host, device
    i2c: dict[str, list[tuple[dict[str, Any], int | None]]] = field(default_factory=dict)
    spi: dict[str, list[tuple[dict[str, Any], int | None]]] = field(default_factory=dict)

    @classmethod
    def from_events(cls, events: Iterable[dict[str, Any]], first_line: int = 2) -> Recording:
        """``events`` in trace order; ``first_line`` is the first event's line in the file."""
        rec = cls()
        last_sample: dict[str, int] = {}
        for n, ev in enumerate(events):
            lineno = first_line + n
            port, kind = ev["port"], ev["kind"]
            if kind == "line" and "baud" in ev:
                host = LineConfig(ev["baud"], min(ev["bits"], 8), ev["parity"], ev["stop"])
                dev = LineConfig.parse(ev["device"]) if isinstance(ev.get("device"), str) else None
                old = rec.serial_lines.get(port)
                rec.serial_lines[port] = (host, dev or (old[1] if old else _default_line(port)))
            elif kind == "serial":
                steps = rec.serial.setdefault(port, [])
                data = bytes.fromhex(ev["data"])
                if ev["dir"] == "host>dev":
                    cfg = LineConfig.parse(ev["line"]) if ev.get("line") else rec.host_line(port)
                    for i, b in enumerate(data):
                        sample = ev["t_ns"] + round(i * cfg.frame_bits * cfg.bit_ns) + cfg.stop_sample_ns
                        steps.append(SerialStep(b, line=lineno, t_ns=ev["t_ns"]))
                        last_sample[port] = sample
                else:
                    delay = max(0, ev["t_ns"] - last_sample.get(port, 0))
                    steps.append(SerialStep(None, data, delay, lineno, ev["t_ns"]))
            elif kind == "i2c":
                rec.i2c.setdefault(port, []).append((ev, lineno))
            elif kind == "spi":
                rec.spi.setdefault(port, []).append((ev, lineno))
        return rec

    def host_line(self, port: str) -> LineConfig:
        return self.serial_lines[port][0] if port in self.serial_lines else _default_line(port)

    def device_line(self, port: str) -> LineConfig:
        return self.serial_lines[port][1] if port in self.serial_lines else _default_line(port)


def _default_line(port: str) -> LineConfig:
    return LineConfig.parse(next((v for k, v in DEFAULT_LINES.items() if k in port.lower()), "9600 8N1"))


# --- serial -----------------------------------------------------------------------------------


class ReplaySerial:
    """A `SerialModel` that answers from the recorded steps of one serial port."""

    def __init__(self, port: str, steps: list[SerialStep], state: ReplayState) -> None:
        self.port = port
        self.steps = steps
        self.state = state
        self.pos = 0
        self.requests = sum(1 for s in steps if s.host is not None)
        self.matched = 0
        self.failed = False
        self.pending: list[Emit] = []
        self.notes: list[Note] = []
        self._schedule(0)  # replies the recording starts with
        self._progress()

    def _progress(self) -> None:
        self.state.progress[self.port] = (self.matched, self.requests)

    def _schedule(self, t_ns: int) -> None:
        while self.pos < len(self.steps) and self.steps[self.pos].host is None:
            step = self.steps[self.pos]
            self.pending.append(Emit(t_ns + step.delay_ns, step.reply))
            self.pos += 1

    def _prompt(self, t_ns: int) -> list[Emit]:
        """Replies due within a frame time of ``t_ns`` go to the line now, with their future
        start (as a device model returns them): the line starts them on time without waiting
        for a clock callback. Later ones (a send-back after ranging) wait in ``poll``."""
        soon = [e for e in self.pending if e.t_ns - t_ns <= PROMPT_NS]
        self.pending = [e for e in self.pending if e.t_ns - t_ns > PROMPT_NS]
        return soon

    def receive(self, t_ns: int, data: bytes) -> list[Emit]:
        for b in data:
            if self.failed:
                return []
            step = self.steps[self.pos] if self.pos < len(self.steps) else None
            if step is None or step.host != b:
                recorded = "the end of the recording" if step is None else f"host byte 0x{step.host:02x}"
                self.failed = True
                self.pending.clear()
                d = Divergence(self.port, self.matched + 1, recorded, f"0x{b:02x}", t_ns, step.line if step else None)
                self.notes.append(self.state.diverge(d))
                return []
            self.pos += 1
            self.matched += 1
            self._progress()
            self._schedule(t_ns)
        return self._prompt(t_ns)

    def poll(self, t_ns: int) -> list[Emit]:
        due = [e for e in self.pending if e.t_ns <= t_ns]
        self.pending = [e for e in self.pending if e.t_ns > t_ns]
        return due

    def next_deadline(self) -> int | None:
        return min((e.t_ns for e in self.pending), default=None)

    def take_notes(self) -> list[Note]:
        notes, self.notes = self.notes, []
        return notes


# --- I2C --------------------------------------------------------------------------------------


def _msg_text(m: dict[str, Any]) -> str:
    op = "read" if m["op"] == "r" else "write"
    if m["op"] == "r":
        return (
            f"{op} 0x{m['addr']:02x} {len(bytes.fromhex(m.get('data', '')))} bytes"
            if "data" in m
            else f"{op} 0x{m['addr']:02x}"
        )
    return f"{op} 0x{m['addr']:02x} [{m.get('data', '')}]"


def _request_text(msgs: Iterable[I2CMsg]) -> str:
    return ", ".join(
        f"read 0x{m.addr:02x} {m.length} bytes" if m.read else f"write 0x{m.addr:02x} [{m.data.hex()}]" for m in msgs
    )


def _recorded_text(msgs: list[dict[str, Any]]) -> str:
    return ", ".join(_msg_text(m) for m in msgs)


class RecordedAddress:
    """An address the recording has, in the bus's device table (`ReplayI2CBus.transfer`
    answers for it; an `I2CModel` in form only)."""

    def __init__(self, address7: int) -> None:
        self.address7 = address7
        self.name = f"recorded@0x{address7:02x}"

    def ack_address(self, t_ns: int, read: bool) -> bool:
        return True

    def write(self, t_ns: int, data: bytes) -> None:
        pass

    def read(self, t_ns: int, length: int) -> bytes:
        return bytes(length)

    def take_notes(self) -> list[Note]:
        return []


class ReplayI2CBus(I2CBus):
    """An `I2CBus` whose whole transactions are matched against the recorded ones."""

    def __init__(self, port: str, recorded: list[tuple[dict[str, Any], int | None]], state: ReplayState) -> None:
        super().__init__(None, port=port)
        self.recorded = recorded
        self.state = state
        self.pos = 0
        self.failed = False
        for ev, _ in recorded:  # the addresses the recording has, for the rig's listing
            for m in ev["msgs"]:
                self.devices.setdefault(m["addr"], RecordedAddress(m["addr"]))
        state.progress[port] = (0, len(recorded))

    @staticmethod
    def _matches(rec: list[dict[str, Any]], msgs: list[I2CMsg]) -> bool:
        if len(rec) != len(msgs):
            return False
        for r, m in zip(rec, msgs):
            if r["addr"] != m.addr or (r["op"] == "r") != m.read:
                return False
            if r.get("nak"):
                continue
            data = bytes.fromhex(r.get("data", ""))
            if (len(data) != m.length) if m.read else (data != m.data):
                return False
        return True

    def transfer(self, t_ns: int, msgs: list[I2CMsg]) -> list[bytes]:
        with self._lock:
            rec = self.recorded[self.pos] if self.pos < len(self.recorded) else None
            logged: list[dict[str, object]] = []
            try:
                if (
                    self.failed
                    or rec is None
                    or not self._matches(_until_nak(rec[0]["msgs"]), msgs[: _nak_len(rec[0])])
                ):
                    if not self.failed:
                        self.failed = True
                        recorded = "the end of the recording" if rec is None else _recorded_text(rec[0]["msgs"])
                        d = Divergence(
                            self.port, self.pos + 1, recorded, _request_text(msgs), t_ns, rec[1] if rec else None
                        )
                        note = self.state.diverge(d)
                        if self.trace is not None:
                            self.trace.emit(note.t_ns, self.port, note.kind, **note.fields)
                    logged.append(
                        {"addr": msgs[0].addr if msgs else 0, "op": "r" if msgs and msgs[0].read else "w", "nak": True}
                    )
                    raise I2CNak(msgs[0].addr if msgs else 0, 0)
                self.pos += 1
                self.state.progress[self.port] = (self.pos, len(self.recorded))
                results = []
                for r in rec[0]["msgs"]:
                    if r.get("nak"):
                        logged.append(dict(r))
                        raise I2CNak(r["addr"], len(logged) - 1)
                    logged.append(dict(r))
                    if r["op"] == "r":
                        results.append(bytes.fromhex(r["data"]))
                return results
            finally:
                if self.trace is not None:
                    ack = not (logged and logged[-1].get("nak"))
                    self.trace.emit(t_ns, self.port, "i2c", addr=msgs[0].addr if msgs else 0, msgs=logged, ack=ack)


def _nak_len(ev: dict[str, Any]) -> int:
    """How many of the host's messages the recording saw (a NAK ends the transaction there)."""
    return len(_until_nak(ev["msgs"]))


def _until_nak(msgs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for i, m in enumerate(msgs):
        if m.get("nak"):
            return msgs[: i + 1]
    return msgs


# --- SPI --------------------------------------------------------------------------------------


class ReplaySPI:
    """An `SPIModel` answering each transfer with the recorded MISO bytes."""

    spi_lsb_first = False
    spi_max_hz = 1_000_000_000

    def __init__(self, port: str, recorded: list[tuple[dict[str, Any], int | None]], state: ReplayState) -> None:
        self.port = port
        self.recorded = recorded
        self.state = state
        self.pos = 0
        self.failed = False
        self.notes: list[Note] = []
        self.spi_mode = int(recorded[0][0].get("mode", ADNS_SPI_MODE)) if recorded else ADNS_SPI_MODE
        state.progress[port] = (0, len(recorded))

    def select(self, t_ns: int) -> None:
        pass

    def deselect(self, t_ns: int) -> None:
        pass

    def transfer(self, t_ns: int, tx: bytes, byte_ns: int) -> bytes:
        rec = self.recorded[self.pos] if self.pos < len(self.recorded) else None
        if self.failed or rec is None or bytes.fromhex(rec[0]["tx"]) != bytes(tx):
            if not self.failed:
                self.failed = True
                recorded = "the end of the recording" if rec is None else f"MOSI [{rec[0]['tx']}]"
                d = Divergence(
                    self.port, self.pos + 1, recorded, f"MOSI [{bytes(tx).hex()}]", t_ns, rec[1] if rec else None
                )
                self.notes.append(self.state.diverge(d))
            return bytes(len(tx))
        self.pos += 1
        self.state.progress[self.port] = (self.pos, len(self.recorded))
        return bytes.fromhex(rec[0]["rx"])

    def take_notes(self) -> list[Note]:
        notes, self.notes = self.notes, []
        return notes


# --- the rig ----------------------------------------------------------------------------------


def replay_rig(clock: Clock, recording: Recording, state: ReplayState, spi_port: str = "spi0.0") -> Rig:
    """A `Rig` of recorded devices (no trace yet: `Rig.attach_trace`). The SPI device served at
    the rig's first SPI path answers from ``spi_port``'s recording (the trace's SPI port)."""
    rig = Rig(clock, None)
    for port, steps in recording.serial.items():
        line = SerialLine(recording.device_line(port), port=port)
        model = ReplaySerial(port, steps, state)
        rig.serial_endpoints[port] = SerialEndpoint(
            port, model, line, clock, None, description={"device": f"recorded {port}"}
        )
    i2c_ports = list(recording.i2c)
    rig.i2c_bus = ReplayI2CBus(
        i2c_ports[0] if i2c_ports else "i2c", recording.i2c.get(i2c_ports[0], []) if i2c_ports else [], state
    )
    if not i2c_ports:
        state.progress.pop("i2c", None)
    for dev in rig.i2c_bus.devices.values():
        rig.devices[getattr(dev, "name", "recorded")] = dev
    spi = recording.spi.get(spi_port) or next(iter(recording.spi.values()), None)
    if spi is not None:
        rig.spi_devices["adns3080"] = ReplaySPI(spi_port, spi, state)  # the only SPI device; the name ports look up
    rig.description = {
        "replay": {
            "serial": sorted(recording.serial),
            "i2c": {p: len(v) for p, v in recording.i2c.items()},
            "spi": {p: len(v) for p, v in recording.spi.items()},
        }
    }
    return rig
