"""Serial-line rules: judged per byte, in the direction that matters.

Settings are judged on the bytes the host sends (each ``serial`` event carries the host's
settings at that byte as ``line``; older traces: the last ``line`` event), not on a ``line``
event: pyserial's ``Serial(tty)`` then ``port.stopbits = 2`` before the first byte is fine.
What the host receives is judged by what a receiver needs: a receiver checks only the first
stop bit (docs/devices/uart.md UART-RX-2), so an 8N1 host reads 8N2 replies intact; only a
baud, data-bit or parity mismatch corrupts them (UART-RX-3).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from protocol.uart import LineConfig, LineConfigError

from .base import Context, Event, Finding, rule
from .wire import is_srf02_port, is_tic_port

DEFAULT_DEVICE_LINE = {"srf02": "9600 8N2", "tic": "9600 8N1"}  # SRF02-SER-1, TIC-LINK-1


def _device_line(port: str, ev: Event | None, ctx: Context) -> LineConfig | None:
    text: Any = ev.get("device") if ev is not None else None
    if not isinstance(text, str) or not text:
        serial = ctx.rig.get("serial")
        desc = serial.get(port) if isinstance(serial, dict) else None
        text = desc.get("line") if isinstance(desc, dict) else None
    if not isinstance(text, str) or not text:
        text = DEFAULT_DEVICE_LINE.get("srf02" if is_srf02_port(port) else "tic" if is_tic_port(port) else "")
    if text is None:
        return None
    try:
        return LineConfig.parse(text)
    except (LineConfigError, TypeError, ValueError):
        return None


def _line_of(ev: Event) -> LineConfig:
    return LineConfig(ev["baud"], ev["bits"], ev["parity"], ev["stop"])


class _Lines:
    """The host's and the device's settings per port as the trace goes."""

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.host: dict[str, LineConfig] = {}
        self.device: dict[str, LineConfig | None] = {}

    def see(self, ev: Event) -> str | None:
        """Take a ``line`` event; returns why it is unreadable, if it is."""
        port = str(ev["port"])
        if ev.get("device"):
            self.device[port] = _device_line(port, ev, self.ctx)
        if "baud" not in ev:
            return None
        try:
            self.host[port] = _line_of(ev)
        except (LineConfigError, TypeError, ValueError) as exc:
            return str(exc)
        return None

    def device_of(self, port: str) -> LineConfig | None:
        if port not in self.device:
            self.device[port] = _device_line(port, None, self.ctx)
        return self.device[port]


@rule(
    "serial-line-settings",
    "every byte the host sends is at the device's line settings (judged per byte, not per termios change)",
    facts=("SRF02-SER-1", "TIC-LINK-1", "UART-RX-3"),
    fix="set baud, data bits, parity and stop bits before the first write (pyserial: Serial(tty, 9600, stopbits=2) "
    "for the SRF02, 9600 8N1 for the Tic)",
)
def _serial_line_settings(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    lines = _Lines(ctx)
    reported: dict[str, str] = {}  # port -> the wrong settings already reported for this run of bytes
    me = _serial_line_settings
    for ev in events:
        port = str(ev["port"])
        if ev["kind"] == "line":
            why = lines.see(ev)
            if why is not None:
                yield me.finding(ev, f"unreadable line settings: {why}", line=dict(ev))
            continue
        if ev["kind"] != "serial" or ev.get("dir") != "host>dev":
            continue
        device = lines.device_of(port)
        try:
            host = LineConfig.parse(ev["line"]) if isinstance(ev.get("line"), str) else lines.host.get(port)
        except (LineConfigError, TypeError, ValueError) as exc:
            yield me.finding(ev, f"unreadable host line settings {ev.get('line')!r}: {exc}")
            continue
        if host is None or device is None:
            continue
        if host == device or _extra_stop_bits_only(host, device):
            reported.pop(port, None)  # UART-RX-2: a 2-stop-bit sender is always readable at 1 stop bit
            continue
        if reported.get(port) == host.describe():
            continue
        reported[port] = host.describe()
        yield me.finding(
            ev,
            f"host sent {len(str(ev.get('data', ''))) // 2} byte(s) at {host.describe()}; the device's UART "
            f"listens at {device.describe()}",
            host_line=host.describe(),
            device_line=device.describe(),
        )


@rule(
    "serial-clean-reception",
    "the device's UART received every host byte without framing, parity or break error",
    facts=("UART-RX-1", "UART-DEC-1"),
    fix="match the device's line settings and do not send breaks; check the baud rate divisor",
)
def _serial_clean_reception(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    lines = _Lines(ctx)
    for ev in events:
        if ev["kind"] == "line":
            lines.see(ev)
            continue
        if ev["kind"] != "violation" or ev.get("dir") != "host>dev":
            continue
        errors = ev.get("errors")
        if isinstance(errors, list) and not errors and _only_stop_bits_differ(lines, str(ev["port"])):
            continue  # the byte arrived intact; its settings are serial-line-settings' business
        what = ", ".join(errors) if errors else ev.get("why", "an error")
        yield _serial_clean_reception.finding(
            ev,
            f"device UART received {ev.get('rx', '?')} with {what}",
            why=ev.get("why"),
        )


def _extra_stop_bits_only(host: LineConfig, device: LineConfig) -> bool:
    """The host sends more stop bits than the device's receiver needs and agrees on the rest: the
    extra stop bit is idle line to a receiver that checks only the first (UART-RX-2), so the part
    reads every byte (a Tic at 9600 8N1 written to at 8N2). Fewer stop bits stay a finding: a
    2-stop-bit receiver gets them only when the bytes have gaps."""
    same = (host.baud, host.bits, host.parity) == (device.baud, device.bits, device.parity)
    return same and host.stop > device.stop


def _only_stop_bits_differ(lines: _Lines, port: str) -> bool:
    """Sender and receiver agree on everything a receiver checks (UART-RX-2: only the first stop bit)."""
    host, device = lines.host.get(port), lines.device_of(port)
    if host is None or device is None:
        return False
    return (host.baud, host.bits, host.parity) == (device.baud, device.bits, device.parity)


@rule(
    "serial-host-reception",
    "the host receives the device's bytes intact: its baud, data bits and parity match (stop bits need not)",
    severity="warning",
    facts=("UART-RX-2", "UART-RX-3", "UART-TTY-1"),
    fix="read at the device's baud, data bits and parity; a host at 1 stop bit reads 2-stop-bit replies fine",
)
def _serial_host_reception(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    lines = _Lines(ctx)
    for ev in events:
        if ev["kind"] == "line":
            lines.see(ev)
            continue
        if ev["kind"] != "violation" or ev.get("dir") != "dev>host":
            continue
        port = str(ev["port"])
        host, device = lines.host.get(port), lines.device_of(port)
        errors = ev.get("errors") if isinstance(ev.get("errors"), list) else None
        if errors == [] and (host is None or device is None or _only_stop_bits_differ(lines, port)):
            continue  # intact: only the stop bits differ (the receiver checks the first one), or nothing to judge by
        yield _serial_host_reception.finding(
            ev,
            f"host received {ev.get('rx', '?')!s} from the device: {ev.get('why', 'corrupted')}",
            host_line=host.describe() if host else None,
            device_line=device.describe() if device else None,
        )
