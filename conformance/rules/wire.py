"""Decoders shared by the rules: what the host did on each wire, from the trace events alone.

Each decoder reads the events a real capture would hold (serial bytes with their direction,
I2C transactions, SPI transfers) and gives the device-level view: SRF02 serial frames, I2C
register accesses with the register pointer kept per address across transactions (a pointer
write then plain reads, as C ``write()``/``read()`` and Arduino Wire do), Tic commands on
serial and I2C, Tic variable reads with their replies, ADNS-3080 register accesses with their
wire times.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from protocol import adns3080 as adns
from protocol import srf02, tic

from .base import Context, Event

SRF02_I2C = range(0x70, 0x80)  # docs/devices/srf02.md SRF02-I2C-1: 0xE0..0xFE, 7-bit 0x70..0x7F
CMPS03_I2C = range(0x60, 0x68)  # docs/devices/cmps03.md CMPS03-I2C-2, CMPS03-REG-5
TIC_I2C_DEFAULT = tic.DEFAULT_DEVICE_NUMBER  # docs/devices/tic.md TIC-LINK-2


def hexdata(ev: Event, key: str = "data") -> bytes:
    try:
        return bytes.fromhex(str(ev.get(key, "")))
    except ValueError:
        return b""


def is_srf02_port(port: str) -> bool:
    return port.startswith("srf02")


def is_tic_port(port: str) -> bool:
    return port.startswith("tic")


def host_activity_end(events: Sequence[Event]) -> int:
    """The time of the host's last action on any wire (0 if none)."""
    end = 0
    for ev in events:
        if (ev["kind"] == "serial" and ev.get("dir") == "host>dev") or ev["kind"] in ("i2c", "spi"):
            end = max(end, int(ev["t_ns"]))
    return end


# --- SRF02 serial -------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    t_ns: int
    port: str
    address: int
    command: int
    ev: Event


def srf02_frames(events: Sequence[Event]) -> Iterator[Frame]:
    """Every 2-byte frame the host sent on an SRF02 serial line; a lone byte pairs with the
    next one (docs/devices/srf02.md SRF02-SER-2, SRF02-DEC-6)."""
    parsers: dict[str, srf02.SerialCommandParser] = {}
    for ev in events:
        if ev["kind"] != "serial" or ev.get("dir") != "host>dev" or not is_srf02_port(str(ev["port"])):
            continue
        parser = parsers.setdefault(ev["port"], srf02.SerialCommandParser())
        for address, command in parser.feed(hexdata(ev)):
            yield Frame(int(ev["t_ns"]), ev["port"], address, command, ev)


# --- I2C register accesses ------------------------------------------------------------------


@dataclass(frozen=True)
class Access:
    """One I2C message as a register access: ``op`` "w" (``reg``: the first register written,
    ``data`` the bytes after the pointer) or "r" (``reg``: where the read began). ``selected``:
    the host wrote the pointer itself (in this or an earlier transaction) since the last
    register write moved it."""

    t_ns: int
    port: str
    addr: int
    op: str
    reg: int | None
    data: bytes
    selected: bool
    ev: Event


def i2c_accesses(events: Sequence[Event], addresses: range | set[int] | frozenset[int]) -> Iterator[Access]:
    """Register accesses to the devices at ``addresses`` (24xx-EEPROM style: a write's first
    byte is the pointer; reads and writes move it on), from acknowledged transactions only."""
    pointer: dict[tuple[str, int], tuple[int, bool]] = {}
    for ev in events:
        if ev["kind"] != "i2c" or not ev.get("ack"):
            continue
        for msg in ev.get("msgs", []):
            if not isinstance(msg, dict) or msg.get("nak") or "data" not in msg:
                continue
            addr = msg.get("addr", ev.get("addr"))
            if addr not in addresses:
                continue
            key = (str(ev["port"]), int(addr))  # type: ignore[arg-type]  # addr is in `addresses`
            data = bytes.fromhex(msg["data"])
            t = int(ev["t_ns"])
            if msg.get("op") == "w":
                if not data:
                    continue  # an address probe sets no pointer
                reg, body = data[0], data[1:]
                pointer[key] = ((reg + len(body)) % 256, not body)
                yield Access(t, key[0], key[1], "w", reg, body, True, ev)
            else:
                known = pointer.get(key)
                if known is None:
                    yield Access(t, key[0], key[1], "r", None, data, False, ev)
                    continue
                pointer[key] = ((known[0] + len(data)) % 256, known[1])
                yield Access(t, key[0], key[1], "r", known[0], data, known[1], ev)


def registers_read(acc: Access) -> dict[int, int]:
    """Register -> value of a read access (empty if the pointer is unknown)."""
    if acc.op != "r" or acc.reg is None:
        return {}
    return {(acc.reg + i) % 256: b for i, b in enumerate(acc.data)}


# --- Tic commands ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TicCmd:
    """A Tic command (``cmd`` None: a malformed packet, ``why`` says what)."""

    t_ns: int
    key: str  # "tic" (serial port name) or "i2c:14"
    cmd: int | None
    value: Any
    raw: bytes
    why: str | None
    ev: Event


def tic_i2c_addresses(ctx: Context) -> set[int]:
    listed = ctx.i2c_addresses()
    if listed is None:
        return {TIC_I2C_DEFAULT}
    found = {a for a in listed if a not in SRF02_I2C and a not in CMPS03_I2C}
    return found or {TIC_I2C_DEFAULT}


def _i2c_tic_command(data: bytes) -> tuple[int | None, Any, str | None]:
    """docs/devices/tic.md TIC-I2C-1, TIC-I2C-2, TIC-DEC-9: exact write lengths on I2C."""
    cmd = data[0]
    if cmd not in tic.COMMANDS:
        return None, None, f"unknown command 0x{cmd:02X}"
    fmt = tic.COMMANDS[cmd][1]
    want = {tic.Format.QUICK: (1,), tic.Format.W7: (2,), tic.Format.W32: (5,), tic.Format.BLOCK_READ: (1, 2, 3)}[fmt]
    if len(data) not in want:
        lengths = " or ".join(str(n) for n in want)
        return None, None, f"{tic.COMMANDS[cmd][0]} (0x{cmd:02X}) is {lengths} byte(s) on I2C, got {len(data)}"
    if fmt is tic.Format.W32:
        return cmd, tic.decode_i2c32(data[1:], signed=cmd in tic.SIGNED_32), None
    if fmt is tic.Format.W7:
        if data[1] & 0x80:
            return None, None, f"{tic.COMMANDS[cmd][0]} data byte 0x{data[1]:02X} has bit 7 set"
        return cmd, data[1], None
    if fmt is tic.Format.BLOCK_READ:
        return cmd, (data[1] if len(data) > 1 else None), None
    return cmd, None, None


def tic_commands(events: Sequence[Event], ctx: Context) -> Iterator[TicCmd]:
    """Every command the host sent a Tic, on its serial lines and on I2C, in trace order."""
    parsers: dict[str, tic.SerialCommandParser] = {}
    addrs = tic_i2c_addresses(ctx)
    for ev in events:
        t = int(ev["t_ns"])
        if ev["kind"] == "serial" and ev.get("dir") == "host>dev" and is_tic_port(str(ev["port"])):
            parser = parsers.setdefault(ev["port"], tic.SerialCommandParser())
            for item in parser.feed(hexdata(ev)):
                if isinstance(item, tic.Command):
                    yield TicCmd(t, ev["port"], item.cmd, item.value, item.raw, None, ev)
                else:
                    yield TicCmd(t, ev["port"], None, None, item.raw, item.why, ev)
        elif ev["kind"] == "i2c" and ev.get("ack") and ev.get("addr") in addrs:
            for msg in ev.get("msgs", []):
                if msg.get("op") != "w" or not msg.get("data"):
                    continue
                data = bytes.fromhex(msg["data"])
                cmd, value, why = _i2c_tic_command(data)
                yield TicCmd(t, f"{ev['port']}:{ev['addr']}", cmd, value, data, why, ev)


READ_VARIABLE = (tic.GET_VARIABLE, tic.GET_VARIABLE_AND_CLEAR_ERRORS)


@dataclass(frozen=True)
class TicRead:
    t_ns: int
    key: str
    offset: int
    data: bytes


def tic_variable_reads(events: Sequence[Event], ctx: Context) -> Iterator[TicRead]:
    """Get-variable replies: serial (the block read's reply bytes that follow on the line) and
    I2C (a ``[cmd, offset]`` write, then a read in the same or the next transaction)."""
    pending: dict[str, tuple[int, int, bytearray, int]] = {}  # serial port -> offset, length, got, t
    i2c_offset: dict[str, int] = {}
    addrs = tic_i2c_addresses(ctx)
    parsers: dict[str, tic.SerialCommandParser] = {}
    for ev in events:
        port = str(ev["port"])
        if ev["kind"] == "serial" and is_tic_port(port):
            if ev.get("dir") == "host>dev":
                parser = parsers.setdefault(port, tic.SerialCommandParser())
                for item in parser.feed(hexdata(ev)):
                    if isinstance(item, tic.Command) and item.cmd in READ_VARIABLE and isinstance(item.value, tuple):
                        offset, length = item.value
                        pending[port] = (offset, length, bytearray(), int(ev["t_ns"]))
            elif port in pending:
                offset, length, got, _t0 = pending[port]
                got.extend(hexdata(ev))
                if len(got) >= length:
                    del pending[port]
                    yield TicRead(int(ev["t_ns"]), port, offset, bytes(got[:length]))
        elif ev["kind"] == "i2c" and ev.get("ack") and ev.get("addr") in addrs:
            key = f"{port}:{ev['addr']}"
            for msg in ev.get("msgs", []):
                data = bytes.fromhex(msg.get("data", "")) if "data" in msg else b""
                if msg.get("op") == "w" and data:
                    if data[0] in READ_VARIABLE and len(data) >= 2:
                        i2c_offset[key] = data[1]
                    elif not (data[0] in READ_VARIABLE and key in i2c_offset):
                        i2c_offset.pop(key, None)  # a lone [cmd] after a set-up is SMBus's read (TIC-I2C-2)
                elif msg.get("op") == "r" and data and key in i2c_offset:
                    yield TicRead(int(ev["t_ns"]), key, i2c_offset.pop(key), data)


# --- ADNS-3080 SPI ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SpiAccess:
    """One ADNS-3080 register access from ``t_ns`` (its address byte's start). Times (ns, None
    when the trace lacks the byte time):
    ``addr_edge_ns`` the address byte's last rising SCLK edge, ``data_ns`` where the data
    byte starts, ``end_ns`` the end of the access's last byte."""

    t_ns: int
    port: str
    reg: int
    write: bool
    data: bytes
    addr_edge_ns: int | None
    data_ns: int | None
    end_ns: int | None
    ev: Event


def _byte_ns(ev: Event) -> int | None:
    if isinstance(ev.get("byte_ns"), int) and ev["byte_ns"] > 0:
        return int(ev["byte_ns"])
    speed = ev.get("speed_hz")
    if isinstance(speed, int) and speed > 0:
        return -(-8 * 1_000_000_000 // speed)
    return None


def spi_accesses(events: Sequence[Event], port_prefix: str = "spi") -> Iterator[SpiAccess]:
    """docs/devices/adns3080.md ADNS-SPI-2: a write is the address with bit 7 set then the
    data byte; a read the address with bit 7 clear, then the data clocked out, in one transfer
    or split over two (address, then data), as spidev hosts do (ADNS-DEC-4)."""
    pending: dict[str, tuple[int, bool, int | None, int]] = {}  # port -> reg, write, edge, start
    for ev in events:
        if ev["kind"] != "spi" or not str(ev["port"]).startswith(port_prefix):
            continue
        tx, rx = hexdata(ev, "tx"), hexdata(ev, "rx")
        port, t, bns = str(ev["port"]), int(ev["t_ns"]), _byte_ns(ev)
        if not tx:
            continue
        end = t + len(tx) * bns if bns is not None else None
        if port in pending:
            reg, write, edge, start = pending.pop(port)
            if write or (not tx[0] & adns.WRITE_BIT and all(b == 0 for b in tx)):
                data = tx[:1] if write else rx
                yield SpiAccess(start, port, reg, write, data, edge, t, end, ev)
                continue
        write = bool(tx[0] & adns.WRITE_BIT)
        reg = tx[0] & ~adns.WRITE_BIT & 0xFF
        edge = t + bns - bns // 16 if bns is not None else None  # half a bit before the byte ends
        if len(tx) == 1:
            pending[port] = (reg, write, edge, t)
            continue
        data = tx[1:] if write else rx[1:]
        yield SpiAccess(t, port, reg, write, data, edge, t + bns if bns is not None else None, end, ev)
