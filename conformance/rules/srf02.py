"""SRF02 rules, serial and I2C: frames, the 65 ms ranging, the register pointer, address changes.

The ranging clock follows the part: a ranging command starts 65 ms during which the ranger
takes no command (docs/devices/srf02.md SRF02-TIMING-1, SRF02-TIMING-2); a command sent then
is ignored and does not restart the clock (SRF02-DEC-5, SRF02-I2C-4).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from protocol import srf02

from .base import Context, Event, Finding, ms, rule
from .wire import SRF02_I2C, hexdata, i2c_accesses, registers_read, srf02_frames

RANGING_NS = srf02.MAX_RANGING_NS  # docs/devices/srf02.md SRF02-TIMING-1: 65 ms
SEQUENCE = srf02.CHANGE_ADDRESS_SEQUENCE  # SRF02-CMD-6: 0xA0, 0xAA, 0xA5, new address


@dataclass(frozen=True)
class Cmd:
    """A command the host sent one ranger. ``accepted``: the ranger was idle (a command sent
    during a ranging is ignored and starts nothing); ``started``: when the ranging in force
    began (None: none yet); ``since``: when the busy window this command fell into began (a
    ranging's 65 ms or a burst's 200 us; None when the ranger was idle)."""

    t_ns: int
    port: str
    address: int
    command: int
    i2c: bool
    accepted: bool
    started: int | None
    since: int | None
    ev: Event

    @property
    def name(self) -> str:
        return f"srf02@0x{self.address << 1:02x}" if self.i2c else f"srf02@{self.address}"


def _i2c_command_writes(ev: Event) -> Iterator[tuple[int, bytes]]:
    """(7-bit address, data) of every acknowledged write to an SRF02's command register in one
    I2C event. A NAKed write carries no data on the wire (the master stops after the address),
    so it cannot be told from a ready poll (SRF02-I2C-5) and is not a command here."""
    for msg in ev.get("msgs", []):
        addr = msg.get("addr", ev.get("addr"))
        if msg.get("op") != "w" or addr not in SRF02_I2C or "data" not in msg:
            continue
        data = hexdata(msg)
        if len(data) >= 2 and data[0] == srf02.REG_COMMAND:
            yield int(addr), data


def commands(events: Sequence[Event]) -> Iterator[Cmd]:
    """Every SRF02 command, serial frames and I2C command-register writes, with the ranger's
    busy state at that moment."""
    started: dict[tuple[str, int], int] = {}
    busy_until: dict[tuple[str, int], int] = {}
    busy_since: dict[tuple[str, int], int] = {}
    serial_by_event: dict[int, list[Any]] = {}
    for frame in srf02_frames(events):
        serial_by_event.setdefault(id(frame.ev), []).append(frame)
    for ev in events:
        t = int(ev["t_ns"])
        items: list[tuple[str, int, int, bool]] = []  # port, address, command, i2c
        if id(ev) in serial_by_event:
            items = [(f.port, f.address, f.command, False) for f in serial_by_event[id(ev)]]
        elif ev["kind"] == "i2c":
            items = [(str(ev["port"]), a, d[1], True) for a, d in _i2c_command_writes(ev)]
        for port, address, command, i2c in items:
            key = (port, address)
            accepted = t >= busy_until.get(key, -1)
            since = None if accepted else busy_since[key]
            if accepted and command in srf02.RANGING:
                started[key], busy_since[key], busy_until[key] = t, t, t + RANGING_NS
            elif accepted and command == srf02.BURST:
                busy_since[key], busy_until[key] = t, t + srf02.BURST_NS  # SRF02-DEC-9
            yield Cmd(t, port, address, command, i2c, accepted, started.get(key), since, ev)


def _cmd_evidence(c: Cmd) -> dict[str, Any]:
    return {"command": f"0x{c.command:02x}", "device": c.name, "ranging_started_ns": c.started}


@rule(
    "srf02-busy-command",
    "no command to a ranger during its 65 ms ranging (an ignored command does not restart the clock)",
    facts=("SRF02-TIMING-1", "SRF02-TIMING-2", "SRF02-DEC-5", "SRF02-I2C-4"),
    fix="wait 65 ms (70 ms to be safe) after a ranging command, or poll register 0 on I2C, before the next command",
)
def _busy_command(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for c in commands(events):
        if c.since is None or (not c.i2c and c.command == srf02.GET_RANGE):
            continue  # idle, or srf02-serial-wait's case
        yield _busy_command.finding(
            c.ev,
            f"command 0x{c.command:02x} to {c.name} {ms(c.t_ns - c.since)} into its "
            f"{'ranging' if c.since == c.started else 'burst'}: the part ignores it and its busy time still "
            "counts from the first command",
            **_cmd_evidence(c),
        )


@rule(
    "srf02-serial-wait",
    "a serial SRF02 is not asked for its range until 65 ms after a ranging command (get range, 0x5E)",
    facts=("SRF02-TIMING-1", "SRF02-CMD-5", "SRF02-DEC-5"),
    fix="sleep at least 65 ms (70 ms to be safe) between the ranging command and 0x5E, or use 0x54 (send back)",
)
def _serial_wait(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for c in commands(events):
        if c.i2c or c.command != srf02.GET_RANGE or c.since is None:
            continue
        waited = c.t_ns - c.since
        yield _serial_wait.finding(
            c.ev,
            f"get range to address {c.address} only {ms(waited)} after "
            f"{'ranging started' if c.since == c.started else 'a burst'}: the ranger drops it",
            waited_ns=waited,
            **_cmd_evidence(c),
        )


def _bus_addresses(events: Sequence[Event], ctx: Context, port: str) -> list[int]:
    listed = ctx.serial_addresses(port)
    return listed if listed is not None else list(srf02.SERIAL_ADDRESSES)


@rule(
    "srf02-serial-frame",
    "every serial frame is [address of a ranger on the bus, known command]",
    facts=("SRF02-SER-2", "SRF02-SER-3", "SRF02-CMD-1", "SRF02-CMD-5", "SRF02-DEC-6"),
    fix="send two bytes per command: the ranger's address (0..15, factory 0) then the command byte",
)
def _serial_frame(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    last: dict[tuple[str, int], int] = {}
    me = _serial_frame
    for f in srf02_frames(events):
        on_bus = _bus_addresses(events, ctx, f.port)
        if f.address not in on_bus:
            what = "not a serial address (0..15)" if f.address > 15 else "no ranger on this bus has it"
            yield me.finding(
                f.ev,
                f"frame {f.address:02x} {f.command:02x}: first byte 0x{f.address:02x} is {what}; "
                "a missing address byte shifts every frame after it",
                frame=f"{f.address:02x}{f.command:02x}",
                bus_addresses=on_bus,
            )
            continue
        new_address_step = last.get((f.port, f.address)) == SEQUENCE[-1]
        last[(f.port, f.address)] = f.command
        if f.command not in srf02.SERIAL_COMMANDS and not new_address_step:
            yield me.finding(
                f.ev,
                f"unknown command 0x{f.command:02x} to address {f.address}",
                frame=f"{f.address:02x}{f.command:02x}",
            )
    pending: dict[str, Event] = {}
    for ev in events:
        if ev["kind"] == "serial" and ev.get("dir") == "host>dev" and str(ev["port"]).startswith("srf02"):
            n = len(hexdata(ev)) + (1 if ev["port"] in pending else 0)
            if n % 2:
                pending[ev["port"]] = ev
            else:
                pending.pop(ev["port"], None)
    for ev in pending.values():
        yield me.finding(ev, "a lone byte at the end: the frame was never completed", severity="warning")


@rule(
    "srf02-i2c-wait",
    "an I2C SRF02's range is read only after 65 ms or a ready poll, from a pointer the host set",
    facts=("SRF02-I2C-1", "SRF02-I2C-4", "SRF02-I2C-5", "SRF02-DEC-11", "SRF02-TIMING-1"),
    fix="after the command, poll register 0 until it is not 0xFF (or wait 70 ms), then write the pointer 0x02 and "
    "read 2 bytes; never take 0xFFFF as a range",
)
def _i2c_wait(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    started: dict[tuple[str, int], int] = {}
    ready: dict[tuple[str, int], bool] = {}
    moved_by_command: dict[tuple[str, int], bool] = {}
    flagged: set[tuple[str, int, int]] = set()
    me = _i2c_wait
    for acc in i2c_accesses(events, SRF02_I2C):
        key = (acc.port, acc.addr)
        if acc.op == "w":
            moved_by_command[key] = bool(acc.data) and acc.reg == srf02.REG_COMMAND
            if acc.reg == srf02.REG_COMMAND and acc.data and acc.data[0] in srf02.RANGING:
                busy = key in started and acc.t_ns - started[key] < RANGING_NS and not ready.get(key)
                if not busy:
                    started[key], ready[key] = acc.t_ns, False
            continue
        regs = registers_read(acc)
        if acc.reg is not None and moved_by_command.get(key) and not acc.selected:
            yield me.finding(
                acc.ev,
                f"read of 0x{acc.addr:02x} begins at register {acc.reg}, where the command write left the pointer: "
                "write the register number first",
                register=acc.reg,
            )
        if srf02.REG_REVISION in regs and regs[srf02.REG_REVISION] != srf02.BUSY_VALUE:
            ready[key] = True
        if not {srf02.REG_RANGE_HIGH, srf02.REG_RANGE_LOW} & set(regs):
            continue
        if key in started and not ready.get(key) and acc.t_ns - started[key] < RANGING_NS:
            if (acc.port, acc.addr, started[key]) not in flagged:
                flagged.add((acc.port, acc.addr, started[key]))
                yield me.finding(
                    acc.ev,
                    f"range of 0x{acc.addr:02x} read {ms(acc.t_ns - started[key])} after the command, "
                    "without a ready poll",
                    waited_ns=acc.t_ns - started[key],
                    command_ns=started[key],
                )
        elif regs.get(srf02.REG_RANGE_HIGH) == srf02.BUSY_VALUE and regs.get(srf02.REG_RANGE_LOW) == srf02.BUSY_VALUE:
            yield me.finding(
                acc.ev, f"range of 0x{acc.addr:02x} read as 0xFFFF: the busy value, not a range", register=acc.reg
            )


@rule(
    "srf02-i2c-command",
    "what an I2C host writes to the command register is an I2C command",
    facts=("SRF02-I2C-3", "SRF02-CMD-1", "SRF02-CMD-6"),
    fix="on I2C use 0x50-0x52 (range), 0x56-0x58 (fake), 0x5C, 0x60 or the address change; the send-back and get "
    "commands are serial only: read registers 2-3 instead",
)
def _i2c_command(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    last: dict[tuple[str, int], int] = {}
    for c in commands(events):
        if not c.i2c:
            continue
        new_address_step = last.get((c.port, c.address)) == SEQUENCE[-1]
        last[(c.port, c.address)] = c.command
        if c.command in srf02.I2C_COMMANDS or new_address_step:
            continue
        what = "a serial-only command" if c.command in srf02.SERIAL_COMMANDS else "not an SRF02 command"
        yield _i2c_command.finding(
            c.ev, f"0x{c.command:02x} written to {c.name}'s command register is {what}", **_cmd_evidence(c)
        )


def _i2c_rangers(events: Sequence[Event], ctx: Context) -> set[int]:
    listed = ctx.i2c_addresses()
    if listed is not None:
        return {a for a in listed if a in SRF02_I2C}
    return {int(ev["addr"]) for ev in events if ev["kind"] == "i2c" and ev.get("ack") and ev.get("addr") in SRF02_I2C}


@rule(
    "srf02-address-change",
    "an address change is 0xA0, 0xAA, 0xA5, new address: complete, in order, to one ranger, alone on an I2C bus",
    facts=("SRF02-CMD-6", "SRF02-DEC-7", "SRF02-I2C-1"),
    fix="send the four commands back to back to the ranger's current address (I2C: four writes to register 0, only "
    "that ranger on the bus); the new address must be free and valid",
)
def _address_change(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _address_change
    step: dict[tuple[str, int], tuple[int, Cmd]] = {}
    for c in commands(events):
        key = (c.port, c.address)
        if not c.accepted:
            continue
        at, first = step.get(key, (0, c))
        if at == len(SEQUENCE):
            del step[key]
            valid = c.command in srf02.I2C_ADDRESSES8 if c.i2c else c.command in srf02.SERIAL_ADDRESSES
            taken = (c.command >> 1 if c.i2c else c.command) in (
                _i2c_rangers(events, ctx) if c.i2c else set(ctx.serial_addresses(c.port) or [])
            ) and (c.command >> 1 if c.i2c else c.command) != c.address
            if not valid:
                want = "an even 0xE0..0xFE" if c.i2c else "0..15"
                yield me.finding(c.ev, f"new address 0x{c.command:02x} for {c.name} is not {want}", **_cmd_evidence(c))
            elif taken:
                yield me.finding(c.ev, f"new address 0x{c.command:02x} is already another ranger's", **_cmd_evidence(c))
            continue
        if c.command == SEQUENCE[at]:
            if at == 0 and not c.i2c:
                sharing = (ctx.serial_addresses(c.port) or []).count(c.address)
                if sharing > 1:
                    yield me.finding(
                        c.ev,
                        f"address change to address {c.address}, which {sharing} rangers on this bus answer to: "
                        "all of them would change; connect one at a time",
                        **_cmd_evidence(c),
                    )
            if at == 0 and c.i2c:
                rangers = _i2c_rangers(events, ctx)
                if len(rangers) > 1:
                    yield me.finding(
                        c.ev,
                        f"address change of {c.name} with {len(rangers)} rangers on the bus: only that ranger may be "
                        "connected",
                        rangers=sorted(rangers),
                        **_cmd_evidence(c),
                    )
            step[key] = (at + 1, first if at else c)
            continue
        if c.command in SEQUENCE:
            yield me.finding(
                c.ev,
                f"address-change step 0x{c.command:02x} to {c.name} out of order (expected 0x{SEQUENCE[at]:02x})",
                **_cmd_evidence(c),
            )
            step.pop(key, None)
        elif at:
            yield me.finding(
                c.ev,
                f"address change of {c.name} interrupted by 0x{c.command:02x} after {at} of 4 steps",
                **_cmd_evidence(c),
            )
            del step[key]
    for (_port, _addr), (at, first) in step.items():
        yield me.finding(
            first.ev, f"address change of {first.name} never completed ({at} of 4 steps)", **_cmd_evidence(first)
        )
    # an address change packed into one I2C write goes to registers 1.. (read-only), not four commands
    for acc in i2c_accesses(events, SRF02_I2C):
        if acc.op == "w" and acc.reg == srf02.REG_COMMAND and acc.data[:2] == bytes(SEQUENCE[:2]):
            yield me.finding(acc.ev, "the address-change steps in one write: each must be its own write to register 0")
