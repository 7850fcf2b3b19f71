"""A fair map score (report.json ``quality``): thin walls against the truth, three-class
agreement where free marked on a wall is the worst error, one headline in 0..1, and the
same score for trivial baseline maps so the figure can be read.

Why not the old figures (``walls``, ``free``): wall precision counted occupied cells within
5 cm of any wall, a 2-3 cell band that rewards thick walls, and the free IoU skipped the
cells next to walls and counted everything visible from any stop as free, so free space
marked straight through an interior wall cost nothing: a map with no sensing at all (the
outer rectangle, inside free) beat the real map. Here (docs/mapper.md, "Map quality"):

- The *region* is what a perfect sensor could see from the stops: cell centres within the
  sonar's range of the sonar at some stop with a clear line of sight through the truth walls.
- Walls are compared as one-cell skeletons: the map's occupied cells are thinned
  (Zhang-Suen) to a one-cell skeleton, the truth walls are their exact segments (sampled
  every half cell). *Accuracy*: distance from each map skeleton cell to the nearest truth
  wall. *Completeness*: distance from each truth wall sample in the region to the nearest
  map skeleton cell. Both as mean, p90 (capped at ``CAP_CM``) and the fractions within 5 and
  10 cm. Thickening a wall does not move its skeleton, so it earns nothing.
- *Agreement*, three classes (occupied / free / unknown) per cell. Truth wall cells (the
  wall passes within half a cell diagonal of the centre) in the region: occupied +1,
  unknown 0, free -2 (free on a wall: a robot would drive into it; the worst error). Truth
  free cells (farther than 5 cm from every wall) in the region: free +1, unknown 0,
  occupied -1. Cells between the two (within 5 cm, not on the wall) are not scored: at the
  cell scale free and wall cannot be told apart there. Outside the region nothing could be
  seen, so free there is a claim without evidence (across a wall, or past the range): -1
  (-2 on a wall). ``g_wall`` and ``g_free`` are the sums over the wall and free cells of the
  region divided by their counts (class-balanced: walls are thin, free space is most of the
  cells, and a map must get both); agreement = (g_wall + g_free) / 2 clipped to 0..1.
- ``score`` = (accuracy + completeness + agreement) / 3, where accuracy and completeness
  are each (fraction within 5 cm + fraction within 10 cm) / 2: 1 for a perfect map, 0 for
  an empty one; see ``score_of``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mapper.evaluation import distance_to_segments, near_walls, sample_segments, visible_wall_samples
from mapper.mapping import Canvas, rotate
from mapper.visibility import disc_map, visible_cells

CAP_CM = 100.0  # distances are capped here for the mean and p90 (no skeleton at all: every distance is the cap)
NEAR_CM = (5.0, 10.0)  # the fractions reported, and averaged into accuracy and completeness
TOL_CM = 5.0  # cells nearer than this to a wall (and not on it) are not scored in the agreement
COST_FREE_ON_WALL = -2.0
COST_OCC_ON_FREE = -1.0
COST_FREE_UNSEEN = -1.0
DISC_CM = 100.0  # the stop_discs baseline's radius


# ---------------------------------------------------------------------------- geometry helpers


def point_distance(px, py, qx, qy, chunk: int = 2048, cap_cm: float | None = None) -> np.ndarray:
    """Distance from each point p to the nearest point q (brute force in chunks); inf without q.

    With ``cap_cm`` a distance above the cap may come back as any value above it (or inf): each
    chunk of p is compared only with the q inside its bounding box widened by the cap, which
    holds every q nearer than the cap, so every distance up to it is the same float (the
    quality caps its distances there anyway; issue 14: brute force dominated at 1 cm)."""
    px, py = np.asarray(px, dtype=float).ravel(), np.asarray(py, dtype=float).ravel()
    qx, qy = np.asarray(qx, dtype=float).ravel(), np.asarray(qy, dtype=float).ravel()
    out = np.full(px.shape, np.inf)
    if qx.size == 0:
        return out
    step = chunk if cap_cm is None else min(chunk, 64)  # small chunks, tight boxes (64: fastest at 5 and 1 cm)
    for i in range(0, px.size, step):
        x, y = px[i : i + step], py[i : i + step]
        cx, cy = qx, qy
        if cap_cm is not None:
            reach = cap_cm * 1.001 + 1e-9
            near = (qx >= x.min() - reach) & (qx <= x.max() + reach) & (qy >= y.min() - reach) & (qy <= y.max() + reach)
            if not near.any():
                continue
            cx, cy = qx[near], qy[near]
        dx = x[:, None] - cx[None, :]
        dy = y[:, None] - cy[None, :]
        out[i : i + step] = np.sqrt(np.min(dx * dx + dy * dy, axis=1))
    return out


def skeleton(mask: np.ndarray) -> np.ndarray:
    """Zhang-Suen thinning (Zhang & Suen 1984) of a boolean image to one-cell-wide lines.

    Vectorised: each sub-iteration removes, all at once, the border cells with 2..6
    neighbours, exactly one 0->1 transition around them, and the sub-iteration's own
    corner conditions; repeated until nothing changes. Isolated cells and one-cell lines
    stay as they are."""
    out = np.zeros(mask.shape, dtype=bool)
    thin = _thinned(mask)
    if thin is not None:
        (r0, c0), img = thin
        out[r0 : r0 + img.shape[0], c0 : c0 + img.shape[1]] = img
    return out


def skeleton_cells(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.nonzero(skeleton(mask))``: the same cells in the same (row-major) order, found in
    the thinned box of the mask rather than over the whole canvas."""
    thin = _thinned(mask)
    if thin is None:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    (r0, c0), img = thin
    rows, cols = np.nonzero(img)
    return rows + r0, cols + c0


def _thinned(mask: np.ndarray) -> tuple[tuple[int, int], np.ndarray] | None:
    """`skeleton` of the mask's bounding box: ((first row, first col), the thinned box), or
    None for an empty mask. The box from the rows and columns with a cell (``any`` per axis: a
    full-canvas ``nonzero`` cost more than the thinning; issue 14)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    img = np.zeros((r1 - r0 + 2, c1 - c0 + 2), dtype=np.uint8)
    img[1:-1, 1:-1] = mask[r0:r1, c0:c1]
    while True:
        changed = False
        for step in (0, 1):
            p2, p3, p4 = img[:-2, 1:-1], img[:-2, 2:], img[1:-1, 2:]
            p5, p6, p7 = img[2:, 2:], img[2:, 1:-1], img[2:, :-2]
            p8, p9 = img[1:-1, :-2], img[:-2, :-2]
            ring = (p2, p3, p4, p5, p6, p7, p8, p9, p2)
            b = sum(p.astype(np.int16) for p in ring[:-1])
            a = sum(((ring[k] == 0) & (ring[k + 1] == 1)).astype(np.int16) for k in range(8))
            if step == 0:
                corner = ((p2 * p4 * p6) == 0) & ((p4 * p6 * p8) == 0)
            else:
                corner = ((p2 * p4 * p8) == 0) & ((p2 * p6 * p8) == 0)
            kill = (img[1:-1, 1:-1] == 1) & (b >= 2) & (b <= 6) & (a == 1) & corner
            if kill.any():
                img[1:-1, 1:-1][kill] = 0
                changed = True
        if not changed:
            break
    return (int(r0), int(c0)), img[1:-1, 1:-1].astype(bool)


# ---------------------------------------------------------------------------- the truth, once


@dataclass(frozen=True)
class QualityTruth:
    """The truth a score needs, in the map frame, computed once per run (it depends on the
    truth alone): the scoring window of the canvas, the region seen in it, the wall / free
    classes, and the visible truth wall samples."""

    canvas: Canvas
    seg: np.ndarray  # truth walls, map frame (x0, y0, x1, y1)
    window: tuple[slice, slice]
    region: np.ndarray  # bool, window shape: a perfect sensor could see the cell centre
    wall: np.ndarray  # bool, window: the wall passes within half a cell diagonal of the centre
    near: np.ndarray  # bool, window: within TOL_CM of a wall (wall cells included)
    sample_x: np.ndarray  # truth wall samples in the region (every half cell)
    sample_y: np.ndarray
    # the scores of the baselines that depend on this truth alone (`baselines`), made once
    truth_only: dict[str, dict[str, Any]] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(
        cls, canvas: Canvas, seg: np.ndarray, origins: Sequence[tuple[float, float]], max_range_cm: float
    ) -> QualityTruth:
        seg = np.asarray(seg, dtype=float).reshape(-1, 4)
        xs = [o[0] for o in origins] + list(seg[:, 0]) + list(seg[:, 2])
        ys = [o[1] for o in origins] + list(seg[:, 1]) + list(seg[:, 3])
        reach = max_range_cm
        win = canvas.window(min(xs) - reach, max(xs) + reach, min(ys) - reach, max(ys) + reach)
        if win is None:
            win = (slice(0, canvas.n), slice(0, canvas.n))
        on_wall, cap = canvas.cell_cm * math.sqrt(0.5), max(TOL_CM, canvas.cell_cm * math.sqrt(0.5))
        # every cell in range of a stop lies inside the window (it covers each stop's reach)
        region = visible_cells(canvas, origins, seg, max_range_cm)[win].copy()
        sx, sy, seen = visible_wall_samples(seg, canvas.cell_cm / 2.0, origins, max_range_cm)
        return cls(
            canvas,
            seg,
            win,
            region,
            near_walls(canvas, seg, on_wall, cap)[win].copy(),
            near_walls(canvas, seg, cap)[win].copy(),
            sx[seen],
            sy[seen],
        )


# ---------------------------------------------------------------------------- the score


def _distances(d: np.ndarray) -> dict[str, Any]:
    capped = np.minimum(d, CAP_CM)
    out: dict[str, Any] = {
        "cells": int(d.size),
        "mean_cm": round(float(capped.mean()), 2) if d.size else CAP_CM,
        "p90_cm": round(float(np.percentile(capped, 90)), 2) if d.size else CAP_CM,
    }
    for near in NEAR_CM:
        out[f"within_{near:g}cm"] = round(float(np.mean(d <= near)), 4) if d.size else 0.0
    out["value"] = round(float(np.mean([out[f"within_{near:g}cm"] for near in NEAR_CM])), 4)
    return out


def agreement(qt: QualityTruth, occupied: np.ndarray, free: np.ndarray) -> dict[str, Any]:
    """Three-class agreement (module docstring): g_wall, g_free, their balanced mean."""
    occ_w, free_w = occupied[qt.window], free[qt.window]
    free_w = free_w & ~occ_w
    wall_r = qt.wall & qt.region
    free_r = ~qt.near & qt.region
    n_wall, n_free = int(wall_r.sum()), int(free_r.sum())
    wall_sum = float(np.sum(occ_w[wall_r])) + COST_FREE_ON_WALL * float(np.sum(free_w[qt.wall]))
    # free cells outside the window are outside the region by construction
    outside_window = int(np.count_nonzero(free & ~occupied)) - int(free_w.sum())
    free_unseen = outside_window + int(np.sum(free_w & ~qt.region & ~qt.wall))
    free_sum = (
        float(np.sum(free_w[free_r])) + COST_OCC_ON_FREE * float(np.sum(occ_w[free_r])) + COST_FREE_UNSEEN * free_unseen
    )
    g_wall = wall_sum / n_wall if n_wall else 0.0
    g_free = free_sum / n_free if n_free else 0.0
    return {
        "value": round(min(1.0, max(0.0, 0.5 * (g_wall + g_free))), 4),
        "g_wall": round(g_wall, 4),
        "g_free": round(g_free, 4),
        "wall_cells": n_wall,
        "free_cells": n_free,
        "wall_cells_occupied": int(np.sum(occ_w[wall_r])),
        "wall_cells_free": int(np.sum(free_w[qt.wall])),  # the worst error, anywhere
        "free_cells_free": int(np.sum(free_w[free_r])),
        "free_cells_occupied": int(np.sum(occ_w[free_r])),
        "free_unseen_cells": int(free_unseen),
    }


def score_of(accuracy: float, completeness: float, agreement_value: float) -> float:
    """The headline: the plain mean of the three parts, each in 0..1 (docs/mapper.md)."""
    return round((accuracy + completeness + agreement_value) / 3.0, 4)


def quality(qt: QualityTruth, occupied: np.ndarray, free: np.ndarray) -> dict[str, Any]:
    """The quality block of one map (boolean canvas arrays) against a prepared truth."""
    canvas = qt.canvas
    rows, cols = skeleton_cells(occupied)
    kx, ky = canvas.centre_xy(rows, cols)
    acc = _distances(distance_to_segments(kx, ky, qt.seg, cap_cm=CAP_CM))
    comp = _distances(point_distance(qt.sample_x, qt.sample_y, kx, ky, cap_cm=CAP_CM))
    agr = agreement(qt, occupied, free)
    return {
        "score": score_of(acc["value"], comp["value"], agr["value"]),
        "wall_accuracy": acc,
        "wall_completeness": comp,
        "agreement": agr,
    }


# ---------------------------------------------------------------------------- baselines


def _raster_segments(canvas: Canvas, seg: np.ndarray, win: tuple[slice, slice]) -> np.ndarray:
    """Cells of the window that the segments pass through (sampled every third of a cell:
    4-connected enough that a flood fill cannot leak through a drawn line)."""
    out = np.zeros((win[0].stop - win[0].start, win[1].stop - win[1].start), dtype=bool)
    sx, sy = sample_segments(seg, canvas.cell_cm / 3.0)
    r, c = canvas.cell_of(sx, sy)
    r, c = r - win[0].start, c - win[1].start
    ok = (r >= 0) & (r < out.shape[0]) & (c >= 0) & (c < out.shape[1])
    out[r[ok], c[ok]] = True
    # close diagonal steps so a 4-connected fill cannot slip between two cells touching at a corner
    diag = out[:-1, :-1] & out[1:, 1:] & ~out[:-1, 1:] & ~out[1:, :-1]
    out[:-1, 1:] |= diag
    anti = out[:-1, 1:] & out[1:, :-1] & ~out[:-1, :-1] & ~out[1:, 1:]
    out[:-1, :-1] |= anti
    return out


def _outside(blocked: np.ndarray) -> np.ndarray:
    """Cells 4-connected to the border without crossing ``blocked`` (an iterative fill)."""
    out = np.zeros(blocked.shape, dtype=bool)
    out[0, :], out[-1, :], out[:, 0], out[:, -1] = True, True, True, True
    out &= ~blocked
    while True:
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        grown &= ~blocked
        if np.array_equal(grown, out):
            return out
        out = grown


def shoebox_map(canvas: Canvas, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The truth's outer walls as occupied, everything inside them free (interior walls and
    obstacles left out): a map handed the building's shell, with no sensing at all."""
    seg = np.asarray(seg, dtype=float).reshape(-1, 4)
    occupied = np.zeros(canvas.shape, dtype=bool)
    free = np.zeros(canvas.shape, dtype=bool)
    if seg.size == 0:
        return occupied, free
    xs, ys = np.concatenate([seg[:, 0], seg[:, 2]]), np.concatenate([seg[:, 1], seg[:, 3]])
    c = 3 * canvas.cell_cm
    win = canvas.window(xs.min() - c, xs.max() + c, ys.min() - c, ys.max() + c)
    if win is None:
        return occupied, free
    lines = _raster_segments(canvas, seg, win)
    out = _outside(lines)
    shell = lines & (
        np.pad(out, 1)[:-2, 1:-1] | np.pad(out, 1)[2:, 1:-1] | np.pad(out, 1)[1:-1, :-2] | np.pad(out, 1)[1:-1, 2:]
    )
    occupied[win] = shell
    free[win] = ~out & ~shell
    return occupied, free


def baselines(qt: QualityTruth, stops_xy: Sequence[tuple[float, float]]) -> dict[str, dict[str, Any]]:
    """The same score for trivial maps: sensorless ``empty`` (all unknown), ``all_free``,
    ``stop_discs`` (free within DISC_CM of each stop: the robot's positions and nothing the
    sonar saw) and ``shoebox`` (handed the truth's outer walls, inside free; a reference).
    All but ``stop_discs`` depend on the truth alone: they are scored once per truth (kept in
    ``qt.truth_only``; a run's two blocks get copies); only ``stop_discs`` depends on the poses
    (issue 14)."""
    canvas = qt.canvas
    none = np.zeros(canvas.shape, dtype=bool)
    if not qt.truth_only:
        fixed = {
            "empty": (none, none),
            "all_free": (none, np.ones(canvas.shape, dtype=bool)),
            "shoebox": shoebox_map(canvas, qt.seg),
        }
        qt.truth_only.update({name: quality(qt, occ, free) for name, (occ, free) in fixed.items()})
    discs = quality(qt, none, disc_map(canvas, stops_xy, DISC_CM))
    kept = copy.deepcopy(qt.truth_only)
    return {"empty": kept["empty"], "all_free": kept["all_free"], "stop_discs": discs, "shoebox": kept["shoebox"]}


def quality_block(
    qt: QualityTruth, occupied: np.ndarray, free: np.ndarray, stops_xy: Sequence[tuple[float, float]]
) -> dict[str, Any]:
    """report.json's ``quality``: the map's score and parts, and the baselines' (same run)."""
    block = quality(qt, occupied, free)
    base = baselines(qt, stops_xy)
    block["baselines"] = {
        name: {"score": b["score"], **{k: v for k, v in b.items() if k != "score"}} for name, b in base.items()
    }
    sensorless = [base[k]["score"] for k in ("empty", "all_free", "stop_discs")]
    block["margin_over_sensorless"] = round(block["score"] - max(sensorless), 4)
    block["margin_over_shoebox"] = round(block["score"] - base["shoebox"]["score"], 4)
    return block


def mission_quality(
    report: dict[str, Any],
    canvas: Canvas,
    walls_map: np.ndarray,
    true_map: Sequence[Any],
    sonar_offset_cm: tuple[float, float],
    max_range_cm: float,
    estimated: tuple[Any, Sequence[Any]],
    ideal: tuple[Any, Sequence[Any]],
) -> None:
    """Adds ``quality`` (the map at the estimated poses) and ``with_true_poses.quality`` (the
    same sweeps at the true poses) to a report: one truth, computed once, scores both and
    the baselines (``stop_discs`` at the poses of its own block). Maps are (builder, poses)."""
    origins = []
    for p in true_map:
        ox, oy = rotate(sonar_offset_cm[0], sonar_offset_cm[1], p.theta_deg)
        origins.append((p.x_cm + ox, p.y_cm + oy))
    qt = QualityTruth.build(canvas, walls_map, origins, max_range_cm)
    for (builder, poses), where in ((estimated, report), (ideal, report.setdefault("with_true_poses", {}))):
        where["quality"] = quality_block(qt, builder.occupied(), builder.free(), [(p.x_cm, p.y_cm) for p in poses])
