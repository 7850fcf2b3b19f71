"""``arcs``: a sonar-aware map from arc intersections across stops, with wall and corner
hypotheses.

What a sonar reading says (docs/devices/srf02.md SRF02-DEC-3, the echo cone): *something*
reflected at range r somewhere inside the +-27 degree cone, and nothing nearer in the cone
did. Plotting the echo on the beam axis (the paper) puts dots inside rooms; smearing it
over the whole arc (the grid) draws walls as chains of curved arcs and rounds corners. The
reflector is one of two kinds (Leonard & Durrant-Whyte 1991: planes give regions of
constant depth, corners and edges give point targets):

- a *wall* (plane): the reading is the perpendicular distance when the wall's foot lies
  inside the cone (specular), otherwise the distance along the cone's edge ray when that
  ray meets the wall within the critical incidence; readings from several stops that see
  one wall are all tangent to one line;
- a *corner or edge* (point): the reading is the distance to the point, and arcs from
  several stops intersect there (Wijk & Christensen 2000, triangulation-based fusion).

So, after every sweep (the map is rebuilt from all readings so far):

1. Wall hypotheses: every pair of readings from two stops gives the lines tangent to both
   arcs (both on the same side, each foot inside its cone); each line gets the readings
   it explains (specular, or along a cone edge) and loses for the readings it contradicts
   (the line's echo would have come back nearer than the reading, inside its cone, within
   the span the supporters saw). Greedy: the best net support (at least ``min_support``
   readings from two stops) is accepted, its readings are explained, repeat.
2. Corner hypotheses: the same over the readings no wall explains, with the intersections
   of pairs of arcs (inside both cones) as candidates, a corner explaining the readings
   whose arc passes through it; a reading whose cone holds the point nearer than its range
   contradicts it (a corner echoes from any direction).
3. Walls are drawn as segments over the span their readings saw (the feet and edge hits,
   split at gaps of more than ``max_gap_cm``; each end extended to the crossing with another
   accepted wall within ``corner_reach_cm`` if that crossing lies within ``corner_near_cm``
   of where the other wall was seen, else by ``extend_cm``), minus the cells a
   reading contradicts (inside its inner cone, nearer than its range: a doorway); corners
   as single cells.
4. Free space: the grid's cone model (an internal ``OccupancyGrid``), never on a wall or
   corner cell drawn here.

The robot's stops are few and readings noisy (about 1 cm), so a hypothesis needs readings
from at least two stops and the tolerances are a few cm. Readings at the minimum range or
without an echo place no hypothesis (they still clear free space as in the grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mapper.mapping import Canvas, GridConfig, MapConfigError, OccupancyGrid, Pose, Sweep, sonar_origin, unit

SPAN_MARGIN_CM = 30.0  # contradictions count this far past the span a wall's readings saw


@dataclass(frozen=True)
class ArcsConfig:
    cone_deg: float = 27.0  # the SRF02's echo cone (docs/devices/srf02.md SRF02-DEC-3)
    critical_deg: float = 40.0  # beyond this incidence a wall sends no echo back along the ray
    tol_cm: float = 4.0  # a reading explains a hypothesis within this
    min_support: int = 3  # readings (from at least two stops) a wall or corner needs
    min_corner_support: int = 2
    contradiction_weight: float = 1.0
    max_gap_cm: float = 70.0  # a wall's span splits at a gap of its readings larger than this
    extend_cm: float = 50.0  # each span is drawn this much past its outermost readings (no corner in reach)
    corner_reach_cm: float = 200.0  # or on to the crossing with another wall this near
    corner_near_cm: float = 100.0  # ... if the crossing is this near the span the other wall was seen over
    carve_deg: float = 15.0  # a reading clears a drawn wall cell inside this half-angle of its axis
    min_tol_cm: float = 1.0
    grid: GridConfig = field(default_factory=GridConfig)

    def __post_init__(self) -> None:
        if not 1.0 <= self.cone_deg <= 60.0:
            raise MapConfigError(f"cone_deg must be in [1, 60], got {self.cone_deg!r}")
        if not 0.0 < self.tol_cm <= 50.0:
            raise MapConfigError(f"tol_cm must be in (0, 50], got {self.tol_cm!r}")
        if self.min_support < 2 or self.min_corner_support < 2:
            raise MapConfigError("min_support and min_corner_support must be >= 2 (two stops)")


@dataclass
class Readings:
    """Every usable reading so far: sonar origin, range, beam axis (radians), stop."""

    ox: np.ndarray
    oy: np.ndarray
    r: np.ndarray
    axis: np.ndarray
    stop: np.ndarray


def _angle_off(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| taken the short way, radians."""
    return np.abs((a - b + math.pi) % (2 * math.pi) - math.pi)


class ArcMap:
    """Wall and corner hypotheses from arcs across stops (see the module docstring)."""

    method = "arcs"

    def __init__(self, canvas: Canvas | None = None, config: ArcsConfig | None = None) -> None:
        canvas, config = canvas or Canvas(), config or ArcsConfig()
        self.canvas = canvas
        self.config = config
        self.grid = OccupancyGrid(canvas, config.grid)
        self.poses: list[Pose] = []
        self._rows: list[tuple[float, float, float, float, int]] = []
        self._occupied: np.ndarray | None = None
        self.walls: list[tuple[float, float, float, float]] = []  # drawn spans, map frame
        self.corners: list[tuple[float, float]] = []

    # -------------------------------------------------------------------- interface

    def integrate(self, sweep: Sweep, pose: Pose) -> None:
        self.grid.integrate(sweep, pose)
        ox, oy = sonar_origin(sweep, pose)
        stop = len(self.poses)
        self.poses.append(pose)
        for r, phi in zip(sweep.ranges_cm, sweep.angles_deg):
            if not 0 < r <= sweep.max_cm:
                continue
            if sweep.min_cm > 0 and r <= sweep.min_cm + self.config.min_tol_cm:
                continue
            ux, uy = unit(pose.theta_deg + phi)
            self._rows.append((ox, oy, float(r), math.atan2(uy, ux), stop))
        self._occupied = None

    def occupied(self) -> np.ndarray:
        if self._occupied is None:
            self._occupied = self._build()
        return self._occupied.copy()

    def free(self) -> np.ndarray:
        return self.grid.free() & ~self.occupied()

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "occupied": self.occupied(),
            "free": self.free(),
            "logodds": self.grid.logodds.copy(),
            "wall_spans": np.array(self.walls, dtype=float).reshape(-1, 4),
            "corners": np.array(self.corners, dtype=float).reshape(-1, 2),
        }

    # -------------------------------------------------------------------- hypotheses

    def readings(self) -> Readings:
        a = np.array(self._rows, dtype=float).reshape(-1, 5)
        return Readings(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4].astype(np.int64))

    def _build(self) -> np.ndarray:
        rd = self.readings()
        occ = np.zeros(self.canvas.shape, dtype=bool)
        self.walls, self.corners = [], []
        if rd.r.size < 2:
            return occ
        explained = np.zeros(rd.r.size, dtype=bool)
        lines = wall_hypotheses(rd, self.config)
        seen = []  # each wall's line and the span its readings hit, for the others' corners
        for nx, ny, c, members in lines:
            hx, hy = _hit_points(rd, nx, ny, c, members, self.config)
            along = hx * -ny + hy * nx
            seen.append((nx, ny, c, float(along.min()), float(along.max())))
        for k, (nx, ny, c, members) in enumerate(lines):
            explained |= members
            for span in self._spans(rd, nx, ny, c, members, seen[:k] + seen[k + 1 :]):
                self.walls.append(span)
        for px, py, members in corner_hypotheses(rd, ~explained, self.config):
            explained |= members
            self.corners.append((px, py))
        for x0, y0, x1, y1 in self.walls:
            _draw_segment(self.canvas, occ, x0, y0, x1, y1)
        if self.corners:
            cx, cy = np.array(self.corners).T
            rows, cols = self.canvas.cell_of(cx, cy)
            ok = self.canvas.inside(rows, cols)
            occ[rows[ok], cols[ok]] = True
        return occ

    def _spans(self, rd: Readings, nx: float, ny: float, c: float, members: np.ndarray, others):
        """The drawn parts of an accepted wall: where its readings hit it, split at gaps,
        each end extended to the nearest crossing with another accepted wall within
        ``corner_reach_cm`` (walls end in corners) or else by ``extend_cm``, minus what
        another reading saw through."""
        cfg = self.config
        tx, ty = -ny, nx
        hx, hy = _hit_points(rd, nx, ny, c, members, cfg)
        s = np.sort(hx * tx + hy * ty)
        if s.size == 0:
            return []
        crossings = _crossings(nx, ny, c, others, self.config.corner_near_cm)
        cuts = np.nonzero(np.diff(s) > cfg.max_gap_cm)[0]
        starts = np.concatenate(([s[0]], s[cuts + 1]))
        ends = np.concatenate((s[cuts], [s[-1]]))
        starts = np.array([_extend(v, -1.0, crossings, cfg) for v in starts])
        ends = np.array([_extend(v, 1.0, crossings, cfg) for v in ends])
        bx, by = c * nx, c * ny  # the line's point nearest the origin
        step = self.canvas.cell_cm / 2.0
        out = []
        for a, b in zip(starts, ends):
            t = np.arange(a, b + step / 2, step)
            px, py = bx + t * tx, by + t * ty
            keep = ~_seen_through(rd, px, py, nx, ny, cfg)
            # runs of kept samples
            edges = np.diff(np.concatenate(([0], keep.astype(np.int8), [0])))
            for i0, i1 in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
                if i1 - i0 >= 2:
                    out.append((float(px[i0]), float(py[i0]), float(px[i1 - 1]), float(py[i1 - 1])))
        return out


# ---------------------------------------------------------------------------- walls


def _crossings(nx: float, ny: float, c: float, others, near_cm: float) -> np.ndarray:
    """Positions along the line (n.x = c, direction (-ny, nx)) where other walls at more
    than 30 degrees to it cross it, within ``near_cm`` of the span the other wall was seen
    over (a corner both walls reach, not a crossing of their lines far away)."""
    out = []
    for mx, my, d, lo, hi in others:
        det = nx * my - ny * mx
        if abs(det) < math.sin(math.radians(30.0)):
            continue
        x = (c * my - d * ny) / det
        y = (nx * d - mx * c) / det
        if lo - near_cm <= x * -my + y * mx <= hi + near_cm:
            out.append(x * -ny + y * nx)
    return np.array(out, dtype=float)


def _extend(s: float, sign: float, crossings: np.ndarray, cfg: ArcsConfig) -> float:
    """A span end pushed outward (``sign``) to the nearest crossing within reach, else by extend_cm."""
    ahead = (crossings - s) * sign
    ok = ahead[(ahead >= -cfg.tol_cm) & (ahead <= cfg.corner_reach_cm)]
    return s + sign * (float(ok.min()) if ok.size else cfg.extend_cm)


def _line_explains(rd: Readings, nx, ny, c, cfg: ArcsConfig):
    """For lines (arrays nx, ny, c: points with n.x = c, the readings on the side n points
    to), per reading: explained (specular or along a cone edge) and the predicted echo range
    (inf if the line sends none). Shapes (lines, readings)."""
    nx, ny, c = (np.asarray(v, dtype=float)[:, None] for v in (nx, ny, c))
    dist = nx * rd.ox[None, :] + ny * rd.oy[None, :] - c  # > 0: the reading faces the wall's side
    foot_dir = np.arctan2(-ny, -nx)
    off = _angle_off(foot_dir, rd.axis[None, :])
    cone = math.radians(cfg.cone_deg)
    crit = math.radians(cfg.critical_deg)
    with np.errstate(invalid="ignore", divide="ignore"):
        edge_inc = off - cone
        pred = np.where(off <= cone, dist, np.where(edge_inc <= crit, dist / np.cos(edge_inc), np.inf))
    pred = np.where(dist > 0, pred, np.inf)
    ok = np.abs(pred - rd.r[None, :]) <= cfg.tol_cm
    return ok, pred


def _hit_points(rd: Readings, nx, ny, c, members, cfg: ArcsConfig):
    """Where the member readings meet the line: the foot (specular) or the cone edge ray."""
    sel = np.nonzero(members)[0]
    ox, oy, r, ax = rd.ox[sel], rd.oy[sel], rd.r[sel], rd.axis[sel]
    foot_dir = math.atan2(-ny, -nx)
    d = (foot_dir - ax + math.pi) % (2 * math.pi) - math.pi
    cone = math.radians(cfg.cone_deg)
    spec = np.abs(d) <= cone
    dist = nx * ox + ny * oy - c
    ray = ax + np.sign(d) * cone
    hx = np.where(spec, ox - dist * nx, ox + r * np.cos(ray))
    hy = np.where(spec, oy - dist * ny, oy + r * np.sin(ray))
    return hx, hy


def _seen_through(rd: Readings, px, py, nx, ny, cfg: ArcsConfig) -> np.ndarray:
    """Points of a wall that some reading saw through: inside its inner cone (carve_deg),
    nearer than its range by more than the tolerance, and facing the wall within the
    critical incidence plus the cone (so the wall there would have echoed)."""
    dx = px[:, None] - rd.ox[None, :]
    dy = py[:, None] - rd.oy[None, :]
    d = np.hypot(dx, dy)
    off = _angle_off(np.arctan2(dy, dx), rd.axis[None, :])
    with np.errstate(invalid="ignore", divide="ignore"):
        inc = np.arccos(np.clip(np.abs(dx * nx + dy * ny) / np.maximum(d, 1e-9), 0.0, 1.0))
    facing = inc <= math.radians(cfg.critical_deg + cfg.cone_deg)
    through = (off <= math.radians(cfg.carve_deg)) & (d < rd.r[None, :] - 2 * cfg.tol_cm) & facing
    return through.any(axis=1)


def wall_hypotheses(rd: Readings, cfg: ArcsConfig, chunk: int = 2048):
    """Accepted walls, best first: (nx, ny, c, member readings)."""
    n = rd.r.size
    i, j = np.triu_indices(n, 1)
    keep = rd.stop[i] != rd.stop[j]
    i, j = i[keep], j[keep]
    dx, dy = rd.ox[i] - rd.ox[j], rd.oy[i] - rd.oy[j]
    L = np.hypot(dx, dy)
    good = L > 1.0
    i, j, dx, dy, L = i[good], j[good], dx[good], dy[good], L[good]
    q = (rd.r[i] - rd.r[j]) / L
    good = np.abs(q) <= 1.0
    i, j, dx, dy, L, q = i[good], j[good], dx[good], dy[good], L[good], q[good]
    psi = np.arctan2(dy, dx)
    th = np.concatenate([psi + np.arccos(q), psi - np.arccos(q)])
    ii = np.concatenate([i, i])
    nx, ny = np.cos(th), np.sin(th)
    c = nx * rd.ox[ii] + ny * rd.oy[ii] - rd.r[ii]
    if nx.size == 0:
        return []
    members = np.zeros((nx.size, n), dtype=bool)
    against = np.zeros((nx.size, n), dtype=bool)
    for k in range(0, nx.size, chunk):
        sl = slice(k, k + chunk)
        ok, pred = _line_explains(rd, nx[sl], ny[sl], c[sl], cfg)
        members[sl] = ok
        against[sl] = pred < rd.r[None, :] - cfg.tol_cm
    # the pair itself must be explained (both feet or edge hits inside the cones)
    rows = np.arange(nx.size)
    jj = np.concatenate([j, j])
    valid = members[rows, ii] & members[rows, jj]
    return _greedy(members, against, valid, rd, cfg.min_support, cfg, lines=(nx, ny, c))


def _greedy(members, against, valid, rd: Readings, min_support: int, cfg: ArcsConfig, *, lines=None, points=None):
    """Accept the hypothesis with the best net support (members not yet explained, minus the
    contradicting readings) while it has ``min_support`` members from two stops; its members
    are then explained. Contradictions only count within the span the members saw."""
    out: list[tuple] = []
    free = np.ones(rd.r.size, dtype=bool)
    if not valid.any():
        return out
    members = members[valid]
    against = against[valid]
    idx = np.nonzero(valid)[0]
    if lines is not None:
        against = against & _within_span(members, against, rd, *(v[idx] for v in lines))
    n_against = against.sum(axis=1)
    alive = np.ones(idx.size, dtype=bool)
    while alive.any():
        support = (members & free[None, :]).sum(axis=1)
        net = np.where(alive, support - cfg.contradiction_weight * n_against, -np.inf)
        best = int(np.argmax(net))
        if not np.isfinite(net[best]) or support[best] < min_support or net[best] < min_support:
            break
        m = members[best] & free
        if np.unique(rd.stop[m]).size < 2:
            alive[best] = False
            continue
        free &= ~members[best]
        alive[best] = False
        k = idx[best]
        if lines is not None:
            out.append((float(lines[0][k]), float(lines[1][k]), float(lines[2][k]), members[best].copy()))
        else:
            assert points is not None
            out.append((float(points[0][k]), float(points[1][k]), members[best].copy()))
    return out


def _within_span(members, against, rd: Readings, nx, ny, c) -> np.ndarray:
    """Per (line, reading): whether the reading's predicted echo on the line falls within
    the span of the line's members (a wall is not contradicted where nobody saw it)."""
    # position along the line of each reading's foot: the projection of its origin
    s_all = rd.ox[None, :] * -ny[:, None] + rd.oy[None, :] * nx[:, None]
    lo = np.where(members, s_all, np.inf).min(axis=1)[:, None] - SPAN_MARGIN_CM
    hi = np.where(members, s_all, -np.inf).max(axis=1)[:, None] + SPAN_MARGIN_CM
    return (s_all >= lo) & (s_all <= hi)


# ---------------------------------------------------------------------------- corners


def corner_hypotheses(rd: Readings, usable: np.ndarray, cfg: ArcsConfig):
    """Accepted corners, best first: (x, y, member readings), from the readings in ``usable``."""
    sel = np.nonzero(usable)[0]
    if sel.size < 2:
        return []
    i, j = np.triu_indices(sel.size, 1)
    i, j = sel[i], sel[j]
    keep = rd.stop[i] != rd.stop[j]
    i, j = i[keep], j[keep]
    dx, dy = rd.ox[j] - rd.ox[i], rd.oy[j] - rd.oy[i]
    d = np.hypot(dx, dy)
    ri, rj = rd.r[i], rd.r[j]
    ok = (d > 1.0) & (d <= ri + rj) & (d >= np.abs(ri - rj))
    i, j, dx, dy, d, ri, rj = i[ok], j[ok], dx[ok], dy[ok], d[ok], ri[ok], rj[ok]
    a = (ri * ri - rj * rj + d * d) / (2 * d)
    h = np.sqrt(np.maximum(ri * ri - a * a, 0.0))
    mx, my = rd.ox[i] + a * dx / d, rd.oy[i] + a * dy / d
    px = np.concatenate([mx + h * dy / d, mx - h * dy / d])
    py = np.concatenate([my - h * dx / d, my + h * dx / d])
    ii, jj = np.concatenate([i, i]), np.concatenate([j, j])
    if px.size == 0:
        return []
    cone = math.radians(cfg.cone_deg)
    n = rd.r.size
    members = np.zeros((px.size, n), dtype=bool)
    against = np.zeros((px.size, n), dtype=bool)
    for k in range(0, px.size, 2048):
        sl = slice(k, k + 2048)
        ddx = px[sl, None] - rd.ox[None, :]
        ddy = py[sl, None] - rd.oy[None, :]
        dd = np.hypot(ddx, ddy)
        inside = _angle_off(np.arctan2(ddy, ddx), rd.axis[None, :]) <= cone
        members[sl] = inside & (np.abs(dd - rd.r[None, :]) <= cfg.tol_cm) & usable[None, :]
        against[sl] = inside & (dd < rd.r[None, :] - cfg.tol_cm)
    rows = np.arange(px.size)
    valid = members[rows, ii] & members[rows, jj]
    return _greedy(members, against, valid, rd, cfg.min_corner_support, cfg, points=(px, py))


# ---------------------------------------------------------------------------- drawing


def _draw_segment(canvas: Canvas, occ: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / (canvas.cell_cm / 2.0)))
    t = np.linspace(0.0, 1.0, n + 1)
    rows, cols = canvas.cell_of(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
    ok = canvas.inside(rows, cols)
    occ[rows[ok], cols[ok]] = True
