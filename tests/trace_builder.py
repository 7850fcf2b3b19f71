"""A small builder of trace events in the documented format (protocol/trace.py), for rule tests.

Every event it makes is checked with `protocol.trace.event_error`, so a rule test cannot pass on
an event shape no port writes. Times are integer ns; `MS` and `US` help write them.
"""

from __future__ import annotations

from typing import Any

from protocol.trace import event_error

MS = 1_000_000
US = 1_000


class TraceBuilder:
    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []

    def add(self, t_ns: int, port: str, kind: str, **fields: Any) -> TraceBuilder:
        ev = {"t_ns": int(t_ns), "port": port, "kind": kind, **fields}
        why = event_error(ev)
        assert why is None, f"not a trace event: {why}: {ev}"
        self.events.append(ev)
        return self

    # --- serial ----------------------------------------------------------------------------
    def line(self, t: int, port: str, host: str, device: str, why: str = "changed") -> TraceBuilder:
        """A ``line`` event: ``host`` like "9600 8N1" (as the pty bridge writes it)."""
        baud, frame = host.split()
        stop = float(frame[2:]) if "." in frame[2:] else int(frame[2:])
        return self.add(
            t,
            port,
            "line",
            why=why,
            device=device,
            baud=int(baud),
            bits=int(frame[0]),
            parity=frame[1],
            stop=stop,
            source="termios",
        )

    def host(self, t: int, port: str, data: str, line: str | None = None) -> TraceBuilder:
        fields = {"dir": "host>dev", "data": data} | ({"line": line} if line else {})
        return self.add(t, port, "serial", **fields)

    def dev(self, t: int, port: str, data: str, src: str = "srf02@0") -> TraceBuilder:
        return self.add(t, port, "serial", dir="dev>host", data=data, src=src)

    # --- I2C -------------------------------------------------------------------------------
    def i2c(self, t: int, addr: int, *msgs: tuple[str, str], ack: bool = True, port: str = "i2c") -> TraceBuilder:
        """One transaction: msgs as ("w", hex) / ("r", hex), or ("w", "nak") for a NAKed address."""
        logged = [
            {"addr": addr, "op": op, "nak": True} if data == "nak" else {"addr": addr, "op": op, "data": data}
            for op, data in msgs
        ]
        return self.add(t, port, "i2c", addr=addr, msgs=logged, ack=ack)

    # --- SPI -------------------------------------------------------------------------------
    def spi(
        self,
        t: int,
        tx: str,
        rx: str | None = None,
        *,
        speed_hz: int = 1_000_000,
        mode: int = 3,
        delay_us: int = 0,
        port: str = "spi0.0",
    ) -> TraceBuilder:
        byte_ns = -(-8 * 1_000_000_000 // speed_hz)
        rx = rx if rx is not None else "00" * (len(tx) // 2)
        return self.add(
            t,
            port,
            "spi",
            op="xfer2",
            tx=tx,
            rx=rx,
            speed_hz=speed_hz,
            byte_ns=byte_ns,
            delay_us=delay_us,
            mode=mode,
            cs_change=False,
            cs=0,
        )

    def note(self, t: int, port: str, kind: str, **fields: Any) -> TraceBuilder:
        return self.add(t, port, kind, **fields)


def tic32(cmd: int, value: int) -> str:
    """A 32-bit Tic command in the serial encoding (docs/devices/tic.md TIC-LINK-6), as hex."""
    b = value.to_bytes(4, "little", signed=value < 0)
    msbs = sum(((x >> 7) & 1) << i for i, x in enumerate(b))
    return bytes([cmd, msbs, *(x & 0x7F for x in b)]).hex()
