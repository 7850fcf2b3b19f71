"""Map building from 12-reading sonar sweeps: the paper's OR map and a log-odds occupancy grid.

Frames and units
----------------
- Lengths are centimetres. The *map frame* has its origin at the robot's centre at the
  first stop and its +x axis along the robot's forward direction there (the paper: "the
  initial orientation of the map canvas is automatically set according to the starting
  point"). Angles are degrees, counter-clockwise from map +x.
- A `Pose` is the robot centre and heading in the map frame. A `Sweep` holds readings at
  shaft angles relative to the robot's forward direction (counter-clockwise positive, as
  the stepper's shaft), taken from the stepper axis, which sits at ``sensor_x_cm``,
  ``sensor_y_cm`` in the robot frame (x forward, y left).
- The canvas is square with an odd number of cells; the map origin is the centre of the
  middle cell. Arrays are indexed ``[row, col]`` in image order: row 0 is the top (largest
  y), so an array saves directly as an image with map +y up, and rotating the world by
  +90 degrees is exactly ``np.rot90(array, 1)``. A point goes to the cell
  ``col = N//2 + rint(x / cell)``, ``row = N//2 - rint(y / cell)`` (numpy's rint rounds
  half to even, which is odd-symmetric, so the rotation property holds on ties too).

Exactness: directions are computed as whole quarter turns (exact swaps and negations)
times the cosine/sine of the remainder, and every inside test is a cross or dot product,
so rotating every pose by a multiple of 90 degrees rotates both maps bit for bit whenever
the heading plus shaft angle reduces exactly (any heading that is a multiple of 1/2**k
degree, which includes every value a 0.1-degree compass gives after rounding to 1/16).

Methods (one interface, `MapBuilder`):

``paper``  The paper's algorithm exactly: each sweep becomes its own binary plot (a free
    layer: the polygon from the sonar through the 12 echo points, filled; a wall layer:
    the 12 echo points), placed by the pose (rotate by heading, shift by displacement),
    and the map is the logical OR of the plots. A reading with no echo (0) still gives the
    polygon a vertex, at ``no_echo_cm`` (default: the maximum range, the literal reading
    of "nothing within range") but no wall mark. A minimum-range reading is drawn as it
    reads (the paper has no special case); the robot's own cell is free and a wall mark
    that would land in it is dropped, because the robot stands there.
``grid``   (default) Log-odds occupancy grid with a cone inverse sensor model in the
    spirit of Moravec & Elfes (1985): for a reading r, cells inside the beam cone
    (``beam_half_deg``) nearer than ``r - occ_tol_cm`` become more likely free, cells on
    the arc ``|d - r| <= occ_tol_cm`` more likely occupied, both weighted by the angle off
    the beam axis (1 on the axis, 0 at the cone edge; the arc weight is squared, because
    an echo most likely comes from near the axis). No echo: free out to
    ``no_echo_free_cm`` only (a grazing wall gives no echo either, so "nothing up to the
    maximum range" would erase real walls), no occupied mark. Minimum-range reading
    (``r <= min_cm + min_tol_cm``): the object is at or nearer than the minimum, so
    nothing is known to be free; by default nothing is marked (``min_range_policy =
    "skip"``), ``"occupied"`` marks the arc at r as for any echo. The robot's footprint
    (``robot_radius_cm``) is marked free at every stop. Readings above ``max_cm`` are
    treated as no echo, and no mark ever lies beyond ``max_cm`` from the sonar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mapper.cones import Cone, apply_cones

SHAFT_ANGLES_DEG: tuple[float, ...] = tuple(30.0 * k for k in range(12))


class MapConfigError(ValueError):
    """A map option out of its range (the message names the field)."""


# ---------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class Pose:
    """Robot centre (cm) and heading (degrees CCW from map +x) in the map frame."""

    x_cm: float = 0.0
    y_cm: float = 0.0
    theta_deg: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x_cm, self.y_cm, self.theta_deg)


@dataclass(frozen=True)
class Sweep:
    """One sweep: ranges in cm (0 = no echo) at shaft angles relative to robot forward."""

    ranges_cm: tuple[float, ...]
    angles_deg: tuple[float, ...] = SHAFT_ANGLES_DEG
    min_cm: float = 0.0  # the sensor's minimum (auto-tune) range when the sweep was taken
    max_cm: float = 600.0
    sensor_x_cm: float = 0.0  # stepper axis in the robot frame
    sensor_y_cm: float = 0.0

    def __post_init__(self) -> None:
        if len(self.ranges_cm) != len(self.angles_deg) or len(self.ranges_cm) < 3:
            raise MapConfigError(
                f"ranges_cm: need one range per angle (>= 3), got {len(self.ranges_cm)} ranges "
                f"for {len(self.angles_deg)} angles"
            )
        for r in self.ranges_cm:
            if not (isinstance(r, (int, float)) and math.isfinite(r) and r >= 0):
                raise MapConfigError(f"ranges_cm: each range must be a finite number >= 0, got {r!r}")
        if not (self.max_cm > 0 and math.isfinite(self.max_cm)):
            raise MapConfigError(f"max_cm must be > 0, got {self.max_cm!r}")
        if not 0 <= self.min_cm < self.max_cm:
            raise MapConfigError(f"min_cm must be in [0, max_cm), got {self.min_cm!r}")


def unit(angle_deg: float) -> tuple[float, float]:
    """(cos, sin) of an angle, as whole quarter turns (exact) times the remainder."""
    a = float(angle_deg) % 360.0
    q = int(a // 90.0) % 4
    rem = math.radians(a - 90.0 * q)
    c, s = math.cos(rem), math.sin(rem)
    for _ in range(q):
        c, s = -s, c
    return c, s


def rotate(x: float, y: float, angle_deg: float) -> tuple[float, float]:
    c, s = unit(angle_deg)
    return x * c - y * s, x * s + y * c


def sonar_origin(sweep: Sweep, pose: Pose) -> tuple[float, float]:
    """The stepper axis in the map frame."""
    ox, oy = rotate(sweep.sensor_x_cm, sweep.sensor_y_cm, pose.theta_deg)
    return pose.x_cm + ox, pose.y_cm + oy


@dataclass(frozen=True)
class Canvas:
    """A square canvas ``size_cm`` wide with ``cell_cm`` cells, the map origin at its centre."""

    size_cm: float = 2000.0
    cell_cm: float = 5.0

    def __post_init__(self) -> None:
        if not (self.cell_cm > 0 and math.isfinite(self.cell_cm)):
            raise MapConfigError(f"cell_cm must be > 0, got {self.cell_cm!r}")
        if not (self.size_cm >= self.cell_cm and math.isfinite(self.size_cm)):
            raise MapConfigError(f"size_cm must be >= cell_cm, got {self.size_cm!r}")

    @property
    def n(self) -> int:
        return 2 * math.ceil(self.size_cm / (2 * self.cell_cm)) + 1

    @property
    def centre(self) -> int:
        return self.n // 2

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    def cell_of(self, x, y):
        """Map point(s) -> (row, col), possibly outside the canvas."""
        col = self.centre + np.rint(np.asarray(x, dtype=float) / self.cell_cm).astype(np.int64)
        row = self.centre - np.rint(np.asarray(y, dtype=float) / self.cell_cm).astype(np.int64)
        return row, col

    def centre_xy(self, row, col):
        """Cell centre(s) in map cm."""
        return ((np.asarray(col) - self.centre) * self.cell_cm, (self.centre - np.asarray(row)) * self.cell_cm)

    def inside(self, row, col):
        return (row >= 0) & (row < self.n) & (col >= 0) & (col < self.n)

    def read(self, raster: np.ndarray, row, col, outside) -> np.ndarray:
        """``raster[row, col]`` where (row, col) is on the canvas (`inside`), ``outside`` where
        not: the raster framed by a one-cell border of ``outside`` and read at the indices
        clipped onto it (one gather, no masks; issue 14)."""
        n = self.n
        framed = np.full((n + 2, n + 2), outside, dtype=raster.dtype)
        framed[1:-1, 1:-1] = raster
        flat = np.clip(row, -1, n) * (n + 2) + np.clip(col, -1, n)  # (row and col broadcast)
        flat += n + 3  # (row + 1) * (n + 2) + (col + 1)
        return framed.ravel().take(flat)

    def window(self, xmin: float, xmax: float, ymin: float, ymax: float):
        """Clipped (row slice, col slice) covering a box in cm, padded by one cell; None if off-canvas."""
        c, m = self.cell_cm, self.centre
        q = (xmin / c, xmax / c, ymin / c, ymax / c)
        if all(abs(v) < 2.0**52 for v in q):  # (NaN fails): Python's round is numpy's rint, half to even
            r0, c0, r1, c1 = m - round(q[3]), m + round(q[0]), m - round(q[2]), m + round(q[1])
        else:
            r0, c0 = self.cell_of(xmin, ymax)
            r1, c1 = self.cell_of(xmax, ymin)
        r0, c0 = max(int(r0) - 1, 0), max(int(c0) - 1, 0)
        r1, c1 = min(int(r1) + 2, self.n), min(int(c1) + 2, self.n)
        if r0 >= r1 or c0 >= c1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def grid_xy(self, rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates of a window as (x[1, w], y[h, 1]) for broadcasting."""
        x = (np.arange(cols.start, cols.stop) - self.centre) * self.cell_cm
        y = (self.centre - np.arange(rows.start, rows.stop)) * self.cell_cm
        return x[None, :], y[:, None]


# ---------------------------------------------------------------------------- interface


class MapBuilder(Protocol):
    method: str
    canvas: Canvas

    def integrate(self, sweep: Sweep, pose: Pose) -> None: ...

    def occupied(self) -> np.ndarray: ...

    def free(self) -> np.ndarray: ...

    def arrays(self) -> dict[str, np.ndarray]: ...


def or_merge(*layers: np.ndarray) -> np.ndarray:
    """Logical OR of binary images of one shape (the paper's merge)."""
    if not layers:
        raise MapConfigError("or_merge: need at least one layer")
    out = np.zeros(layers[0].shape, dtype=bool)
    for layer in layers:
        if layer.shape != out.shape:
            raise MapConfigError(f"or_merge: shapes differ {layer.shape} vs {out.shape}")
        np.logical_or(out, layer, out=out)
    return out


# ---------------------------------------------------------------------------- paper


@dataclass(frozen=True)
class PaperConfig:
    no_echo_cm: float | None = None  # polygon vertex for a no-echo reading; None = the sweep's max_cm


@dataclass
class Plot:
    """One sweep's binary plot, stored as a window of the canvas."""

    rows: slice
    cols: slice
    free: np.ndarray
    wall: np.ndarray

    def full(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        free = np.zeros(shape, dtype=bool)
        wall = np.zeros(shape, dtype=bool)
        free[self.rows, self.cols] = self.free
        wall[self.rows, self.cols] = self.wall
        return free, wall


def _fill_triangle(canvas: Canvas, out: np.ndarray, ow: tuple[slice, slice], a, b, c) -> None:
    """Set every cell of `out` (a window `ow` of the canvas) whose centre is in triangle abc
    (counter-clockwise, boundary included)."""
    xs = (a[0], b[0], c[0])
    ys = (a[1], b[1], c[1])
    win = canvas.window(min(xs), max(xs), min(ys), max(ys))
    if win is None:
        return
    rows = slice(max(win[0].start, ow[0].start), min(win[0].stop, ow[0].stop))
    cols = slice(max(win[1].start, ow[1].start), min(win[1].stop, ow[1].stop))
    if rows.start >= rows.stop or cols.start >= cols.stop:
        return
    x, y = canvas.grid_xy(rows, cols)
    inside = np.ones((rows.stop - rows.start, cols.stop - cols.start), dtype=bool)
    for (px, py), (qx, qy) in ((a, b), (b, c), (c, a)):
        ex, ey = qx - px, qy - py
        inside &= (ex * (y - py) - ey * (x - px)) >= 0.0
    out[rows.start - ow[0].start : rows.stop - ow[0].start, cols.start - ow[1].start : cols.stop - ow[1].start] |= (
        inside
    )


def rasterise_plot(canvas: Canvas, sweep: Sweep, pose: Pose, config: PaperConfig = PaperConfig()) -> Plot | None:
    """The paper's plot of one sweep: polar -> Cartesian, rotate by heading, shift, rasterise."""
    ox, oy = sonar_origin(sweep, pose)
    no_echo = sweep.max_cm if config.no_echo_cm is None else min(config.no_echo_cm, sweep.max_cm)
    verts: list[tuple[float, float]] = []
    walls: list[tuple[float, float]] = []
    for r, phi in zip(sweep.ranges_cm, sweep.angles_deg):
        echo = 0 < r <= sweep.max_cm
        dist = float(r) if echo else no_echo
        ux, uy = unit(pose.theta_deg + phi)
        p = (ox + dist * ux, oy + dist * uy)
        verts.append(p)
        if echo:
            walls.append(p)
    xs = [ox, pose.x_cm] + [v[0] for v in verts]
    ys = [oy, pose.y_cm] + [v[1] for v in verts]
    win = canvas.window(min(xs), max(xs), min(ys), max(ys))
    if win is None:
        return None
    h, w = win[0].stop - win[0].start, win[1].stop - win[1].start
    free = np.zeros((h, w), dtype=bool)
    order = np.argsort(np.asarray(sweep.angles_deg) % 360.0, kind="stable")
    o = (ox, oy)
    for i in range(len(order)):
        p, q = verts[order[i]], verts[order[(i + 1) % len(order)]]
        # the fan triangle (o, p, q) is counter-clockwise when q follows p by < 180 degrees
        if (p[0] - ox) * (q[1] - oy) - (p[1] - oy) * (q[0] - ox) < 0:
            p, q = q, p
        _fill_triangle(canvas, free, win, o, p, q)
    # the robot stands in its own cell: free, never a wall (with coarse cells the fan can miss
    # that cell's centre even though it covers the robot)
    rr, rc = canvas.cell_of(pose.x_cm, pose.y_cm)
    if canvas.inside(rr, rc):
        free[rr - win[0].start, rc - win[1].start] = True
    wall = np.zeros((h, w), dtype=bool)
    if walls:
        wx, wy = np.array(walls).T
        rows, cols = canvas.cell_of(wx, wy)
        keep = canvas.inside(rows, cols) & ~((rows == rr) & (cols == rc))
        wall[rows[keep] - win[0].start, cols[keep] - win[1].start] = True
    return Plot(win[0], win[1], free, wall)


class PaperMap:
    """The paper's map: the OR of every sweep's binary plot."""

    method = "paper"

    def __init__(
        self, canvas: Canvas = Canvas(), config: PaperConfig = PaperConfig(), *, keep_plots: bool = True
    ) -> None:
        self.canvas = canvas
        self.config = config
        self.keep_plots = keep_plots
        self.free_layer = np.zeros(canvas.shape, dtype=bool)
        self.wall_layer = np.zeros(canvas.shape, dtype=bool)
        self.plots: list[Plot] = []
        self.poses: list[Pose] = []

    def integrate(self, sweep: Sweep, pose: Pose) -> None:
        plot = rasterise_plot(self.canvas, sweep, pose, self.config)
        self.poses.append(pose)
        if plot is None:
            return
        self.free_layer[plot.rows, plot.cols] |= plot.free
        self.wall_layer[plot.rows, plot.cols] |= plot.wall
        if self.keep_plots:
            self.plots.append(plot)

    def occupied(self) -> np.ndarray:
        return self.wall_layer.copy()

    def free(self) -> np.ndarray:
        return self.free_layer & ~self.wall_layer

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "occupied": self.occupied(),
            "free": self.free(),
            "free_layer": self.free_layer.copy(),
            "wall_layer": self.wall_layer.copy(),
        }


# ---------------------------------------------------------------------------- grid


@dataclass(frozen=True)
class GridConfig:
    beam_half_deg: float = 27.0  # the SRF02's echo cone (docs/devices/srf02.md SRF02-DEC-3)
    l_free: float = -0.8
    l_occ: float = 0.85
    l_min: float = -4.0
    l_max: float = 4.0
    occ_tol_cm: float = 4.0  # half-width of the occupied arc (at least 0.75 cell)
    occ_power: float = 2.0  # the arc's weight is the angular weight to this power
    no_echo_free_cm: float = 60.0
    min_tol_cm: float = 1.0
    min_range_policy: str = "skip"  # "skip" | "occupied"
    robot_radius_cm: float = 15.0
    occupied_above: float = 0.5  # log-odds thresholds for the binary views
    free_below: float = -0.2

    def __post_init__(self) -> None:
        if not 1.0 <= self.beam_half_deg <= 60.0:
            raise MapConfigError(f"beam_half_deg must be in [1, 60], got {self.beam_half_deg!r}")
        if not self.l_free < 0 < self.l_occ:
            raise MapConfigError("l_free must be < 0 and l_occ > 0")
        if not self.l_min < self.free_below <= 0 <= self.occupied_above < self.l_max:
            raise MapConfigError("need l_min < free_below <= 0 <= occupied_above < l_max")
        if self.min_range_policy not in ("skip", "occupied"):
            raise MapConfigError(f"min_range_policy must be 'skip' or 'occupied', got {self.min_range_policy!r}")
        for name in ("occ_tol_cm", "no_echo_free_cm", "min_tol_cm", "robot_radius_cm"):
            if getattr(self, name) < 0:
                raise MapConfigError(f"{name} must be >= 0")


def _sector_box(ox: float, oy: float, radius: float, axis_deg: float, half_deg: float):
    pts = [(ox, oy)]
    for a in (axis_deg - half_deg, axis_deg, axis_deg + half_deg):
        ux, uy = unit(a)
        pts.append((ox + radius * ux, oy + radius * uy))
    for k in range(4):  # cardinal directions inside the cone bound the arc
        if abs(((90.0 * k - axis_deg + 180.0) % 360.0) - 180.0) <= half_deg:
            ux, uy = unit(90.0 * k)
            pts.append((ox + radius * ux, oy + radius * uy))
    xs, ys = zip(*pts)
    return min(xs), max(xs), min(ys), max(ys)


class OccupancyGrid:
    """Log-odds occupancy grid with a cone inverse sensor model (see module docstring)."""

    method = "grid"
    native = True  # the compiled cone kernel when available (mapper/cones_native.py); False: numpy

    def __init__(self, canvas: Canvas = Canvas(), config: GridConfig = GridConfig()) -> None:
        self.canvas = canvas
        self.config = config
        self.logodds = np.zeros(canvas.shape, dtype=np.float32)
        self.poses: list[Pose] = []
        self._cos_half = math.cos(math.radians(config.beam_half_deg))

    def integrate(self, sweep: Sweep, pose: Pose) -> None:
        cfg = self.config
        self.poses.append(pose)
        ox, oy = sonar_origin(sweep, pose)
        tol = max(cfg.occ_tol_cm, 0.75 * self.canvas.cell_cm)
        readings: list[tuple[float, float, float | None]] = []
        for r, phi in zip(sweep.ranges_cm, sweep.angles_deg):
            axis = pose.theta_deg + phi
            echo = 0 < r <= sweep.max_cm
            if not echo:
                readings.append((axis, min(cfg.no_echo_free_cm, sweep.max_cm), None))
            elif sweep.min_cm > 0 and r <= sweep.min_cm + cfg.min_tol_cm:
                if cfg.min_range_policy == "occupied":
                    readings.append((axis, min(r + tol, sweep.max_cm), float(r)))
            else:
                readings.append((axis, min(r + tol, sweep.max_cm), float(r)))
        self._apply(ox, oy, readings)
        self._mark_robot(pose)

    def _apply(self, ox: float, oy: float, readings: list[tuple[float, float, float | None]]) -> None:
        """The readings of one sweep (one sonar origin), in order (mapper/cones.py: only the cells
        a cone can touch, all readings in one pass, the log-odds bit-identical)."""
        cfg, cv = self.config, self.canvas
        tol = max(cfg.occ_tol_cm, 0.75 * cv.cell_cm)
        cones = []
        for axis, radius, r_occ in readings:
            win = cv.window(*_sector_box(ox, oy, radius, axis, cfg.beam_half_deg))
            if win is None:
                continue
            ux, uy = unit(axis)
            e1, e2 = unit(axis + cfg.beam_half_deg), unit(axis - cfg.beam_half_deg)
            if r_occ is None:  # free while d <= radius, no arc
                free_lim, arc = math.nextafter(radius, math.inf), math.nan
            else:
                free_lim, arc = r_occ - tol, r_occ
            cones.append(Cone(win[0], win[1], ux, uy, (e1[1], -e1[0]), (-e2[1], e2[0]), radius, free_lim, arc))
        apply_cones(
            self.logodds, cones, ox, oy, cv.cell_cm, self._cos_half, cfg.l_free, cfg.l_occ, cfg.occ_power, tol,
            cfg.l_min, cfg.l_max, native=self.native,
        )  # fmt: skip

    def _mark_robot(self, pose: Pose) -> None:
        cfg = self.config
        rad = max(cfg.robot_radius_cm, 0.0)
        win = self.canvas.window(pose.x_cm - rad, pose.x_cm + rad, pose.y_cm - rad, pose.y_cm + rad)
        if win is None:
            return
        x, y = self.canvas.grid_xy(*win)
        inside = np.hypot(x - pose.x_cm, y - pose.y_cm) <= rad
        row, col = self.canvas.cell_of(pose.x_cm, pose.y_cm)
        if self.canvas.inside(row, col):
            inside[int(row) - win[0].start, int(col) - win[1].start] = True
        view = self.logodds[win]
        view[inside] = np.minimum(view[inside], cfg.l_min)

    def occupied(self) -> np.ndarray:
        return self.logodds > self.config.occupied_above

    def free(self) -> np.ndarray:
        return self.logodds < self.config.free_below

    def probability(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.logodds.astype(np.float64)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {"occupied": self.occupied(), "free": self.free(), "logodds": self.logodds.copy()}


METHODS = ("grid", "paper", "arcs")


def make_builder(method: str = "grid", canvas: Canvas | None = None, **options) -> MapBuilder:
    """A map builder by name; ``options`` go to its config (PaperConfig / GridConfig fields)."""
    canvas = canvas or Canvas()
    if method == "grid":
        return OccupancyGrid(canvas, GridConfig(**options))
    if method == "arcs":
        from mapper.arcs import ArcMap, ArcsConfig  # it builds on this module

        return ArcMap(canvas, ArcsConfig(**options))
    if method == "paper":
        keep = options.pop("keep_plots", True)
        return PaperMap(canvas, PaperConfig(**options), keep_plots=keep)
    raise MapConfigError(f"method must be one of {METHODS}, got {method!r}")
