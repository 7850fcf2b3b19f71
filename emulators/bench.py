"""Bench files: the TOML that picks a real-time rig's devices and options for `serve` and `exec`.

Every key is optional; a wrong key, type or value is a `BenchError` naming the file, the
line and the field (``bench.toml:7: srf02.mode: must be one of "serial", "i2c", got "spi"``).
The typed model is `emulators.config.BenchFile`; the limits are emulators.config's (a file
of at most 1 MiB, nesting at most 32 deep)::

    seed = 7                  # device noise seed (--seed overrides)
    target_cm = 150.0         # the fixed sonar target (--target-cm overrides)
    timeout_ms = 2000         # the shim's per-call timeout (SONARHIL_TIMEOUT_MS)

    [srf02]
    mode = "serial"           # "serial" (pty, addresses 0..15) or "i2c" (on the I2C bus)
    addresses = [0]           # serial: 0..15; i2c: 8-bit addresses 0xE0, 0xE2 .. 0xFE
    i2c_busy = "nak"          # I2C while ranging: "nak" the address (the part) or "ack" and read 0xFF
    busy = "fixed"            # ranging time: "fixed" 65 ms window (the part) or "echo"-dependent
    version = 6               # software version (get version, I2C register 0)
    busy_ms = 65.0            # every ranging takes exactly this long (overrides busy; what selftest measured)

    [devices]                 # include a device (true), leave it out (false)
    cmps03 = true
    tic = true
    adns3080 = true

    [i2c]
    path = "/dev/i2c-1"       # the emulated i2c-dev node
    bus_hz = 100000           # bus speed: wire time of each transaction

    [spi]
    path = "/dev/spidev0.0"   # the emulated spidev node of the ADNS-3080

    [faults.srf02]            # fault injection (docs/faults.md): a serial endpoint or I2C device
    seed = 1
    drop = 0.05               # probability per reply byte
    [faults.cmps03]
    nak = 0.1                 # probability per address phase
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from emulators import config
from emulators.clock import Clock, VirtualClock
from emulators.config import BenchError, BenchFile, ConfigError, RigOptions
from emulators.faults import FaultPlan, plans_from
from emulators.rig import Rig, build_rig

__all__ = ["Bench", "BenchConfig", "BenchError", "check_bench", "load_bench", "resolve", "rig_options"]


@dataclass(frozen=True)
class BenchConfig:
    """A checked bench file: the typed `emulators.config.BenchFile`, its fault plans, and the
    SRF02 addresses resolved for the mode."""

    file: BenchFile = field(default_factory=BenchFile)
    faults: dict[str, FaultPlan] = field(default_factory=dict)
    addresses: tuple[int, ...] = (0,)


def load_bench(path: str | os.PathLike[str]) -> BenchConfig:
    """Read and check a bench file (at most 1 MiB); every problem is a `BenchError` naming the
    file, the line and the field."""
    return _check(config.read_file(path, BenchError))


def check_bench(table: Mapping[str, Any], source: str = "<bench>") -> BenchConfig:
    """A bench given as a dict (the tables of a bench file)."""
    return _check(config.from_mapping(table, source, BenchError))


def _check(doc: config.Document) -> BenchConfig:
    f: BenchFile = doc.convert(BenchFile)
    mode = f.srf02.mode
    addresses = f.srf02.addresses if f.srf02.addresses is not None else ([0] if mode == "serial" else [0xE0])
    for i, a in enumerate(addresses):
        if not (0 <= a <= 15 if mode == "serial" else (0xE0 <= a <= 0xFE and a % 2 == 0)):
            want = "0..15" if mode == "serial" else "an even 8-bit address 0xE0..0xFE"
            raise doc.fail(("srf02", "addresses", i), f"must be {want} in {mode} mode, got {a} ({a:#04x})")
    if mode == "i2c" and len(set(addresses)) != len(addresses):
        raise doc.fail(("srf02", "addresses"), "two I2C rangers at one address: the bus has one device an address")
    if mode == "serial" and f.srf02.i2c_busy is not None:
        raise doc.fail(("srf02", "i2c_busy"), 'applies to an SRF02 in i2c mode only (mode is "serial")')
    bench = BenchConfig(f, plans_from(doc, f.faults, ("faults",)), tuple(addresses))
    if bench.faults:  # a target this bench does not build, or a fault that does not apply to it
        try:
            build_rig(VirtualClock(), None, options=rig_options(bench))
        except ConfigError as exc:
            raise doc.fail(exc.path or "faults", exc.reason) from None
    return bench


def rig_options(bench: BenchConfig) -> RigOptions:
    """build_rig options for a checked bench."""
    d, s = bench.file.devices, bench.file.srf02
    # an I2C-mode ranger is not on the serial bus
    srf: dict[str, Any] = (
        {"srf02_i2c": list(bench.addresses), "srf02_addresses": []}
        if s.mode == "i2c"
        else {"srf02_addresses": list(bench.addresses)}
    )
    busy_ns = None if s.busy_ms is None else round(s.busy_ms * 1_000_000)
    pairs = (("i2c_busy_policy", s.i2c_busy), ("busy", s.busy), ("version", s.version), ("busy_ns", busy_ns))
    config = {name: value for name, value in pairs if value is not None}
    return RigOptions(cmps03=d.cmps03, tic=d.tic, adns3080=d.adns3080, faults=dict(bench.faults), srf02=config, **srf)


@dataclass(frozen=True)
class Bench:
    """A checked bench with the command line's overrides applied."""

    seed: int = 0
    target_cm: float = 100.0
    timeout_ns: int | None = None  # the file's timeout_ms
    i2c_path: str = "/dev/i2c-1"
    spi_path: str = "/dev/spidev0.0"
    bus_hz: int | None = None
    options: RigOptions = field(default_factory=RigOptions)

    def build_rig(self, clock: Clock) -> Rig:
        """The rig this bench describes (no trace yet: attach it once the header is known)."""
        rig = build_rig(clock, None, target_cm=self.target_cm, seed=self.seed, options=self.options)
        if self.bus_hz is not None:
            rig.i2c_bus.bus_hz = self.bus_hz
        return rig


def resolve(
    bench: BenchConfig | Mapping[str, Any], *, seed: int | None = None, target_cm: float | None = None
) -> Bench:
    """A `Bench` from a checked bench (``{}`` for none); the arguments override the file."""
    if not isinstance(bench, BenchConfig):
        bench = check_bench(bench)
    f = bench.file
    return Bench(
        seed=seed if seed is not None else f.seed,
        target_cm=target_cm if target_cm is not None else float(f.target_cm),
        timeout_ns=None if f.timeout_ms is None else f.timeout_ms * 1_000_000,
        i2c_path=f.i2c.path,
        spi_path=f.spi.path,
        bus_hz=f.i2c.bus_hz,
        options=rig_options(bench),
    )
