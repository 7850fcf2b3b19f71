"""The grid's span update (mapper/cones.py) and its compiled kernel (mapper/cones_native.py)
against the whole-window update (issue 14): equal log-odds, bit for bit.

``whole_window`` below is written from the model as mapper/cones.py's docstring states it
(the float operations of the grid before this change, per cell of each cone's window, one
reading at a time with its clip). Both fast paths must give the same float32 bits: on random
sweeps (poses, ranges with and without echo, minimum-range readings, cone widths, cell
sizes, canvas edges), on a cone edge and range bounds exactly on cell centres, with the
sonar on a cell centre, and on the embedded tours.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from mapper.cones_native import library
from mapper.mapping import Canvas, GridConfig, OccupancyGrid, Pose, Sweep, _sector_box, unit


def whole_window(grid: OccupancyGrid, ox, oy, axis_deg, radius, r_occ) -> None:
    """One reading over every cell of its window (the model, straightforwardly)."""
    cfg, cv = grid.config, grid.canvas
    tol = max(cfg.occ_tol_cm, 0.75 * cv.cell_cm)
    win = cv.window(*_sector_box(ox, oy, radius, axis_deg, cfg.beam_half_deg))
    if win is None:
        return
    x, y = cv.grid_xy(*win)
    dx, dy = np.broadcast_arrays(x - ox, y - oy)
    ux, uy = unit(axis_deg)
    ch = math.cos(math.radians(cfg.beam_half_deg))
    d = np.sqrt(dx * dx + dy * dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = (dx * ux + dy * uy) / d
    cosang[(dx == 0) & (dy == 0)] = 1.0  # the sonar on a cell centre: on the axis
    w = np.minimum((cosang - ch) / (1.0 - ch), 1.0)
    cone = cosang > ch
    inc = np.zeros(d.shape)
    if r_occ is None:
        free = cone & (d <= radius)
    else:
        free = cone & (d < r_occ - tol)
        occ = cone & (np.abs(d - r_occ) <= tol) & (d <= radius) & ~free
        inc[occ] = cfg.l_occ * w[occ] ** cfg.occ_power
    inc[free] = cfg.l_free * w[free]
    view = grid.logodds[win]
    view += inc.astype(np.float32)
    np.clip(view, cfg.l_min, cfg.l_max, out=view)


class WholeWindowGrid(OccupancyGrid):
    def _apply(self, ox, oy, readings) -> None:
        for axis, radius, r_occ in readings:
            whole_window(self, ox, oy, axis, radius, r_occ)


class NumpyGrid(OccupancyGrid):
    native = False


def grids(canvas: Canvas, cfg: GridConfig) -> list[OccupancyGrid]:
    return [WholeWindowGrid(canvas, cfg), NumpyGrid(canvas, cfg), OccupancyGrid(canvas, cfg)]


def assert_bits_equal(ref: OccupancyGrid, *others: OccupancyGrid) -> None:
    for g in others:
        diff = int(np.count_nonzero(ref.logodds.view(np.uint32) != g.logodds.view(np.uint32)))
        assert diff == 0, f"{type(g).__name__}: {diff} cells differ from the whole-window update"


def test_the_kernel_is_built_here():
    """The compiled kernel is what runs on this machine (a C compiler is part of `make install`),
    so the tests below compare it and not the numpy path twice; SONARHIL_MAP_NATIVE=0 refuses it."""
    assert (library() is None) if os.environ.get("SONARHIL_MAP_NATIVE") == "0" else (library() is not None)


coord = st.floats(-350.0, 350.0, allow_nan=False)
range_cm = st.one_of(st.just(0.0), st.floats(0.0, 330.0), st.integers(0, 330).map(float))


@settings(max_examples=examples(60), deadline=None)
@given(
    cell=st.sampled_from([1.0, 2.0, 2.5, 5.0, 7.3]),
    half=st.one_of(st.floats(1.0, 60.0), st.sampled_from([27.0, 45.0, 60.0])),
    x=st.one_of(coord, st.integers(-300, 300).map(float)),
    y=st.one_of(coord, st.integers(-300, 300).map(float)),
    theta=st.one_of(st.floats(-720.0, 720.0), st.sampled_from([0.0, 45.0, 90.0, -135.0])),
    readings=st.lists(st.tuples(range_cm, st.floats(0.0, 360.0)), min_size=3, max_size=6),
    min_cm=st.sampled_from([0.0, 15.0]),
    policy=st.sampled_from(["skip", "occupied"]),
    power=st.sampled_from([2.0, 2.0, 1.5]),
)
def test_span_update_equals_the_whole_window_bit_for_bit(cell, half, x, y, theta, readings, min_cm, policy, power):
    """Random sweeps; the cones reach off the 6 m canvas; a second sweep overlaps the first (sums
    and clips accumulate); occ_power 1.5 takes the numpy path in both fast grids."""
    canvas = Canvas(600.0, cell)
    cfg = GridConfig(beam_half_deg=half, min_range_policy=policy, occ_power=power, l_max=2.0, l_min=-2.0)
    ranges, angles = zip(*readings)
    sweep = Sweep(tuple(ranges), angles_deg=tuple(angles), max_cm=300.0, min_cm=min_cm)
    gs = grids(canvas, cfg)
    for g in gs:
        for pose in (Pose(x, y, theta), Pose(-x, y, theta + 90.0), Pose(x, y, theta)):
            g.integrate(sweep, pose)
    assert_bits_equal(*gs)


@pytest.mark.parametrize("half", [45.0, math.degrees(math.atan2(1.0, 2.0)), 60.0])
@pytest.mark.parametrize("theta", [0.0, 90.0, 45.0, math.degrees(math.atan2(1.0, 2.0))])
def test_cone_edges_and_range_bounds_on_cell_centres(half, theta):
    """The sonar on a cell centre, cone edges through lattice cells (45 degrees: the diagonal;
    atan(1/2): cells (2k, k)), axes along them, integer ranges (3-4-5 cells lie exactly on
    d == r - tol and d == r + tol) and no-echo radii on whole cells."""
    canvas = Canvas(300.0, 1.0)
    cfg = GridConfig(beam_half_deg=half, occ_tol_cm=5.0, no_echo_free_cm=50.0)
    sweep = Sweep((50.0, 30.0, 0.0, 45.0, 25.0, 0.0), angles_deg=(0.0, 36.87, 90.0, 180.0, 225.0, 300.0), max_cm=120.0)
    gs = grids(canvas, cfg)
    for g in gs:
        g.integrate(sweep, Pose(0.0, 0.0, theta))
        g.integrate(sweep, Pose(10.0, -20.0, theta + half))
    assert_bits_equal(*gs)
    assert gs[0].occupied().any() and gs[0].free().any()


def test_a_cone_edge_exactly_on_a_cell_centre_is_decided_alike():
    """A cell whose centre is on the cone's edge in exact arithmetic: the float test decides it,
    the same way in every path (here the diagonal cells of a 45-degree cone along +x)."""
    canvas = Canvas(100.0, 1.0)
    cfg = GridConfig(beam_half_deg=45.0)
    sweep = Sweep((40.0, 0.0, 0.0), angles_deg=(0.0, 120.0, 240.0), max_cm=100.0)
    gs = grids(canvas, cfg)
    for g in gs:
        g.integrate(sweep, Pose(0.0, 0.0, 0.0))
    assert_bits_equal(*gs)
    c = canvas.centre
    on_edge = [gs[0].logodds[c - k, c + k] for k in range(1, 30)]
    assert len(set(on_edge)) <= 2  # all decided the same way (with the robot's footprint)


@pytest.mark.parametrize("cell", [5.0, 1.0])
def test_the_default_tour_gives_the_same_bits(cell, default_tour):
    """The arena's own tour (real ranges, estimated poses) on the 20 m canvas."""
    sweeps, poses = default_tour
    gs = grids(Canvas(2000.0, cell), GridConfig())
    for g in gs:
        for s, p in zip(sweeps, poses):
            g.integrate(s, p)
    assert_bits_equal(*gs)
    assert gs[2].occupied().any()


@pytest.fixture(scope="module")
def default_tour():
    from emulators.session import DEFAULT_SCENARIO, MissionSession, robot_mounts
    from emulators.world.scenario import load_scenario
    from mapper.mission import MissionConfig, run_mission

    scenario = load_scenario(DEFAULT_SCENARIO)
    with MissionSession(scenario) as s:
        res = run_mission(s.ports, s.clock, MissionConfig.build(**robot_mounts(scenario)), s.operator, s.observer)
    return [st.sweep for st in res.stops], res.est_poses
