"""Scenario files: the embedded defaults load; bad files name the field path and the line."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulators.world.scenario import ScenarioError, available_scenarios, load_scenario, parse_scenario
from examples_budget import examples

BASE = """\
name = "t"
seed = 4

[[walls]]
closed = true
points = [[0, 0], [400, 0], [400, 300], [0, 300]]

[[obstacles]]
points = [[200, 100], [240, 100], [240, 140], [200, 140]]
"""


def stops_text(n):
    """n stops on a line at y = 50 (clear of the box), each field on its own known line."""
    lines, where = [], {}
    for i in range(n):
        lines.append("[[stops]]")
        for key, value in (("x_cm", 50 + 40 * i % 300), ("y_cm", 50), ("heading_deg", 0)):
            lines.append(f"{key} = {value}")
            where[(i, key)] = len(lines)
        if i > 0:
            lines.append("speed_cm_s = 25")
            where[(i, "speed_cm_s")] = len(lines)
        lines.append("")
    return lines, where


def test_embedded_scenarios_load():
    assert {"arena", "paper-fig3"} <= set(available_scenarios())
    arena = load_scenario("arena")
    assert len(arena.stops) >= 20 and len(arena.floor) >= 1 and len(arena.disturbances) >= 1
    assert len(arena.obstacles) >= 3 and len(arena.walls) >= 5
    assert min(f.squal for f in arena.floor) < arena.default_squal
    fig3 = load_scenario("paper-fig3")
    assert len(fig3.stops) == 3


def test_a_valid_file_loads_with_defaults(tmp_path):
    lines, _ = stops_text(3)
    p = tmp_path / "mine.toml"
    p.write_text(BASE + "\n" + "\n".join(lines))
    sc = load_scenario(p)
    assert sc.name == "t" and sc.seed == 4 and sc.north_deg == 90.0 and sc.default_squal == 100
    assert sc.sonar.cone_deg == 27.0 and sc.sonar.critical_deg == 40.0 and sc.sonar.max_range_cm == 600.0
    assert [s.speed_cm_s for s in sc.stops] == [None, 25.0, 25.0]
    assert load_scenario(str(p)).stops == sc.stops


@settings(max_examples=examples(40))
@given(n=st.integers(2, 6), data=st.data())
def test_semantic_errors_name_the_field_path_and_line(n, data):
    lines, where = stops_text(n)
    i = data.draw(st.integers(0, n - 1))
    keys = ["x_cm", "y_cm", "heading_deg"] + (["speed_cm_s"] if i > 0 else [])
    key = data.draw(st.sampled_from(keys))
    bad = data.draw(
        st.sampled_from(['"ten"', "true", "[1, 2]", "nan", "inf"] + (["-5", "0"] if key == "speed_cm_s" else ["1e9"]))
    )
    line = where[(i, key)]
    lines[line - 1] = f"{key} = {bad}"
    text = BASE + "\n" + "\n".join(lines)
    offset = BASE.count("\n") + 1
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "bad.toml")
    assert e.value.path == f"stops[{i}].{key}"
    assert e.value.line == line + offset
    assert f"bad.toml:{line + offset}: stops[{i}].{key}:" in str(e.value)


@given(lineno=st.integers(1, 12))
def test_syntax_errors_name_the_line(lineno):
    lines, _ = stops_text(3)
    text_lines = (BASE + "\n" + "\n".join(lines)).splitlines()
    text_lines.insert(lineno - 1, "this is = = not toml")
    with pytest.raises(ScenarioError) as e:
        parse_scenario("\n".join(text_lines), "syn.toml")
    assert e.value.line == lineno
    assert str(e.value).startswith(f"syn.toml:{lineno}: TOML syntax")


def error_of(extra, stops=3, base=BASE):
    lines, _ = stops_text(stops)
    with pytest.raises(ScenarioError) as e:
        parse_scenario(base + extra + "\n" + "\n".join(lines), "x.toml")
    return e.value


def line_of(text, needle, nth=0):
    hits = [k for k, ln in enumerate((BASE + text).splitlines(), 1) if needle in ln]
    return hits[nth]


@pytest.mark.parametrize(
    "extra, path, needle, why",
    [
        (
            "\n[[obstacles]]\npoints = [[10, 200], [60, 260], [60, 200], [10, 260]]\n",
            "obstacles[1].points",
            "[[10, 200]",
            "not simple",
        ),
        ("\n[[walls]]\npoints = [[10, 200]]\n", "walls[1].points", "[[10, 200]]", "at least 2"),
        (
            "\n[[walls]]\npoints = [[10, 200], [10, 200], [50, 250]]\n",
            "walls[1].points[1]",
            "[[10, 200], [10",
            "zero-length",
        ),
        (
            "\n[[floor]]\nsquall = 5\npoints = [[10, 200], [60, 200], [60, 260]]\n",
            "floor[0].squall",
            "squall",
            "unknown field",
        ),
        (
            "\n[[floor]]\nsqual = 170\npoints = [[10, 200], [60, 200], [60, 260]]\n",
            "floor[0].squal",
            "squal = 170",
            "between 0 and 169, got 170",
        ),
        (
            '\n[magnetic]\nnorth_deg = "up"\n',
            "magnetic.north_deg",
            "north_deg",
            'must be a number between -360 and 360, got "up"',
        ),
        (
            "\n[[magnetic.disturbances]]\ncenter = [10, 10]\nradius_cm = -1\noffset_deg = 5\n",
            "magnetic.disturbances[0].radius_cm",
            "radius_cm",
            "> 0",
        ),
        (
            "\n[[magnetic.disturbances]]\nradius_cm = 10\noffset_deg = 5\n",
            "magnetic.disturbances[0].center",
            "[[magnetic.disturbances]]",
            "required",
        ),
        ("\n[sonar]\ncone_deg = 95\n", "sonar.cone_deg", "cone_deg", "between 0 and 90, got 95"),
        ("\n[sonar]\nrays = 2.5\n", "sonar.rays", "rays", "must be an integer between 1 and 181, got 2.5"),
        ("\n[mounts.mouse]\nangle = 5\n", "mounts.mouse.angle", "angle", "unknown field"),
        ("\n[robot]\nspeed_cm_s = 0\n", "robot.speed_cm_s", "speed_cm_s", "> 0"),
        ("\n[devices]\nsrf02 = 5\n", "devices.srf02", "srf02 = 5", "must be a table, got 5"),
        # a polyline that doubles back along itself overlaps (edges 0 and 1 share [50, 200]..[100, 200])
        (
            "\n[[walls]]\npoints = [[10, 200], [100, 200], [50, 200]]\n",
            "walls[1].points",
            "[[10, 200], [100",
            "not simple",
        ),
        (
            "\n[[obstacles]]\npoints = [[10, 200], [60, 200], [60, 260], [60, 230]]\n",
            "obstacles[1].points",
            "[[10, 200], [60",
            "not simple",
        ),
        # huge numbers: a unit mistake, never silently reduced modulo 360 or used as given
        ("\n[magnetic]\nnorth_deg = 1e308\n", "magnetic.north_deg", "north_deg", "between -360 and 360, got 1e+308"),
        (
            "\n[mounts.sonar]\nzero_deg = -1e300\n",
            "mounts.sonar.zero_deg",
            "zero_deg",
            "between -360 and 360, got -1e+300",
        ),
        (
            "\n[mounts.mouse]\nangle_deg = 7200\n",
            "mounts.mouse.angle_deg",
            "angle_deg",
            "between -360 and 360, got 7200",
        ),
        (
            "\n[[magnetic.disturbances]]\ncenter = [10, 10]\nradius_cm = 1e300\noffset_deg = 5\n",
            "magnetic.disturbances[0].radius_cm",
            "radius_cm",
            "> 0 and <= 100000, got 1e+300",
        ),
        (
            "\n[[magnetic.disturbances]]\ncenter = [10, 10]\nradius_cm = inf\noffset_deg = 5\n",
            "magnetic.disturbances[0].radius_cm",
            "radius_cm",
            "finite",
        ),
        # multi-line arrays: the element's own line
        (
            "\n[magnetic]\ndisturbances = [\n"
            '  { offset_deg = 5, points = [[10, 200], [60, 200], [60, 260]] },  # [a] "b"\n'
            '  { name = "x [", offset_deg = 5, points = [[10, 200], [60, nan], [60, 260]] },\n]\n',
            "magnetic.disturbances[1].points[1][1]",
            'name = "x [',
            "must be a finite number",
        ),
        (
            "\n[[walls]]\npoints = [\n  [10, 200],\n  [60, 200],\n  [60, 200.0],\n]\n",
            "walls[1].points[2]",
            "[60, 200.0]",
            "zero-length",
        ),
    ],
)
def test_field_errors(extra, path, needle, why):
    e = error_of(extra)
    assert e.path == path
    assert why in e.reason
    assert e.line == line_of(extra, needle)


def test_move_through_a_wall_or_too_close_is_refused():
    # stop 1 inside the box: the move from stop 0 crosses obstacles[0]
    text = BASE + "\n[[stops]]\nx_cm = 50\ny_cm = 120\n\n[[stops]]\nx_cm = 300\ny_cm = 120\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "m.toml")
    assert e.value.path == "stops[1]" and "crosses obstacles[0]" in e.value.reason
    assert e.value.line == [k for k, ln in enumerate(text.splitlines(), 1) if ln == "[[stops]]"][1]
    text = BASE + "\n[[stops]]\nx_cm = 50\ny_cm = 90\n\n[[stops]]\nx_cm = 300\ny_cm = 90\n"
    with pytest.raises(ScenarioError, match=r"passes 10\.0 cm from obstacles\[0\]"):
        parse_scenario(text, "m.toml")


def test_start_has_no_move_and_stops_are_required():
    assert error_of("", stops=0).path == "stops"
    text = BASE + "\n[[stops]]\nx_cm = 50\ny_cm = 50\nspeed_cm_s = 3\n"
    with pytest.raises(ScenarioError, match="no move arrives"):
        parse_scenario(text)


def test_unknown_name_lists_the_embedded_ones(tmp_path):
    with pytest.raises(ScenarioError, match="arena, paper-fig3"):
        load_scenario("no-such-scenario")
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    assert issubclass(ScenarioError, ValueError)


@given(k=st.integers(-5, 5))
def test_rotating_four_quarter_turns_is_the_identity_and_moves_everything(k):
    sc = load_scenario("arena")
    assert sc.rotated(k).rotated(-k) == sc
    assert sc.rotated(4 * k) == sc
    r = sc.rotated(1)
    assert r.north_deg == pytest.approx((sc.north_deg + 90) % 360)
    assert [(s.x_cm, s.y_cm) for s in r.stops] == [(-s.y_cm, s.x_cm) for s in sc.stops]
    assert [p[2] for p in r.stop_poses()] == pytest.approx([(p[2] + 90) % 360 for p in sc.stop_poses()])
    assert math.isclose(r.disturbances[0].center[0], -sc.disturbances[0].center[1])


def test_the_example_in_docs_world_md_loads():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "world.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    sc = parse_scenario(block, "docs/world.md")
    assert sc.name == "corridor" and len(sc.stops) == 3 and sc.mouse_mount.x_cm == -8
    assert sc.stops[2].turn_rate_deg_s == 30 and sc.floor[0].squal == 6


def test_a_stop_too_close_to_or_on_a_wall_is_named_once_and_said_plainly():
    """Found in review (issue 15: "messages do not repeat the file or field name twice"): a first
    stop 1 cm from a wall read "stops[0]: stops[0] passes 1.0 cm from walls[0]", and a stop on
    the wall line "outside every closed room"."""
    near = BASE + "\n[[stops]]\nx_cm = 395\ny_cm = 200\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(near, "m.toml")
    assert e.value.path == "stops[0]"
    assert e.value.reason == "(395, 200) stands 5.0 cm from walls[0] (robot.radius_cm = 15)"
    on = BASE + "\n[[stops]]\nx_cm = 50\ny_cm = 50\n\n[[stops]]\nx_cm = 400\ny_cm = 200\n"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(on, "m.toml")
    assert e.value.path == "stops[1]" and e.value.reason == "(400, 200) is on walls[0]"
