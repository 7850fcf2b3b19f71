"""`VirtualRig` and `ServedDevices`: a bench's (and optionally a scenario's) devices for one test.

Both take the same inputs: ``bench`` (None for the defaults, a bench file path, a dict of its
tables, or a resolved `emulators.bench.Bench`), ``trace_path`` (None: the trace is kept in
memory only) and a trace ``header``. Their trace keeps its events in memory (``trace.events``)
so the rules can judge them when the test is over: a test's trace is small.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from emulators.bench import Bench, BenchConfig, check_bench, load_bench, resolve
from emulators.clock import VirtualClock
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.ports.spidev import VirtualSpiDev
from emulators.trace import Trace
from emulators.world.scenario import Scenario, load_scenario
from emulators.world.world import World

BenchLike = Bench | BenchConfig | Mapping[str, Any] | str | os.PathLike[str] | None
_UNIQUE = itertools.count(1)


def bench_from(bench: BenchLike, *, seed: int | None = None, target_cm: float | None = None) -> Bench:
    """Any accepted bench form as a resolved `Bench` (a bad file is a `BenchError` naming it)."""
    if isinstance(bench, Bench):
        return bench
    if bench is None:
        return resolve({}, seed=seed, target_cm=target_cm)
    if isinstance(bench, (str, os.PathLike)):
        return resolve(load_bench(bench), seed=seed, target_cm=target_cm)
    if isinstance(bench, BenchConfig):
        return resolve(bench, seed=seed, target_cm=target_cm)
    return resolve(check_bench(bench), seed=seed, target_cm=target_cm)


class VirtualRig:
    """A bench's rig in virtual time, its trace, and the host's ports onto it.

    ``scenario`` (an embedded scenario's name, a scenario file, or a `Scenario`) puts the
    devices in its world (``world``): the sonar sees its walls along the Tic's shaft, the
    compass its magnetic field, the mouse its floor; without one the sonar faces a flat target
    at the bench's ``target_cm``. ``sources`` overrides single sources (``range``,
    ``heading``, ``motion``; see emulators/rig.py). Ports opened here are closed by `close`.
    """

    def __init__(
        self,
        bench: BenchLike = None,
        *,
        scenario: Scenario | str | os.PathLike[str] | None = None,
        trace_path: str | os.PathLike[str] | None = None,
        header: Mapping[str, Any] | None = None,
        sources: Mapping[str, Any] | None = None,
        seed: int | None = None,
    ) -> None:
        self.bench = bench_from(bench, seed=seed)
        self.clock = VirtualClock()
        self.world: World | None = None
        self.scenario: Scenario | None = None
        all_sources: dict[str, Any] = {}
        if scenario is not None:
            self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(os.fspath(scenario))
            self.world = World.from_scenario(self.scenario, seed)
            all_sources = {
                "range_factory": self.world.range_source,
                "heading": self.world.heading_source(),
                "motion": self.world.motion_source(),
            }
        all_sources.update(sources or {})
        self.rig = self._build(all_sources)
        self.trace_path = None if trace_path is None else Path(trace_path)
        described = {**(header or {}), **self.rig.description}
        if self.scenario is not None:
            described["scenario"] = self.scenario.name
        self.trace = Trace(self.trace_path, rig=described, seed=self.bench.seed, keep=True)
        self.rig.attach_trace(self.trace)
        self._ports: list[Any] = []
        self._names: dict[str, str] = {}
        protocol_sonarhil.install()
        for name, ep in self.rig.serial_endpoints.items():
            unique = f"{name}~{next(_UNIQUE)}"
            protocol_sonarhil.register_endpoint(unique, ep)
            protocol_sonarhil.register_endpoint(name, ep)  # sonarhil://srf02 for the user's own code
            self._names[name] = unique
        self.closed = False

    def _build(self, sources: dict[str, Any]) -> Any:
        """`Bench.build_rig` with the scenario's (or the caller's) sources."""
        from emulators.rig import build_rig

        b = self.bench
        rig = build_rig(self.clock, None, target_cm=b.target_cm, seed=b.seed, sources=sources, options=b.options)
        if b.bus_hz is not None and rig.i2c_bus is not None:
            rig.i2c_bus.bus_hz = b.bus_hz
        return rig

    @property
    def devices(self) -> dict[str, Any]:
        """The emulated devices by name (``srf02@0``, ``tic``, ``cmps03``, ``adns3080``)."""
        return self.rig.devices

    def serial(self, name: str = "srf02", **settings: Any) -> Any:
        """An open pyserial port on serial endpoint ``name`` (``srf02``, ``tic``), at the
        device's line settings (SRF02 9600 8N2, Tic 9600 8N1) unless ``settings`` say otherwise
        (``baudrate``, ``bytesize``, ``parity``, ``stopbits``, ``timeout``: default 0.5 s)."""
        import serial

        if name not in self._names:
            raise ValueError(f"no serial endpoint {name!r} on this rig (it has: {', '.join(self._names) or 'none'})")
        line = self.rig.serial_endpoints[name].line.device
        opts: dict[str, Any] = {
            "baudrate": line.baud,
            "bytesize": line.bits,
            "parity": line.parity,
            "stopbits": line.stop,
            "timeout": 0.5,
        }
        opts.update(settings)
        port = serial.serial_for_url(f"sonarhil://{self._names[name]}", **opts)
        self._ports.append(port)
        return port

    def smbus(self) -> VirtualSMBus:
        """An smbus2-compatible bus on the rig's I2C bus (CMPS03 0x60, Tic 14, I2C SRF02s)."""
        if self.rig.i2c_bus is None:
            raise ValueError("this rig has no I2C bus")
        bus = VirtualSMBus(self.rig.i2c_bus, self.clock)
        self._ports.append(bus)
        return bus

    def spi(self, name: str = "adns3080", **settings: Any) -> VirtualSpiDev:
        """An open spidev-compatible device on SPI device ``name``, set to the device's mode
        and top speed (ADNS-3080: mode 3, 2 MHz) unless ``settings`` (``mode``,
        ``max_speed_hz``) say otherwise."""
        if name not in self.rig.spi_devices:
            have = ", ".join(self.rig.spi_devices) or "none"
            raise ValueError(f"no SPI device {name!r} on this rig (it has: {have})")
        device = self.rig.spi_devices[name]
        spi = VirtualSpiDev(device, self.clock, self.trace, port="spi0.0")
        spi.open(0, 0)
        spi.mode = settings.pop("mode", getattr(device, "spi_mode", 0))
        spi.max_speed_hz = settings.pop("max_speed_hz", getattr(device, "spi_max_hz", 0) or 500_000)
        for key, value in settings.items():
            setattr(spi, key, value)
        self._ports.append(spi)
        return spi

    @property
    def events(self) -> list[dict[str, Any]]:
        return list(self.trace.events or [])

    def complete_trace(self) -> None:
        """Nothing to wait for: in virtual time every event is traced as it happens (the ports
        stay open for the test's own fixtures' teardown)."""

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for port in reversed(self._ports):
            try:
                port.close()
            except Exception:
                pass
        for name, unique in self._names.items():
            ep = self.rig.serial_endpoints[name]
            protocol_sonarhil.unregister_endpoint(unique)
            if protocol_sonarhil.registered().get(name) is ep:
                protocol_sonarhil.unregister_endpoint(name)
        self.rig.close()
        self.trace.close()

    def __enter__(self) -> VirtualRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ServedDevices:
    """A bench's devices in real time for another process: the serial endpoints on ptys, I2C
    and SPI through the LD_PRELOAD shim (emulators/served.py, what ``sonarhil exec`` serves).

    ``placeholders`` and ``env`` are what ``sonarhil exec`` gives its program: ``{srf02_tty}``
    ``{tic_tty}`` ``{i2c_bus}`` ``{i2c_dev}`` ``{spi_dev}`` ``{socket}``, and the environment with
    ``LD_PRELOAD`` and the ``SONARHIL_*`` variables. `run` runs one program with both."""

    def __init__(
        self,
        bench: BenchLike = None,
        *,
        trace_path: str | os.PathLike[str] | None = None,
        header: Mapping[str, Any] | None = None,
        seed: int | None = None,
    ) -> None:
        from emulators.served import ServedRig

        self.bench = bench_from(bench, seed=seed)
        self.trace_path = None if trace_path is None else Path(trace_path)
        self.served = ServedRig(self.bench, dict(header or {}), trace_path=self.trace_path, keep=True, client=True)
        self.trace = self.served.trace
        self.placeholders: dict[str, str] = self.served.placeholders
        self.env: dict[str, str] = self.served.client_env()
        self.closed = False

    def expand(self, argv: Sequence[str]) -> list[str]:
        """``argv`` with its placeholders replaced (an unknown one is a ValueError naming it)."""
        from sonarhil.execute import expand

        return [expand(str(a), self.placeholders) for a in argv]

    def run(self, argv: Sequence[str], *, timeout: float = 60.0, **kwargs: Any) -> Any:
        """`subprocess.run` of ``argv`` (placeholders expanded) in the client environment,
        with a timeout (default 60 s) so a hung program fails the test instead of hanging it."""
        import subprocess

        env = {**self.env, **kwargs.pop("env", {})}
        return subprocess.run(self.expand(argv), env=env, timeout=timeout, **kwargs)

    @property
    def events(self) -> list[dict[str, Any]]:
        return list(self.trace.events or [])

    def complete_trace(self) -> None:
        """Stop serving: the ptys' and the shim server's threads trace until they stop."""
        self.close()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.served.close()

    def __enter__(self) -> ServedDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
