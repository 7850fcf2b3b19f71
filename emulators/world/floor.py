"""The floor under the mouse sensor: its ground motion at the mount, and surface quality.

``sensor_motion_cm(drive, t0, t1, mount)`` is how far the sensor moved over the floor,
integrated exactly phase by phase in the sensor's own (rotating) axes: a straight drive
moves it by the drive vector seen in its axes; a turn about the robot centre moves an
offset sensor along its arc, which in its own axes is one constant direction (so one
report over a whole turn has the arc length r * dtheta). ``Floor.surface_quality_at`` is
the SQUAL of the floor patch at a point (a later patch covers an earlier one).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from emulators import fastpath
from emulators.world import geometry as geo
from emulators.world.scenario import MouseMount, Scenario


class Floor:
    """The scenario's floor patches and their SQUAL."""

    def __init__(self, scenario: Scenario) -> None:
        self._patches = [(geo.bbox(f.points), f.points, f.squal) for f in scenario.floor]
        self.default_squal = scenario.default_squal

    def surface_quality_at(self, x_cm: float, y_cm: float) -> int:
        """SQUAL of the floor at a point: the last floor patch containing it, else the default."""
        return _squal_at(self._patches, self.default_squal, x_cm, y_cm)

    def candidates(self, x0: float, y0: float, x1: float, y1: float) -> list[Patch]:
        """The patches whose box meets the box ``x0..x1, y0..y1``, in order: with them,
        `_squal_at` answers like `surface_quality_at` for every point inside that box."""
        return [p for p in self._patches if p[0][0] <= x1 and x0 <= p[0][2] and p[0][1] <= y1 and y0 <= p[0][3]]


Patch = tuple[tuple[float, float, float, float], Any, int]  # (bbox, polygon, squal)
_EXACT_INT = 1 << 53  # ints below this convert to float64 exactly
BLOCK_FRAMES = 4096  # frames a `FrameBlock` holds at most (2 s at 2000 fps): a long phase in pieces, memory bounded


@dataclass(frozen=True)
class FrameBlock:
    """Frames ``first..last`` of period ``f`` from ``o`` (frame i spans ``o + (i-1)f .. o +
    if``), all inside one drive phase: per frame the sensor's ground motion in its own axes
    (metres) and the SQUAL at the frame's end, -1 where it did not move (`WorldMotion.frame_block`):
    float64 and int arrays, index ``i`` for frame ``first + i``."""

    o: int
    f: int
    first: int
    last: int
    mx: np.ndarray
    my: np.ndarray
    squal: np.ndarray


def _squal_at(patches: list[Patch], default: int, x_cm: float, y_cm: float) -> int:
    for (x0, y0, x1, y1), poly, squal in reversed(patches):  # called every mouse frame
        if x0 <= x_cm <= x1 and y0 <= y_cm <= y1 and geo.point_in_polygon(x_cm, y_cm, poly):
            return squal
    return default


class _Drive(Protocol):
    def true_pose(self, t_ns: int) -> Any: ...

    def legs(self, t0_ns: int, t1_ns: int) -> Iterator[Any]: ...


def sensor_motion_cm(drive: _Drive, t0_ns: int, t1_ns: int, mount: MouseMount) -> tuple[float, float]:
    """How far the sensor at ``mount`` moved over the floor between t0 and t1, integrated
    exactly in the sensor's own (rotating) axes, cm. A turn about the robot centre moves
    an offset sensor along an arc: in its own axes that is a constant direction, so the
    result's length is the arc length r * dtheta."""
    if t1_ns < t0_ns:
        raise ValueError(f"ground motion: t1_ns ({t1_ns}) before t0_ns ({t0_ns})")
    dx = dy = 0.0
    for p in drive.legs(t0_ns, t1_ns):
        df = p.frac(t1_ns) - p.frac(t0_ns)
        if df == 0.0:
            continue
        if p.kind == "drive":
            wx, wy = (p.x1 - p.x0) * df, (p.y1 - p.y0) * df
            sx, sy = geo.rotate_xy(wx, wy, -(p.h0 + mount.angle_deg))
        else:
            dth = math.radians(p.h1 - p.h0) * df
            sx, sy = geo.rotate_xy(-mount.y_cm * dth, mount.x_cm * dth, -mount.angle_deg)
        dx += sx
        dy += sy
    return dx, dy


class WorldMotion:
    """MotionSource: the sensor's motion over the floor in its own axes (metres), and SQUAL."""

    def __init__(self, drive: _Drive, floor: Floor, mount: MouseMount) -> None:
        self.drive, self.floor, self.mount = drive, floor, mount
        # the fast path (emulators/fastpath.py): per-phase constants and the floor patches
        # each phase's sensor path can meet, computed once; the same floating-point
        # operations per frame as `sensor_motion_cm` and `surface_quality`, so equal results
        self._timeline = getattr(drive, "_timeline", None) if not fastpath.exact() else None
        self._motion_consts: dict[int, tuple[Any, ...]] = {}
        self._squal_segments: dict[tuple[int, bool], tuple[list[Patch] | None, int]] = {}

    def ground_motion_m(self, t0_ns: int, t1_ns: int) -> tuple[float, float]:
        if self._timeline is None:
            dx, dy = sensor_motion_cm(self.drive, t0_ns, t1_ns, self.mount)
            return dx / 100.0, dy / 100.0
        if t1_ns < t0_ns:
            raise ValueError(f"ground motion: t1_ns ({t1_ns}) before t0_ns ({t0_ns})")
        phases, _, ends = self._timeline = self.drive._timeline  # type: ignore[attr-defined]
        dx = dy = 0.0
        for i in range(bisect.bisect_right(ends, t0_ns), len(phases)):
            p = phases[i]
            a = p.t0
            if a >= t1_ns:
                break
            d = p.t1 - a
            f1 = (t1_ns - a) / d
            f1 = 1.0 if f1 > 1.0 else (0.0 if f1 < 0.0 else f1)
            f0 = (t0_ns - a) / d
            f0 = 1.0 if f0 > 1.0 else (0.0 if f0 < 0.0 else f0)
            df = f1 - f0
            if df == 0.0:
                continue
            consts = self._motion_consts.get(id(p))
            if consts is None:
                consts = self._motion_consts[id(p)] = self._phase_consts(p)
            sx, sy = self._sensor_motion(consts, df)
            dx += sx
            dy += sy
        return dx / 100.0, dy / 100.0

    def _sensor_motion(self, consts: tuple[Any, ...], df: Any) -> tuple[Any, Any]:
        """The sensor's motion in its own axes (cm) for a phase fraction ``df``: a float for
        one frame, a numpy array for a block; the same IEEE operations either way, so a
        block's frames equal the frame-by-frame values."""
        drive, ux, uy, rot, c, s = consts
        if drive:
            x, y = ux * df, uy * df
        else:
            dth = ux * df
            x, y = uy * dth, self.mount.x_cm * dth
        if rot is None:
            return c * x - s * y, s * x + c * y
        return ((x, y), (-y, x), (-x, -y), (y, -x))[rot]

    def frame_block(self, o: int, f: int, j: int) -> FrameBlock | None:
        """Frames ``j..`` of period ``f`` from ``o`` (at most `BLOCK_FRAMES`) that lie inside
        the drive phase in which frame ``j`` starts, ending before the phase does, if ``j``
        is one of them (else None: the caller takes frame ``j`` the general way). Per frame,
        what `ground_motion_m` and `surface_quality` give for it: computed at once with
        numpy's elementwise float64 operations, the same IEEE operations in the same order
        as the per-frame code, so the values are equal, not close (the frame ending exactly
        at the phase's end is left out: its SQUAL may depend on the phase that follows).
        The fast path only (`_timeline` set)."""
        phases, _, ends = self._timeline = self.drive._timeline  # type: ignore[attr-defined]
        t0 = o + (j - 1) * f
        i = bisect.bisect_right(ends, t0)
        if i >= len(phases):
            return None
        p = phases[i]
        a, b = p.t0, p.t1
        first = -((o - a) // f) + 1  # the first frame starting at or after the phase's start
        last = (b - 1 - o) // f  # the last frame ending before its end
        if not first <= j <= last or max(abs(o), abs(o + last * f), b - a) >= _EXACT_INT:
            return None  # (beyond 2**53 ns an int no longer converts to a float exactly)
        first, last = j, min(last, j + BLOCK_FRAMES - 1)  # a frame's numbers do not depend on where a block starts
        consts = self._motion_consts.get(id(p))
        if consts is None:
            consts = self._motion_consts[id(p)] = self._phase_consts(p)
        seg = self._squal_segments.get((id(p), False))
        if seg is None:
            seg = self._squal_segments[(id(p), False)] = self._segment(a, p, False)
        patches, squal = seg
        ts = o + np.arange(first - 1, last + 1, dtype=np.int64) * f  # the frames' edges
        fr = (ts - a) / (b - a)  # inside the phase: in [0, 1], as `Phase.frac`'s clamp leaves it
        sx, sy = self._sensor_motion(consts, fr[1:] - fr[:-1])
        mx, my = (0.0 + sx) / 100.0, (0.0 + sy) / 100.0
        moved = (mx != 0.0) | (my != 0.0)
        if patches is None:
            squals = np.where(moved, squal, -1)
        else:
            squals = np.full(len(moved), -1)
            for i in np.flatnonzero(moved).tolist():
                squals[i] = self.surface_quality(int(ts[i + 1]))
        return FrameBlock(o, f, first, last, mx, my, squals)

    def _phase_consts(self, p: Any) -> tuple[Any, ...]:
        """What `sensor_motion_cm` recomputes for phase ``p`` every frame: its vector (a
        drive) or turn angle in radians (a turn), and `geo.rotate_xy`'s rotation."""
        if p.kind == "drive":
            deg = -(p.h0 + self.mount.angle_deg)
            head: tuple[Any, ...] = (True, p.x1 - p.x0, p.y1 - p.y0)
        else:
            deg = -self.mount.angle_deg
            head = (False, math.radians(p.h1 - p.h0), -self.mount.y_cm)
        quarter = deg / 90.0
        if quarter == int(quarter):
            return (*head, int(quarter) % 4, 0.0, 0.0)
        return (*head, None, math.cos(math.radians(deg)), math.sin(math.radians(deg)))

    def still_between(self, t0_ns: int, t1_ns: int) -> bool:
        """No drive phase advances between t0 and t1, so every sub-span's ground motion is
        exactly zero (a phase's fraction is monotone in time): the ADNS-3080 model skips
        such spans at once instead of frame by frame."""
        return all(p.frac(t1_ns) - p.frac(t0_ns) == 0.0 for p in self.drive.legs(t0_ns, t1_ns))

    def surface_quality(self, t_ns: int) -> int:
        if self._timeline is not None:
            phases, t0s, _ = self._timeline = self.drive._timeline  # type: ignore[attr-defined]
            i = bisect.bisect_right(t0s, t_ns) - 1
            key = (id(phases[i]) if i >= 0 else -1, i < 0 or t_ns >= phases[i].t1)
            seg = self._squal_segments.get(key)
            if seg is None:
                seg = self._squal_segments[key] = self._segment(t_ns, phases[i] if i >= 0 else None, key[1])
            patches, squal = seg
            if patches is None:  # no patch can be under the sensor in this segment (or it stands)
                return squal
            pose = self.drive.true_pose(t_ns)
            return _squal_at(patches, self.floor.default_squal, *pose.to_world(self.mount.x_cm, self.mount.y_cm))
        pose = self.drive.true_pose(t_ns)
        return self.floor.surface_quality_at(*pose.to_world(self.mount.x_cm, self.mount.y_cm))

    def _segment(self, t_ns: int, p: Any, standing: bool) -> tuple[list[Patch] | None, int]:
        """A stretch of the timeline: standing (one pose: its SQUAL, computed once) or phase
        ``p`` (the patches whose box meets a box around every point the sensor passes:
        the sensor is within its mount radius of the centre, which moves on a segment)."""
        mx, my = self.mount.x_cm, self.mount.y_cm
        if standing:
            return None, self.floor.surface_quality_at(*self.drive.true_pose(t_ns).to_world(mx, my))
        r = math.hypot(mx, my) * (1 + 1e-9) + 1e-6
        sub = self.floor.candidates(min(p.x0, p.x1) - r, min(p.y0, p.y1) - r, max(p.x0, p.x1) + r, max(p.y0, p.y1) + r)
        return (sub, 0) if sub else (None, self.floor.default_squal)
