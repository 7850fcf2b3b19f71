"""A mission session: a scenario's world, the rig of emulated devices sensing it, the trace,
and the host's ports onto the rig, opened as a user's program opens them.

``MissionSession(scenario, ...)`` builds the world, a clock (virtual, or the wall clock with
``realtime``), the rig with the world's range/heading/motion sources, the trace, and the
ports: pyserial URLs ``sonarhil://srf02`` (9600 8N2) and ``sonarhil://tic`` (9600 8N1), or
with ``realtime`` real ptys (the host's writes stamped at the call: `StampedSerial`); an
smbus2-compatible bus for the CMPS03 and an spidev-compatible device for the ADNS-3080. It also
plays the two parts a mission leaves to its caller (mapper/mission.py): the operator
(``WorldOperator``: the world moves and turns the robot) and the observer (``TraceObserver``:
one ``truth`` event a stop and a calibration turn in the trace, and the same truth kept as plain
data for the evaluation).
Closing it closes the ports, the rig, the trace and the clock, in that order.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import serial

from emulators.clock import RealClock, VirtualClock
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.ports.spidev import VirtualSpiDev
from emulators.rig import Rig, build_rig
from emulators.trace import Trace
from emulators.world.scenario import Scenario
from emulators.world.world import World

DEFAULT_SCENARIO = "arena"


class StampedSerial(serial.Serial):
    """pyserial on a `PtyBridge`'s pty, for a host in this process: reads and line settings go
    through the pty; each write reaches the line model at the time of the call
    (`PtyBridge.stamped_write`), as the LD_PRELOAD shim does for a program (docs/serial.md
    "Host-stamped writes"). Written into the pty instead, the bytes would be stamped when the
    bridge's thread reads them, late by however late that thread runs: on a loaded machine the
    mapper's 70 ms wait after a ranging command then reached the SRF02 as less than its 65 ms
    window (docs/devices/srf02.md SRF02-TIMING-1, SRF02-TIMING-2), the get-range was ignored
    and a correct driver timed out. This process knows when it wrote, so it says so."""

    def __init__(self, bridge: Any, clock: Any, **settings: Any) -> None:
        """``bridge``: a started `PtyBridge` (its pty is opened); ``clock``: the rig's."""
        self._bridge, self._stamp_clock = bridge, clock
        super().__init__(bridge.path, **settings)

    def write(self, data: Any) -> int:
        if not self.is_open:
            raise serial.PortNotOpenError()
        raw = bytes(data)
        self._bridge.stamped_write(raw, self._stamp_clock.now_ns())
        return len(raw)


class HostPorts:
    """The host's side of the rig, opened as a user's program opens them (in real time, on
    ptys, with `StampedSerial`)."""

    def __init__(self, rig, clock, trace, realtime: bool) -> None:
        self.bridges = []
        self.srf02: serial.SerialBase
        self.tic: serial.SerialBase
        if realtime:
            from emulators.ports.pty_bridge import PtyBridge

            bridges = {}
            for name in ("srf02", "tic"):
                bridges[name] = PtyBridge(rig.serial_endpoints[name])
                bridges[name].start()
                self.bridges.append(bridges[name])
            line = {"baudrate": 9600, "bytesize": 8, "parity": "N", "timeout": 0.5}
            self.srf02 = StampedSerial(bridges["srf02"], clock, stopbits=2, **line)  # SRF02-SER-1: 8N2
            self.tic = StampedSerial(bridges["tic"], clock, stopbits=1, **line)  # TIC-LINK-1: 8N1
        else:
            protocol_sonarhil.install()
            for name in ("srf02", "tic"):
                protocol_sonarhil.register_endpoint(name, rig.serial_endpoints[name])
            self.srf02 = serial.serial_for_url(
                "sonarhil://srf02", baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0.5
            )
            self.tic = serial.serial_for_url(
                "sonarhil://tic", baudrate=9600, bytesize=8, parity="N", stopbits=1, timeout=0.5
            )
        self.smbus = VirtualSMBus(rig.i2c_bus, clock)
        self.spi = VirtualSpiDev(rig.spi_devices["adns3080"], clock, trace, port="spi0.0")
        self.spi.open(0, 0)

    def close(self) -> None:
        for p in (self.srf02, self.tic):
            p.close()
        self.spi.close()
        self.smbus.close()
        for b in self.bridges:
            b.close()


class WorldOperator:
    """The mission's operator (mapper.mission.Operator), played by the world: the scripted
    moves between the scenario's stops, and turns in place to a magnetic bearing (by the
    arena's north, so inside a disturbance zone the compass disagrees, as with a person)."""

    def __init__(self, world: World) -> None:
        self.world = world

    @property
    def stops(self) -> int:
        return len(self.world.stops)

    def start_move(self, t_ns: int) -> int:
        return self.world.start_move(t_ns)

    def start_turn(self, t_ns: int, bearing_deg: float) -> int:
        return self.world.start_turn(t_ns, bearing_deg=bearing_deg)

    def start_turn_back(self, t_ns: int) -> int:
        return self.world.start_turn(t_ns, self.world.stops[self.world.stop_index].heading_deg)


class TraceObserver:
    """The mission's observer (mapper.mission.Observer): writes the world's truth at each
    stop (port ``world``) and after each calibration turn (port ``drive``) into the trace,
    and keeps it: ``stop_poses`` (true x, y, heading at each sweep) and ``turns`` (per turn
    the true pose at its start and end and the true magnetic bearing it faced)."""

    def __init__(self, world: World, trace: Trace) -> None:
        self.world, self.trace = world, trace
        self.stop_poses: list[tuple[float, float, float]] = []
        self.turns: list[dict[str, Any]] = []

    def _pose(self, t_ns: int) -> tuple[float, float, float]:
        p = self.world.true_pose(t_ns)
        return (p.x_cm, p.y_cm, p.heading_deg)

    def turned(self, label: str, t_start_ns: int, t_end_ns: int, bearing_deg: float | None) -> None:
        end = self._pose(t_end_ns)
        self.trace.emit(t_end_ns, "drive", "truth", turn=label, pose=list(end), bearing=bearing_deg)
        self.turns.append(
            {
                "start": self._pose(t_start_ns),
                "end": end,
                "true_bearing_deg": round(self.world.bearing_for_heading(end[2]), 6),
            }
        )

    def swept(
        self, index: int, t_ns: int, est: tuple[float, float, float], ranges: list[int], bearing_deg: float
    ) -> None:
        tp = self._pose(t_ns)
        self.trace.emit(
            t_ns,
            "world",
            "truth",
            stop=index,
            pose=list(tp),
            est=[round(v, 3) for v in est],
            ranges=ranges,
            bearing=bearing_deg,
        )
        self.stop_poses.append(tp)


class MissionSession:
    """World, clock, rig, trace and host ports for one mission (see the module docstring).

    ``header``: fields for the trace header besides the rig's description (e.g. the
    command, scenario name, map method); ``trace_path`` None keeps no trace file."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        seed: int | None = None,
        realtime: bool = False,
        trace_path: str | Path | None = None,
        header: dict[str, Any] | None = None,
    ) -> None:
        self.scenario = scenario
        self.world = World.from_scenario(scenario, seed)
        self.seed = self.world.seed
        self.realtime = realtime
        self.clock = RealClock() if realtime else VirtualClock()
        devices = scenario.devices  # [devices.NAME] of the scenario (docs/world.md)
        options = {
            "tic": True,
            "cmps03": True,
            "adns3080": True,
            "srf02": devices.get("srf02", {}),
            "cmps03_config": devices.get("cmps03", {}),
            "adns3080_config": devices.get("adns3080", {}),
        }
        self.rig = build_rig(self.clock, None, seed=self.seed, sources=world_sources(self.world), options=options)
        self.trace = Trace(trace_path, rig={**(header or {}), **self.rig.description}, seed=self.seed, keep=False)
        self.rig.attach_trace(self.trace)
        self.ports = HostPorts(self.rig, self.clock, self.trace, realtime)
        self.operator = WorldOperator(self.world)
        self.observer = TraceObserver(self.world, self.trace)

    def close(self) -> None:
        self.ports.close()
        self.rig.close()
        self.trace.close()
        if isinstance(self.clock, RealClock):
            self.clock.close()

    def __enter__(self) -> MissionSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def truth(self) -> dict[str, Any]:
        """The ground truth of what ran, as plain data (mapper.evaluation.MissionTruth's
        fields): walls and obstacles (N x 4, world cm), the true pose at each sweep, the
        sonar's true mount offset, the calibration turns, whether the CMPS03 accepted a
        calibration (the emulated module's state)."""
        return mission_truth(self.scenario, self.world, self.observer, self.rig)


def mission_truth(scenario: Scenario, world: World, observer: TraceObserver, rig: Rig) -> dict[str, Any]:
    """`MissionSession.truth` for any session with a world, an observer and a rig with a
    CMPS03 (the firmware mission's too)."""
    sm = scenario.sonar_mount
    return {
        "walls": world.truth_walls(),
        "stop_poses": list(observer.stop_poses),
        "sonar_offset_cm": (sm.x_cm, sm.y_cm),
        "turns": list(observer.turns),
        "compass_calibrated": bool(rig.devices["cmps03"].calibrated),
    }


def robot_mounts(scenario: Scenario) -> dict[str, tuple[float, float, float]]:
    """The robot's sensor mounts as plain numbers (mapper.mission.MissionConfig.build's
    ``sonar`` and ``mouse``): the sonar's x, y cm and zero direction, the mouse's x, y cm
    and yaw, robot frame."""
    sm, mm = scenario.sonar_mount, scenario.mouse_mount
    return {"sonar": (sm.x_cm, sm.y_cm, sm.zero_deg), "mouse": (mm.x_cm, mm.y_cm, mm.angle_deg)}


DEFAULT_DWELL_NS = 2_000_000_000  # how long a timed tour stands at each stop (sonarhil exec/serve/conform --scenario)


class _StillShaft:
    """The sonar's shaft when no Tic turns it (a bench without the Tic): always at 0°."""

    def shaft_angle_deg(self, t_ns: int) -> float:
        return 0.0


def world_sources(world: World) -> dict[str, Any]:
    """The rig's ``sources`` for a world: the SRF02 pings along the Tic's shaft (a still
    shaft without a Tic), the CMPS03 reads the robot's bearing, the ADNS-3080 its floor."""
    return {
        "range_factory": lambda shaft: world.range_source(shaft if shaft is not None else _StillShaft()),
        "heading": world.heading_source(),
        "motion": world.motion_source(),
    }


class TimedTour:
    """The robot's drive for a program that does not drive it (`sonarhil exec`, `serve`,
    `conform` with ``--scenario``): the world stands at each stop for ``dwell_ns``, then
    moves on to the next by the scenario's move rule (turn, drive, turn) at the robot's
    speed, until the last stop, where it stays. The Tic's shaft is the program's own (its
    commands turn the sonar); the tour only moves the robot.

    Truth in the trace, at the time each happens: ``truth`` on port ``world`` at every
    arrival (``stop``, ``pose`` [x, y, heading], ``bearing``: the compass's true magnetic
    bearing) and on port ``drive`` at every departure (``move``: the stop it leaves,
    ``pose``, ``arrive_ns``). Callbacks run on the clock's thread (`Clock.call_at`)."""

    def __init__(self, world: World, clock: Any, trace: Trace | None, *, dwell_ns: int = DEFAULT_DWELL_NS) -> None:
        if isinstance(dwell_ns, bool) or not isinstance(dwell_ns, int) or dwell_ns < 0:
            raise ValueError(f"dwell_ns must be an integer >= 0, got {dwell_ns!r}")
        self.world, self.clock, self.trace, self.dwell_ns = world, clock, trace, dwell_ns
        self._handle: Any = None
        self._closed = False

    def _truth(self, t_ns: int, port: str, **fields: Any) -> None:
        if self.trace is not None:
            p = self.world.true_pose(t_ns)
            pose = [round(p.x_cm, 3), round(p.y_cm, 3), round(p.heading_deg, 3)]
            self.trace.emit(t_ns, port, "truth", pose=pose, **fields)

    def start(self, t_ns: int | None = None) -> TimedTour:
        t = self.clock.now_ns() if t_ns is None else int(t_ns)
        self._arrived(t)
        return self

    def _arrived(self, t_ns: int) -> None:
        if self._closed:
            return
        stop = self.world.stop_index
        bearing = round(self.world.bearing_for_heading(self.world.true_pose(t_ns).heading_deg), 3)
        self._truth(t_ns, "world", stop=stop, bearing=bearing)
        if stop < len(self.world.stops) - 1:
            leave = t_ns + self.dwell_ns
            self._handle = self.clock.call_at(leave, lambda: self._leave(leave))

    def _leave(self, t_ns: int) -> None:
        if self._closed:
            return
        stop = self.world.stop_index
        arrive = self.world.start_move(t_ns)
        self._truth(t_ns, "drive", move=stop, arrive_ns=arrive)
        self._handle = self.clock.call_at(arrive, lambda: self._arrived(arrive))

    def close(self) -> None:
        self._closed = True
        if self._handle is not None:
            self.clock.cancel(self._handle)
            self._handle = None
