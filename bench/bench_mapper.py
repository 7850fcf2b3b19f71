"""Mapper benchmarks, measured in one run (numbers for docs/mapper.md and the README):

1. Virtual-time speed of the default run as `make run` does it: a whole `sonarhil run --out`
   process (embedded arena, grid method, trace written), simulated seconds per wall second,
   against the exact models (``SONARHIL_EXACT=1``) measured in the same run.
2. Map integration throughput, sweeps per second, on a 20 m x 20 m canvas at 5 cm and
   1 cm cells, for both methods (numpy, as shipped) against a straightforward per-cell
   pure-Python baseline written here: the same model, cell by cell, over the same windows.
   The baseline's result is checked against the shipped one, so the ratio compares equal
   work; both are timed on the same sweeps with a fresh map per pass. Beside it, the
   shipped integration alone (one map, every sweep of the tour), in CPU ms per sweep (the machine
   is shared), best of 5. The
   sweeps are the default run's own (real ranges, real poses).
3. The arcs method: integration throughput (its free-space grid plus storing the readings)
   and the time to build its wall and corner hypotheses from all the sweeps, which it does
   once, when the map is read.
4. The grid's compiled cone kernel against its numpy path (mapper/cones_native.py,
   ``SONARHIL_MAP_NATIVE=0``), alternately in the same minutes, and the report's evaluation
   (``evaluate_mission``) of the default tour at 5 cm and 1 cm, CPU seconds.

    .venv/bin/python bench/bench_mapper.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emulators.session import DEFAULT_SCENARIO, MissionSession, robot_mounts
from emulators.world.scenario import load_scenario
from mapper.arcs import ArcMap
from mapper.cones_native import library
from mapper.mapping import (
    Canvas,
    GridConfig,
    OccupancyGrid,
    PaperMap,
    _sector_box,
    sonar_origin,
    unit,
)
from mapper.mission import MissionConfig, run_mission

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import run_once  # the whole-process default run, shared

# ------------------------------------------------------------------ per-cell baselines


def baseline_grid(canvas: Canvas, sweeps, poses, cfg: GridConfig = GridConfig()):
    n = canvas.n
    L = [[0.0] * n for _ in range(n)]
    cos_half = math.cos(math.radians(cfg.beam_half_deg))
    tol = max(cfg.occ_tol_cm, 0.75 * canvas.cell_cm)
    c = canvas.cell_cm
    for sweep, pose in zip(sweeps, poses):
        ox, oy = sonar_origin(sweep, pose)
        for r, phi in zip(sweep.ranges_cm, sweep.angles_deg):
            axis = pose.theta_deg + phi
            echo = 0 < r <= sweep.max_cm
            if not echo:
                radius, r_occ = min(cfg.no_echo_free_cm, sweep.max_cm), None
            elif sweep.min_cm > 0 and r <= sweep.min_cm + cfg.min_tol_cm:
                continue
            else:
                radius, r_occ = min(r + tol, sweep.max_cm), float(r)
            win = canvas.window(*_sector_box(ox, oy, radius, axis, cfg.beam_half_deg))
            if win is None:
                continue
            ux, uy = unit(axis)
            for row in range(win[0].start, win[0].stop):
                y = (canvas.centre - row) * c
                for col in range(win[1].start, win[1].stop):
                    x = (col - canvas.centre) * c
                    dx, dy = x - ox, y - oy
                    d = math.hypot(dx, dy)
                    cosang = (dx * ux + dy * uy) / d if d > 0 else 1.0
                    w = min(max((cosang - cos_half) / (1.0 - cos_half), 0.0), 1.0)
                    if w <= 0:
                        continue
                    inc = 0.0
                    if r_occ is None:
                        if d <= radius:
                            inc = cfg.l_free * w
                    elif d < r_occ - tol:
                        inc = cfg.l_free * w
                    elif abs(d - r_occ) <= tol and d <= radius:
                        inc = cfg.l_occ * w * w
                    if inc:
                        L[row][col] = min(max(L[row][col] + inc, cfg.l_min), cfg.l_max)
        rad = cfg.robot_radius_cm
        rr, rc = canvas.cell_of(pose.x_cm, pose.y_cm)
        k = int(rad // c) + 1
        for row in range(int(rr) - k, int(rr) + k + 1):
            for col in range(int(rc) - k, int(rc) + k + 1):
                x, y = (col - canvas.centre) * c, (canvas.centre - row) * c
                if math.hypot(x - pose.x_cm, y - pose.y_cm) <= rad or (row, col) == (rr, rc):
                    L[row][col] = min(L[row][col], cfg.l_min)
    return L


def baseline_paper(canvas: Canvas, sweeps, poses):
    n = canvas.n
    free = [[False] * n for _ in range(n)]
    c = canvas.cell_cm
    for sweep, pose in zip(sweeps, poses):
        ox, oy = sonar_origin(sweep, pose)
        verts = []
        for r, phi in zip(sweep.ranges_cm, sweep.angles_deg):
            dist = r if 0 < r <= sweep.max_cm else sweep.max_cm
            ux, uy = unit(pose.theta_deg + phi)
            verts.append((ox + dist * ux, oy + dist * uy))
        tris = [((ox, oy), verts[i], verts[(i + 1) % len(verts)]) for i in range(len(verts))]
        for a, b, t in tris:
            xs, ys = (a[0], b[0], t[0]), (a[1], b[1], t[1])
            win = canvas.window(min(xs), max(xs), min(ys), max(ys))
            if win is None:
                continue
            for row in range(win[0].start, win[0].stop):
                y = (canvas.centre - row) * c
                for col in range(win[1].start, win[1].stop):
                    x = (col - canvas.centre) * c
                    if all(
                        (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]) >= 0.0
                        for p, q in ((a, b), (b, t), (t, a))
                    ):
                        free[row][col] = True
    return free


# ------------------------------------------------------------------ measurement


def rate(fn, sweeps, poses, min_s: float) -> tuple[float, object]:
    """Sweeps per second of fn(sweeps, poses), repeating the whole set until min_s has passed."""
    done, t0, out = 0, time.perf_counter(), None
    while True:
        out = fn(sweeps, poses)
        done += len(sweeps)
        dt = time.perf_counter() - t0
        if dt >= min_s:
            return done / dt, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer baseline sweeps")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:  # what `make run` does: a whole process, trace written
        exact = run_once(Path(tmp) / "exact", exact=True)
        fast = run_once(Path(tmp) / "fast", exact=False)
    for label, (wall, cpu, sim) in (("exact models (SONARHIL_EXACT=1)", exact), ("shipped (fast paths)", fast)):
        print(
            f"default run ({DEFAULT_SCENARIO}, grid, whole `sonarhil run --out` process, trace written), {label}: "
            f"simulated {sim:.1f} s in {wall:.2f} s wall ({cpu:.2f} s CPU) -> {sim / wall:.1f} simulated s per wall s"
        )
    print(f"  shipped / exact: x{exact[0] / fast[0]:.2f} wall, x{exact[1] / fast[1]:.2f} CPU")

    scenario = load_scenario(DEFAULT_SCENARIO)
    with MissionSession(scenario) as s:  # the tour's sweeps and poses for the map benches (no trace)
        res = run_mission(s.ports, s.clock, MissionConfig.build(**robot_mounts(scenario)), s.operator, s.observer)

    sweeps = [s.sweep for s in res.stops]
    poses = res.est_poses
    for cell, n_base in ((5.0, 6 if args.quick else 24), (1.0, 1 if args.quick else 2)):
        canvas = Canvas(2000.0, cell)
        for method in ("grid", "paper"):

            def shipped(sw, po, method=method):
                m = OccupancyGrid(canvas) if method == "grid" else PaperMap(canvas, keep_plots=False)
                for s, p in zip(sw, po):
                    m.integrate(s, p)
                return m

            bsw, bpo = sweeps[:n_base], poses[:n_base]  # both timed on the same sweeps, a fresh map per pass
            fast, _ = rate(shipped, bsw, bpo, 1.0)
            base_fn = baseline_grid if method == "grid" else baseline_paper
            slow, ref = rate(lambda sw, po: base_fn(canvas, sw, po), bsw, bpo, 0.0)
            per_sweep_ms, numpy_ms = math.inf, math.inf
            for _ in range(5):  # integration alone: one map, every sweep of the tour; best of 5 (a loaded machine)
                kinds = (OccupancyGrid, NumpyGrid) if method == "grid" else (None,)
                for kind in kinds:  # the grid: the compiled kernel and the numpy path, alternately
                    m = kind(canvas) if kind is not None else PaperMap(canvas, keep_plots=False)
                    t_int = time.process_time()
                    for sw, po in zip(sweeps, poses):
                        m.integrate(sw, po)
                    ms = (time.process_time() - t_int) / len(sweeps) * 1000
                    if kind is NumpyGrid:
                        numpy_ms = min(numpy_ms, ms)
                    else:
                        per_sweep_ms = min(per_sweep_ms, ms)
            check = shipped(bsw, bpo)
            got = check.logodds if method == "grid" else check.free_layer
            ok = (
                np.allclose(got, np.array(ref, dtype=np.float64), atol=1e-4)
                if method == "grid"
                else np.array_equal(got, np.array(ref, dtype=bool))
            )
            print(
                f"{method:5s} {cell:g} cm cells ({canvas.n}x{canvas.n}): numpy {fast:9.1f} sweeps/s, "
                f"per-cell Python {slow:8.3f} sweeps/s (both on {n_base} sweeps) -> x{fast / slow:,.0f}; "
                f"integration alone {per_sweep_ms:.2f} ms CPU per sweep, best of 5 (target <= 1 ms)"
                f"  [same map: {'yes' if ok else 'NO'}]"
            )
            if not ok:
                return 1
            if method == "grid":
                same = _integrated(NumpyGrid(canvas), sweeps, poses).logodds.tobytes() == (
                    _integrated(OccupancyGrid(canvas), sweeps, poses).logodds.tobytes()
                )
                kernel = "compiled kernel" if library() is not None else "numpy (no compiled kernel here)"
                print(
                    f"      {cell:g} cm, the grid's {kernel} {per_sweep_ms:.2f} ms against its numpy path "
                    f"(SONARHIL_MAP_NATIVE=0) {numpy_ms:.2f} ms per sweep, same minutes: x{numpy_ms / per_sweep_ms:.1f}"
                    f"  [log-odds bit-identical: {'yes' if same else 'NO'}]"
                )
                if not same:
                    return 1
        arcs_rate, _ = rate(lambda sw, po: _integrated(ArcMap(canvas), sw, po), sweeps, poses, 1.0)
        t1 = time.perf_counter()
        _integrated(ArcMap(canvas), sweeps, poses).occupied()
        build = time.perf_counter() - t1
        print(
            f"arcs  {cell:g} cm cells ({canvas.n}x{canvas.n}): integrate {arcs_rate:9.1f} sweeps/s "
            f"({1e3 / arcs_rate:.2f} ms a sweep: the grid's free space plus storing the readings); "
            f"the hypotheses of all {len(sweeps)} sweeps: {build * 1e3:.0f} ms once, when the map is read"
        )
    for cell in (5.0, 1.0):  # the report: line of sight, nearest distances, the quality truth
        print(f"report evaluation (evaluate_mission, grid, both maps and baselines) at {cell:g} cm: "
              f"{_evaluation_s(scenario, cell):.2f} s CPU, best of 3")  # fmt: skip
    return 0


def _evaluation_s(scenario, cell: float) -> float:
    """CPU seconds of one `evaluate_mission` of the default tour at ``cell`` (caches cleared)."""
    import mapper.visibility
    from mapper.evaluation import MissionTruth, _coverage_total, evaluate_mission

    with MissionSession(scenario) as s:
        cfg = MissionConfig.build(**robot_mounts(scenario), cell_cm=cell)
        res = run_mission(s.ports, s.clock, cfg, s.operator, s.observer)
        truth = MissionTruth(**s.truth())
    best = math.inf
    for _ in range(3):
        _coverage_total.cache_clear()
        mapper.visibility._visible_cells.cache_clear()
        t = time.process_time()
        evaluate_mission(res, truth, meta={}, wall_s=1.0, max_range_cm=600.0)
        best = min(best, time.process_time() - t)
    return best


class NumpyGrid(OccupancyGrid):
    native = False  # the numpy path of the same update (mapper/cones.py)


def _integrated(m, sweeps, poses):
    for s, p in zip(sweeps, poses):
        m.integrate(s, p)
    return m


if __name__ == "__main__":
    raise SystemExit(main())
