"""The grid's leaner update against the whole-window update it replaced (issue 14).

``OccupancyGrid._update`` evaluates the cone model in fewer whole-window passes,
with sqrt(dx*dx + dy*dy) for np.hypot. ``reference_update`` below is the previous version, kept
verbatim: every cell of the cone's bounding box, in float64 with np.hypot. The contract
checked: the log-odds agree within ``ATOL`` (a float32 rounding step of an increment, or a cell
whose distance is within an ulp of a range bound; none occurred on the scenarios) and the
occupied / free maps are identical, on random readings and on both embedded scenarios' tours.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulators.session import MissionSession, robot_mounts
from emulators.world.scenario import available_scenarios, load_scenario
from examples_budget import examples
from mapper.mapping import Canvas, GridConfig, OccupancyGrid, Pose, Sweep, _sector_box, unit
from mapper.mission import MissionConfig, run_mission

ATOL = 1e-5


def reference_update(self, ox, oy, axis_deg, radius, r_occ) -> None:
    """The whole-window update (mapper/mapping.py before issue 14), the reference."""
    cfg = self.config
    tol = max(cfg.occ_tol_cm, 0.75 * self.canvas.cell_cm)
    win = self.canvas.window(*_sector_box(ox, oy, radius, axis_deg, cfg.beam_half_deg))
    if win is None:
        return
    x, y = self.canvas.grid_xy(*win)
    dx, dy = x - ox, y - oy
    d = np.hypot(dx, dy)
    ux, uy = unit(axis_deg)
    along = dx * ux + dy * uy
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = np.where(d > 0, along / d, 1.0)
    w = np.clip((cosang - self._cos_half) / (1.0 - self._cos_half), 0.0, 1.0)
    inc = np.zeros(d.shape, dtype=np.float32)
    if r_occ is None:
        free = (d <= radius) & (w > 0)
    else:
        free = (d < r_occ - tol) & (w > 0)
        occ = (np.abs(d - r_occ) <= tol) & (d <= radius) & (w > 0)
        inc[occ] = (cfg.l_occ * w[occ] ** cfg.occ_power).astype(np.float32)
    inc[free] = (cfg.l_free * w[free]).astype(np.float32)
    view = self.logodds[win]
    view += inc
    np.clip(view, cfg.l_min, cfg.l_max, out=view)


class ReferenceGrid(OccupancyGrid):
    def _apply(self, ox, oy, readings) -> None:  # one whole-window update per reading, in order
        for axis, radius, r_occ in readings:
            reference_update(self, ox, oy, axis, radius, r_occ)


def assert_same(ref: OccupancyGrid, got: OccupancyGrid) -> None:
    np.testing.assert_allclose(got.logodds, ref.logodds, rtol=0, atol=ATOL)
    assert np.array_equal(got.occupied(), ref.occupied())
    assert np.array_equal(got.free(), ref.free())


coord = st.floats(-450.0, 450.0, allow_nan=False)
range_cm = st.one_of(st.just(0.0), st.floats(0.0, 420.0))  # 0 and > max_cm: no echo


@settings(max_examples=examples(120), deadline=None)
@given(
    cell=st.sampled_from([0.5, 1.0, 2.0, 2.5, 5.0, 7.3]),
    half=st.floats(1.0, 60.0),
    x=coord,
    y=coord,
    theta=st.floats(-720.0, 720.0),
    readings=st.lists(st.tuples(range_cm, st.floats(0.0, 360.0)), min_size=3, max_size=6),
    min_cm=st.sampled_from([0.0, 15.0]),
    policy=st.sampled_from(["skip", "occupied"]),
)
def test_row_span_update_matches_whole_window(cell, half, x, y, theta, readings, min_cm, policy):
    """Random poses, ranges (echo, no echo, below the minimum), angles, cone widths, cell sizes;
    canvas edges included (the cones reach off an 8 m canvas)."""
    canvas = Canvas(800.0, cell)
    cfg = GridConfig(beam_half_deg=half, min_range_policy=policy)
    ranges, angles = zip(*readings)
    sweep = Sweep(tuple(ranges), angles_deg=tuple(angles), max_cm=400.0, min_cm=min_cm)
    ref, got = ReferenceGrid(canvas, cfg), OccupancyGrid(canvas, cfg)
    for g in (ref, got):
        g.integrate(sweep, Pose(x, y, theta))
        g.integrate(sweep, Pose(-x, y, theta + 90.0))  # overlapping readings accumulate, clip
    assert_same(ref, got)


def test_exact_cell_distances_on_the_bounds():
    """Origin on a cell centre, integer ranges: 3-4-5 cells lie exactly on d == r - tol, d == r + tol."""
    canvas = Canvas(400.0, 1.0)
    sweep = Sweep((50.0, 29.0, 0.0), angles_deg=(0.0, 36.87, 90.0), max_cm=400.0)
    ref, got = ReferenceGrid(canvas, GridConfig()), OccupancyGrid(canvas, GridConfig())
    for g in (ref, got):
        g.integrate(sweep, Pose(0.0, 0.0, 0.0))
    assert_same(ref, got)
    assert got.occupied().any() and got.free().any()


@pytest.mark.parametrize("name", available_scenarios())
def test_embedded_scenario_tours_give_the_same_maps(name):
    """Each embedded scenario's own tour (real ranges, estimated poses) at 5 cm and 1 cm cells."""
    scenario = load_scenario(name)
    with MissionSession(scenario) as s:
        res = run_mission(s.ports, s.clock, MissionConfig.build(**robot_mounts(scenario)), s.operator, s.observer)
    for cell in (5.0, 1.0):
        canvas = Canvas(2000.0, cell)
        ref, got = ReferenceGrid(canvas), OccupancyGrid(canvas)
        for g in (ref, got):
            for stop, pose in zip(res.stops, res.est_poses):
                g.integrate(stop.sweep, pose)
        assert_same(ref, got)
        assert got.occupied().any()
