"""`trace replay --against-emulator`: a recording's host side fed into the device models.

The other direction of a replay: instead of serving recorded devices to a live program, the
recorded host requests are played, at their recorded times in virtual time, into the bench's
emulated rig (serial bytes and line changes through the endpoints, I2C transactions through
the bus with the recorded read lengths, SPI transfers through `VirtualSpiDev` in the recorded
mode and speed), and what the models answer is compared with what the recording has
(`conformance.trace_diff`, wire content only). A real robot's capture that a driver choked on
thus becomes a reproducible device-side case: where the models answer differently from the
real part, the first divergence says so, with its time and bytes.
"""

from __future__ import annotations

import io
from typing import Any

from conformance.trace_diff import diff_items, items_by_port, report
from emulators.bench import Bench
from emulators.buses.i2c import I2CMsg, I2CNak
from emulators.clock import VirtualClock
from emulators.ports.spidev import VirtualSpiDev
from emulators.rig import Rig
from emulators.trace import Trace
from protocol.trace import file_errors_named, read_trace
from protocol.uart import LineConfig

SETTLE_NS = 1_000_000_000  # after the last request: replies still due (a ranging, a send-back)


def _feed(rig: Rig, clock: VirtualClock, trace: Trace, ev: dict[str, Any], spi: dict[str, VirtualSpiDev]) -> None:
    kind, port = ev["kind"], ev["port"]
    if kind in ("serial", "line") and port in rig.serial_endpoints:
        ep = rig.serial_endpoints[port]
        if kind == "line" and "baud" in ev and ev.get("why") != "open":
            ep.set_host(LineConfig(ev["baud"], min(ev["bits"], 8), ev["parity"], ev["stop"]))
            if ev.get("why") == "break" and ev.get("duration_ns"):
                ep.host_break(ev["duration_ns"])
        elif kind == "serial" and ev["dir"] == "host>dev":
            ep.host_write(bytes.fromhex(ev["data"]))
        ep.service()
    elif kind == "i2c" and rig.i2c_bus is not None:
        msgs = []
        for m in ev["msgs"]:
            if m["op"] == "r":
                msgs.append(I2CMsg(m["addr"], read=True, length=len(bytes.fromhex(m.get("data", "")))))
            else:
                msgs.append(I2CMsg(m["addr"], data=bytes.fromhex(m.get("data", ""))))
        try:
            rig.i2c_bus.transfer(clock.now_ns(), msgs)
        except I2CNak:
            pass
    elif kind == "spi" and rig.spi_devices:
        dev = spi.get(port)
        if dev is None:
            model = next(iter(rig.spi_devices.values()))
            dev = spi[port] = VirtualSpiDev(model, clock, trace, port=port)
            dev.open(0, 0)
        dev.mode = int(ev.get("mode", 0))
        if ev.get("speed_hz"):
            dev.max_speed_hz = ev["speed_hz"]
        dev.xfer2(list(bytes.fromhex(ev["tx"])))


def against_emulator(path: str, bench: Bench, *, trace_path: str | None = None, tolerance_ns: int = 1_000_000) -> int:
    """Feed ``path``'s host side into ``bench``'s models; print the comparison; 0 same, 1 not."""
    try:
        with file_errors_named(path):
            recorded = read_trace(path)
    except ValueError as exc:  # a format error, a non-ASCII file, or file_errors_named's own (re-named once)
        why = str(exc).removeprefix(f"{path}: ")  # read_trace names the file in some messages
        raise ValueError(f"{path}: {why}") from None
    clock = VirtualClock()
    rig = bench.build_rig(clock)
    sink: Any = trace_path if trace_path is not None else io.StringIO()
    trace = Trace(
        sink,
        rig={"command": "trace replay --against-emulator", "recording": path, **rig.description},
        seed=bench.seed,
        keep=True,
    )
    rig.attach_trace(trace)
    spi: dict[str, VirtualSpiDev] = {}
    last = 0
    try:
        # in time order: a recorder writes each port in order but not across ports (a run's trace
        # has the Tic's first 21 ms before the ADNS-3080's transfers at 0 ms); fed in file order, the
        # later port's requests all came at the clock the earlier one had reached
        for ev in sorted(recorded.events, key=lambda e: e["t_ns"]):
            last = max(last, ev["t_ns"])
            clock.advance_to(max(ev["t_ns"], clock.now_ns()))
            _feed(rig, clock, trace, ev, spi)
        clock.advance_to(max(last, clock.now_ns()) + SETTLE_NS)
        for ep in rig.serial_endpoints.values():
            ep.service()
    finally:
        rig.close()
        trace.close()
    assert trace.events is not None
    played_ports = {e["port"] for e in recorded.events if e["kind"] in ("serial", "i2c", "spi")}
    a = items_by_port(recorded.events, bus_only=True, ports=played_ports)
    b = items_by_port(trace.events, bus_only=True, ports=played_ports)
    result = diff_items(a, b, tolerance_ns)
    print("\n".join(report(result, f"{path} (recorded)", "the models' answers", tolerance_ns)))
    return 0 if result.equal else 1
