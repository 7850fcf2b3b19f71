"""Dead-reckoning localization from the compass heading and the mouse sensor's counts.

The paper: "the digital compass conveys the direction of the robot"; the optical assembly
"calculates the displacement by counting pixels traversed"; the initial orientation of the
canvas is set by the starting point. So:

- Heading. The map heading is ``theta = -(bearing - bearing0)`` unwrapped: the compass
  bearing is clockwise from magnetic north, map angles are counter-clockwise, and the first
  stop's bearing is map angle 0 (the robot's forward direction at the start is map +x).
  Each change is taken the short way round (359 -> 1 is a 2 degree clockwise turn).
- Displacement. The mouse sensor sits at ``(x_cm, y_cm)`` in the robot frame (x forward,
  y left), its own x axis at ``yaw_deg`` from the robot's forward direction, optionally
  mirrored (a sensor looking down may count y the other way), and counts either its own
  motion over the floor or the floor's motion under it (``reports``). Per poll i, with the
  sensor's displacement ``d_i`` (counts / cpi * 2.54 cm) turned into the robot frame, the
  robot centre moves by::

      dp_i = R(theta_mid) d_i - (R(theta_i+1) - R(theta_i)) m

  i.e. the sensor's motion rotated into the map frame, minus the motion the mount offset
  ``m`` makes only because the robot turned. With m = 0 it is plain odometry; a turn on
  the spot with an offset mount gives counts along the arc and no centre motion.
- Heading during a move. The compass is sampled during the move; each sample is taken to
  describe the instant ``compass_lag_ns`` before it was read (half the CMPS03's 66 ms
  update period by default) and the heading at each mouse poll is interpolated linearly
  in time between samples, starting from the previous stop's heading. The pose at a stop
  takes its heading from the stop's own (stationary) reading.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapper.mapping import Pose

CM_PER_INCH = 2.54


class LocalizationError(ValueError):
    """Bad localization input (the message names the field)."""


def wrap180(deg: float) -> float:
    """An angle difference taken the short way, in [-180, 180)."""
    return (float(deg) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class MouseMount:
    x_cm: float = 0.0
    y_cm: float = 0.0
    yaw_deg: float = 0.0
    mirror_y: bool = False
    reports: str = "sensor"  # "sensor": counts are the sensor's motion; "floor": the floor's under it
    cpi: float = 1600.0

    def __post_init__(self) -> None:
        if self.reports not in ("sensor", "floor"):
            raise LocalizationError(f"reports must be 'sensor' or 'floor', got {self.reports!r}")
        if not (self.cpi > 0 and math.isfinite(self.cpi)):
            raise LocalizationError(f"cpi must be > 0, got {self.cpi!r}")

    def counts_to_robot_cm(self, dx, dy) -> tuple[np.ndarray, np.ndarray]:
        """Counts (arrays ok) -> the sensor's displacement in robot-frame axes, cm."""
        k = CM_PER_INCH / self.cpi * (1.0 if self.reports == "sensor" else -1.0)
        sx = np.asarray(dx, dtype=float) * k
        sy = np.asarray(dy, dtype=float) * k * (-1.0 if self.mirror_y else 1.0)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return c * sx - s * sy, s * sx + c * sy


class CompassHeading:
    """Bearings (clockwise from north) -> continuous map heading (CCW, 0 at the first bearing)."""

    def __init__(self, first_bearing_deg: float) -> None:
        _check_bearing(first_bearing_deg)
        self.bearing0 = float(first_bearing_deg)
        self._last_bearing = float(first_bearing_deg)
        self.theta_deg = 0.0

    def update(self, bearing_deg: float) -> float:
        _check_bearing(bearing_deg)
        self.theta_deg -= wrap180(bearing_deg - self._last_bearing)
        self._last_bearing = float(bearing_deg)
        return self.theta_deg


def _check_bearing(b: float) -> None:
    if not (isinstance(b, (int, float)) and math.isfinite(b)):
        raise LocalizationError(f"bearing_deg must be a finite number, got {b!r}")


def poll_array(polls) -> np.ndarray:
    """Mouse polls (t_ns, dx, dy) as an (n, 3) float array, the values ``np.asarray(polls,
    dtype=float)`` holds (each number converted on its own, as there), built in one pass over
    the numbers rather than through numpy's nested-sequence discovery (issue 14: a tour has
    36 k polls); an array is used as it is. Anything but a sequence of triples (a pair beside
    a 4-tuple: the right total, a flat list of numbers) gets numpy's own verdict (or error)."""
    if isinstance(polls, np.ndarray):
        return np.asarray(polls, dtype=float).reshape(-1, 3)
    try:
        triples = set(map(len, polls)) == {3}  # each poll, not just the total (rev15)
    except TypeError:  # a poll without a length: not a triple
        triples = False
    if not triples:
        return np.asarray(polls, dtype=float).reshape(-1, 3)
    return np.fromiter(itertools.chain.from_iterable(polls), dtype=float).reshape(-1, 3)


def integrate_polls(pose: Pose, d_robot_x, d_robot_y, thetas_deg, mount: MouseMount) -> Pose:
    """Dead-reckon through polls: ``thetas_deg`` has one heading more than there are polls
    (the heading before the first poll, then after each); returns the pose after the last,
    with the heading ``thetas_deg[-1]``."""
    th = np.radians(np.asarray(thetas_deg, dtype=float))
    dxr = np.asarray(d_robot_x, dtype=float)
    dyr = np.asarray(d_robot_y, dtype=float)
    if th.shape != (dxr.size + 1,) or dxr.shape != dyr.shape:
        raise LocalizationError(f"thetas_deg: need len(polls)+1 headings, got {th.size} for {dxr.size} polls")
    mid = 0.5 * (th[:-1] + th[1:])
    c, s = np.cos(mid), np.sin(mid)
    move_x = float(np.sum(c * dxr - s * dyr))
    move_y = float(np.sum(s * dxr + c * dyr))
    # the offset mount's rotation-induced motion telescopes to (R(theta_end) - R(theta_start)) m
    c0, s0, c1, s1 = math.cos(th[0]), math.sin(th[0]), math.cos(th[-1]), math.sin(th[-1])
    mx, my = mount.x_cm, mount.y_cm
    arc_x = (c1 * mx - s1 * my) - (c0 * mx - s0 * my)
    arc_y = (s1 * mx + c1 * my) - (s0 * mx + c0 * my)
    return Pose(pose.x_cm + move_x - arc_x, pose.y_cm + move_y - arc_y, float(np.degrees(th[-1])))


class DeadReckoning:
    """The robot's estimated pose, stop by stop."""

    def __init__(self, mount: MouseMount = MouseMount(), *, compass_lag_ns: int = 33_000_000) -> None:
        self.mount = mount
        self.compass_lag_ns = int(compass_lag_ns)
        self.heading: CompassHeading | None = None
        self.pose = Pose()
        self.total_counts = [0, 0]

    def start(self, bearing_deg: float) -> Pose:
        """The first stop: the canvas orientation is set by this bearing."""
        self.heading = CompassHeading(bearing_deg)
        self.pose = Pose(0.0, 0.0, 0.0)
        return self.pose

    def move(
        self,
        t_start_ns: int,
        polls: Sequence[tuple[int, int, int]] | np.ndarray,
        compass: Sequence[tuple[int, float]],
        stop_bearing_deg: float,
        squals: Sequence[int] | None = None,
    ) -> Pose:
        """Integrate one move: ``polls`` (t_ns, dx, dy) counts read during it (or their
        `poll_array`), ``compass``
        (t_ns, bearing) samples read during it, then the bearing read at the new stop.
        ``squals`` (each poll's SQUAL) is not used: the paper's dead reckoning trusts every
        count (mapper/localization_corrected.py distrusts low ones)."""
        if self.heading is None:
            raise LocalizationError("start(bearing) must come before move()")
        theta_start = self.heading.theta_deg
        knots_t = [float(t_start_ns)]
        knots_th = [theta_start]
        for t, b in compass:
            knots_t.append(max(float(t - self.compass_lag_ns), knots_t[-1]))
            knots_th.append(self.heading.update(b))
        theta_stop = self.heading.update(stop_bearing_deg)
        if len(polls):
            arr = poll_array(polls)
            t = arr[:, 0]
            if np.any(np.diff(t) < 0):
                raise LocalizationError("polls: times must not go backwards")
            self.total_counts[0] += int(arr[:, 1].sum())
            self.total_counts[1] += int(arr[:, 2].sum())
            # headings after each poll: interpolated along the compass samples; the stop
            # reading holds from the last sample's instant (or the move's start) on
            knots_t.append(max(float(t[-1]), knots_t[-1]) + 1.0)
            knots_th.append(theta_stop)
            th_after = np.interp(t, knots_t, knots_th)
            th_after[-1] = theta_stop
            thetas = np.concatenate(([theta_start], th_after))
            dxr, dyr = self.mount.counts_to_robot_cm(arr[:, 1], arr[:, 2])
        else:
            thetas = np.array([theta_start, theta_stop])
            dxr = dyr = np.zeros(1)
        self.pose = integrate_polls(self.pose, dxr, dyr, thetas, self.mount)
        return self.pose
