"""Where the checks run: `EmulatorTarget` (a fresh virtual-time rig per check) and
`HardwareTarget` (real ports: a serial port per serial device, /dev/i2c-N, /dev/spidevB.C).

Both offer the same ports and a clock with ``now_ns()`` / ``sleep_ns()``; a port a target does not
have raises `NotRun` naming the option that gives it. A physical set-up (`Target.setup`) is made
by the emulator itself (it moves its target, turns its compass, moves its floor); on hardware
it is confirmed by the user when interactive, by ``--yes`` for a bench that is already set up,
and otherwise the check is "not run" with the set-up in words.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sonarhil.selftest.core import Check, NotRun

Confirm = Callable[[str], bool]
NEEDS = "needs: "  # a set-up not confirmed: the reason starts so, and SETUP_HINT says what to do
SETUP_HINT = "a check that needs a set-up asks for it on a terminal; with --yes it runs as set up"


@dataclass
class TurnableHeading:
    """The emulated compass's heading source: still, or turning at ``rate_deg_s`` from ``t0_ns``."""

    degrees: float = 0.0
    rate_deg_s: float = 0.0
    t0_ns: int = 0

    def heading_deg(self, t_ns: int) -> float:
        return (self.degrees + self.rate_deg_s * max(0, t_ns - self.t0_ns) / 1e9) % 360.0

    def turn(self, t_ns: int, rate_deg_s: float) -> None:
        self.degrees, self.rate_deg_s, self.t0_ns = self.heading_deg(t_ns), rate_deg_s, t_ns


class Target:
    """The ports, the clock and the set-ups the checks use (subclasses fill them in)."""

    name = "target"
    srf02_address = 0  # serial address (SRF02-SER-2: factory 0)
    srf02_i2c_address = 0x70  # 7-bit form of 0xE0 (SRF02-I2C-1)
    cmps03_address = 0x60  # CMPS03-I2C-2
    tic_device = 14  # TIC-LINK-2
    latency_ns = 0  # what a port adds to a measured time (USB serial adapters: milliseconds)

    def __init__(self, *, target_cm: float = 100.0) -> None:
        self.target_cm = target_cm
        self.notes: list[str] = []
        self.records: dict[str, Any] = {}
        self.clock: Any = None

    def begin(self, check: Check) -> None:
        self.notes = []

    def end(self) -> None:
        """After a check (whatever its outcome)."""

    def measured(self, text: str) -> None:
        self.notes.append(text)

    def record(self, key: str, value: Any) -> None:
        self.records[key] = value

    def srf02_serial(self) -> Any:
        raise NotRun("no SRF02 serial port (--port)")

    def tic_serial(self) -> Any:
        raise NotRun("no Tic serial port (--tic-port)")

    def i2c(self) -> Any:
        raise NotRun("no I2C bus (--i2c-bus N)")

    def spi(self) -> Any:
        raise NotRun("no SPI device (--spi /dev/spidevB.C)")

    def setup(self, what: str, emulate: Callable[[], None] | None = None) -> None:
        """Make the physical set-up ``what`` (see the module docstring) or raise `NotRun`."""
        raise NotRun(f"needs: {what}")

    def close(self) -> None:
        pass


class EmulatorTarget(Target):
    """The emulators in virtual time: a fresh rig for every check, with an SRF02 both on the
    serial bus (address 0) and on I2C (0xE0), the Tic, the CMPS03 and the ADNS-3080.
    ``bench``: a bench (file, dict or `Bench`) whose decisions the emulated parts take."""

    name = "emulator"

    def __init__(self, bench: Any = None, *, target_cm: float | None = None) -> None:
        from sonarhil.testing import bench_from

        self.bench = bench_from(bench, target_cm=target_cm)
        super().__init__(target_cm=self.bench.target_cm)
        self.rig: Any = None
        self._cache: dict[str, Any] = {}
        self._absent: str | None = None  # why the current check's device is not on the bench

    def _rig_bench(self) -> Any:
        """The bench with rangers on both buses (its SRF02 decisions apply to both)."""
        import dataclasses

        import msgspec

        opts = self.bench.options
        serial_addresses = list(opts.srf02_addresses) or [0]
        i2c = [opts.srf02_i2c] if isinstance(opts.srf02_i2c, int) else list(opts.srf02_i2c)
        both = msgspec.structs.replace(opts, srf02_addresses=serial_addresses, srf02_i2c=i2c or [0xE0])
        return dataclasses.replace(self.bench, options=both)

    def begin(self, check: Check) -> None:
        from emulators.devices.sources import ConstantVelocity
        from sonarhil.testing import VirtualRig

        super().begin(check)
        self.end()
        self.heading = TurnableHeading(0.0)
        self.motion = ConstantVelocity()
        self.rig = VirtualRig(
            self._rig_bench(), sources={"heading": self.heading, "motion": self.motion}, header={"selftest": check.key}
        )
        self.clock = self.rig.clock
        self._cache = {}
        self._absent = None
        if check.device in ("cmps03", "tic", "adns3080") and not getattr(self.bench.options, check.device):
            self._absent = f"the bench leaves the {check.device} out ([devices] {check.device} = false)"

    def end(self) -> None:
        if self.rig is not None:
            self.rig.close()
            self.rig = None

    def _port(self, key: str, make: Callable[[], Any]) -> Any:
        if self._absent is not None:  # nothing to check: not a fail of the emulator
            raise NotRun(self._absent)
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def srf02_serial(self) -> Any:
        return self._port("srf02", lambda: self.rig.serial("srf02", timeout=0.2))

    def tic_serial(self) -> Any:
        return self._port("tic", lambda: self.rig.serial("tic", timeout=0.2))

    def i2c(self) -> Any:
        return self._port("i2c", self.rig.smbus)

    def spi(self) -> Any:
        return self._port("spi", self.rig.spi)

    def setup(self, what: str, emulate: Callable[[], None] | None = None) -> None:
        if emulate is not None:
            emulate()

    def turn_compass(self, rate_deg_s: float) -> None:
        self.heading.turn(self.clock.now_ns(), rate_deg_s)

    def move_floor(self, vx_m_s: float) -> None:
        self.motion.vx_m_s = vx_m_s


class WallClock:
    """Monotonic wall time from 0, the clock the checks wait on with real parts."""

    def __init__(self) -> None:
        self._t0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._t0

    def sleep_ns(self, ns: int) -> None:
        if ns > 0:
            time.sleep(ns / 1e9)


def parse_spi(path: str) -> tuple[int, int]:
    """``/dev/spidevB.C`` -> (B, C); anything else a ValueError naming the form."""
    m = re.fullmatch(r"/dev/spidev(\d+)\.(\d+)", path)
    if not m:
        raise ValueError(f"--spi must be /dev/spidevB.C (e.g. /dev/spidev0.0), got {path!r}")
    return int(m.group(1)), int(m.group(2))


def ask(prompt: str) -> bool:
    """Ask on the terminal; Enter or y confirms, anything else skips."""
    prompt = f"\nset-up needed: {prompt}\n  press Enter when it is in place (s then Enter to skip): "
    print(prompt, end="", file=sys.stderr)
    sys.stderr.flush()
    try:
        answer = input()
    except EOFError:
        return False
    return answer.strip().lower() in ("", "y", "yes")


class HardwareTarget(Target):
    """Real parts through the kernel's interfaces: ``port`` (the SRF02's serial port, 9600 8N2),
    ``tic_port`` (9600 8N1), ``i2c_bus`` (N of /dev/i2c-N: CMPS03, an I2C-mode SRF02), ``spi``
    (/dev/spidevB.C: the ADNS-3080, mode 3). ``confirm``: asks for a set-up (None: not
    interactive, so set-ups are not run unless ``assume_setup``)."""

    name = "hardware"
    latency_ns = 20_000_000  # a USB serial adapter may hold a byte for up to 16 ms

    def __init__(
        self,
        *,
        port: str | None = None,
        tic_port: str | None = None,
        i2c_bus: int | None = None,
        spi: str | None = None,
        target_cm: float = 100.0,
        confirm: Confirm | None = None,
        assume_setup: bool = False,
    ) -> None:
        super().__init__(target_cm=target_cm)
        self.port_path, self.tic_path, self.i2c_number = port, tic_port, i2c_bus
        self.spi_path = spi
        self.spi_ids = parse_spi(spi) if spi is not None else None
        self.confirm, self.assume_setup = confirm, assume_setup
        self.clock = WallClock()
        self._open: dict[str, Any] = {}

    def _serial(self, key: str, path: str | None, option: str, stopbits: int) -> Any:
        if path is None:
            raise NotRun(f"no {key} serial port ({option})")
        if key not in self._open:
            import serial

            self._open[key] = serial.Serial(path, 9600, bytesize=8, parity="N", stopbits=stopbits, timeout=0.2)
        return self._open[key]

    def srf02_serial(self) -> Any:
        return self._serial("SRF02", self.port_path, "--port", 2)  # SRF02-SER-1: 9600 8N2

    def tic_serial(self) -> Any:
        return self._serial("Tic", self.tic_path, "--tic-port", 1)  # TIC-LINK-1: 9600 8N1

    def i2c(self) -> Any:
        if self.i2c_number is None:
            raise NotRun("no I2C bus (--i2c-bus N)")
        if "i2c" not in self._open:
            import smbus2

            self._open["i2c"] = smbus2.SMBus(self.i2c_number)
        return self._open["i2c"]

    def spi(self) -> Any:
        if self.spi_ids is None:
            raise NotRun("no SPI device (--spi /dev/spidevB.C)")
        if "spi" not in self._open:
            try:
                import spidev  # type: ignore[import-not-found]
            except ImportError:
                raise NotRun("the Python spidev module is not installed (pip install spidev)") from None
            dev = spidev.SpiDev()
            dev.open(*self.spi_ids)
            dev.mode = 3  # ADNS-SPI-1
            dev.max_speed_hz = 2_000_000
            self._open["spi"] = dev
        return self._open["spi"]

    def open_all(self) -> None:
        """Open every port given, so a wrong path is a usage error (ValueError naming the option)
        before any check runs, not a failed check."""
        given = (
            ("--port", self.port_path, self.srf02_serial),
            ("--tic-port", self.tic_path, self.tic_serial),
            ("--i2c-bus", self.i2c_number, self.i2c),
            ("--spi", self.spi_path, self.spi),
        )
        for option, value, opener in given:
            if value is None:
                continue
            try:
                opener()
            except NotRun:
                pass  # e.g. no spidev module: each SPI check says so
            except OSError as exc:
                self.close()
                raise ValueError(f"{option} {value}: cannot open: {exc.strerror or exc}") from None

    def setup(self, what: str, emulate: Callable[[], None] | None = None) -> None:
        if self.assume_setup:
            return
        if self.confirm is None:
            raise NotRun(f"{NEEDS}{what}")
        if not self.confirm(what):
            raise NotRun(f"skipped by the user: {what}")

    def close(self) -> None:
        for port in self._open.values():
            try:
                port.close()
            except Exception:
                pass
        self._open = {}
