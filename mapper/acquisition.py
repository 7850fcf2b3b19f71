"""Sweep acquisition: what the base station asks of the robot at each stop and during each move.

At a stop (the robot stands still, as in the paper): for k = 0..11, move the stepper to the
target computed from the index (``StepperAxis.move_to_index(k, 12)``: round(k * 1600 / 12)
microsteps, so twelve steps never drift), wait until it has settled (the axis keeps the
Tic's command timeout alive while it waits), then range once (SRF02, cm). The reading's
angle is the shaft position the controller reports after settling. Odd stops sweep the
indices in reverse (11..0), so the shaft (and the ranger's cable) never has to unwind a
whole turn between sweeps. Then the heading
(CMPS03). Readings of 0 are "no echo"; the SRF02's current minimum (auto-tune) range is
read once per stop so the map can treat minimum-range readings explicitly.

During a move: the drive is started by the operator (a callable returning when the move
will be over: the robot's drive motors are not an emulated device), and the mouse sensor
is read (Motion_Burst) every ``mouse_poll_ns`` until the move has ended plus one more
poll, so its 8-bit deltas never overflow at the robot's speed (1600 cpi at 20 cm/s is
12,600 counts/s: 50 counts per 4 ms poll, under half of the 127 a report holds, so up to
about 40 cm/s is safe; an overflow is still collected by the driver and counted), the
compass every ``compass_poll_ns`` (its bearing updates every 66 ms), and the stepper
controller is kept alive every ``keepalive_ns``.

Compass calibration (``calibrate_compass``): the CMPS03 notes ask for the module level and
255 written to register 15 facing North, East, South and West in turn. The operator (a
callable that starts turning the robot in place to face a point and returns when the turn
will be over) turns the robot; each turn is tracked like a move (mouse, compass, keep-alive)
and then for ``settle_ns`` more with the robot still, so the compass has settled when the
driver's ``calibrate`` writes the point. ``turn`` tracks any other turn in place (e.g. back
to the start heading).

Only host drivers are used (any objects with the agreed methods); this never imports the
emulators.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mapper.clock import HostClock
from mapper.mapping import Sweep

LOW_SQUAL = 16  # decision: a SQUAL under this counts as "the sensor may not be tracking" (near 0 = no tracking)


@dataclass(frozen=True)
class AcquisitionConfig:
    readings: int = 12
    microsteps_per_rev: int = 1600
    settle_timeout_ns: int = 10_000_000_000
    alternate: bool = True  # odd stops sweep 11..0, so the shaft never unwinds a full turn
    mouse_poll_ns: int = 4_000_000
    compass_poll_ns: int = 70_000_000
    keepalive_ns: int = 400_000_000
    max_cm: float = 600.0
    sonar_x_cm: float = 0.0  # stepper axis in the robot frame
    sonar_y_cm: float = 0.0
    sonar_zero_deg: float = 0.0  # beam direction at shaft position 0, from robot forward
    cpi: int = 1600
    # the turntable's speed and acceleration, in Tic units (microsteps per 10,000 s and per
    # 100 s^2): 600 microsteps/s (135 deg/s) and 3000 microsteps/s^2, so a 30-degree step
    # takes about 0.42 s; None keeps the controller's settings (200 microsteps/s by default)
    stepper_max_speed: int | None = 6_000_000
    stepper_max_accel: int | None = 300_000

    def __post_init__(self) -> None:
        if self.readings < 3:
            raise ValueError(f"readings must be >= 3, got {self.readings}")
        for name in ("mouse_poll_ns", "compass_poll_ns", "keepalive_ns"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0")


@dataclass
class StopData:
    index: int
    t_ns: int  # when the sweep started
    sweep: Sweep
    bearing_deg: float
    raw_cm: list[int]
    shaft_deg: list[float]


@dataclass
class MoveData:
    t_start_ns: int
    t_end_ns: int
    polls: list[tuple[int, int, int]] = field(default_factory=list)
    compass: list[tuple[int, float]] = field(default_factory=list)
    overflows: int = 0
    kind: str = "move"  # "move" (stop to stop) or "turn" (in place)
    label: str = ""  # a turn's purpose, e.g. the calibration point "N"
    end_bearing_deg: float | None = None  # a turn: the bearing read once it has settled
    squals: list[int] = field(
        default_factory=list
    )  # SQUAL of each poll (the corrected localization distrusts low ones)

    @property
    def min_squal(self) -> int:
        return min(self.squals, default=255)

    @property
    def low_squal_polls(self) -> int:
        """Polls whose SQUAL was under LOW_SQUAL: the sensor may not track."""
        return sum(s < LOW_SQUAL for s in self.squals)


class Acquisition:
    def __init__(
        self,
        ranger: Any,
        axis: Any,
        compass: Any,
        mouse: Any,
        clock: HostClock,
        config: AcquisitionConfig = AcquisitionConfig(),
        sweeper: Any = None,
    ) -> None:
        self.ranger, self.axis, self.compass, self.mouse = ranger, axis, compass, mouse
        # the robot sweeps by itself (firmware in the loop, docs/firmware.md): ``sweeper.sweep()``
        # returns a protocol.robot_link.Report; then there is no ranger or axis here
        self.sweeper = sweeper
        self.clock = clock
        self.config = config
        self._stops = 0

    def setup(self) -> None:
        """Power the stepper, check the mouse sensor and set its resolution."""
        if self.axis is not None:
            self.axis.start()  # energize, exit safe start, zero the shaft where it stands
        if self.axis is not None and self.config.stepper_max_speed is not None:
            self.axis.driver.set_max_speed(self.config.stepper_max_speed)
        if self.axis is not None and self.config.stepper_max_accel is not None:
            self.axis.driver.set_max_accel(self.config.stepper_max_accel)
            self.axis.driver.set_max_decel(self.config.stepper_max_accel)
        self.mouse.check_product()
        self.mouse.set_resolution(self.config.cpi)
        self.mouse.read_motion()  # drop whatever accumulated before we started

    def sweep(self) -> StopData:
        if self.sweeper is not None:
            return self._robot_sweep()
        cfg = self.config
        t0 = self.clock.now_ns()
        min_cm = float(self.ranger.minimum_cm())
        raw: list[int] = []
        shaft: list[float] = []
        order = range(cfg.readings)
        if cfg.alternate and self._stops % 2:
            order = order[::-1]
        by_index: dict[int, tuple[int, float]] = {}
        for k in order:
            self.axis.move_to_index(k, cfg.readings)
            position = self.axis.wait_settled(cfg.settle_timeout_ns)
            angle = (position - self.axis.origin) * 360.0 / cfg.microsteps_per_rev
            by_index[k] = (int(self.ranger.range_cm()), angle)
        for k in range(cfg.readings):  # stored in index order whichever way the shaft went
            raw.append(by_index[k][0])
            shaft.append(by_index[k][1])
        return self._stop_data(t0, raw, shaft, min_cm)

    def _robot_sweep(self) -> StopData:
        """The robot's own sweep: its report's ranges at k * 360 / readings degrees."""
        t0 = self.clock.now_ns()
        report = self.sweeper.sweep()
        n = len(report.ranges_cm)
        return self._stop_data(t0, list(report.ranges_cm), [k * 360.0 / n for k in range(n)], report.minimum_cm)

    def _stop_data(self, t0: int, raw: list[int], shaft: list[float], min_cm: float) -> StopData:
        cfg = self.config
        bearing = float(self.compass.bearing_deg())
        sweep = Sweep(
            tuple(float(r) for r in raw),
            tuple(cfg.sonar_zero_deg + a for a in shaft),
            min_cm=min(float(min_cm), cfg.max_cm - 1),
            max_cm=cfg.max_cm,
            sensor_x_cm=cfg.sonar_x_cm,
            sensor_y_cm=cfg.sonar_y_cm,
        )
        data = StopData(self._stops, t0, sweep, bearing, raw, shaft)
        self._stops += 1
        return data

    def move(self, start_drive: Callable[[int], int]) -> MoveData:
        """Start the drive (``start_drive(now_ns) -> end_ns``) and track it with the mouse."""
        return self._track(start_drive, self.config.mouse_poll_ns, MoveData(0, 0))

    def turn(self, start_turn: Callable[[int], int], *, settle_ns: int = 500_000_000, label: str = "") -> MoveData:
        """A turn in place (``start_turn(now_ns) -> end_ns``), tracked like a move and then
        for ``settle_ns`` with the robot still; ends by reading the settled bearing."""
        if settle_ns < 0:
            raise ValueError(f"settle_ns must be >= 0, got {settle_ns}")
        data = self._track(
            start_turn, max(self.config.mouse_poll_ns, int(settle_ns)), MoveData(0, 0, kind="turn", label=label)
        )
        data.end_bearing_deg = float(self.compass.bearing_deg())
        return data

    def calibrate_compass(
        self, start_turn: Callable[[str, int], int], *, settle_ns: int = 500_000_000
    ) -> list[MoveData]:
        """The CMPS03's four-point calibration through its driver's ``calibrate``: for N, E,
        S, W in turn ``start_turn(point, now_ns) -> end_ns`` turns the robot in place (the
        operator's part), the turn is tracked and settled (``turn``), then the driver writes
        the point. Returns the four turns."""
        turns: list[MoveData] = []

        def turn_to(point: str) -> None:
            turns.append(self.turn(lambda t: start_turn(point, t), settle_ns=settle_ns, label=point))

        self.compass.calibrate(turn_to, settle_ns=0)  # settled while tracking, keep-alive included
        return turns

    def _track(self, start: Callable[[int], int], tail_ns: int, data: MoveData) -> MoveData:
        """Poll the mouse every ``mouse_poll_ns`` (the compass and the keep-alive at their own
        periods) until ``tail_ns`` after the motion ends. The loop runs 35 k times in a default
        run, so what it reads each poll is looked up once; what it gathers goes straight into
        ``data`` (an interrupted tour keeps what it tracked)."""
        cfg = self.config
        now_ns, sleep_ns = self.clock.now_ns, self.clock.sleep_ns
        burst = self.mouse.burst
        burst()  # counts from the sweep (should be none) stay out of the move
        t0 = now_ns()
        end = int(start(t0))
        data.t_start_ns, data.t_end_ns = t0, end
        poll_ns, compass_ns, alive_ns = cfg.mouse_poll_ns, cfg.compass_poll_ns, cfg.keepalive_ns
        next_compass = t0 + compass_ns
        next_alive = t0 + alive_ns
        last = end + tail_ns
        add_poll, add_squal = data.polls.append, data.squals.append
        tick = t0
        while True:
            tick += poll_ns
            now = now_ns()
            if tick > now:
                sleep_ns(tick - now)
            dx, dy, squal, ovf = burst()
            now = now_ns()
            add_poll((now, int(dx), int(dy)))
            add_squal(int(squal))
            if ovf:
                data.overflows += 1
            if now >= next_compass:
                data.compass.append((now, float(self.compass.bearing_deg())))
                next_compass += compass_ns
            if now >= next_alive and self.axis is not None:
                self.axis.keepalive()
                next_alive += alive_ns
            if now > last:
                break
        return data
