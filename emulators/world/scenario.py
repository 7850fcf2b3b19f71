"""Scenario files: the arena, the floor, magnetic north, the robot's tour and its sensor mounts.

A scenario is a TOML file (units cm and degrees; see docs/world.md for every field).
``load_scenario(path_or_name)`` reads a file, or an embedded default by name
(``arena``, ``paper-fig3``: emulators/scenarios/*.toml). Every problem is a
``ScenarioError`` that names the field path (``stops[3].x_cm``) and, where it can be
found, the line.

Conventions (one place, used by the world too):

- world frame: x right, y up, cm. Angles in world degrees counter-clockwise from +x.
- robot frame: x forward, y left (a mount at x_cm = 5 sits 5 cm ahead of the centre).
- ``magnetic.north_deg``: the world direction magnetic north points to (90 = +y).
- compass bearing: clockwise from magnetic north: ``bearing = (north_deg - heading_deg) mod 360``.
- ``stops[0]`` is the start pose; a move to ``stops[i]`` is rotate in place to face it,
  drive straight, then rotate in place to ``stops[i].heading_deg`` (if given).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from emulators import config
from emulators.config import ANGLE_LIMIT_DEG, COORD_LIMIT_CM, SQUAL_MAX, ScenarioError
from emulators.world import geometry as geo

Point = tuple[float, float]
__all__ = [
    "ANGLE_LIMIT_DEG",
    "COORD_LIMIT_CM",
    "SQUAL_MAX",
    "Scenario",
    "ScenarioError",
    "available_scenarios",
    "load_scenario",
    "parse_scenario",
]


MAX_EDGES = 10_000  # wall and obstacle points in all: every move is checked against every edge


# ---------------------------------------------------------------- the dataclasses


@dataclass(frozen=True)
class Polyline:
    """A wall or obstacle: a polyline (two points = one segment), or a closed polygon."""

    points: tuple[Point, ...]
    closed: bool = False
    name: str = ""

    def segments(self) -> np.ndarray:
        return geo.polyline_segments(list(self.points), self.closed)


@dataclass(frozen=True)
class FloorPatch:
    """A polygon of floor with its own surface quality (the mouse sensor's SQUAL)."""

    points: tuple[Point, ...]
    squal: int
    name: str = ""


@dataclass(frozen=True)
class Disturbance:
    """A zone where the compass reads ``offset_deg`` more (clockwise) than the true bearing.

    Either a circle (``center``, ``radius_cm``) or a polygon (``points``).
    """

    offset_deg: float
    center: Point | None = None
    radius_cm: float | None = None
    points: tuple[Point, ...] | None = None
    name: str = ""

    def contains(self, x: float, y: float) -> bool:
        if self.points is not None:
            return geo.point_in_polygon(x, y, self.points)
        assert self.center is not None and self.radius_cm is not None
        return math.hypot(x - self.center[0], y - self.center[1]) <= self.radius_cm


@dataclass(frozen=True)
class Stop:
    """A place the robot stops to sweep. ``heading_deg`` None: keep the heading of travel.
    ``speed_cm_s`` / ``turn_rate_deg_s`` None: the robot's defaults for the move arriving here."""

    x_cm: float
    y_cm: float
    heading_deg: float | None = None
    speed_cm_s: float | None = None
    turn_rate_deg_s: float | None = None
    name: str = ""


@dataclass(frozen=True)
class RobotParams:
    speed_cm_s: float = 20.0
    turn_rate_deg_s: float = 45.0
    radius_cm: float = 15.0  # clearance every move must keep from walls and obstacles


@dataclass(frozen=True)
class SonarMount:
    """Stepper axis (and transducer) offset from the robot centre in robot axes; the beam
    points at robot heading + ``zero_deg`` + shaft angle."""

    x_cm: float = 0.0
    y_cm: float = 0.0
    zero_deg: float = 0.0


@dataclass(frozen=True)
class MouseMount:
    """Mouse sensor offset from the robot centre (robot axes) and the direction of its +x
    axis relative to robot forward (CCW degrees); its +y axis is 90° CCW from its +x."""

    x_cm: float = 0.0
    y_cm: float = 0.0
    angle_deg: float = 0.0


@dataclass(frozen=True)
class CompassMount:
    x_cm: float = 0.0
    y_cm: float = 0.0


@dataclass(frozen=True)
class SonarPhysics:
    """The SRF02 beam decisions (docs/devices/srf02.md SRF02-DEC-3)."""

    cone_deg: float = 27.0  # half-angle: echoes possible within ±cone_deg of the axis
    critical_deg: float = 40.0  # a ray hitting a wall at more incidence than this: no echo
    rays: int = 9  # rays cast across the cone (odd keeps one on the axis)
    noise_cm: float = 1.0  # Gaussian sigma added to the echo distance
    max_range_cm: float = 600.0  # farther first echoes: no echo
    corner_echoes: bool = True  # segment endpoints (corners, edges) in the cone echo


@dataclass(frozen=True)
class Scenario:
    name: str
    stops: tuple[Stop, ...]
    walls: tuple[Polyline, ...] = ()
    obstacles: tuple[Polyline, ...] = ()
    floor: tuple[FloorPatch, ...] = ()
    default_squal: int = 100
    north_deg: float = 90.0
    disturbances: tuple[Disturbance, ...] = ()
    robot: RobotParams = RobotParams()
    sonar_mount: SonarMount = SonarMount()
    mouse_mount: MouseMount = MouseMount()
    compass_mount: CompassMount = CompassMount()
    sonar: SonarPhysics = SonarPhysics()
    # per device (cmps03, srf02, adns3080) its model's config fields from [devices.NAME]
    devices: dict[str, dict[str, Any]] = field(default_factory=dict)
    seed: int = 0
    description: str = ""
    source: str = "<scenario>"

    def segments(self) -> np.ndarray:
        """All walls then all obstacles as an (N, 4) array of x0, y0, x1, y1 (cm)."""
        parts = [p.segments() for p in (*self.walls, *self.obstacles)]
        return np.concatenate(parts) if parts else np.zeros((0, 4))

    def stop_poses(self) -> list[tuple[float, float, float]]:
        """(x_cm, y_cm, heading_deg) at each stop, headings resolved by the move rule."""
        poses: list[tuple[float, float, float]] = []
        for i, s in enumerate(self.stops):
            if i == 0:
                heading = s.heading_deg if s.heading_deg is not None else 0.0
            else:
                px, py, heading = poses[-1]
                if (s.x_cm, s.y_cm) != (px, py):
                    heading = math.degrees(math.atan2(s.y_cm - py, s.x_cm - px))
                if s.heading_deg is not None:
                    heading = s.heading_deg
            poses.append((s.x_cm, s.y_cm, geo.norm360(heading)))
        return poses

    def rotated(self, quarter_turns: int, about: Point = (0.0, 0.0)) -> Scenario:
        """The same scenario with the whole world (walls, floor, zones, stops, north) turned
        ``90° * quarter_turns`` counter-clockwise about ``about``. Mounts are in robot axes
        and stay as they are. Exact: 90° rotations introduce no rounding."""
        deg = 90.0 * quarter_turns

        def pt(p: Point) -> Point:
            x, y = geo.rotate_xy(p[0] - about[0], p[1] - about[1], deg)
            return (x + about[0], y + about[1])

        def pts(ps: tuple[Point, ...] | None) -> tuple[Point, ...] | None:
            return None if ps is None else tuple(pt(p) for p in ps)

        def head(h: float | None) -> float | None:
            return None if h is None else geo.norm360(h + deg)

        rep = dataclasses.replace
        return rep(
            self,
            walls=tuple(rep(w, points=pts(w.points)) for w in self.walls),
            obstacles=tuple(rep(w, points=pts(w.points)) for w in self.obstacles),
            floor=tuple(rep(f, points=pts(f.points)) for f in self.floor),
            disturbances=tuple(
                rep(d, points=pts(d.points), center=None if d.center is None else pt(d.center))
                for d in self.disturbances
            ),
            stops=tuple(
                rep(s, x_cm=pt((s.x_cm, s.y_cm))[0], y_cm=pt((s.x_cm, s.y_cm))[1], heading_deg=head(s.heading_deg))
                for s in self.stops
            ),
            north_deg=geo.norm360(self.north_deg + deg),
        )


# ---------------------------------------------------------------- parsing


class _Reader:
    """The parsed file and its line index: located `ScenarioError`s and the geometry checks
    the typed model (emulators.config.ScenarioFile) cannot express."""

    def __init__(self, doc: config.Document) -> None:
        self.doc = doc

    def fail(self, path: str | tuple, message: str) -> config.ConfigError:
        return self.doc.fail(path, message)

    def points(self, raw: list[tuple[float, float]], path: str, *, closed: bool) -> tuple[Point, ...]:
        fp = f"{path}.points"
        pts = tuple((float(x), float(y)) for x, y in raw)
        need = 3 if closed else 2
        if len(pts) < need:
            raise self.fail(fp, f"needs at least {need} points ({'closed polygon' if closed else 'polyline'})")
        seq = list(pts) + ([pts[0]] if closed else [])
        for i in range(len(seq) - 1):
            if math.dist(seq[i], seq[i + 1]) < 1e-6:
                raise self.fail(f"{fp}[{(i + 1) % len(pts)}]", "repeats the previous point (a zero-length edge)")
        bad = geo.self_intersection(list(pts), closed)
        if bad is not None:
            raise self.fail(
                fp, f"edges {bad[0]} and {bad[1]} cross, touch or overlap (the polygon/polyline is not simple)"
            )
        if closed and abs(geo.polygon_area(list(pts))) < 1e-6:
            raise self.fail(fp, "the polygon has no area")
        return pts


def _shapes(r: _Reader, raw: list[config.ShapeFile], key: str, closed_default: bool) -> tuple[Polyline, ...]:
    out = []
    for i, t in enumerate(raw):
        closed = closed_default if t.closed is None else t.closed
        out.append(Polyline(r.points(t.points, f"{key}[{i}]", closed=closed), closed, t.name))
    return tuple(out)


def parse_scenario(text: str, source: str = "<scenario>", default_name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text; ``source`` names it in errors."""
    return _build(config.read_toml(text, source, ScenarioError), default_name)


def _build(doc: config.Document, default_name: str) -> Scenario:
    r = _Reader(doc)
    if not isinstance(doc.data, dict):  # pragma: no cover - tomllib always gives a table
        raise r.fail("", "must be a table")
    f: config.ScenarioFile = doc.convert(config.ScenarioFile)

    walls = _shapes(r, f.walls, "walls", False)
    obstacles = _shapes(r, f.obstacles, "obstacles", True)
    edges = sum(len(p.points) for p in (*walls, *obstacles))
    if edges > MAX_EDGES:
        raise r.fail("walls", f"{edges} wall and obstacle points in all: at most {MAX_EDGES}")
    floor = tuple(
        FloorPatch(r.points(t.points, f"floor[{i}]", closed=True), t.squal, t.name) for i, t in enumerate(f.floor)
    )

    zones = []
    for i, z in enumerate(f.magnetic.disturbances):
        path = f"magnetic.disturbances[{i}]"
        if z.points is not None:
            if z.center is not None or z.radius_cm is not None:
                raise r.fail(path, "give either center + radius_cm (a circle) or points (a polygon), not both")
            zones.append(Disturbance(z.offset_deg, points=r.points(z.points, path, closed=True), name=z.name))
        else:
            if z.center is None:
                raise r.fail(f"{path}.center", "required (or points for a polygon zone)")
            if z.radius_cm is None:
                raise r.fail(f"{path}.radius_cm", "required")
            zones.append(
                Disturbance(
                    z.offset_deg, center=(float(z.center[0]), float(z.center[1])), radius_cm=z.radius_cm, name=z.name
                )
            )

    if not f.stops:
        raise r.fail("stops", "at least one stop (the start pose) is required")
    stops = []
    for i, t in enumerate(f.stops):
        if i == 0:
            for k in ("speed_cm_s", "turn_rate_deg_s"):
                if getattr(t, k) is not None:
                    raise r.fail(f"stops[0].{k}", "stops[0] is the start pose: no move arrives there")
        h = t.heading_deg
        stops.append(
            Stop(t.x_cm, t.y_cm, None if h is None else geo.norm360(h), t.speed_cm_s, t.turn_rate_deg_s, t.name)
        )

    m = f.mounts
    scenario = Scenario(
        name=default_name if f.name is None else f.name,
        stops=tuple(stops),
        walls=walls,
        obstacles=obstacles,
        floor=floor,
        default_squal=f.arena.default_squal,
        north_deg=geo.norm360(f.magnetic.north_deg),
        disturbances=tuple(zones),
        robot=RobotParams(f.robot.speed_cm_s, f.robot.turn_rate_deg_s, f.robot.radius_cm),
        sonar_mount=SonarMount(m.sonar.x_cm, m.sonar.y_cm, m.sonar.zero_deg),
        mouse_mount=MouseMount(m.mouse.x_cm, m.mouse.y_cm, m.mouse.angle_deg),
        compass_mount=CompassMount(m.compass.x_cm, m.compass.y_cm),
        sonar=SonarPhysics(
            f.sonar.cone_deg,
            f.sonar.critical_deg,
            f.sonar.rays,
            f.sonar.noise_cm,
            f.sonar.max_range_cm,
            f.sonar.corner_echoes,
        ),
        devices=f.devices.config_fields(),
        seed=f.seed,
        description=f.description,
        source=doc.source or "<scenario>",
    )
    _check_rooms(r, scenario)
    _check_moves(r, scenario)
    return scenario


def _check_rooms(r: _Reader, sc: Scenario) -> None:
    """A scenario that cannot be right is refused: no walls (nothing to echo, nothing to score
    a map against), a stop outside every closed room (walls with ``closed = true``: the robot
    would map the open plain), a stop inside an obstacle (solid: no robot stands in one)."""
    if not sc.walls:
        raise r.fail(
            "walls", "a scenario needs walls: at least one [[walls]] with closed = true, the room the stops are in"
        )
    rooms = [(i, w) for i, w in enumerate(sc.walls) if w.closed]
    if not rooms:
        raise r.fail(
            ("walls", 0),
            "no closed room: at least one [[walls]] must have closed = true and hold the stops (docs/world.md)",
        )
    segs, owner = sc.segments(), _owners(sc)
    for k, s in enumerate(sc.stops):
        where = f"({s.x_cm:g}, {s.y_cm:g})"
        if not any(geo.point_in_polygon(s.x_cm, s.y_cm, w.points) for _, w in rooms):
            here = np.array([s.x_cm, s.y_cm])
            dist = geo.segment_segment_distance(segs, here, here)
            if dist.size and float(dist.min()) == 0.0:
                raise r.fail(f"stops[{k}]", f"{where} is on {owner[int(np.argmin(dist))]}")
            names = ", ".join(f"walls[{i}]" + (f" {w.name!r}" if w.name else "") for i, w in rooms)
            raise r.fail(f"stops[{k}]", f"{where} is outside every closed room ({names})")
        for j, o in enumerate(sc.obstacles):
            if o.closed and geo.point_in_polygon(s.x_cm, s.y_cm, o.points):
                name = f" {o.name!r}" if o.name else ""
                raise r.fail(f"stops[{k}]", f"{where} is inside obstacles[{j}]{name}, which is solid")


def _owners(sc: Scenario) -> list[str]:
    """The name of the wall or obstacle each of ``sc.segments()`` belongs to, in that order."""
    named = [(f"walls[{i}]", w) for i, w in enumerate(sc.walls)] + [
        (f"obstacles[{i}]", o) for i, o in enumerate(sc.obstacles)
    ]
    return [n for n, p in named for _ in range(len(p.segments()))]


def _check_moves(r: _Reader, sc: Scenario) -> None:
    """Every stop and every straight drive keeps ``robot.radius_cm`` from walls and obstacles."""
    if not sc.walls and not sc.obstacles:
        return
    segs, owner = sc.segments(), _owners(sc)
    radius = sc.robot.radius_cm
    prev = None
    for i, s in enumerate(sc.stops):
        here = np.array([s.x_cm, s.y_cm])
        a = here if prev is None else prev
        dist = geo.segment_segment_distance(segs, a, here)
        j = int(np.argmin(dist))
        if dist[j] == 0.0 or dist[j] < radius:
            if prev is None:  # the start: no move, the robot stands there (the field names the stop)
                what = f"({s.x_cm:g}, {s.y_cm:g})"
                verb = "is on" if dist[j] == 0.0 else f"stands {dist[j]:.1f} cm from"
            else:
                what = f"the move from stops[{i - 1}] to stops[{i}]"
                verb = "crosses" if dist[j] == 0.0 else f"passes {dist[j]:.1f} cm from"
            raise r.fail(f"stops[{i}]", f"{what} {verb} {owner[j]} (robot.radius_cm = {radius:g})")
        prev = here


# ---------------------------------------------------------------- loading


def available_scenarios() -> list[str]:
    """Names of the embedded scenarios."""
    root = resources.files(__package__) / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a scenario from a file path, or an embedded default by name (``arena``, ``paper-fig3``)."""
    p = Path(path_or_name)
    if p.is_file():
        return _build(config.read_file(p, ScenarioError), p.stem)
    name = str(path_or_name)
    if p.is_dir():
        raise ScenarioError("is a directory, not a scenario file", source=name)
    if name.endswith(".toml") or "/" in name or "\\" in name:
        raise ScenarioError("no such file", source=name)
    res = resources.files(__package__) / "scenarios" / f"{name}.toml"
    if not res.is_file():
        raise ScenarioError(
            f"no such file or embedded scenario (embedded: {', '.join(available_scenarios())})", source=name
        )
    return parse_scenario(res.read_text(encoding="utf-8"), f"<embedded {name}>", name)
