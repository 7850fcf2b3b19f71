"""Trace events in words: what each transaction meant to the device it went to.

`Describer` is fed the events of one trace in order and returns, per event, a short text
such as ``SRF02 0x00: real range cm`` or ``CMPS03 read bearing word 2..3 -> 123.4 deg``.
It keeps a little state per port (a serial command waiting for its reply, an ADNS-3080
register address waiting for its data byte) and nothing else, so a listing of any size
runs in constant memory. Which device an event is for comes from the port name (serial:
``srf02`` / ``tic`` in it) and the I2C address (SRF02 0x70..0x7F, CMPS03 0x60..0x67, any
other: the Tic, default 14); an SPI port is the ADNS-3080 (the only SPI device here).

Pure: the codecs of protocol/ only. The facts decoded are those of docs/devices/*.md
(SRF02-CMD-1..6, TIC-CMD-1, TIC-VAR-1, CMPS03-I2C-1, CMPS03-REG-3, ADNS-REG-1, ADNS-MOT-5);
an undecodable payload is shown as hex with the reason, never guessed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from protocol import adns3080, cmps03, srf02, tic

SRF02_I2C = range(0x70, 0x80)
CMPS03_I2C = range(0x60, 0x68)

_SRF02_NAMES = {
    srf02.BURST: "burst (no ranging)",
    srf02.GET_VERSION: "get version",
    srf02.GET_RANGE: "get range",
    srf02.GET_MINIMUM: "get minimum",
    srf02.AUTOTUNE_RESTART: "autotune restart",
    srf02.CHANGE_ADDRESS_1: "change address 1/3",
    srf02.CHANGE_ADDRESS_2: "change address 2/3",
    srf02.CHANGE_ADDRESS_3: "change address 3/3",
}

_ADNS_REGS = [
    "PRODUCT_ID",
    "REVISION_ID",
    "MOTION",
    "DELTA_X",
    "DELTA_Y",
    "SQUAL",
    "PIXEL_SUM",
    "MAXIMUM_PIXEL",
    "CONFIGURATION_BITS",
    "EXTENDED_CONFIG",
    "DATA_OUT_LOWER",
    "DATA_OUT_UPPER",
    "SHUTTER_LOWER",
    "SHUTTER_UPPER",
    "FRAME_PERIOD_LOWER",
    "FRAME_PERIOD_UPPER",
    "MOTION_CLEAR",
    "FRAME_CAPTURE",
    "SROM_ENABLE",
    "FRAME_PERIOD_MAX_BOUND_LOWER",
    "FRAME_PERIOD_MAX_BOUND_UPPER",
    "FRAME_PERIOD_MIN_BOUND_LOWER",
    "FRAME_PERIOD_MIN_BOUND_UPPER",
    "SHUTTER_MAX_BOUND_LOWER",
    "SHUTTER_MAX_BOUND_UPPER",
    "SROM_ID",
    "OBSERVATION",
    "INVERSE_PRODUCT_ID",
    "PIXEL_BURST",
    "MOTION_BURST",
    "SROM_LOAD",
]
# register address -> the datasheet's name (Motion, Delta_X, SQUAL, ...), from protocol.adns3080's constants
_ADNS_NAMES = {
    getattr(adns3080, name): "SQUAL" if name == "SQUAL" else "_".join(w.capitalize() for w in name.split("_"))
    for name in _ADNS_REGS
}


def srf02_command(cmd: int) -> str:
    """An SRF02 command byte in words (SRF02-CMD-1..6)."""
    ranging = srf02.RANGING.get(cmd)
    if ranging is not None:
        return f"{'real' if ranging.real else 'fake'} range {ranging.unit}" + (" (send back)" if ranging.auto else "")
    return _SRF02_NAMES.get(cmd, f"unknown command 0x{cmd:02x}")


def _srf02_reply_kind(cmd: int) -> str | None:
    ranging = srf02.RANGING.get(cmd)
    if ranging is not None:
        return f"range {ranging.unit}" if ranging.auto else None
    return {srf02.GET_VERSION: "version", srf02.GET_RANGE: "range", srf02.GET_MINIMUM: "minimum"}.get(cmd)


def tic_variables(offset: int, data: bytes) -> str:
    """A get-variable reply as ``name value`` pairs (the Tic's variable layout)."""
    fields = tic.decode_block(offset, data)
    if not fields:
        return f"bytes {data.hex()}"
    parts = []
    for off, value in sorted(fields.items()):
        name = tic.Var(off).name.lower()
        if off == tic.Var.OPERATION_STATE and value in tic.OperationState._value2member_map_:
            parts.append(f"{name} {tic.OperationState(value).name.lower()}")
        else:
            parts.append(f"{name} {value}")
    return ", ".join(parts)


def tic_command(cmd: int, value: int | tuple[int, int] | None) -> str:
    """A Tic command and its decoded data (``set target position 800``)."""
    if cmd not in tic.COMMANDS:
        return f"unknown command 0x{cmd:02x}"
    name = tic.COMMANDS[cmd][0].replace("_", " ")
    if value is None:
        return name
    if isinstance(value, tuple):
        return f"{name} offset 0x{value[0]:02x} length {value[1]}"
    return f"{name} {value}"


def _tic_i2c_write(data: bytes) -> tuple[str, int | None]:
    """(text, block-read offset or None) for the write of a Tic I2C transaction."""
    cmd = data[0]
    if cmd not in tic.COMMANDS:
        return f"unknown command 0x{cmd:02x}", None
    fmt = tic.COMMANDS[cmd][1]
    body = data[1:]
    try:
        if fmt is tic.Format.QUICK:
            return tic_command(cmd, None), None
        if fmt is tic.Format.BLOCK_READ:
            return tic_command(cmd, None) + (f" offset 0x{body[0]:02x}" if body else ""), body[0] if body else None
        if fmt is tic.Format.W7:
            return tic_command(cmd, body[0]), None
        return tic_command(cmd, tic.decode_i2c32(body, signed=cmd in tic.SIGNED_32)), None
    except (IndexError, ValueError, tic.TicProtocolError):
        return f"{tic_command(cmd, None)} (short data {body.hex()})", None


def _cmps03_read(reg: int, data: bytes) -> str:
    """Register reads from ``reg`` on (CMPS03-I2C-1: reads continue with the next register)."""
    regs = {reg + i: b for i, b in enumerate(data)}
    parts = []
    if cmps03.REG_REVISION in regs:
        parts.append(f"revision {regs[cmps03.REG_REVISION]}")
    if cmps03.REG_BEARING_BYTE in regs:
        byte = regs[cmps03.REG_BEARING_BYTE]
        parts.append(f"bearing byte {byte} ({byte * 360 / cmps03.BYTE_FULL_CIRCLE:.1f} deg)")
    if cmps03.REG_BEARING_HIGH in regs and cmps03.REG_BEARING_LOW in regs:
        word = cmps03.decode_word(regs[cmps03.REG_BEARING_HIGH], regs[cmps03.REG_BEARING_LOW])
        deg = f"{word / 10:.1f} deg" if word < cmps03.WORD_FULL_CIRCLE else "out of range"
        parts.append(f"bearing word 2..3 -> {word} ({deg})")
    for high, name in ((4, "raw x"), (6, "raw y"), (8, "cal x"), (10, "cal y")):
        if high in regs and high + 1 in regs:
            parts.append(f"{name} {cmps03.decode_s16(regs[high], regs[high + 1])}")
    return f"read reg {reg}..{reg + len(data) - 1}: " + ", ".join(parts) if parts else f"read reg {reg}: {data.hex()}"


def _srf02_i2c_read(reg: int, data: bytes) -> str:
    regs = {reg + i: b for i, b in enumerate(data)}
    if data and all(b == srf02.BUSY_VALUE for b in data) and len(data) > 1:
        return f"read reg {reg}..: all 0xff (ranging, busy)"
    parts = []
    if srf02.REG_REVISION in regs:
        rev = regs[srf02.REG_REVISION]
        parts.append("revision 0xff (busy)" if rev == srf02.BUSY_VALUE else f"revision {rev}")
    for high, name in ((srf02.REG_RANGE_HIGH, "range"), (srf02.REG_MINIMUM_HIGH, "minimum")):
        if high in regs and high + 1 in regs:
            parts.append(f"{name} -> {(regs[high] << 8) | regs[high + 1]}")
    return f"read reg {reg}: " + ", ".join(parts) if parts else f"read reg {reg}: {data.hex()}"


def _i2c_device(addr: int) -> str:
    if addr in SRF02_I2C:
        return "SRF02"
    if addr in CMPS03_I2C:
        return "CMPS03"
    return "Tic"


def describe_i2c(ev: dict[str, Any], pointers: dict[tuple[str, int], int] | None = None) -> str:
    """One combined I2C transaction: the write's meaning, and the read's decoded bytes.

    ``pointers`` (port, address) -> register pointer, kept across transactions for the
    EEPROM-like parts (CMPS03-I2C-1, SRF02-I2C-1): a write sets it, a read continues from it
    and moves it on, so a read in its own transaction (the pointer written in an earlier
    one) is decoded from the right register; with no pointer written yet it is not guessed."""
    pointers = {} if pointers is None else pointers
    addr = ev["addr"]
    device = _i2c_device(addr)
    head = f"{device} 0x{addr:02x}"
    msgs = ev["msgs"]
    nak = next((m for m in msgs if m.get("nak")), None)
    if nak is not None:
        return f"{head}: NAK on {'write' if nak['op'] == 'w' else 'read'}"
    writes = [bytes.fromhex(m["data"]) for m in msgs if m["op"] == "w"]
    reads = [bytes.fromhex(m["data"]) for m in msgs if m["op"] == "r"]
    wdata = writes[0] if writes else b""
    rdata = reads[0] if reads else None
    if device == "Tic":
        if not wdata:
            return f"{head}: read {rdata.hex() if rdata else ''} (no command)"
        text, offset = _tic_i2c_write(wdata)
        if rdata is not None:
            if offset is not None and wdata[0] in (tic.GET_VARIABLE, tic.GET_VARIABLE_AND_CLEAR_ERRORS):
                text += " -> " + tic_variables(offset, rdata)
            else:
                text += f" -> {rdata.hex()}"
        return f"{head}: {text}"
    key = (ev["port"], addr)
    if wdata:
        pointers[key] = (wdata[0] + len(wdata) - 1) & 0xFF  # the register number, then each byte written
    if rdata is not None:
        reg = pointers.get(key)
        if reg is None:
            return f"{head}: read at the register pointer (none written in this trace): {rdata.hex()}"
        pointers[key] = (reg + len(rdata)) & 0xFF
        read = _cmps03_read if device == "CMPS03" else _srf02_i2c_read
        return f"{head}: {read(reg, rdata)}"
    if device == "SRF02" and len(wdata) == 2 and wdata[0] == srf02.REG_COMMAND:
        return f"{head}: command {srf02_command(wdata[1])}"
    if device == "CMPS03" and len(wdata) >= 2:
        return f"{head}: write reg {wdata[0]} <- {wdata[1:].hex()}"
    return f"{head}: write {wdata.hex()}"


class _SerialState:
    """Per serial port: the device's parser and the reply the last command asks for."""

    def __init__(self, device: str) -> None:
        self.device = device
        self.srf02 = srf02.SerialCommandParser()
        self.tic = tic.SerialCommandParser()
        self.reply: str | None = None  # what the next dev>host bytes are
        self.reply_offset = 0
        self.reply_buf = b""

    def host(self, data: bytes) -> str:
        if self.device == "SRF02":
            frames = self.srf02.feed(data)
            texts = []
            for address, cmd in frames:
                texts.append(f"0x{address:02x}: {srf02_command(cmd)}")
                self.reply = _srf02_reply_kind(cmd)
                self.reply_buf = b""
            if self.srf02.pending is not None:
                texts.append(f"(byte 0x{self.srf02.pending:02x} waits for its partner)")
            return "; ".join(texts)
        out = []
        for item in self.tic.feed(data):
            if isinstance(item, tic.ParseError):
                out.append(f"{item.kind} error: {item.why}")
                continue
            out.append(("" if item.device is None else f"dev {item.device}: ") + tic_command(item.cmd, item.value))
            if item.cmd in (tic.GET_VARIABLE, tic.GET_VARIABLE_AND_CLEAR_ERRORS, tic.GET_SETTING):
                assert isinstance(item.value, tuple)
                self.reply = "variables" if item.cmd != tic.GET_SETTING else "setting"
                self.reply_offset = item.value[0]
                self.reply_buf = b""
        return "; ".join(out)

    def dev(self, data: bytes) -> str:
        if self.reply is None:
            return "unrequested bytes"
        self.reply_buf += data
        if self.device == "SRF02":
            want = 1 if self.reply == "version" else 2
            if len(self.reply_buf) < want:
                return f"{self.reply} (partial)"
            value = self.reply_buf[0] if want == 1 else srf02.decode_result(self.reply_buf[:2])
            kind, self.reply = self.reply, None
            return f"{kind} -> {value}"
        if self.reply == "variables":
            text = tic_variables(self.reply_offset, self.reply_buf)
        else:
            text = f"setting 0x{self.reply_offset:02x}: {self.reply_buf.hex()}"
        return f"reply: {text}"


class _SpiState:
    """ADNS-3080 on one SPI port: an address byte, then its data byte (separate transfers or
    one); a read of Motion_Burst returns seven bytes (ADNS-MOT-5)."""

    def __init__(self) -> None:
        self.pending: int | None = None  # an address byte sent alone, waiting for its data

    def transfer(self, tx: bytes, rx: bytes) -> str:
        if not tx:
            return "empty transfer"
        if self.pending is not None:
            addr, self.pending = self.pending, None
            return _adns(addr, tx, rx, 0)
        if len(tx) == 1:
            self.pending = tx[0]
            reg = tx[0] & 0x7F
            verb = "write" if tx[0] & adns3080.WRITE_BIT else "read"
            return f"ADNS-3080 {verb} {_adns_name(reg)} (address)"
        return _adns(tx[0], tx, rx, 1)


def _adns_name(reg: int) -> str:
    return _ADNS_NAMES.get(reg, f"reg 0x{reg:02x}")


def _adns(addr: int, tx: bytes, rx: bytes, start: int) -> str:
    reg = addr & 0x7F
    if addr & adns3080.WRITE_BIT:
        return f"ADNS-3080 write {_adns_name(reg)} <- 0x{tx[start]:02x}"
    data = rx[start:]
    if reg == adns3080.MOTION_BURST and len(data) >= adns3080.MOTION_BURST_LEN:
        b = adns3080.decode_motion_burst(data[: adns3080.MOTION_BURST_LEN])
        return (
            f"ADNS-3080 Motion_Burst: Motion 0x{b.motion:02x}, dx {b.dx}, dy {b.dy}, SQUAL {b.squal}, "
            f"shutter {b.shutter}, max pixel {b.max_pixel}"
        )
    if not data:
        return f"ADNS-3080 read {_adns_name(reg)}: no data"
    value = data[0]
    text = f"ADNS-3080 read {_adns_name(reg)} -> 0x{value:02x}"
    if reg in (adns3080.DELTA_X, adns3080.DELTA_Y):
        text += f" ({'dx' if reg == adns3080.DELTA_X else 'dy'} {adns3080.s8(value)})"
    elif reg == adns3080.MOTION:
        flags = [n for bit, n in ((0x80, "MOT"), (0x10, "OVF"), (0x01, "1600 cpi")) if value & bit]
        text += f" ({', '.join(flags) or 'no motion'})"
    elif reg == adns3080.SQUAL:
        text += f" (SQUAL {value})"
    return text


def _line(ev: dict[str, Any]) -> str:
    if "baud" in ev:
        text = f"line {ev['baud']} {ev['bits']}{ev['parity']}{ev['stop']:g}"
    else:
        text = "line state"
    why = str(ev.get("why") or "")
    if isinstance(ev.get("duration_ns"), int):  # a break: how long the line was held low
        why += f" {ev['duration_ns'] / 1e6:.3f} ms"
    return text + (f" ({why.strip()})" if why.strip() else "")


def _rounded(value: Any) -> Any:
    """Floats to 6 decimals (a world's 92.00000000000001 cm reads 92.0), lists element-wise."""
    if isinstance(value, float):
        return round(value, 6)
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def _truth(ev: dict[str, Any]) -> str:
    keys = ("true_cm", "reading", "unit", "echo_kind", "bearing_deg", "stop", "pose")
    return "truth: " + ", ".join(f"{k} {_rounded(ev[k])}" for k in keys if k in ev)


def _annotation(ev: dict[str, Any]) -> str:
    extra = f" [{ev['fault']}]" if "fault" in ev else ""
    return f"{ev['kind']}{extra}: {ev.get('why') or ''}".rstrip(": ")


class Describer:
    """``describe(event)`` -> text; feed one trace's events in order (see the module doc)."""

    def __init__(self) -> None:
        self._serial: dict[str, _SerialState] = {}
        self._spi: dict[str, _SpiState] = {}
        self._pointers: dict[tuple[str, int], int] = {}  # the SRF02's and CMPS03's register pointers
        self._kinds: dict[str, Callable[[dict[str, Any]], str]] = {
            "serial": self._serial_event,
            "i2c": lambda ev: describe_i2c(ev, self._pointers),
            "spi": self._spi_event,
            "line": _line,
            "truth": _truth,
            "gpio": lambda ev: f"gpio level {ev['level']}",
        }

    def describe(self, ev: dict[str, Any]) -> str:
        handler = self._kinds.get(ev["kind"], _annotation)
        try:
            return handler(ev)
        except (ValueError, KeyError, IndexError, TypeError) as exc:  # a malformed payload: say so, never guess
            return f"undecodable ({type(exc).__name__}: {exc})"

    def _serial_event(self, ev: dict[str, Any]) -> str:
        port = ev["port"]
        state = self._serial.get(port)
        if state is None:
            state = self._serial[port] = _SerialState("Tic" if "tic" in port.lower() else "SRF02")
        data = bytes.fromhex(ev["data"])
        text = state.host(data) if ev["dir"] == "host>dev" else state.dev(data)
        return f"{state.device} {text}"

    def _spi_event(self, ev: dict[str, Any]) -> str:
        state = self._spi.setdefault(ev["port"], _SpiState())
        return state.transfer(bytes.fromhex(ev["tx"]), bytes.fromhex(ev["rx"]))


def hex_summary(ev: dict[str, Any]) -> str:
    """The raw bytes of a bus event, compactly (``w:00 r:0e1f`` / ``tx 02 rx 64``)."""
    kind = ev["kind"]
    if kind == "serial":
        return str(ev["data"])
    if kind == "i2c":
        return " ".join(f"{m['op']}:" + ("NAK" if m.get("nak") else m.get("data", "")) for m in ev["msgs"])
    if kind == "spi":
        return f"tx {ev['tx']} rx {ev['rx']}"
    return ""
