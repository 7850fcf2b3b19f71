"""Rules across devices: what the devices themselves noted (ignored commands, violations),
injected faults, the shaft's truth while pinging, read-only registers and replies read whole."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from protocol import srf02
from protocol import tic as T

from . import srf02 as srf02_rules
from .base import Context, Event, Finding, rule
from .wire import (
    CMPS03_I2C,
    SRF02_I2C,
    hexdata,
    i2c_accesses,
    is_tic_port,
    registers_read,
    spi_accesses,
    tic_commands,
)

# SRF02-I2C-5: a NAK while ranging is how a polling host learns the part is busy, not a host error
EXPECTED_IGNORES = ("address NAK while ranging",)


@rule(
    "device-ignored",
    "no host command was ignored or rejected by a device (its `ignored` notes)",
    severity="warning",
    facts=("SRF02-DEC-5", "SRF02-DEC-6", "SRF02-DEC-11", "TIC-DEC-2", "CMPS03-DEC-3", "ADNS-DEC-5", "UART-DEC-3"),
    fix="see the device's reason: a command it cannot take in its state, a register it does not have, bytes the host "
    "did not read",
)
def _ignored(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for ev in _for_others_dropped(events):
        if ev["kind"] != "ignored" or str(ev.get("why", "")) in EXPECTED_IGNORES:
            continue
        who = ev.get("device", ev["port"])
        yield _ignored.finding(
            ev,
            f"{who} ignored {ev.get('data', 'a command')}: {ev.get('why', 'no reason given')}",
            device=who,
            why=ev.get("why"),
        )


def _for_others_dropped(events: Sequence[Event]) -> Iterator[Event]:
    """The events less a busy serial SRF02's "bytes while ranging" note when the host sent that
    ranger no frame during its ranging: on one bus every ranger hears every frame and takes only
    its own (SRF02-SER-2, SRF02-SER-3), so ranger 0 dropping ranger 1's frame while it ranges
    loses nothing; a frame of its own sent then is srf02-busy-command's, and stays one here."""
    refused: dict[tuple[str, str], list[int]] = {}  # (port, ranger) -> times of its frames it was too busy for
    for c in srf02_rules.commands(events):
        if not c.i2c and not c.accepted:
            refused.setdefault((c.port, c.name), []).append(c.t_ns)
    for ev in events:
        until = ev.get("busy_until_ns")
        if ev["kind"] == "ignored" and ev.get("why") == "bytes while ranging" and isinstance(until, int):
            since = until - srf02_rules.RANGING_NS
            own = refused.get((str(ev["port"]), str(ev.get("device"))), [])
            if not any(since <= t <= ev["t_ns"] for t in own):
                continue
        yield ev


@rule(
    "no-device-timing-violations",
    "no device recorded a timing or protocol violation",
    facts=("ADNS-DEC-1", "CMPS03-DEC-6", "TIC-ERR-8"),
    fix="see the device's reason in the message",
)
def _no_violations(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for ev in events:
        if ev["kind"] == "violation" and ev.get("dir") not in ("host>dev", "dev>host"):
            yield _no_violations.finding(ev, str(ev.get("why", "violation")), why=ev.get("why"))


@rule(
    "no-injected-faults",
    "no fault was injected (a fuzz run lists each injected fault here)",
    severity="info",
    facts=("UART-DEC-3",),
    fix="nothing to fix in the host: this lists the faults a fuzz run injected, to read next to its other findings",
)
def _no_injected_faults(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for ev in events:
        if ev["kind"] == "fault" and ev.get("injected") is True:
            yield _no_injected_faults.finding(
                ev,
                f"injected {ev.get('fault', 'fault')} on {ev.get('target', ev['port'])}: {ev.get('why', '')}",
                fault=ev.get("fault"),
                target=ev.get("target"),
            )


@rule(
    "still-while-ranging",
    "the stepper shaft does not move while the SRF02 pings (judged from the world's truth)",
    facts=("TIC-DEC-6", "SRF02-TIMING-1"),
    fix="wait until the Tic reports the target position before the ranging command",
)
def _still_while_ranging(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    for ev in events:
        if ev["kind"] == "truth" and ev.get("shaft_moving"):
            yield _still_while_ranging.finding(
                ev,
                f"ping while the shaft moved (at {ev.get('shaft_deg', '?')}°): the reading is smeared",
                shaft_deg=ev.get("shaft_deg"),
            )


# SRF02-I2C-2: only location 0; CMPS03-REG-8: 12..15; ADNS-REG-6: the read-only registers
CMPS03_WRITABLE = frozenset(range(12, 16))
ADNS_READ_ONLY = frozenset(range(0x00, 0x08)) | frozenset(range(0x0C, 0x12)) | {0x1F, 0x3F, 0x50}


@rule(
    "no-readonly-writes",
    "no writes to read-only registers (SRF02 1-5, CMPS03 0-11, the ADNS-3080's read-only registers)",
    facts=("SRF02-I2C-2", "SRF02-DEC-11", "CMPS03-REG-8", "ADNS-REG-6"),
    fix="write only the command register (SRF02 0, CMPS03 12-15) and the ADNS-3080's configuration registers; a "
    "multi-byte write runs on into the next registers",
)
def _readonly(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _readonly
    for addresses, writable, part in (
        (SRF02_I2C, srf02.WRITABLE_REGISTERS, "SRF02"),
        (CMPS03_I2C, CMPS03_WRITABLE, "CMPS03"),
    ):
        for acc in i2c_accesses(events, addresses):
            if acc.op != "w" or not acc.data or acc.reg is None:
                continue
            bad = [(acc.reg + i) % 256 for i in range(len(acc.data)) if (acc.reg + i) % 256 not in writable]
            if bad:
                yield me.finding(
                    acc.ev,
                    f"{part} at 0x{acc.addr:02x}: write to read-only register(s) {', '.join(map(str, bad))}",
                    registers=bad,
                )
    for sacc in spi_accesses(events):
        if sacc.write and sacc.reg in ADNS_READ_ONLY:
            yield me.finding(sacc.ev, f"ADNS-3080: write to read-only register 0x{sacc.reg:02x}", register=sacc.reg)


REPLY_LENGTH = {srf02.GET_VERSION: 1, srf02.GET_RANGE: 2, srf02.GET_MINIMUM: 2} | {
    c: 2 for c, r in srf02.RANGING.items() if r.auto
}


@rule(
    "reply-read-complete",
    "a device's reply is read completely before the next command (SRF02 send-back and get, Tic block reads, the "
    "SRF02's 2-byte range on I2C)",
    facts=("SRF02-CMD-2", "SRF02-CMD-5", "SRF02-RES-1", "SRF02-SER-3", "TIC-LINK-7"),
    fix="read every byte of a reply (2 for a range, 1 for the version; the block's length from the Tic) before the "
    "next command; on I2C read registers 2 and 3",
)
def _reply_read(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _reply_read
    # serial: replies the device sends (dev>host bytes) before the next host command on that line
    pending: dict[str, tuple[int, int, str, Event]] = {}  # port -> bytes expected, bytes seen, what, cmd event
    steps: dict[int, list[tuple[str, int, Event]]] = {}  # event -> (what, reply length) per command in it
    for c in srf02_rules.commands(events):
        if not c.i2c:
            want = REPLY_LENGTH.get(c.command, 0) if c.accepted else 0
            steps.setdefault(id(c.ev), []).append((f"0x{c.command:02x} to {c.name}", want, c.ev))
    for tc in tic_commands(events, ctx):
        if tc.cmd in (T.GET_VARIABLE, T.GET_VARIABLE_AND_CLEAR_ERRORS, T.GET_SETTING) and tc.value is not None:
            want = tc.value[1] if is_tic_port(tc.key) else 0
        else:
            want = 0
        steps.setdefault(id(tc.ev), []).append((f"{tc.raw.hex()} to {tc.key}", want, tc.ev))
    for ev in events:
        port = str(ev["port"])
        if ev["kind"] != "serial":
            continue
        if ev.get("dir") == "dev>host":
            if port in pending:
                want, got, what, cev = pending[port]
                pending[port] = (want, got + len(hexdata(ev)), what, cev)
            continue
        for what_next, want_next, _ in steps.get(id(ev), []):
            if port in pending:
                want, got, what, cev = pending.pop(port)
                if got < want:
                    yield me.finding(
                        ev,
                        f"{what_next} sent after {got} of the {want} reply byte(s) of {what}",
                        reply_command=what,
                        command_ns=cev["t_ns"],
                    )
            if want_next:
                pending[port] = (want_next, 0, what_next, ev)
    # I2C: both range bytes before the next command to that ranger
    seen: dict[tuple[str, int], set[int]] = {}
    for acc in i2c_accesses(events, SRF02_I2C):
        key = (acc.port, acc.addr)
        if acc.op == "r":
            seen.setdefault(key, set()).update(set(registers_read(acc)) & {srf02.REG_RANGE_HIGH, srf02.REG_RANGE_LOW})
        elif acc.reg == srf02.REG_COMMAND and acc.data:
            halves = seen.pop(key, set())
            if len(halves) == 1:
                half = "high" if srf02.REG_RANGE_HIGH in halves else "low"
                yield me.finding(
                    acc.ev,
                    f"next command to 0x{acc.addr:02x} after reading only the range's {half} byte",
                    register=sorted(halves)[0],
                )
