"""The co-simulation: s51 running a firmware image in lockstep with the VirtualClock.

`FirmwareCosim` is a clock callback that keeps the simulated 8051 at or just ahead of
virtual time. Each turn (at clock time T) it steps s51 towards a horizon H, the earliest of
T + ``quantum_ns`` and the next deadline of anything that can give the firmware input (the
RXD line and its SRF02s, the link device), with an instruction count predicted from the
cycles per instruction of the previous turn. Then, in one console exchange, it reads:

- the step's oscillator ticks (virtual ns = ticks * 1e9 / xtal, integer);
- whether the step stopped at a write to SBUF (an event breakpoint): the byte, and the line
  it goes out with, computed from the SFRs as the 8051 would (SCON mode and TB8, PCON.SMOD,
  TMOD, TH1: `uart_line`), are put on the SRF02's serial line at the write's time, and the
  next turn starts there, so the SRF02 hears it before the firmware runs on;
- the P1 and P3 levels recorded since (ucsim's VCD dumper, exact times): P1's low nibble
  drives the bare stepper (`PhaseStepper`), P3.4 is the link's Tx pin (`LinkDevice`).

Bytes the RXD line delivers (the SRF02's replies, the base station's commands) go to s51's
UART at the first turn at or after their time. Everything is traced: the firmware's UART
(``srf02`` port: ``line`` events with ``source`` "firmware", ``serial`` events), the phases
(``phase`` events on port ``p1``; a ``truth`` event with ``shaft_moving`` when the shaft
turns while the SRF02 ranges, which ``still-while-ranging`` judges), the link (``link``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from emulators.buses.serial_line import SRF02_LINE
from emulators.clock import NS_PER_S, VirtualClock
from emulators.cosim.link import LinkDevice
from emulators.cosim.ucsim import Ucsim
from emulators.devices.stepper_phases import COILS, PhaseStepper
from emulators.ports.serial_port import SerialEndpoint
from emulators.trace import Trace
from protocol.uart import LineConfig

SCON, PCON, TMOD, TH1 = 0x98, 0x87, 0x89, 0x8D
LINK_PIN = 4  # P3.4


class FirmwareLineError(ValueError):
    """The firmware's UART settings cannot be a serial line (mode 0, or no Timer 1 baud)."""


def uart_line(scon: int, pcon: int, tmod: int, th1: int, xtal_hz: int) -> LineConfig:
    """The frame an 8051 UART puts on TXD with these SFRs (docs/firmware.md, "The firmware's UART").

    Mode 1: 8 data bits, 1 stop (8N1). Modes 2 and 3: 8 data bits, the ninth bit TB8, 1
    stop: TB8 = 1 is on the wire exactly a second stop bit (8N2), TB8 = 0 a space bit (8S1).
    Modes 1 and 3 take their baud from Timer 1 in mode 2: 2^SMOD / 32 * xtal / 12 / (256 - TH1);
    mode 2 is xtal / 64 (SMOD = 0) or / 32."""
    mode = scon >> 6
    smod = (pcon >> 7) & 1
    if mode == 0:
        raise FirmwareLineError("SCON mode 0 is a shift register, not an asynchronous line")
    if mode == 2:
        baud = round(xtal_hz * (1 << smod) / 64)
    else:
        if (tmod >> 4) & 0x3 != 2:
            raise FirmwareLineError(f"Timer 1 is not in mode 2 (TMOD=0x{tmod:02x}): no steady baud rate")
        baud = round((1 << smod) * xtal_hz / (32 * 12 * (256 - th1)))
    if mode == 1:
        return LineConfig(baud, 8, "N", 1)
    return LineConfig(baud, 8, "N", 2) if scon & 0x08 else LineConfig(baud, 8, "S", 1)


@dataclass
class CosimStats:
    turns: int = 0  # lockstep turns (s51 exchanges: Ucsim.exchanges)
    wall_s: float = 0.0  # wall time spent in the turns
    rx_late_ns: list[int] = field(default_factory=list)


class FirmwareCosim:
    """One firmware image in the loop (see the module docstring)."""

    def __init__(
        self,
        ihx: str,
        clock: VirtualClock,
        trace: Trace | None,
        rxd: SerialEndpoint,
        stepper: PhaseStepper,
        link: LinkDevice,
        *,
        ranging: Any = None,
        xtal_hz: int = 11_059_200,
        quantum_ns: int = 10_000_000,
    ) -> None:
        self.clock, self.trace, self.rxd, self.stepper, self.link = clock, trace, rxd, stepper, link
        self.ranging = ranging  # callable(t_ns) -> bool: the SRF02 is ranging
        self.xtal_hz, self.quantum_ns = xtal_hz, quantum_ns
        self.sim = Ucsim(ihx, xtal_hz)
        self.ticks = 0
        self.now_ns = 0
        self._cpi = 24.0  # oscillator ticks per instruction, learnt as it runs
        self._pending_rx: list[tuple[int, bytes]] = []
        self._rx_free_ns = 0  # when s51's receiver has finished the last byte it was given
        self._line: LineConfig | None = None
        self.stats = CosimStats()
        self.closed = False
        rxd.host_sink = self._on_rx
        clock.call_at(clock.now_ns(), self._turn)

    # --- inputs to the firmware ----------------------------------------------------------
    def _on_rx(self, t_ns: int, data: bytes) -> None:
        self._pending_rx.append((t_ns, data))

    def _deliver_rx(self) -> None:
        """Hand s51 the bytes that are due, one at a time: s51's receiver takes a byte from its
        input only while it is idle, and one offered during its previous frame is not always
        taken at a simulated instant, so the next waits until that frame is over."""
        if not self._pending_rx or self._pending_rx[0][0] > self.now_ns or self.now_ns < self._rx_free_ns:
            return
        t, data = self._pending_rx[0]
        self._pending_rx[0] = (t, data[1:])
        if not data[1:]:
            self._pending_rx.pop(0)
        self.stats.rx_late_ns.append(self.now_ns - t)
        self.sim.receive(data[:1])
        frame = (self._line or SRF02_LINE).byte_ns
        self._rx_free_ns = self.now_ns + frame + frame // 8

    def _horizon(self, t_ns: int) -> int:
        """How far s51 may run: to the first instant the firmware could get input.

        That is when the RXD line decides a byte (a reply's frame already on the wire: its
        stop sample; a byte being received: that decision), never sooner than a device could
        answer (a byte the SRF02 is receiving is decided at D, its reply at D plus a frame's
        stop sample at the earliest; an automatic send-back likewise after the model's
        deadline), or a quantum, or a pending byte s51 can take."""
        line = self.rxd.line
        answer_ns = line.device.stop_sample_ns
        cands = [t_ns + self.quantum_ns]
        cands += [f.stop_sample + 1 for f in line.tx.frames]
        host = line._host_rx.next_decision_ns()  # the line's two receivers: no public accessor
        dev = line._dev_rx.next_decision_ns()
        model = self.rxd.model.next_deadline()
        cands += [d for d in (host, self.link.next_deadline()) if d is not None]
        cands += [d + answer_ns for d in (dev, model) if d is not None]
        cands += [max(t, self._rx_free_ns) for t, _ in self._pending_rx]
        cands.append(self._rx_free_ns)  # the receiver checks every cycle until then: s51 is slower
        later = [c for c in cands if c > self.now_ns]
        return min(later) if later else self.now_ns + 1

    # --- the lockstep turn ---------------------------------------------------------------
    def _turn(self) -> None:
        if self.closed:
            return
        wall0 = time.perf_counter()
        now = self.clock.now_ns()
        self.rxd.service()
        self._deliver_rx()
        self.sim.watch_rx(self.now_ns < self._rx_free_ns)  # until the receiver has taken it
        horizon = self._horizon(max(now, self.now_ns))
        want_ticks = (horizon - self.now_ns) * self.xtal_hz // NS_PER_S
        n = max(1, int(want_ticks / self._cpi))
        result = self.sim.step(n, (SCON, PCON, TMOD, TH1))
        self.stats.turns += 1
        ran = result.ticks - self.ticks
        if not result.sbuf_write and ran > 0:
            self._cpi = max(12.0, ran / n)
        self.ticks = result.ticks
        self.now_ns = self.ticks * NS_PER_S // self.xtal_hz
        self._pins()
        if result.sbuf_write and result.tx_value is not None:
            t_tx, value, sfr = self.now_ns, result.tx_value, result.sfr
            self.clock.call_at(t_tx, lambda: self._tx(t_tx, value, sfr))
        self.link.poll(self.now_ns)
        self.stats.wall_s += time.perf_counter() - wall0
        self.clock.call_at(max(self.now_ns, now + 1), self._turn)

    def _tx(self, t_ns: int, value: int, sfr: dict[int, int]) -> None:
        try:
            line = uart_line(sfr[SCON], sfr[PCON], sfr[TMOD], sfr[TH1], self.xtal_hz)
        except FirmwareLineError as exc:
            if self.trace is not None:
                self.trace.emit(t_ns, "srf02", "violation", dir="host>dev", why=str(exc), rx=f"{value:02x}")
            return
        if line != self._line:
            self._line = line
            self.rxd.set_host(line, source="firmware")
        self.rxd.host_write(bytes([value]), t_ns=t_ns)

    def _pins(self) -> None:
        for t_ps, port, value in self.sim.pin_changes():
            t_ns = t_ps // 1000
            if port == "P1":
                self._phase(t_ns, value)
            elif port == "P3":
                self.link.pin(t_ns, (value >> LINK_PIN) & 1)

    def _phase(self, t_ns: int, value: int) -> None:
        change = self.stepper.set_pins(t_ns, value)
        if change is None or self.trace is None:
            return
        coils = [name for bit, name in enumerate(COILS) if change.pins >> bit & 1]
        self.trace.emit(
            t_ns,
            "p1",
            "phase",
            pins=f"{change.pins:04b}",
            coils=coils,
            field=change.field,
            moved=change.moved,
            position=change.position,
            shaft_deg=round(self.stepper.shaft_angle_deg(t_ns + abs(change.moved) * self.stepper.spec.move_ns), 6),
            min_interval_ns=self.stepper.spec.min_interval_ns,
            why=change.why,
        )
        if change.moved and self.ranging is not None:
            # judged when the clock is there: s51 runs ahead, a ranging may start in between
            self.clock.call_at(t_ns, lambda: self._moved_while_ranging(t_ns))

    def _moved_while_ranging(self, t_ns: int) -> None:
        if self.trace is not None and self.ranging is not None and self.ranging(t_ns):
            self.trace.emit(
                t_ns,
                "p1",
                "truth",
                shaft_moving=True,
                shaft_deg=round(self.stepper.shaft_angle_deg(t_ns), 6),
                why="the stepper moved while the SRF02 was ranging",
            )

    def close(self) -> None:
        self.closed = True
        self.sim.close()
