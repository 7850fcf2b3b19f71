"""map.png stands on its own (issue 15): drawn in the scenario's frame over the scenario's
extent, the same for every method; compare.png puts the methods side by side."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from emulators.world.scenario import load_scenario
from examples_budget import examples
from mapper.evaluation import write_outputs
from mapper.mapping import make_builder
from mapper.render import UNKNOWN, View, extent, to_map, to_scenario
from mission_support import run_scenario

coord = st.floats(-2000, 2000, allow_nan=False)


@settings(max_examples=examples(100))
@given(x0=coord, y0=coord, th=st.floats(-720, 720, allow_nan=False), x=coord, y=coord)
def test_the_map_and_scenario_frames_are_inverse(x0, y0, th, x, y):
    sx, sy = to_scenario((x0, y0, th), *to_map((x0, y0, th), x, y))
    assert math.isclose(float(sx), x, abs_tol=1e-6) and math.isclose(float(sy), y, abs_tol=1e-6)


def test_a_start_pose_facing_north_puts_the_maps_forward_up():
    """A robot at (100, 50) facing +y (90 degrees): its forward (map +x) is the scenario's +y."""
    sx, sy = to_scenario((100.0, 50.0, 90.0), 30.0, 0.0)
    assert (float(sx), float(sy)) == (100.0, 80.0)


def _figure(tmp_path, scenario, method: str, compare: bool = False):
    out = tmp_path / f"{scenario.name}-{method}-{compare}"
    out.mkdir()
    run = run_scenario(scenario, method=method, max_stops=2, calibrate=False)
    others = None
    if compare:
        other = make_builder("paper" if method == "grid" else "grid", run.builder.canvas)
        for stop, pose in zip(run.stops, run.est_poses):
            other.integrate(stop.sweep, pose)
        others = {"grid": (run.builder, None), "paper": (other, None)} if method == "grid" else None
    write_outputs(out, run.result, run.evaluation, north_deg=scenario.north_deg, compare=others)
    return out, run


def test_every_method_draws_the_same_extent_and_the_world_turns_with_the_scenario(tmp_path):
    fig3 = load_scenario("paper-fig3")
    grid, run = _figure(tmp_path, fig3, "grid", compare=True)
    paper, _ = _figure(tmp_path, fig3, "paper")
    with Image.open(grid / "map.png") as a, Image.open(paper / "map.png") as b:
        assert a.size == b.size
        size = a.size
    # the extent is the scenario's walls (480 x 380 cm) plus the margin, in the scenario's frame
    view = View(run.builder.canvas, run.evaluation.frame, "", run.evaluation.truth_walls, run.evaluation.true_poses)
    xmin, xmax, ymin, ymax = extent(view)
    assert (round(xmin), round(xmax), round(ymin), round(ymax)) == (-40, 520, -40, 420)
    # the same world turned a quarter (robot and all): the map frame is the same, the figure turns
    turned, _ = _figure(tmp_path, fig3.rotated(1), "grid")
    with Image.open(turned / "map.png") as c:
        # 560 x 460 cm of scenario stood on end: narrower and taller at the same scale
        assert c.size[0] < size[0] and c.size[1] > size[1], (c.size, size)
    with Image.open(grid / "compare.png") as both:
        assert both.size[0] > size[0] * 1.5 and both.size[1] == size[1]


def test_outside_the_canvas_is_unknown_and_inside_the_map_shows(tmp_path):
    out, run = _figure(tmp_path, load_scenario("paper-fig3"), "paper")
    img = np.asarray(Image.open(out / "map.png").convert("L"))
    assert (img == 255).sum() > 10_000  # free cells (and the paper's white margin)
    assert (img == UNKNOWN).sum() > 10_000  # unknown, in the panel
    assert (img == 0).sum() > 100  # walls, text, the frame
