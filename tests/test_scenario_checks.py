"""Scenarios that cannot be right are refused with file:line (issue 15), and a scenario's
[devices.NAME] tables reach the emulated devices (docs/world.md)."""

from __future__ import annotations

import pytest

from emulators.session import MissionSession
from emulators.world.scenario import ScenarioError, parse_scenario
from sonarhil import cli

ROOM = """\
name = "room"
[[walls]]
name = "room"
closed = true
points = [[0, 0], [400, 0], [400, 300], [0, 300]]

[[obstacles]]
name = "crate"
points = [[200, 100], [300, 100], [300, 200], [200, 200]]
"""


def stops(*xy: tuple[float, float]) -> str:
    return "".join(f"\n[[stops]]\nx_cm = {x}\ny_cm = {y}\n" for x, y in xy)


def refused(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "s.toml")
    return e.value


def test_a_room_with_stops_inside_loads():
    sc = parse_scenario(ROOM + stops((100, 100), (100, 250)), "s.toml")
    assert len(sc.stops) == 2


def test_a_scenario_without_walls_is_refused():
    e = refused(stops((0, 0)))
    assert e.path == "walls" and "needs walls" in e.reason
    assert str(e).startswith("s.toml: walls: ")


def test_walls_without_a_closed_room_are_refused_naming_the_line():
    e = refused("[[walls]]\npoints = [[0, 0], [400, 0]]\n" + stops((100, 100)))
    assert (e.path, e.line) == ("walls[0]", 1) and "no closed room" in e.reason


@pytest.mark.parametrize("xy", [(500, 100), (-20, 150), (200, 301)])
def test_a_stop_outside_every_closed_room_is_refused_with_its_line(xy):
    text = ROOM + stops((100, 100), xy)
    e = refused(text)
    line = text.splitlines().index("[[stops]]", text.splitlines().index("[[stops]]") + 1) + 1
    assert (e.path, e.line) == ("stops[1]", line), e
    assert "outside every closed room (walls[0] 'room')" in e.reason
    assert str(e).count("s.toml") == 1 and str(e).count("stops[1]") == 1  # named once


def test_a_stop_inside_an_obstacle_is_refused():
    """Far from the crate's edges (the clearance check alone would pass it), but inside it."""
    e = refused(ROOM + stops((100, 100), (250, 150)))
    assert e.path == "stops[1]" and "inside obstacles[0] 'crate'" in e.reason


def test_an_open_obstacle_is_a_line_not_a_solid():
    text = ROOM.replace('name = "crate"\n', 'name = "crate"\nclosed = false\n')
    assert len(parse_scenario(text + stops((100, 100), (250, 150)), "s.toml").stops) == 2


def _trace(tmp_path, name: str, extra: str) -> bytes:
    path = tmp_path / f"{name}.toml"
    path.write_text(ROOM + extra + stops((100, 100), (100, 250)))
    out = tmp_path / name
    assert cli.main(["run", str(path), "--no-calibrate", "--no-progress", "--out", str(out)]) == 0
    return (out / "trace.jsonl").read_bytes()


def test_cmps03_noise_in_a_scenario_changes_the_trace(tmp_path):
    """docs/world.md: [devices.cmps03] noise_sigma_deg is the CMPS03 model's CMPS03Config field
    (docs/devices/cmps03.md CMPS03-DEC-5); 20 degrees of it must show in the bearings read."""
    quiet = _trace(tmp_path, "quiet", "")
    noisy = _trace(tmp_path, "noisy", "\n[devices.cmps03]\nnoise_sigma_deg = 20.0\n")
    same = _trace(tmp_path, "same", "\n[devices.cmps03]\nnoise_sigma_deg = 0.5\n")  # the default, written out
    assert noisy != quiet
    assert same == quiet


def test_every_device_table_reaches_its_model():
    text = (
        ROOM
        + "\n[devices.cmps03]\nnoise_sigma_deg = 7.5\ndeviation_deg = 1.0\n"
        + "[devices.srf02]\ntemperature_c = 30.0\nbusy = 'echo'\n"
        + "[devices.adns3080]\nmin_squal = 20\nframe_rate_hz = 3000\n"
        + stops((100, 100))
    )
    sc = parse_scenario(text, "s.toml")
    with MissionSession(sc) as session:
        devices = session.rig.devices
        assert (devices["cmps03"].config.noise_sigma_deg, devices["cmps03"].config.deviation_deg) == (7.5, 1.0)
        assert (devices["srf02@0"].config.temperature_c, devices["srf02@0"].config.busy) == (30.0, "echo")
        assert (devices["adns3080"].config.min_squal, devices["adns3080"].config.frame_rate_hz) == (20, 3000)
