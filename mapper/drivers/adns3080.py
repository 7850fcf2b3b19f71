"""Host driver for the ADNS-3080 optical flow sensor on an spidev-compatible object.

Works on ``spidev.SpiDev`` and on the emulators' ``VirtualSpiDev`` alike; never imports
the emulators. Each register read is two transfers: the address, a sleep of tSRAD on the
given clock, then the data byte (python-spidev cannot pause inside one transfer); after
each access the driver waits the tSRW/tSRR or tSWW/tSWR minimum. With ``cs`` (a GPIO
output on NCS, ``on()`` = asserted) the driver sets spidev's ``no_cs`` and holds NCS low
across each whole access, as the datasheet wants; without it spidev's CS frames each
transfer. Counts are accumulated in
``total_counts``. An overflowed report (OVF) means the part lost path data (its 8-bit
delta buffers were full); the lost counts cannot be read back, so the driver counts the
report in ``overflows`` and the caller must poll faster. After a burst the driver keeps
NCS high for tBEXIT before the next access. A Motion byte with reserved bits set (0xFF from
a MISO stuck high, another register's value from a part out of step) raises
`ADNS3080BadReply` before any count is taken.
"""

from __future__ import annotations

from typing import Any

from mapper.clock import HostClock
from protocol import adns3080 as P


class ADNS3080Error(Exception):
    """Base of the mouse driver's errors."""


class ADNS3080BadProduct(ADNS3080Error):
    """Product_ID / Inverse_Product_ID are not 0x17 / 0xE8: wrong part, wiring or SPI mode."""


class ADNS3080BadReply(ADNS3080Error):
    """A Motion byte the part cannot send: reserved bits set (docs/devices/adns3080.md
    ADNS-MOT-1 defines bits 7, 4 and 0 only). A MISO line stuck high reads 0xFF, and a part
    out of step with the driver answers another register; either would be taken for motion."""


# the bits Motion (0x02) defines: MOT, OVF, the resolution (docs/devices/adns3080.md ADNS-MOT-1)
_MOTION_DEFINED = P.MOTION_MOT | P.MOTION_OVF | P.MOTION_RES


class ADNS3080Driver:
    def __init__(
        self,
        spi: Any,
        clock: HostClock,
        *,
        speed_hz: int = 1_000_000,
        reset: Any = None,
        cs: Any = None,
        configure: bool = True,
    ) -> None:
        if not 0 < speed_hz <= P.SPI_MAX_HZ:
            raise ValueError(f"speed_hz must be 1..{P.SPI_MAX_HZ}, got {speed_hz}")
        self.spi = spi
        self.clock = clock
        self.reset_line = reset  # a gpiozero-like output (on/off) on the RESET pin, or None
        self.cs = cs  # a gpiozero-like output, on() = NCS asserted; None: spidev's own CS
        self.total_counts = [0, 0]
        self.overflows = 0
        if configure:
            spi.mode = P.SPI_MODE
            spi.max_speed_hz = speed_hz
            if cs is not None:
                spi.no_cs = True

    # -- register access ---------------------------------------------------------------
    def _select(self, on: bool) -> None:
        if self.cs is not None:
            self.cs.on() if on else self.cs.off()

    def _read(self, reg: int, n: int) -> list[int]:
        """Address, tSRAD, then n data bytes (1, or a burst); NCS held across when we own it."""
        self._select(True)
        self.spi.xfer2([P.read_address(reg)])
        self.clock.sleep_ns(P.t_srad_ns(reg))
        data = list(self.spi.xfer2([0x00] * n))
        self._select(False)
        burst = reg in (P.MOTION_BURST, P.PIXEL_BURST)
        self.clock.sleep_ns(max(P.T_SRR_NS, P.T_BEXIT_NS) if burst else P.T_SRR_NS)  # NCS high tBEXIT ends a burst
        if len(data) != n:
            raise ADNS3080Error(f"ADNS-3080 register {reg:#04x}: clocked {n} byte(s), spidev gave {data!r}")
        return data

    def read_register(self, reg: int) -> int:
        return self._read(reg, 1)[0]

    def write_register(self, reg: int, value: int) -> None:
        if not 0 <= value <= 0xFF:
            raise ValueError(f"register value must be 0..255, got {value}")
        self._select(True)
        self.spi.xfer2([P.write_address(reg), value])
        self._select(False)
        self.clock.sleep_ns(max(P.T_SWW_NS, P.T_SWR_NS))

    def reset(self) -> None:
        """Pulse RESET (needs the ``reset`` line) and wait until the part is ready."""
        if self.reset_line is None:
            raise ADNS3080Error("no reset line given to the driver")
        self.reset_line.on()
        self.clock.sleep_ns(2 * P.T_RESET_PULSE_NS)
        self.reset_line.off()
        self.clock.sleep_ns(P.T_RESET_WAIT_NS)

    # -- identity and settings ---------------------------------------------------------
    def check_product(self) -> int:
        pid = self.read_register(P.PRODUCT_ID)
        inv = self.read_register(P.INVERSE_PRODUCT_ID)
        if pid != P.PRODUCT_ID_VALUE or inv != P.INVERSE_PRODUCT_ID_VALUE:
            raise ADNS3080BadProduct(
                f"ADNS-3080 not found: Product_ID {pid:#04x} (want 0x17), Inverse_Product_ID {inv:#04x} (want 0xe8)"
            )
        rev = self.read_register(P.REVISION_ID)
        if rev == 0xFF:  # what a MISO line stuck high (released) reads, as on the CMPS03
            raise ADNS3080BadReply("ADNS-3080 Revision_ID 0xff: a MISO line stuck high, not a revision")
        return rev

    def set_resolution(self, cpi: int) -> None:
        if cpi not in P.RESOLUTIONS_CPI:
            raise ValueError(f"cpi must be 400 or 1600, got {cpi!r}")
        bits = self.read_register(P.CONFIGURATION_BITS)
        bits = bits | P.CONFIG_RESOLUTION_1600 if cpi == 1600 else bits & ~P.CONFIG_RESOLUTION_1600
        self.write_register(P.CONFIGURATION_BITS, bits)

    def resolution(self) -> int:
        return P.cpi_from_config(self.read_register(P.CONFIGURATION_BITS))

    def motion_clear(self) -> None:
        self.write_register(P.MOTION_CLEAR, 0x00)

    # -- motion ------------------------------------------------------------------------
    def _collect(self, read_once: Any) -> tuple[int, int, int, bool]:
        motion, dx, dy, squal = read_once()
        if motion & ~_MOTION_DEFINED & 0xFF:
            raise ADNS3080BadReply(
                f"ADNS-3080 Motion {motion:#04x} has reserved bits set: a stuck MISO or a part out of step"
            )
        overflow = bool(motion & P.MOTION_OVF)  # path data was lost; reading again cannot bring it back
        self.overflows += int(overflow)
        self.total_counts[0] += dx
        self.total_counts[1] += dy
        return dx, dy, squal, overflow

    def _read_motion_once(self) -> tuple[int, int, int, int]:
        motion = self.read_register(P.MOTION)
        x = y = 0
        if motion & P.MOTION_MOT:
            x = P.s8(self.read_register(P.DELTA_X))
            y = P.s8(self.read_register(P.DELTA_Y))
        return motion, x, y, self.read_register(P.SQUAL)

    def read_motion(self) -> tuple[int, int, int, bool]:
        """(dx, dy, squal, overflow) since the last read, by registers; ``overflow`` means
        the part lost counts since the last read (poll faster)."""
        return self._collect(self._read_motion_once)

    def _burst_once(self) -> tuple[int, int, int, int]:
        b = self.read_burst()
        return b.motion, b.dx, b.dy, b.squal

    def read_burst(self) -> P.MotionBurst:
        """One Motion_Burst (7 bytes), without accumulating."""
        return P.decode_motion_burst(self._read(P.MOTION_BURST, P.MOTION_BURST_LEN))

    def burst(self) -> tuple[int, int, int, bool]:
        """Like `read_motion`, through Motion_Burst: fewer transfers, one tSRAD."""
        return self._collect(self._burst_once)

    # -- frame capture -----------------------------------------------------------------
    def capture_frame(self) -> list[int]:
        """Grab the 30x30 image (6-bit pixels, row-major). The part stops tracking until a
        reset; with a reset line the driver resets it afterwards."""
        period = (self.read_register(P.FRAME_PERIOD_UPPER) << 8) | self.read_register(P.FRAME_PERIOD_LOWER)
        self.write_register(P.FRAME_CAPTURE, P.FRAME_CAPTURE_START)
        self.clock.sleep_ns(3 * P.frame_period_ns(period) + P.T_CAPTURE_EXTRA_NS)
        data = self._read(P.PIXEL_BURST, P.FRAME_PIXELS)
        if not data[0] & P.PIXEL_FIRST_BIT or any(b & P.PIXEL_FIRST_BIT for b in data[1:]):
            raise ADNS3080Error("frame capture: the first-pixel bit is not on pixel 0 alone")
        if self.reset_line is not None:
            self.reset()
        return [b & P.PIXEL_MASK for b in data]
