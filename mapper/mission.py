"""The mission: the base station's tour of a robot, stop by stop, and the compass calibration.

The mapper's side of ``sonarhil run``, on host ports only (it never imports the emulators):
the host drivers are opened on the ports given (pyserial ports for the SRF02 and the Tic,
an smbus2-like bus for the CMPS03, a spidev-like device for the ADNS-3080), then

1. setup (stepper speed, mouse resolution), and with ``calibrate`` the CMPS03's four-point
   calibration at the first stop: the operator turns the robot in place to face magnetic
   N, E, S and W (each turn tracked, then the driver writes 255 to register 15), then back
   to the stop's heading; a dead reckoning of its own integrates the turns, as a check that
   turning on the spot leaves the centre where it was;
2. per stop: the operator drives to it (tracked by mouse and compass, except before the
   first), the sweep, dead reckoning (compass + mouse) and the map.

The moves are the operator's part (on the robot a person or a motion controller; in the
emulation the world): an ``Operator``. An ``Observer`` sees each stop and calibration turn
as it happens (the emulation writes ground truth into its trace from it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from mapper.acquisition import Acquisition, AcquisitionConfig, MoveData, StopData
from mapper.clock import HostClock
from mapper.drivers.adns3080 import ADNS3080Driver
from mapper.drivers.cmps03 import CMPS03Driver
from mapper.drivers.srf02 import SRF02SerialDriver
from mapper.drivers.tic import StepperAxis, TicSerialDriver
from mapper.localization import DeadReckoning, MouseMount
from mapper.localization_corrected import make_localizer
from mapper.mapping import Canvas, MapBuilder, Pose, make_builder
from protocol.cmps03 import CALIBRATION_POINT_DEG

SRF02_MAX_CM = 600.0  # the ranger's specified maximum (docs/devices/srf02.md SRF02-RANGE-1)


class Operator(Protocol):
    """Who moves the robot (its drive motors are not the base station's devices)."""

    @property
    def stops(self) -> int:
        """How many stops the tour has (the first is where the robot stands)."""

    def start_move(self, t_ns: int) -> int:
        """Start driving to the next stop at ``t_ns``; returns when the robot will be there."""

    def start_turn(self, t_ns: int, bearing_deg: float) -> int:
        """Start turning in place to face the magnetic ``bearing_deg`` (clockwise from
        north); returns when the turn will be over."""

    def start_turn_back(self, t_ns: int) -> int:
        """Start turning in place back to the heading the robot stopped at (its stop's own);
        returns when the turn will be over."""


class Observer(Protocol):
    """Sees the mission's progress as it happens (plain values only)."""

    def turned(self, label: str, t_start_ns: int, t_end_ns: int, bearing_deg: float | None) -> None:
        """A calibration turn ("N", "E", "S", "W", "start") was tracked: started at
        ``t_start_ns``, the robot stopped turning at ``t_end_ns``, settled bearing read."""

    def swept(
        self, index: int, t_ns: int, est: tuple[float, float, float], ranges: list[int], bearing_deg: float
    ) -> None:
        """Stop ``index`` was swept from ``t_ns``: the mapper's pose (x, y cm, theta deg in
        the map frame), the raw ranges (cm, 0 = no echo) and the bearing read."""


class HostPorts(Protocol):
    """The ports a program opens: ``srf02`` and ``tic`` pyserial-like serial ports, ``smbus``
    an smbus2-like bus (the CMPS03 at 0x60), ``spi`` a spidev-like device (the ADNS-3080).
    Optional ``robot``: the link to a robot that sweeps by itself (its firmware's reports,
    mapper/drivers/robot_link.py); then ``srf02`` and ``tic`` are not used."""

    srf02: Any
    tic: Any
    smbus: Any
    spi: Any


@dataclass(frozen=True)
class MissionConfig:
    acquisition: AcquisitionConfig
    mouse: MouseMount
    method: str = "grid"
    canvas: Canvas = field(default_factory=Canvas)
    max_stops: int | None = None  # None: every stop of the tour
    calibrate: bool = True
    localization: str = "corrected"  # or "paper": the open-loop dead reckoning (mapper/localization_corrected.py)

    def __post_init__(self) -> None:
        _check_max_stops(self.max_stops)

    @classmethod
    def build(
        cls,
        *,
        sonar: tuple[float, float, float],
        mouse: tuple[float, float, float],
        method: str = "grid",
        cell_cm: float = 5.0,
        canvas_cm: float = 2000.0,
        max_stops: int | None = None,
        calibrate: bool = True,
        acquisition: dict[str, Any] | None = None,
        localization: str = "corrected",
    ) -> MissionConfig:
        """From the robot's mounts: ``sonar`` (x cm, y cm, beam direction at shaft 0 in
        degrees from forward) and ``mouse`` (x cm, y cm, yaw deg of its +x axis), robot frame.
        ``acquisition``: AcquisitionConfig fields to override (e.g. ``mouse_poll_ns``)."""
        _check_max_stops(max_stops)  # before the canvas's own checks
        acq = AcquisitionConfig(
            **{
                "sonar_x_cm": sonar[0],
                "sonar_y_cm": sonar[1],
                "sonar_zero_deg": sonar[2],
                "max_cm": SRF02_MAX_CM,
                **(acquisition or {}),
            }
        )
        mount = MouseMount(x_cm=mouse[0], y_cm=mouse[1], yaw_deg=mouse[2], cpi=acq.cpi)
        return cls(acq, mount, method, Canvas(canvas_cm, cell_cm), max_stops, calibrate, localization)


def _check_max_stops(max_stops: int | None) -> None:
    if max_stops is not None and max_stops < 1:
        raise ValueError(f"stops must be >= 1, got {max_stops}")


@dataclass
class Calibration:
    """The compass calibration's turns (N, E, S, W, then back: "start") and the turns' own
    dead reckoning at the end (``residual``, map frame of the first turn)."""

    turns: list[MoveData]
    residual: Pose
    t_begin_ns: int
    t_end_ns: int


@dataclass
class MissionResult:
    config: MissionConfig
    builder: MapBuilder
    est_poses: list[Pose]
    stops: list[StopData]
    moves: list[MoveData]
    calibration: Calibration | None
    sim_ns: int


class MissionInterrupted(Exception):
    """The tour was stopped by a KeyboardInterrupt (SIGINT, or a signal the caller turns into
    one) between or inside its steps; ``partial`` is what it had done: the stops swept so far,
    their poses and the map they make (a sweep cut short may be in the map, not in ``stops``)."""

    def __init__(self, partial: MissionResult) -> None:
        super().__init__(f"interrupted after {len(partial.stops)} stop(s)")
        self.partial = partial


def run_mission(
    ports: HostPorts,
    clock: HostClock,
    config: MissionConfig,
    operator: Operator,
    observer: Observer,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> MissionResult:
    """The tour (see the module docstring). ``progress(done, total)`` is called with 0
    before the setup and after each stop."""
    cfg = config.acquisition
    compass = CMPS03Driver(ports.smbus, clock)
    mouse = ADNS3080Driver(ports.spi, clock)
    robot = getattr(ports, "robot", None)  # firmware in the loop: the robot sweeps itself
    if robot is not None:
        from mapper.drivers.robot_link import RobotLinkDriver  # the firmware's link: only for its missions

        acq = Acquisition(None, None, compass, mouse, clock, cfg, sweeper=RobotLinkDriver(robot))
    else:
        ranger = SRF02SerialDriver(ports.srf02, clock, address=0)
        axis = StepperAxis(TicSerialDriver(ports.tic, clock, 14), clock, cfg.microsteps_per_rev)
        acq = Acquisition(ranger, axis, compass, mouse, clock, cfg)
    dr = make_localizer(config.localization, config.mouse)
    builder = make_builder(config.method, config.canvas)
    n = operator.stops if config.max_stops is None else min(config.max_stops, operator.stops)
    stops: list[StopData] = []
    moves: list[MoveData] = []
    est: list[Pose] = []
    calibration: Calibration | None = None
    try:
        if progress:
            progress(0, n)
        acq.setup()
        calibration = _calibrate_compass(acq, compass, dr.mount, operator, observer) if config.calibrate else None
        for i in range(n):
            if i > 0:
                moves.append(acq.move(operator.start_move))
            stop = acq.sweep()
            if i == 0:
                pose = dr.start(stop.bearing_deg)
            else:
                m = moves[-1]
                pose = dr.move(m.t_start_ns, m.polls, m.compass, stop.bearing_deg, squals=m.squals)
            refine = getattr(dr, "refine", None)  # the matched localization: sweep-to-map matching
            if refine is not None:
                pose = refine(stop.sweep, pose)
            builder.integrate(stop.sweep, pose)
            stops.append(stop)
            est.append(pose)
            observer.swept(i, stop.t_ns, (pose.x_cm, pose.y_cm, pose.theta_deg), stop.raw_cm, stop.bearing_deg)
            if progress:
                progress(i + 1, n)
    except KeyboardInterrupt as exc:
        partial = MissionResult(
            config, builder, est, stops, moves[: max(0, len(stops) - 1)], calibration, clock.now_ns()
        )
        raise MissionInterrupted(partial) from exc
    return MissionResult(config, builder, est, stops, moves, calibration, clock.now_ns())


def _calibrate_compass(
    acq: Acquisition, compass: CMPS03Driver, mount: MouseMount, operator: Operator, observer: Observer
) -> Calibration:
    """The CMPS03's four-point calibration at the first stop, before its sweep.

    The operator turns the robot in place to face magnetic N, E, S, W, and afterwards back
    to the start heading. The host tracks every turn (mouse, compass, keep-alive,
    ``Acquisition.turn``); a dead reckoning of its own integrates them, as a check that
    turning on the spot leaves the centre where it was (the tour's dead reckoning starts at
    the first sweep, whose bearing, now calibrated, anchors the map)."""
    t_begin = acq.clock.now_ns()
    check = DeadReckoning(mount)
    check.start(float(compass.bearing_deg()))
    turns = acq.calibrate_compass(lambda point, t: operator.start_turn(t, CALIBRATION_POINT_DEG[point]))
    turns.append(acq.turn(operator.start_turn_back, label="start"))
    for m in turns:
        assert m.end_bearing_deg is not None  # a turn ends with the settled bearing read
        pose = check.move(m.t_start_ns, m.polls, m.compass, m.end_bearing_deg)
        observer.turned(m.label, m.t_start_ns, m.t_end_ns, m.end_bearing_deg)
    return Calibration(turns, pose, t_begin, acq.clock.now_ns())
