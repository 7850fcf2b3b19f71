"""Accuracy of a map against ground truth, as plain numbers for ``report.json``.

The truth arrives as plain data from the caller (the mapper never imports the emulators):
wall segments and the robot's true pose at each stop, both in the *world* frame (cm,
degrees counter-clockwise from world +x). They are brought into the map frame through the
robot's true pose at the first stop, because the map frame is defined by the start: its
origin at the robot's centre and its +x along the robot's forward direction there. A
compass error at the first stop therefore shows as heading (and map) error, as it should.

Definitions (``tol_cm``, default 5 cm):

- Wall precision: the fraction of occupied map cells whose centre lies within ``tol_cm``
  of a truth wall segment.
- Wall recall: truth walls are sampled every half cell; a sample counts if it is
  *visible*: within the sonar's maximum range of the sonar position at some stop with a
  clear line of sight (no other wall segment in between). Recall is the fraction of
  visible samples with an occupied cell centre within ``tol_cm``. ``recall_all`` uses
  every sample, seen or not.
- Free-space IoU: truth free = cell centres farther than ``tol_cm`` from every wall and
  visible (as above) from some stop. The evaluated area is the canvas minus the truth
  wall band (cells within ``tol_cm`` of a wall, where free and wall cannot be told apart
  at this scale). IoU = |map free & truth free| / |map free | truth free| over that area:
  a visible free cell the map never marked counts against it. ``iou_known`` is the same
  ratio restricted to the cells the map knows (free or occupied). Also ``precision`` (map
  free that is truly free) and ``coverage`` (the share of all visible truth free cells
  that the map calls free).
- Pose error per stop: Euclidean distance of the estimated and the true robot centre in
  the map frame, and the wrapped heading difference.

``evaluate_mission(result, truth, ...)`` assembles a whole run's report.json and map.npz
arrays from a `mapper.mission.MissionResult` and a `MissionTruth`: the accuracy of the map,
of the same sweeps placed at the true poses (the map method's own accuracy, without
localization drift), the acquisition counts and the compass calibration;
``write_outputs`` writes map.npz, map.png and report.json.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mapper.mapping import Canvas, MapBuilder, Pose, make_builder, rotate
from mapper.render import Panel, View, map_image, render_figure
from mapper.visibility import visible_any, visible_cells, within

if TYPE_CHECKING:
    from mapper.mission import Calibration, MissionResult

NS_PER_S = 1_000_000_000


def heading180(deg: float, ndigits: int | None = None) -> float:
    """A heading in (-180, 180] (report.json's convention: 180, never -180); with ``ndigits``
    rounded first and after, so the rounding never lands on -180 nor leaves float residue. A zero
    is +0.0 (``+ 0.0``: the negation makes it -0.0, which JSON writes as a negative angle)."""
    if ndigits is None:
        return -((-float(deg) + 180.0) % 360.0 - 180.0) + 0.0
    return round(heading180(round(float(deg), ndigits)), ndigits) + 0.0


def world_to_map(start: Sequence[float], x, y):
    """World points -> map frame, given the robot's true start pose (x, y, theta) in the world."""
    x0, y0, th0 = (float(v) for v in start)
    c, s = math.cos(math.radians(th0)), math.sin(math.radians(th0))
    dx, dy = np.asarray(x, dtype=float) - x0, np.asarray(y, dtype=float) - y0
    return c * dx + s * dy, -s * dx + c * dy


def poses_to_map(start: Sequence[float], poses: Sequence[Sequence[float]]) -> list[Pose]:
    out = []
    for x, y, th in poses:
        mx, my = world_to_map(start, x, y)
        out.append(Pose(float(mx), float(my), float(th) - float(start[2])))
    return out


def segments_to_map(start: Sequence[float], segments) -> np.ndarray:
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    ax, ay = world_to_map(start, seg[:, 0], seg[:, 1])
    bx, by = world_to_map(start, seg[:, 2], seg[:, 3])
    return np.stack([ax, ay, bx, by], axis=1)


def distance_to_segments(px, py, seg: np.ndarray, chunk: int = 4096, cap_cm: float | None = None) -> np.ndarray:
    """Distance from each point to the nearest segment (rows x0, y0, x1, y1).

    With ``cap_cm`` a distance above the cap may come back as any value above it (or inf): a
    chunk of points is compared only with the segments whose box, widened by the cap, meets
    the chunk's box; they include every segment nearer than the cap, so every distance up to
    the cap is the same float (callers compare with a tolerance or cap; issue 14)."""
    px = np.asarray(px, dtype=float).ravel()
    py = np.asarray(py, dtype=float).ravel()
    out = np.full(px.shape, np.inf)
    if seg.size == 0:
        return out
    seg = np.asarray(seg, dtype=float).reshape(-1, 4)
    lo_x, hi_x = np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2])
    lo_y, hi_y = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
    reach = None if cap_cm is None else cap_cm * 1.001 + 1e-9
    for i in range(0, px.size, chunk):
        x = px[i : i + chunk, None]
        y = py[i : i + chunk, None]
        s = seg
        if reach is not None:
            near = (lo_x <= x.max() + reach) & (hi_x >= x.min() - reach)
            near &= (lo_y <= y.max() + reach) & (hi_y >= y.min() - reach)
            if not near.any():
                continue
            s = seg[near]
        ax, ay, bx, by = (s[:, j][None, :] for j in range(4))
        ex, ey = bx - ax, by - ay
        ll = np.maximum(ex * ex + ey * ey, 1e-12)
        t = np.clip(((x - ax) * ex + (y - ay) * ey) / ll, 0.0, 1.0)
        out[i : i + chunk] = np.sqrt(np.min((ax + t * ex - x) ** 2 + (ay + t * ey - y) ** 2, axis=1))
    return out


def near_walls(canvas: Canvas, seg: np.ndarray, within_cm: float, cap_cm: float | None = None) -> np.ndarray:
    """The canvas cells (a read-only bool array) whose centre lies within ``within_cm`` of a
    segment: ``distance_to_segments(centre, seg, cap_cm=cap) <= within_cm`` for every cell,
    with ``cap`` = ``cap_cm`` (default ``within_cm``; at least ``within_cm``), the same verdict.

    Why: the accuracy asks it of the occupied and known cells of both maps and of the visible
    cells, the quality of its scoring window (issue 14). Computed once per truth and cap over
    the window of the cells that can lie within the cap of a wall (the segments' box widened
    by it, padded by a cell): every distance there is `distance_to_segments`' own float up to
    the cap (the nearest segment is always among those it compares), and a cell outside lies
    farther than the cap from every segment."""
    cap = float(within_cm if cap_cm is None else cap_cm)
    if not cap >= within_cm:
        raise ValueError(f"cap_cm must be >= within_cm ({within_cm}), got {cap_cm}")
    seg = np.ascontiguousarray(seg, dtype=float).reshape(-1, 4)
    return _near_walls(canvas, seg.tobytes(), float(within_cm), cap)


@functools.lru_cache(maxsize=8)
def _near_walls(canvas: Canvas, seg_bytes: bytes, within_cm: float, cap_cm: float) -> np.ndarray:
    out = np.zeros(canvas.shape, dtype=bool)
    win, d = _wall_distances(canvas, seg_bytes, cap_cm)
    if win is not None:
        out[win] = d <= within_cm
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=4)
def _wall_distances(canvas: Canvas, seg_bytes: bytes, cap_cm: float) -> tuple[tuple[slice, slice] | None, np.ndarray]:
    """`near_walls`' window and its cells' `distance_to_segments` (capped at ``cap_cm``)."""
    seg = np.frombuffer(seg_bytes, dtype=float).reshape(-1, 4)
    if seg.size == 0:
        return None, np.zeros((0, 0))
    if np.isfinite(seg).all():
        xs, ys = np.concatenate([seg[:, 0], seg[:, 2]]), np.concatenate([seg[:, 1], seg[:, 3]])
        win = canvas.window(xs.min() - cap_cm, xs.max() + cap_cm, ys.min() - cap_cm, ys.max() + cap_cm)
    else:  # no box to trust: every cell
        win = (slice(0, canvas.n), slice(0, canvas.n))
    if win is None:
        return None, np.zeros((0, 0))
    gx, gy = np.broadcast_arrays(*canvas.grid_xy(*win))
    return win, distance_to_segments(gx, gy, seg, cap_cm=cap_cm).reshape(gx.shape)


def sample_segments(seg: np.ndarray, step_cm: float) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for x0, y0, x1, y1 in seg:
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step_cm))
        t = np.linspace(0.0, 1.0, n + 1)
        xs.append(x0 + t * (x1 - x0))
        ys.append(y0 + t * (y1 - y0))
    if not xs:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(xs), np.concatenate(ys)


def visible_wall_samples(
    seg: np.ndarray, step_cm: float, origins: Sequence[tuple[float, float]], max_cm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The truth walls sampled every ``step_cm`` (`sample_segments`) and which samples are
    visible from some origin (`visible_any`), as read-only arrays ``(x, y, seen)``. They depend
    on the truth alone, so they are computed once: the accuracy of both maps (the run's and the
    true poses') and the quality's completeness read the same samples (issue 14)."""
    seg = np.ascontiguousarray(seg, dtype=float).reshape(-1, 4)
    key = tuple((float(x), float(y)) for x, y in origins)
    return _visible_wall_samples(seg.tobytes(), float(step_cm), key, float(max_cm))


@functools.lru_cache(maxsize=4)
def _visible_wall_samples(
    seg_bytes: bytes, step_cm: float, origins: tuple, max_cm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    seg = np.frombuffer(seg_bytes, dtype=float).reshape(-1, 4)
    sx, sy = sample_segments(seg, step_cm)
    seen = visible_any(origins, sx, sy, seg, max_cm) if sx.size else np.zeros(0, dtype=bool)
    for a in (sx, sy, seen):
        a.flags.writeable = False
    return sx, sy, seen


def _near_occupied(canvas: Canvas, occupied: np.ndarray, px, py, tol_cm: float) -> np.ndarray:
    """For each point, whether an occupied cell centre lies within tol_cm (``np.hypot`` of the
    differences <= tol_cm, by `within`); the cells around each point read by `Canvas.read`."""
    c = canvas.cell_cm
    k = math.ceil(tol_cm / c) + 1
    offs = np.array([(di, dj) for di in range(-k, k + 1) for dj in range(-k, k + 1)])
    row, col = canvas.cell_of(px, py)
    rows = row[:, None] + offs[None, :, 0]
    cols = col[:, None] + offs[None, :, 1]
    cx, cy = canvas.centre_xy(rows, cols)
    close = within(cx - np.asarray(px)[:, None], cy - np.asarray(py)[:, None], tol_cm)
    return (canvas.read(occupied, rows, cols, False) & close).any(axis=1)


def accuracy(
    canvas: Canvas,
    occupied: np.ndarray,
    free: np.ndarray,
    est_poses: Sequence[Pose],
    true_poses_world: Sequence[Sequence[float]],
    walls_world,
    *,
    sonar_offset_cm: tuple[float, float] = (0.0, 0.0),
    max_range_cm: float = 600.0,
    tol_cm: float = 5.0,
) -> dict[str, Any]:
    """The accuracy part of report.json (see module docstring for the definitions)."""
    if len(est_poses) != len(true_poses_world) or not est_poses:
        raise ValueError(
            f"true_poses_world: need one true pose per stop ({len(est_poses)}), got {len(true_poses_world)}"
        )
    start = true_poses_world[0]
    seg = segments_to_map(start, walls_world)
    true_map = poses_to_map(start, true_poses_world)
    origins = []
    for p in true_map:
        ox, oy = rotate(sonar_offset_cm[0], sonar_offset_cm[1], p.theta_deg)
        origins.append((p.x_cm + ox, p.y_cm + oy))

    # walls
    orow, ocol = np.nonzero(occupied)
    near = near_walls(canvas, seg, tol_cm)
    precision = float(np.mean(near[orow, ocol])) if orow.size else 0.0
    sx, sy, seen = visible_wall_samples(seg, canvas.cell_cm / 2.0, origins, max_range_cm)
    if sx.size:
        hit = _near_occupied(canvas, occupied, sx, sy, tol_cm)
        recall = float(hit[seen].mean()) if seen.any() else 0.0
        recall_all = float(hit.mean())
    else:
        recall = recall_all = 0.0

    # free space
    known = free | occupied
    krow, kcol = np.nonzero(known)
    band = near[krow, kcol]
    kr, kc = krow[~band], kcol[~band]
    truth_free = visible_cells(canvas, origins, seg, max_range_cm)[kr, kc]
    map_free = free[kr, kc]
    inter = int(np.sum(map_free & truth_free))
    union_known = int(np.sum(map_free | truth_free))
    # all visible truth-free cells on the canvas (within range of a stop), known or not
    cov_total = _coverage_total(canvas, tuple(origins), seg.tobytes(), max_range_cm, tol_cm)
    union = int(map_free.sum()) + cov_total - inter
    free_report = {
        "iou": inter / union if union else 0.0,
        "iou_known": inter / union_known if union_known else 0.0,
        "precision": inter / int(map_free.sum()) if map_free.any() else 0.0,
        "coverage": inter / cov_total if cov_total else 0.0,
        "map_free_cells": int(free.sum()),
        "truth_free_cells_visible": cov_total,
    }

    # poses
    per_stop = []
    for i, (e, t) in enumerate(zip(est_poses, true_map)):
        err = math.hypot(e.x_cm - t.x_cm, e.y_cm - t.y_cm)
        derr = heading180(e.theta_deg - t.theta_deg)
        per_stop.append(
            {
                "stop": i,
                "est": [round(e.x_cm, 2), round(e.y_cm, 2), heading180(e.theta_deg, 2)],
                "true": [round(t.x_cm, 2), round(t.y_cm, 2), heading180(t.theta_deg, 2)],
                "err_cm": round(err, 2),
                "err_deg": heading180(derr, 2),
            }
        )
    errs = [p["err_cm"] for p in per_stop]
    return {
        "tolerance_cm": tol_cm,
        "walls": {
            "precision": precision,
            "recall": recall,
            "recall_all": recall_all,
            "occupied_cells": int(orow.size),
            "wall_samples": int(sx.size),
            "visible_samples": int(seen.sum()),
        },
        "free": free_report,
        "pose": {
            "mean_err_cm": float(np.mean(errs)),
            "max_err_cm": float(np.max(errs)),
            "final_err_cm": float(errs[-1]),
            "max_err_deg": float(max(abs(p["err_deg"]) for p in per_stop)),
            "per_stop": per_stop,
        },
    }


@functools.lru_cache(maxsize=8)
def _coverage_total(canvas: Canvas, origins: tuple, seg_bytes: bytes, max_cm: float, tol_cm: float) -> int:
    """Visible truth-free cells over the whole canvas (only cells within range of a stop).
    Depends on the truth alone, so it is cached: a run scores two maps against one truth."""
    seg = np.frombuffer(seg_bytes, dtype=float).reshape(-1, 4)
    r, c = np.nonzero(visible_cells(canvas, origins, seg, max_cm))
    return int(np.count_nonzero(~near_walls(canvas, seg, tol_cm)[r, c]))


@dataclass(frozen=True)
class MissionTruth:
    """What really happened in a mission, as plain data from the caller (world frame: cm,
    degrees counter-clockwise from world +x)."""

    walls: Any  # (N, 4) wall and obstacle segments x0, y0, x1, y1
    stop_poses: Sequence[Sequence[float]]  # the robot's true (x, y, heading) at each sweep
    sonar_offset_cm: tuple[float, float] = (0.0, 0.0)  # the sonar's true mount, robot frame
    # per calibration turn: "start" and "end" true poses, "true_bearing_deg" faced at the end
    turns: Sequence[dict[str, Any]] = ()
    compass_calibrated: bool = False  # the module accepted a calibration (its own state)


@dataclass
class Evaluation:
    report: dict[str, Any]
    arrays: dict[str, np.ndarray]
    true_poses: list[Pose]  # map frame
    truth_walls: np.ndarray  # map frame
    frame: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the robot's true start pose in the world


def evaluate_mission(
    result: MissionResult, truth: MissionTruth, *, meta: dict[str, Any], wall_s: float, max_range_cm: float
) -> Evaluation:
    """report.json (``meta`` first: scenario, method, seed, ...) and the map.npz arrays of a
    mission; ``wall_s`` is the run's wall-clock time, ``max_range_cm`` the sonar's range."""
    builder, est, stops, moves = result.builder, result.est_poses, result.stops, result.moves
    true_world = [tuple(p) for p in truth.stop_poses]
    canvas = builder.canvas
    sim_s = result.sim_ns / NS_PER_S

    def score(m, poses):
        return accuracy(
            canvas,
            m.occupied(),
            m.free(),
            poses,
            true_world,
            truth.walls,
            sonar_offset_cm=truth.sonar_offset_cm,
            max_range_cm=max_range_cm,
        )

    acc = score(builder, est)
    true_map = poses_to_map(true_world[0], true_world)
    ideal = make_builder(result.config.method, canvas)
    for stop, pose in zip(stops, true_map):
        ideal.integrate(stop.sweep, pose)
    ideal_acc = score(ideal, true_map)
    walls_map = segments_to_map(true_world[0], truth.walls)
    report = {
        **meta,
        "stops": len(est),
        "cell_cm": canvas.cell_cm,
        "canvas_cells": canvas.n,
        **acc,
        "with_true_poses": {"walls": ideal_acc["walls"], "free": ideal_acc["free"]},
        "compass": compass_report(result.calibration, truth),
        "acquisition": {
            "readings": sum(len(s.raw_cm) for s in stops),
            "no_echo": sum(r == 0 for s in stops for r in s.raw_cm),
            "mouse_polls": sum(len(m.polls) for m in moves),
            "mouse_overflows": sum(m.overflows for m in moves),
            "mouse_low_squal_polls": sum(m.low_squal_polls for m in moves),
            "moves_with_low_squal": [i + 1 for i, m in enumerate(moves) if m.low_squal_polls],
            "compass_samples": sum(len(m.compass) for m in moves),
        },
        "time": {
            "wall_s": round(wall_s, 3),
            "sim_s": round(sim_s, 3),
            "sim_per_wall": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        },
    }
    from mapper.quality import mission_quality  # it builds on this module's geometry

    mission_quality(
        report, canvas, walls_map, true_map, truth.sonar_offset_cm, max_range_cm, (builder, est), (ideal, true_map)
    )
    arrays = dict(builder.arrays())
    arrays.update(
        {
            "est_poses": np.array([p.as_tuple() for p in est], dtype=float),
            "true_poses": np.array([p.as_tuple() for p in true_map], dtype=float),
            "truth_walls": walls_map,
            "cell_cm": np.array(canvas.cell_cm),
            "canvas_cm": np.array(canvas.size_cm),
        }
    )
    return Evaluation(report, arrays, true_map, walls_map, tuple(float(v) for v in true_world[0]))


def compass_report(calibration: Calibration | None, truth: MissionTruth) -> dict[str, Any]:
    """Whether the compass was calibrated: the run's procedure (its turns, the settled
    bearings against the true ones, the turns' own dead reckoning: turning on the spot
    should leave the centre put) and the module's verdict (``truth.compass_calibrated``)."""
    if calibration is None:
        return {"calibrated": False, "calibration_run": False}
    turns = calibration.turns
    points = [
        {
            "point": m.label,
            "bearing_deg": m.end_bearing_deg,
            "true_bearing_deg": t["true_bearing_deg"],
            "turn_s": round((m.t_end_ns - m.t_start_ns) / NS_PER_S, 3),
            "mouse_polls": len(m.polls),
            "mouse_overflows": m.overflows,
        }
        for m, t in zip(turns, truth.turns)
    ]
    pose = calibration.residual
    return {
        "calibrated": truth.compass_calibrated,
        "calibration_run": True,
        "points": points,
        "sim_s": round((calibration.t_end_ns - calibration.t_begin_ns) / NS_PER_S, 3),
        "back_at_start": tuple(truth.turns[-1]["end"]) == tuple(truth.turns[0]["start"]),
        "dr_residual_cm": round(float(np.hypot(pose.x_cm, pose.y_cm)), 3),
        "dr_residual_deg": heading180(pose.theta_deg, 3),
        "turned_deg": round(float(pose.theta_deg), 3),  # net, counter-clockwise (a full turn: +-360)
    }


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Write through ``.NAME.part`` beside ``path`` and rename it into place (os.replace), so a
    reader sees the old file or the whole new one, never half of one."""
    tmp = path.with_name(f".{path.name}.part")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _panel(builder: MapBuilder, est: Sequence[Pose], title: str) -> Panel:
    probability = builder.probability() if hasattr(builder, "probability") else None
    return Panel(map_image(builder.occupied(), builder.free(), probability), title, est, probability is not None)


def figure_title(report: dict[str, Any], methods: Sequence[str]) -> str:
    """The figure's title from report.json's fields: scenario, method(s), seed, stops, status."""
    status = "" if report.get("status", "complete") == "complete" else f" ({report['status']})"
    return (
        f"{report.get('scenario', '?')}: {' and '.join(methods)} map{'s' if len(methods) > 1 else ''}, "
        f"seed {report.get('seed', '?')}, {_count(report.get('stops', 0), 'stop')}{status}, "
        f"cell {report.get('cell_cm', 0):g} cm"
    )


def panel_title(method: str, report: dict[str, Any] | None) -> str:
    if not report or "walls" not in report:
        return f"{method} map"
    return (
        f"{method} map: walls P {report['walls']['precision']:.2f} R {report['walls']['recall']:.2f}, "
        f"free IoU {report['free']['iou']:.2f}"
    )


def write_outputs(
    outdir: str | Path,
    result: MissionResult,
    evaluation: Evaluation,
    *,
    north_deg: float | None = None,
    compare: dict[str, tuple[MapBuilder, dict[str, Any] | None]] | None = None,
    started: float | None = None,
) -> list[str]:
    """map.npz, map.png, compare.png (with ``compare``: method -> (builder, its accuracy) of
    the same sweeps and poses, drawn side by side) and report.json into ``outdir``
    (docs/mapper.md, "Outputs"), each written atomically, report.json last. ``started``: the
    run's ``time.perf_counter()`` at its start, so ``wall_s`` covers the whole run, outputs
    included. Returns the names written."""
    import time

    outdir = Path(outdir)
    report = evaluation.report
    builder = result.builder
    method = result.config.method

    def savez(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez_compressed(f, **evaluation.arrays)

    _atomic(outdir / "map.npz", savez)
    view = View(
        builder.canvas,
        evaluation.frame,
        figure_title(report, [method]),
        evaluation.truth_walls,
        evaluation.true_poses,
        north_deg,
    )
    written = ["map.npz", "map.png"]
    own = _panel(builder, result.est_poses, panel_title(method, report))
    _atomic(outdir / "map.png", lambda tmp: render_figure(tmp, [own], view))
    if compare:
        panels = [
            own if name == method else _panel(b, result.est_poses, panel_title(name, r))
            for name, (b, r) in compare.items()
        ]
        both = dataclasses.replace(view, title=figure_title(report, list(compare)))
        _atomic(outdir / "compare.png", lambda tmp: render_figure(tmp, panels, both))
        written.append("compare.png")
    if started is not None:
        wall_s = time.perf_counter() - started
        sim_s = report["time"]["sim_s"]
        report["time"]["wall_s"] = round(wall_s, 3)
        report["time"]["sim_per_wall"] = round(sim_s / wall_s, 2) if wall_s > 0 else None
    _atomic(outdir / "report.json", lambda tmp: tmp.write_text(json.dumps(report, indent=2) + "\n"))
    written.append("report.json")
    return written


def _count(n: int, noun: str) -> str:
    """``1 stop``, ``3 stops``: a count with its noun."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
