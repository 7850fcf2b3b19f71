"""A bench's rig served in real time behind real ports, for programs outside this process.

``ServedRig(bench, header, ...)`` starts, in order: the wall clock, the bench's rig, the
trace (header: ``header`` plus the rig's description), every serial endpoint on its own
pty (`PtyBridge`), then the I2C/SPI shim server (emulators/ports/shim_server.py). Two
kinds of client:

- ``client=False`` (``sonarhil serve``): the shim server through ``serve_shim``, whose
  endpoint descriptions join the ptys' in ``endpoints`` (one dict an endpoint, with
  ``path`` and the client ``env``); serial endpoints the shim knows get that ``env`` too.
  Without a C compiler the I2C/SPI endpoints are left out (``serve_shim`` says so).
- ``client=True`` (``sonarhil exec``): the shim library must build (else `ShimError`,
  before anything starts); the server always runs; ``placeholders`` (the ``{srf02_tty}``
  ... ``{socket}`` values) and ``client_env()`` (the shim's environment plus the
  ``SONARHIL_*`` variables) are what the program gets.

``scenario`` (a `emulators.world.scenario.Scenario`, default None: the bench's fixed target
and a still robot): the devices sense that scenario's world instead, and a `TimedTour`
(emulators/session.py) drives the robot through its stops in real time, ``dwell_ns`` at each
(docs/conform.md): the SRF02 sees its walls along the Tic's shaft, the CMPS03 turns with the
robot, the ADNS-3080 sees the floor move; the world's truth goes into the trace.

``close()`` (or leaving the ``with``) stops the tour, the shim server, the ptys, the rig, the
clock and then the trace, in that order.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from emulators.bench import Bench
from emulators.clock import RealClock
from emulators.ports.pty_bridge import PtyBridge
from emulators.ports.shim_server import ShimServer, build_library, bus_number, serve_shim, server_for_rig
from emulators.rig import Rig, build_rig
from emulators.session import DEFAULT_DWELL_NS, TimedTour, world_sources
from emulators.trace import Trace
from emulators.world.scenario import Scenario
from emulators.world.world import World

PLACEHOLDERS = ("srf02_tty", "tic_tty", "i2c_bus", "i2c_dev", "spi_dev", "socket")

Served = list[tuple[dict[str, Any], Callable[[], None]]]


def serve_serial_ptys(rig: Rig) -> Served:
    """Every serial endpoint of the rig on its own pty: (description with ``path``, close)."""
    described = {d["endpoint"]: d for d in rig.endpoints() if d["bus"] == "serial"}
    out: Served = []
    for name, ep in rig.serial_endpoints.items():
        bridge = PtyBridge(ep)
        path = bridge.start()
        out.append(({**described[name], "path": path}, bridge.close))
    return out


def share_shim_env(endpoints: list[dict[str, Any]]) -> None:
    """Serial endpoints whose pty the shim server knows get its client ``env`` too: a
    program run with it has its requested data bits and parity seen (a pty hides them)."""
    env = next((d["env"] for d in endpoints if "SONARHIL_SERIAL_DEVICES" in d.get("env", {})), None)
    if env is None:
        return
    paths = env["SONARHIL_SERIAL_DEVICES"].split(":")
    for desc in endpoints:
        if desc.get("bus") == "serial" and desc.get("path") in paths:
            desc["env"] = env


def build_world_rig(bench: Bench, clock: Any, world: World | None) -> Rig:
    """The bench's rig; with a world, its devices sense that world (`world_sources`)
    instead of the bench's fixed target, still heading and still floor."""
    if world is None:
        return bench.build_rig(clock)
    rig = build_rig(
        clock, None, target_cm=bench.target_cm, seed=bench.seed, sources=world_sources(world), options=bench.options
    )
    if bench.bus_hz is not None and rig.i2c_bus is not None:
        rig.i2c_bus.bus_hz = bench.bus_hz
    return rig


class ServedRig:
    """See the module docstring. ``trace_path`` None: no trace file; ``keep``: whether the
    trace also keeps its events in memory (off by default: `serve` and `exec` run for as long
    as their user wants, and a trace in memory grows by about 1 KB a transaction).
    ``build_rig(clock)``: another rig than the bench's devices (`trace replay`'s recorded
    devices, emulators.devices.replay); the bench still gives the paths and the timeout."""

    def __init__(
        self,
        bench: Bench,
        header: dict[str, Any],
        *,
        trace_path: str | Path | None = None,
        keep: bool = False,
        client: bool = False,
        scenario: Scenario | None = None,
        dwell_ns: int = DEFAULT_DWELL_NS,
        build_rig: Callable[[RealClock], Rig] | None = None,
    ) -> None:
        self.bench = bench
        self.world = World.from_scenario(scenario, bench.seed) if scenario is not None else None
        self.tour: TimedTour | None = None
        if client:
            build_library()  # a program run under the shim needs it: fail before starting anything
        self._closers: list[Callable[[], None]] = []
        self.endpoints: list[dict[str, Any]] = []
        self.server: ShimServer | None = None
        self.clock = RealClock()
        try:
            if build_rig is not None:
                self.rig = build_rig(self.clock)  # RigError names a bad value
            else:
                self.rig = build_world_rig(bench, self.clock, self.world)
        except BaseException:
            self.clock.close()
            raise
        if scenario is not None:
            header = {**header, "world": {"scenario": scenario.name, "tour": "timer", "dwell_ns": dwell_ns}}
        self.trace = Trace(trace_path, rig={**header, **self.rig.description}, seed=bench.seed, keep=keep)
        self.rig.attach_trace(self.trace)
        try:
            if self.world is not None:
                self.tour = TimedTour(self.world, self.clock, self.trace, dwell_ns=dwell_ns).start(0)
            self._serve(client)
        except BaseException:
            self.close()
            raise

    def _serve(self, client: bool) -> None:
        bench = self.bench
        served = serve_serial_ptys(self.rig)
        self._add(served)
        if client:
            self.server = server_for_rig(self.rig, i2c_path=bench.i2c_path, spi_paths=[bench.spi_path]).start()
            self._closers.append(self.server.stop)
        else:
            self._add(
                serve_shim(self.rig, i2c_path=bench.i2c_path, spi_paths=[bench.spi_path], timeout_ns=bench.timeout_ns)
            )
            share_shim_env(self.endpoints)

    def _add(self, served: Served) -> None:
        for desc, close in served:
            self.endpoints.append(desc)
            self._closers.append(close)

    @property
    def placeholders(self) -> dict[str, str]:
        """``{srf02_tty} {tic_tty} {i2c_bus} {i2c_dev} {spi_dev} {socket}`` (client=True)."""
        ttys = {d["endpoint"]: d["path"] for d in self.endpoints if d["bus"] == "serial"}
        i2c_path, bus = self.bench.i2c_path, bus_number(self.bench.i2c_path)
        return {
            "srf02_tty": ttys.get("srf02", ""),
            "tic_tty": ttys.get("tic", ""),
            "i2c_bus": str(bus if bus is not None else ""),
            "i2c_dev": i2c_path,
            "spi_dev": self.bench.spi_path,
            "socket": self.server.socket_path if self.server is not None else "",
        }

    def client_env(self) -> dict[str, str]:
        """The environment for a client program (client=True): os.environ, the shim's
        ``LD_PRELOAD`` and ``SONARHIL_SOCKET`` ..., and ``SONARHIL_<PLACEHOLDER>``s."""
        if self.server is None:
            raise RuntimeError("client_env: the rig was served without client=True")
        env = self.server.client_env(timeout_ns=self.bench.timeout_ns)
        env.update({f"SONARHIL_{k.upper()}": v for k, v in self.placeholders.items() if k != "socket"})
        return env

    def close(self) -> None:
        if self.tour is not None:
            self.tour.close()
        closers, self._closers = self._closers, []
        for close in reversed(closers):
            close()
        self.rig.close()
        self.clock.close()
        self.trace.close()

    def __enter__(self) -> ServedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
