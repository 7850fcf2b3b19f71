"""Real-time mode: the firmware under s51 with UART0 on a terminal (``s51 -s TTY``), such as
the SRF02 pty of ``sonarhil serve``, paced to the wall clock.

Why paced: s51 running free (``run``) simulates an 8051 at 11.0592 MHz ~4.7 times faster than
real time on this machine, so the firmware's 70 ms ranging wait lasts ~15 ms of wall time and
the served SRF02, ranging in real time, ignores the get-range that comes too early
(docs/firmware.md "Real time"). `run_realtime` steps s51 through its console in slices of
``slice_s`` of simulated time and sleeps after each until the wall clock has caught up, so
simulated time never runs ahead of wall time by more than a slice, and where s51 falls
behind (the host is busy) the wall clock's origin moves instead of s51 catching up in a
burst that would shorten the firmware's waits as the SRF02 sees them; ``uart0_check_often``
is on, or s51 reads the tty only in its idle loop or every 10^6 loop turns and a reply
comes after the firmware's 20 ms reply timeout. The link (P3.4, bit-banged 9600 8N1) is decoded from ucsim's VCD
record of P3 with the project's bit-level UART receiver. The bare stepper is not served: the
phases go nowhere and the shaft stays still, so the SRF02 sees its fixed target.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from emulators.cosim.link import LINK_LINE
from emulators.cosim.ucsim import Ucsim
from protocol.uart import UartReceiver

XTAL_HZ = 11_059_200
LINK_BIT = 4  # P3.4


@dataclass
class RealtimeRun:
    link: bytes = b""  # what the firmware sent on its link
    simulated_s: float = 0.0
    wall_s: float = 0.0
    late_s: float = 0.0  # wall time the simulation fell behind (s51 slower than real time), in all
    stalls: int = 0  # slices after which it was behind by more than a slice
    framing_errors: int = 0
    phases: list[int] = field(default_factory=list)  # P1's low nibble at each change


def run_realtime(
    ihx: str, tty: str, seconds: float, *, slice_s: float = 0.001, link_bytes: int | None = None
) -> RealtimeRun:
    """Run ``ihx`` with UART0 on ``tty`` for ``seconds`` of simulated time (paced to the
    wall clock), or until the firmware has sent ``link_bytes`` bytes on its link. The tty's
    line settings are the caller's (``stty`` or termios: 9600 8N2 raw for the SRF02)."""
    out = RealtimeRun()
    rx = UartReceiver(LINK_LINE)
    level = 1
    link = bytearray()
    per_slice = max(1, int(slice_s * XTAL_HZ / 12))  # one machine cycle an instruction at least
    sim = Ucsim(ihx, XTAL_HZ, tty=tty)
    started = time.monotonic()
    try:
        sim.watch_rx(True)  # read the tty at every cycle, not only in s51's idle loop
        origin = time.monotonic()
        while sim.ticks < seconds * XTAL_HZ:
            sim.step(per_slice, ())
            t_sim = sim.ticks / XTAL_HZ
            for t_ps, port, value in sim.pin_changes():
                t_ns = t_ps // 1000
                if port == "P3" and (value >> LINK_BIT) & 1 != level:
                    level = (value >> LINK_BIT) & 1
                    rx.feed([(t_ns, level)])
                elif port == "P1" and (not out.phases or out.phases[-1] != value & 0x0F):
                    out.phases.append(value & 0x0F)
            for item in rx.decode(int(t_sim * 1e9)):
                link.append(item.value)
                out.framing_errors += int(not item.ok)
            wall = time.monotonic() - origin
            if wall - t_sim > slice_s:  # behind: never catch up in a burst (the firmware's waits
                origin += wall - t_sim  # would shrink); the 8051 just ran slower for a while
                out.stalls += 1
                out.late_s += wall - t_sim
            elif t_sim > wall:
                time.sleep(t_sim - wall)
            if link_bytes is not None and len(link) >= link_bytes:
                break
    finally:
        sim.close()
    out.link = bytes(link)
    out.simulated_s = sim.ticks / XTAL_HZ
    out.wall_s = time.monotonic() - started
    return out
