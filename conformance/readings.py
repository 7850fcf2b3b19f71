"""Readings against the devices: what a program believes, judged by what the device presented.

A program under test (the DUT) may print its readings on stdout as JSON lines
(docs/conform.md, "Readings")::

    {"device": "srf02", "value": 123, "unit": "cm"}
    {"device": "cmps03", "value": 271.5, "unit": "deg"}
    {"device": "adns3080", "quantity": "dx", "value": -3}
    {"device": "tic", "value": 400}

`presented_values(events)` reads from a trace what each device put on the wire: the SRF02's
2-byte results (serial send-backs and 0x5E replies, I2C reads of registers 2-3) in the unit its
last ranging command chose (docs/devices/srf02.md SRF02-RES-1, SRF02-CMD-1, SRF02-CMD-2,
SRF02-CMD-5), the CMPS03's bearing byte and word (CMPS03-REG-2, CMPS03-REG-3), the ADNS-3080's
Delta_X / Delta_Y (ADNS-MOT-2, ADNS-MOT-5), the Tic's current position (TIC-VAR-1, TIC-I2C-1).
Replies are paired with their requests across injected faults (docs/conform.md, "Across
injected faults"): a damaged reply counts as the device meant it (a serial fault's ``reply``, a
``corrupt``'s flipped bit undone), one whose value the host could not have had (truncated, lost,
read under ``busy``) presents nothing, and bytes a fault kept from the device (``lost``, ``got``)
are not the device's requests. It reads only `protocol` and trace events, so it judges a capture of real hardware
the same way.

`check_readings(events, readings)` compares each reading with the device's latest value at the
line's time, within the unit's resolution, and returns `Finding`s (rule
``readings-match-device``): a wrong value (with a hint when it is the bytes swapped or the
number in another unit), a stale value (one the device presented before), a reading of a
device nothing read yet, and lines that look like readings but break the schema.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from conformance.rules.base import Finding
from protocol import adns3080 as adns
from protocol import cmps03, srf02, tic

RULE = "readings-match-device"
Event = dict[str, Any]

DEVICES = {"srf02": ("range",), "cmps03": ("bearing",), "adns3080": ("dx", "dy"), "tic": ("position",)}
# unit names a line may use -> the canonical unit
UNITS = {
    "srf02": {"cm": srf02.CM, "inch": srf02.INCH, "inches": srf02.INCH, "in": srf02.INCH, "us": srf02.US},
    "cmps03": {"deg": "deg", "degrees": "deg", "raw": "raw"},
    "adns3080": {"counts": "counts"},
    "tic": {"steps": "steps", "microsteps": "steps"},
}
DEFAULT_UNIT = {"adns3080": "counts", "tic": "steps"}
US_PER_UNIT = {srf02.INCH: srf02.US_PER_INCH, srf02.CM: srf02.US_PER_CM, srf02.US: 1}  # SRF02-DEC-1
FACTS = {"srf02": "SRF02-RES-1", "cmps03": "CMPS03-REG-3", "adns3080": "ADNS-MOT-2", "tic": "TIC-VAR-1"}
FIX = (
    "print what the device presented: decode the bytes as the fact says (byte order, sign, unit of "
    "the command you sent) and print a reading only after the read that produced it"
)
DEFAULT_LAG_NS = 20_000_000  # a line may report a value read up to this long before it was seen
TIC_I2C_ADDRESS = 14
CMPS03_ADDRESS = 0x60


@dataclass(frozen=True)
class Reading:
    """One reading line of the DUT: ``t_ns`` when it was seen (the rig's clock)."""

    t_ns: int
    lineno: int
    text: str
    device: str
    quantity: str
    value: float | None  # None: the DUT says "no echo" (JSON null)
    unit: str
    address: int | None = None
    port: str | None = None


@dataclass(frozen=True)
class Presented:
    """A value a device put on the wire: ``values`` by kind (``range``; the CMPS03's
    ``byte`` and ``word``; ``dx``/``dy``; ``position``), ``unit`` for the SRF02's range."""

    t_ns: int
    port: str
    device: str
    address: int | None
    quantity: str
    values: dict[str, int]
    unit: str = ""
    data: bytes = b""


# --------------------------------------------------------------------------- the DUT's lines


class ReadingError(ValueError):
    """A line that names a device but is not a valid reading."""


def _quoted(value: Any) -> str:
    """A value from the program's line as JSON, cut to 40 characters for a message."""
    return json.dumps(value)[:40]


def parse_reading(text: str, t_ns: int, lineno: int = 0) -> Reading | None:
    """The reading on one stdout line; None for a line that is not a reading (not a JSON
    object with ``device``); `ReadingError` for one that names a device but breaks the schema."""
    stripped = text.strip()
    if not stripped.startswith("{"):
        return None
    try:
        obj = json.loads(stripped)
    except (ValueError, RecursionError):
        return None
    if not isinstance(obj, dict) or "device" not in obj:
        return None
    device = obj["device"]
    if not isinstance(device, str) or device not in DEVICES:  # a list or object is unhashable
        raise ReadingError(f"device must be one of {', '.join(DEVICES)}, got {_quoted(device)}")
    quantities = DEVICES[device]
    quantity = obj.get("quantity", quantities[0] if len(quantities) == 1 else None)
    if not isinstance(quantity, str) or quantity not in quantities:
        raise ReadingError(f"{device}: quantity must be one of {', '.join(quantities)}, got {_quoted(quantity)}")
    value = obj.get("value", "missing")
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if value is not None and not (number and math.isfinite(value)):
        raise ReadingError(f"{device}: value must be a finite number (or null: no echo), got {_quoted(value)}")
    unit_name = obj.get("unit", DEFAULT_UNIT.get(device))
    if not isinstance(unit_name, str) or unit_name not in UNITS[device]:
        raise ReadingError(f"{device}: unit must be one of {', '.join(UNITS[device])}, got {_quoted(unit_name)}")
    address, port = obj.get("address"), obj.get("port")
    if address is not None and (isinstance(address, bool) or not isinstance(address, int)):
        raise ReadingError(f"{device}: address must be an integer, got {_quoted(address)}")
    if port is not None and not isinstance(port, str):
        raise ReadingError(f"{device}: port must be a string, got {_quoted(port)}")
    return Reading(int(t_ns), lineno, stripped, device, quantity, value, UNITS[device][unit_name], address, port)


# --------------------------------------------------------------------------- the wire


class _Replies:
    """The device's replies, paired with its requests across injected faults (docs/faults.md).

    ``expected`` holds the replies the device owes, in the order it answers them (its own
    parser's view of the bytes it received: a byte ``noise`` garbled counts as what the device
    ``got``, one marked ``lost`` never reached it). An unfaulted reply takes its length of the
    wire's bytes. A faulted one is named by its fault notes (``reply_no``, ``reply``: the bytes
    as the device meant them): its wire bytes are computed from the notes (``keep``, dropped,
    doubled, flipped bytes) and skipped, arriving late for a ``delay``, not at all when the
    port was closed; so a later reply is never read from a damaged one's bytes."""

    def __init__(self) -> None:
        self.expected: list[list[Any]] = []  # [length, tag, wire bytes or None, presented or None]
        self.buf = bytearray()
        self.first_t: int | None = None
        self.done = 0  # replies the device emitted so far (the wrapper's ``reply_no`` counts them)
        self.late: list[tuple[int, bytes]] = []  # delayed replies: (release t, wire bytes)

    def reset(self) -> None:
        """A power glitch: owed replies are never sent, held ones are lost."""
        self.expected.clear()
        self.late.clear()
        self.buf.clear()
        self.first_t = None

    def faulted(self, notes: list[Event]) -> Iterator[tuple[int, Any, bytes]]:
        """One reply's fault notes: the reply it was (by ``reply_no``), the bytes the host got
        instead; yields (t, tag, reply as meant) when the host could have got it."""
        first = notes[0]
        index = int(first.get("reply_no", self.done + 1)) - 1 - self.done
        if not 0 <= index < len(self.expected) or self.expected[index][2] is not None:
            index = next((i for i, e in enumerate(self.expected) if e[2] is None), -1)
        if index < 0:
            return
        meant = bytes.fromhex(first["reply"])
        kinds = {n["fault"] for n in notes}
        wire = bytearray(meant)
        keep = next((int(n["keep"]) for n in notes if n["fault"] == "truncate" and "keep" in n), len(meant))
        del wire[keep:]
        for n in sorted((n for n in notes if "byte" in n), key=lambda n: -int(n["byte"])):
            i = int(n["byte"])
            if i >= len(wire):
                continue
            if n["fault"] == "drop":
                del wire[i]
            elif n["fault"] == "duplicate":
                wire.insert(i, wire[i])
            elif n["fault"] == "corrupt" and "bit" in n:
                wire[i] ^= 1 << int(n["bit"])
        entry = self.expected[index]
        t = int(first["t_ns"])
        lost = "reopen" in kinds  # the port was closed: nothing went out
        if "delay" in kinds:
            delay = next(int(n["delay_ns"]) for n in notes if n["fault"] == "delay")
            t += delay
            if not lost:
                self.late.append((t, bytes(wire)))
            wire = bytearray()
        elif lost:
            wire = bytearray()
        entry[2] = bytes(wire)
        # truncated or lost: the host never had the value; damaged bytes: judged by the reply as meant
        if not lost and "truncate" not in kinds and len(meant) == entry[0]:
            entry[3] = (t, meant)
        yield from self._pair(t)

    def feed(self, t_ns: int, data: bytes) -> Iterator[tuple[int, Any, bytes]]:
        for release, late in list(self.late):
            if release <= t_ns and data.startswith(late):
                self.late.remove((release, late))
                data = data[len(late) :]
        if self.first_t is None:
            self.first_t = t_ns
        self.buf += data
        yield from self._pair(t_ns)

    def _pair(self, t_ns: int) -> Iterator[tuple[int, Any, bytes]]:
        while self.expected:
            n, tag, wire, presented = self.expected[0]
            size = n if wire is None else len(wire)
            if len(self.buf) < size:
                break
            self.expected.pop(0)
            self.done += 1
            reply, self.buf[:] = bytes(self.buf[:size]), self.buf[size:]
            if wire is None:
                yield (t_ns if self.first_t is None else self.first_t), tag, reply
            elif presented is not None:
                yield presented[0], tag, presented[1]
            self.first_t = t_ns if self.buf else None
        if not self.expected:
            self.buf.clear()
            self.first_t = None


def _byte_ns(line: Any) -> int:
    """One frame's time on the wire for a ``line`` like "9600 8N2" (start, data, parity, stop bits)."""
    try:
        baud, frame = str(line).split()
        bits = 1 + int(frame[0]) + (frame[1] != "N") + float(frame[2:])
        return max(1, int(bits * 1_000_000_000 / int(baud)))
    except (ValueError, IndexError, ZeroDivisionError):
        return 11 * 1_000_000_000 // 9600  # SRF02-LINK: 9600 8N2


REPLY_SLACK_NS = 5_000_000  # a reply's request may be logged up to this much later than its bytes' time


class _Received:
    """The bytes the device received, from the host's bytes and the faults on them: a ``lost``
    byte never arrived, a ``noise`` byte arrived as ``got``. Each host byte waits here with
    the time it arrives (one frame after the one before, from its ``line``) until that time
    has passed, so a fault noted at a byte's arrival finds that byte, not an earlier equal one."""

    def __init__(self) -> None:
        self.pending: list[tuple[int, int]] = []  # (arrival t, byte)
        self.free_ns = 0  # when the line is free for the next host byte

    def host(self, ev: Event, data: bytes) -> None:
        frame = _byte_ns(ev.get("line"))
        t = max(int(ev["t_ns"]), self.free_ns)
        for b in data:
            t += frame
            self.pending.append((t, b))
        self.free_ns = t

    def fault(self, ev: Event) -> tuple[bytes, bytes | None]:
        """(the bytes that arrived before the faulted one, what the device got for it: None when lost)."""
        value, t = ev.get("value"), int(ev["t_ns"])
        got = None if ev.get("lost") else ev.get("got", value)
        matches = [i for i, (_, b) in enumerate(self.pending) if b == value]
        if not matches:
            before = self.take(t)
        else:
            at = min(matches, key=lambda i: abs(self.pending[i][0] - t))
            before = bytes(b for _, b in self.pending[:at])
            del self.pending[: at + 1]
        return before, (bytes([got]) if isinstance(got, int) and 0 <= got < 256 else None)

    def take(self, t_ns: int | None = None) -> bytes:
        """The bytes that have arrived by ``t_ns`` (all of them without a time)."""
        n = len(self.pending) if t_ns is None else sum(1 for a, _ in self.pending if a <= t_ns)
        out = bytes(b for _, b in self.pending[:n])
        del self.pending[:n]
        return out


Requests = Callable[[bytes], Iterator[tuple[int, Any]]]  # received bytes -> (reply length, tag) per request


def _serial_replies(
    events: Sequence[Event], port: str, requests: Requests, new_parser: Callable[[], None]
) -> Iterator[tuple[int, Any, bytes]]:
    """(t, tag, reply) for each reply the device on ``port`` gave to a request ``requests``
    makes of the bytes it received, across the injected faults (see `_Replies`, `_Received`)."""
    replies, received = _Replies(), _Received()
    notes: list[Event] = []

    def deliver(data: bytes) -> None:
        for n, tag in requests(data):
            replies.expected.append([n, tag, None, None])

    def close_notes() -> Iterator[tuple[int, Any, bytes]]:
        if notes:
            group = notes[:]
            notes.clear()
            yield from replies.faulted(group)

    for ev in events:
        if ev["port"] != port:
            continue
        kind = ev["kind"]
        if kind == "fault" and ev.get("injected"):
            if ev.get("dir") == "host>dev":
                yield from close_notes()
                before, got = received.fault(ev)
                deliver(before)
                if ev.get("fault") == "reset":
                    new_parser()
                    replies.reset()
                elif ev.get("fault") == "reopen" and "until_ns" in ev:
                    replies.late.clear()  # held replies are lost
                if got is not None:
                    deliver(got)
            elif "reply" in ev:
                if notes and notes[0].get("reply_no") != ev.get("reply_no"):
                    yield from close_notes()
                deliver(received.take(int(ev["t_ns"]) + REPLY_SLACK_NS))
                notes.append(ev)
            continue
        if kind != "serial":
            continue
        yield from close_notes()
        data = bytes.fromhex(ev["data"])
        if ev["dir"] == "host>dev":
            received.host(ev, data)
            continue
        deliver(received.take(int(ev["t_ns"]) + REPLY_SLACK_NS))
        yield from replies.feed(ev["t_ns"], data)
    yield from close_notes()
    deliver(received.take())


def _srf02_answering(events: Sequence[Event], port: str) -> set[int] | None:
    """The bus addresses the trace shows answering (the emulator's ``src``/``device``
    ``srf02@N``); None when it does not say (a capture of real hardware): then every frame
    counts. A frame to another address (a ``noise``-garbled address byte) gets no reply."""
    found: set[int] = set()
    for ev in events:
        if ev["port"] == port:
            name = ev.get("src") or ev.get("device")
            if isinstance(name, str) and name.startswith("srf02@") and name[6:].isdigit():
                found.add(int(name[6:]))
    return found or None


def _srf02_serial(events: Sequence[Event], port: str) -> Iterator[Presented]:
    parser = [srf02.SerialCommandParser()]
    unit: dict[int, str] = {}
    answering = _srf02_answering(events, port)

    def requests(data: bytes) -> Iterator[tuple[int, Any]]:
        for addr, cmd in parser[0].feed(data):
            if answering is not None and addr not in answering:
                continue
            ranging = srf02.RANGING.get(cmd)
            if ranging is not None:
                unit[addr] = ranging.unit
                if ranging.auto:
                    yield 2, ("range", addr)
            elif cmd == srf02.GET_RANGE:
                yield 2, ("range", addr)
            elif cmd == srf02.GET_MINIMUM:
                yield 2, ("minimum", addr)
            elif cmd == srf02.GET_VERSION:
                yield 1, ("version", addr)

    def new_parser() -> None:
        parser[0] = srf02.SerialCommandParser()

    for t, (what, addr), reply in _serial_replies(events, port, requests, new_parser):
        if what == "range" and addr in unit:
            value = srf02.decode_result(reply)
            yield Presented(t, port, "srf02", addr, "range", {"range": value}, unit[addr], reply)


def _tic_serial(events: Sequence[Event], port: str) -> Iterator[Presented]:
    parser = [tic.SerialCommandParser()]

    def requests(data: bytes) -> Iterator[tuple[int, Any]]:
        for cmd in parser[0].feed(data):
            if isinstance(cmd, tic.Command) and isinstance(cmd.value, tuple):
                offset, length = cmd.value
                kind = "var" if cmd.cmd in (tic.GET_VARIABLE, tic.GET_VARIABLE_AND_CLEAR_ERRORS) else "setting"
                yield length, (kind, offset)

    def new_parser() -> None:
        parser[0] = tic.SerialCommandParser()

    for t, (kind, offset), block in _serial_replies(events, port, requests, new_parser):
        p = _tic_position(t, port, offset, block) if kind == "var" else None
        if p is not None:
            yield p


def _tic_position(t_ns: int, port: str, offset: int, block: bytes) -> Presented | None:
    """The current position (i32, little-endian, TIC-VAR-1) in a block of variables from ``offset``."""
    at = tic.Var.CURRENT_POSITION - offset
    if at < 0 or at + 4 > len(block):
        return None
    raw = block[at : at + 4]
    value = int.from_bytes(raw, "little", signed=True)
    return Presented(t_ns, port, "tic", None, "position", {"position": value}, "steps", raw)


class _I2CRegisters:
    """Per 7-bit address: the register pointer (kept across transactions) and the Tic's
    pending variable offset; yields what each read message presented."""

    def __init__(self) -> None:
        self.pointer: dict[int, int] = {}
        self.tic_offset: int | None = None
        self.unit: dict[int, str] = {}

    def write(self, addr: int, data: bytes) -> None:
        if not data:
            return
        if addr == TIC_I2C_ADDRESS:
            is_read = data[0] in (tic.GET_VARIABLE, tic.GET_VARIABLE_AND_CLEAR_ERRORS)
            if is_read and len(data) > 1:
                self.tic_offset = data[1]
            elif not (is_read and self.tic_offset is not None):
                self.tic_offset = None  # a lone [cmd] after a set-up is SMBus's read of it (TIC-I2C-2)
            return
        self.pointer[addr] = data[0] + len(data) - 1
        if addr in srf02.I2C_ADDRESSES7 and data[0] == srf02.REG_COMMAND and len(data) > 1:
            ranging = srf02.RANGING.get(data[1])
            if ranging is not None:
                self.unit[addr] = ranging.unit

    def read(self, t_ns: int, port: str, addr: int, data: bytes) -> Presented | None:
        if addr == TIC_I2C_ADDRESS:
            offset, self.tic_offset = self.tic_offset, None
            return None if offset is None else _tic_position(t_ns, port, offset, data)
        start = self.pointer.get(addr, 0)
        self.pointer[addr] = start + len(data)
        regs = {start + i: b for i, b in enumerate(data)}
        if addr == CMPS03_ADDRESS:
            values = {}
            if cmps03.REG_BEARING_BYTE in regs:
                values["byte"] = regs[cmps03.REG_BEARING_BYTE]
            if cmps03.REG_BEARING_HIGH in regs and cmps03.REG_BEARING_LOW in regs:
                values["word"] = regs[cmps03.REG_BEARING_HIGH] << 8 | regs[cmps03.REG_BEARING_LOW]
            return Presented(t_ns, port, "cmps03", None, "bearing", values, "", data) if values else None
        if addr in srf02.I2C_ADDRESSES7 and srf02.REG_RANGE_HIGH in regs and srf02.REG_RANGE_LOW in regs:
            value = regs[srf02.REG_RANGE_HIGH] << 8 | regs[srf02.REG_RANGE_LOW]
            address8 = srf02.address7_to_8(addr)
            unit = self.unit.get(addr, "")
            return Presented(t_ns, port, "srf02", address8, "range", {"range": value}, unit, data) if unit else None
        return None


_I2C_UNKNOWABLE = ("busy", "truncate", "duplicate", "reset")  # the read's bytes are not what the device meant


def _i2c_transaction(regs: _I2CRegisters, ev: Event, faults: list[Event]) -> Iterator[Presented]:
    """One transaction with the faults noted after it (docs/faults.md): a ``drop``ped write
    never reached the device (its pointer and command stay); a ``corrupt`` bit is undone;
    under ``busy``, ``truncate``, ``duplicate`` or ``reset`` the read's value is unknowable,
    so it presents nothing (a reading of it is judged by the values before)."""
    kinds = {f.get("fault") for f in faults}
    dropped = [f.get("why", "") for f in faults if f.get("fault") == "drop"]
    reads: list[tuple[int, bytearray]] = []
    for msg in ev["msgs"]:
        if msg.get("nak"):
            break
        addr, data = msg.get("addr", ev["addr"]), bytes.fromhex(msg.get("data", ""))
        if msg["op"] == "w":
            lost = next((w for w in dropped if f"write of {data.hex() or 'nothing'} " in w), None)
            if lost is not None:
                dropped.remove(lost)
                continue
            regs.write(addr, data)
        else:
            reads.append((addr, bytearray(data)))
    for f in faults:
        if f.get("fault") == "corrupt" and "byte" in f and "bit" in f and reads:
            last = reads[-1][1]
            if 0 <= f["byte"] < len(last):
                last[f["byte"]] ^= 1 << f["bit"]  # the byte the device presented
    unknowable = any(k in kinds for k in _I2C_UNKNOWABLE)
    for addr, read in reads:
        p = regs.read(ev["t_ns"], ev["port"], addr, bytes(read))
        if p is not None and not unknowable:
            yield p


def _i2c(events: Sequence[Event]) -> Iterator[Presented]:
    regs = _I2CRegisters()
    held: dict[str, tuple[Event, list[Event]]] = {}  # the last transaction per port, until its faults are in
    for ev in events:
        if ev["kind"] == "fault" and ev.get("injected") and ev["port"] in held:
            held[ev["port"]][1].append(ev)
            continue
        if ev["kind"] != "i2c":
            continue
        if ev["port"] in held:
            yield from _i2c_transaction(regs, *held.pop(ev["port"]))
        held[ev["port"]] = (ev, [])
    for port in sorted(held):
        yield from _i2c_transaction(regs, *held[port])


_SPI_UNKNOWABLE = ("busy", "truncate", "duplicate", "drop", "reset")  # MISO is not what the device meant


def _adns(events: Sequence[Event]) -> Iterator[Presented]:
    """Delta_X / Delta_Y reads (in one transfer, or address and data split over two), and
    Motion_Burst's bytes 1-2 (ADNS-MOT-2, ADNS-MOT-5). A transfer's fault notes follow it in
    the trace: a ``corrupt`` bit is undone; after the other faults the value is unknowable
    and presents nothing (docs/faults.md)."""
    waiting: dict[str, int] = {}
    held: dict[str, tuple[Event, list[Event]]] = {}

    def judge(ev: Event, faults: list[Event]) -> Iterator[Presented]:
        port, tx, rx = ev["port"], bytes.fromhex(ev.get("tx", "")), bytearray.fromhex(ev.get("rx", ""))
        if not tx:
            return
        for f in faults:
            if f.get("fault") == "corrupt" and "byte" in f and "bit" in f and 0 <= f["byte"] < len(rx):
                rx[f["byte"]] ^= 1 << f["bit"]
        unknowable = any(f.get("fault") in _SPI_UNKNOWABLE for f in faults)
        if port in waiting and not tx[0] & adns.WRITE_BIT and not any(tx):
            register, data = waiting.pop(port), bytes(rx)
        else:
            waiting.pop(port, None)
            if tx[0] & adns.WRITE_BIT:
                return
            if len(tx) == 1:
                if not unknowable:
                    waiting[port] = tx[0]
                return
            register, data = tx[0], bytes(rx[1:])
        if unknowable:
            return
        signed = [b - 256 if b & 0x80 else b for b in data]
        if register == adns.MOTION_BURST and len(data) >= 3:
            for name, value in (("dx", signed[1]), ("dy", signed[2])):
                yield Presented(ev["t_ns"], port, "adns3080", None, name, {name: value}, "counts", data[:3])
        elif register in (adns.DELTA_X, adns.DELTA_Y) and data:
            name = "dx" if register == adns.DELTA_X else "dy"
            yield Presented(ev["t_ns"], port, "adns3080", None, name, {name: signed[0]}, "counts", data[:1])

    for ev in events:
        if ev["kind"] == "fault" and ev.get("injected") and ev["port"] in held:
            held[ev["port"]][1].append(ev)
        elif ev["kind"] == "spi":
            if ev["port"] in held:
                yield from judge(*held.pop(ev["port"]))
            held[ev["port"]] = (ev, [])
    for port in sorted(held):
        yield from judge(*held[port])


def presented_values(events: Iterable[Event]) -> list[Presented]:
    """Every value the trace shows a device presenting, in time order. Serial ports are
    told apart by name: ``srf02`` (the SRF02 bus) and ``tic`` (the rig's names)."""
    evs = [e for e in events if isinstance(e.get("port"), str)]
    out = [
        *_srf02_serial(evs, "srf02"),
        *_tic_serial(evs, "tic"),
        *_i2c(evs),
        *_adns(evs),
    ]
    return sorted(out, key=lambda p: p.t_ns)


# --------------------------------------------------------------------------- comparing


def _circular(a: float, b: float) -> float:
    d = math.fmod(a - b, 360.0)
    return min(abs(d), 360.0 - abs(d))


def matches(reading: Reading, p: Presented) -> bool:
    """Whether ``reading`` says what ``p`` presented, within the unit's resolution."""
    v = reading.value
    if reading.device == "srf02":
        raw = p.values["range"]
        if v is None:
            return raw == 0  # SRF02-RES-1: 0 means no echo
        if reading.unit == p.unit:
            return abs(v - raw) < 1
        # SRF02-DEC-1: unit = us // k, so the device's value stands for [raw, raw + 1) * k us; the
        # line's for one of its units either way (rounded or floored); 58 and 148 us are 2.55 cm an
        # inch, not 2.54: a DUT converting with 2.54 is right within 1 %
        k_dev, k_line = US_PER_UNIT[p.unit], US_PER_UNIT[reading.unit]
        return abs(v * k_line - (raw + 0.5) * k_dev) <= k_dev / 2 + k_line + 0.01 * raw * k_dev
    if v is None:
        return False
    if reading.device == "cmps03":
        if reading.unit == "raw":
            return any(abs(v - x) < 1 for x in p.values.values())
        word, byte = p.values.get("word"), p.values.get("byte")
        res_byte = 360.0 / cmps03.BYTE_FULL_CIRCLE
        if not -res_byte <= v <= 360.0 + res_byte:  # a bearing, not a number that wraps to one
            return False
        return (word is not None and _circular(v, word / 10.0) <= 0.1) or (
            byte is not None and _circular(v, byte * res_byte) <= res_byte
        )
    return abs(v - p.values[reading.quantity]) < 1


def _hint(reading: Reading, p: Presented) -> str:
    """Why a reading may differ: the bytes swapped, another unit, a raw register value."""
    v = reading.value
    if v is None:
        return ""
    if reading.device == "srf02":
        raw = p.values["range"]
        if v == ((raw & 0xFF) << 8 | raw >> 8) and v != raw:
            return "; it is the result with its bytes swapped (SRF02-RES-1: high byte first)"
        if reading.unit != p.unit and abs(v - raw) < 1:
            return f"; it is the number the ranger gave in {p.unit} (SRF02-CMD-1), labelled {reading.unit}"
    if reading.device == "cmps03":
        word = p.values.get("word")
        if word is not None and v == ((word & 0xFF) << 8 | word >> 8) and v != word:
            return "; it is the word with its bytes swapped (CMPS03-REG-3: high byte first)"
        if word is not None and reading.unit == "deg" and abs(v - word) < 1:
            return "; it is the word in tenths of a degree (CMPS03-REG-3), not degrees"
    if reading.device == "tic":
        pos = p.values["position"]
        swapped = int.from_bytes(pos.to_bytes(4, "little", signed=True), "big", signed=True)
        if v == swapped and v != pos:
            return "; it is the position read big-endian (TIC-VAR-1: variables are little-endian)"
    return ""


def _show(p: Presented) -> str:
    parts = ", ".join(f"{k} {v}" for k, v in p.values.items())
    unit = f" {p.unit}" if p.unit and p.device == "srf02" else ""
    return f"{parts}{unit} (bytes {p.data.hex()}) at {p.t_ns / 1e6:.3f} ms"


STALE_LOOKBACK = 64  # how many earlier values of a device a wrong reading is compared with (to call it stale)


class _Index:
    """The presented values by (device, quantity, address, port) filter, each in time order
    with its times, built once per filter: a reading finds its candidates by bisection."""

    def __init__(self, presented: list[Presented]) -> None:
        self.presented = presented
        self._lists: dict[tuple[Any, ...], tuple[list[Presented], list[int]]] = {}

    def upto(self, r: Reading) -> tuple[list[Presented], int]:
        """(the values of r's device and quantity that r's address/port allow, how many of
        them were presented at or before r's line)."""
        key = (r.device, r.quantity, r.address, r.port)
        if key not in self._lists:
            ps = [
                p
                for p in self.presented
                if p.device == r.device
                and p.quantity == r.quantity
                and (r.address is None or p.address == r.address)
                and (r.port is None or p.port == r.port)
            ]
            self._lists[key] = (ps, [p.t_ns for p in ps])
        ps, times = self._lists[key]
        return ps, bisect.bisect_right(times, r.t_ns)


def check_readings(
    events: Iterable[Event], readings: Iterable[Reading], *, lag_ns: int = DEFAULT_LAG_NS
) -> list[Finding]:
    """Each reading against the device's value at its time (see the module docstring).

    A reading matches the latest value the device presented before the line was seen, or
    one presented later than the value the previous line of that device matched and at
    most ``lag_ns`` before the line (the DUT read again before its line reached us). A
    reading that matches neither is stale when it matches one of the STALE_LOOKBACK values
    before, else wrong."""
    index = _Index(presented_values(events))
    out: list[Finding] = []
    last_match: dict[tuple[str, str], int] = {}
    for r in readings:
        key = (r.device, r.quantity)
        ps, n = index.upto(r)
        evidence: dict[str, Any] = {"line": r.text, "lineno": r.lineno}
        fact = FACTS[r.device]
        if n == 0:
            out.append(
                Finding(
                    RULE,
                    r.t_ns,
                    r.port or r.device,
                    f"{r.device} {r.quantity} printed ({r.text}) before the device presented any on the wire",
                    fact=(fact,),
                    evidence=evidence,
                )
            )
            continue
        latest, since = ps[n - 1], last_match.get(key, -1)
        recent = [latest]
        for i in range(n - 2, -1, -1):
            if ps[i].t_ns < since or r.t_ns - ps[i].t_ns > lag_ns:
                break
            recent.append(ps[i])
        hit = next((p for p in recent if matches(r, p)), None)
        if hit is not None:
            last_match[key] = hit.t_ns
            continue
        evidence.update(device_value=latest.values, device_unit=latest.unit, device_t_ns=latest.t_ns)
        evidence["bytes"] = latest.data.hex()
        older = next((p for p in reversed(ps[max(0, n - 1 - STALE_LOOKBACK) : n - 1]) if matches(r, p)), None)
        if older is not None:
            message = (
                f"stale {r.device} {r.quantity}: the line ({r.text}) is what the device presented at "
                f"{older.t_ns / 1e6:.3f} ms; since then it presented {_show(latest)}"
            )
            evidence["matches_t_ns"] = older.t_ns
        else:
            message = f"{r.device} {r.quantity}: the line ({r.text}) is not what the device presented: {_show(latest)}"
            message += _hint(r, latest)
        out.append(Finding(RULE, r.t_ns, latest.port, message, fact=(fact,), evidence=evidence))
    return out


def schema_finding(t_ns: int, lineno: int, text: str, why: str) -> Finding:
    """A line that names a device but is not a valid reading (docs/conform.md's schema)."""
    return Finding(
        RULE,
        t_ns,
        "stdout",
        f"line {lineno} is not a valid reading ({why}): {text.strip()[:120]}",
        severity="warning",
        evidence={"line": text.strip(), "lineno": lineno},
    )
