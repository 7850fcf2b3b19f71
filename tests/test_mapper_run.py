"""End to end: `sonarhil run` on the paper's Fig. 3 experiment, outputs and determinism."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

from conformance.rules import check_trace
from emulators.session import MissionSession
from emulators.world.scenario import load_scenario
from mapper.drivers.srf02 import SRF02SerialDriver
from mapper.evaluation import segments_to_map
from mapper.mapping import PaperMap, Pose, or_merge, rasterise_plot, sonar_origin
from mission_support import run_scenario
from protocol import srf02
from protocol.trace import read_trace
from sonarhil import cli


@pytest.fixture(scope="module")
def fig3():
    return run_scenario(load_scenario("paper-fig3"), method="paper")


def test_fig3_three_sweeps_a_linear_move_then_a_50_degree_turn(fig3):
    sc = load_scenario("paper-fig3")
    # expected from the scenario file itself: stops (120,160,0), (220,160,0), (300,210,50)
    (x0, y0, h0), (x1, y1, h1), (x2, y2, h2) = sc.stop_poses()
    assert (h1 - h0, h2 - h0) == (0.0, 50.0)
    e0, e1, e2 = fig3.est_poses
    assert (e0.x_cm, e0.y_cm, e0.theta_deg) == (0.0, 0.0, 0.0)  # the canvas starts at the first stop
    # the calibrated compass's deviation (0.5 degrees) and noise are all the heading error there
    # is (measured 0.3 and 1.1 degrees; 1.5 and 3.0 cm)
    assert fig3.report["compass"]["calibrated"] is True
    assert abs(e1.theta_deg - 0.0) < 2.5
    assert abs(e2.theta_deg - 50.0) < 2.5
    assert math.hypot(e1.x_cm - (x1 - x0), e1.y_cm - (y1 - y0)) < 4.0
    assert math.hypot(e2.x_cm - (x2 - x0), e2.y_cm - (y2 - y0)) < 6.0


def test_fig3_map_is_the_or_of_three_plots_and_the_third_is_rotated(fig3):
    m = fig3.builder
    assert isinstance(m, PaperMap) and len(m.plots) == 3
    fulls = [p.full(m.canvas.shape) for p in m.plots]
    assert np.array_equal(m.free_layer, or_merge(*[f for f, _ in fulls]))
    assert np.array_equal(m.wall_layer, or_merge(*[w for _, w in fulls]))
    for plot, (free, wall), stop, pose in zip(m.plots, fulls, fig3.stops, fig3.est_poses):
        assert wall.sum() >= 10 and free.sum() > 100
        again = rasterise_plot(m.canvas, stop.sweep, pose)  # each plot: that sweep at that pose
        assert np.array_equal(again.wall, plot.wall) and np.array_equal(again.free, plot.free)
    # the third sweep fits the true room only when turned by the robot's 50 degrees. Reference:
    # the nearest wall within the SRF02's +-27 degree cone (docs/devices/srf02.md SRF02-DEC-3), by brute-force
    # rays every half degree (a model of the sensor independent of the emulator's code)
    sc = load_scenario("paper-fig3")
    walls = segments_to_map(sc.stop_poses()[0], sc.segments())
    sweep, est = fig3.stops[2].sweep, fig3.est_poses[2]

    def ray(ox, oy, deg):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        best = math.inf
        for x0, y0, x1, y1 in walls:
            ex, ey = x1 - x0, y1 - y0
            den = c * ey - s * ex
            if abs(den) > 1e-12:
                t = ((x0 - ox) * ey - (y0 - oy) * ex) / den
                u = ((x0 - ox) * s - (y0 - oy) * c) / den
                if t > 1e-9 and 0 <= u <= 1:
                    best = min(best, t)
        return best

    def errors(theta):
        ox, oy = sonar_origin(sweep, Pose(est.x_cm, est.y_cm, theta))
        return np.array(
            [
                abs(r - min(ray(ox, oy, theta + a + d) for d in np.arange(-27.0, 27.01, 0.5)))
                for r, a in zip(sweep.ranges_cm, sweep.angles_deg)
            ]
        )

    at_est, unrotated = errors(est.theta_deg), errors(0.0)
    assert np.median(at_est) < 5.0 and np.mean(at_est < 5.0) >= 0.6
    assert np.median(unrotated) > 30.0 and np.mean(unrotated < 5.0) <= 0.25


def test_cli_outputs_and_same_seed_same_bytes(tmp_path):
    dirs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        out = tmp_path / name
        assert (
            cli.main(["run", "paper-fig3", "--stops", "2", "--seed", str(seed), "--out", str(out), "--no-progress"])
            == 0
        )
        dirs.append(out)
    a, b, c = dirs
    for d in dirs:
        for f in ("map.png", "map.npz", "trace.jsonl", "report.json"):
            assert (d / f).stat().st_size > 0, f
    assert (a / "trace.jsonl").read_bytes() == (b / "trace.jsonl").read_bytes()
    assert (a / "trace.jsonl").read_bytes() != (c / "trace.jsonl").read_bytes()
    na, nb = np.load(a / "map.npz"), np.load(b / "map.npz")
    assert sorted(na.files) == sorted(nb.files)
    for k in na.files:
        assert np.array_equal(na[k], nb[k]), k
    report = json.loads((a / "report.json").read_text())
    assert report["stops"] == 2 and report["method"] == "grid"
    assert {"walls", "free", "pose", "time", "acquisition", "with_true_poses"} <= set(report)
    # every byte went through the traced ports: serial (SRF02, Tic), I2C (compass), SPI (mouse)
    tr = read_trace(a / "trace.jsonl")
    kinds = {(e["port"], e["kind"]) for e in tr.events}
    assert {("srf02", "serial"), ("tic", "serial"), ("i2c", "i2c"), ("spi0.0", "spi")} <= kinds
    assert check_trace(tr.events) == []
    truths = [e for e in tr.events if e["port"] == "world" and e["kind"] == "truth"]
    assert [e["stop"] for e in truths] == [0, 1]


def _calibration_writes(events):
    return [
        e
        for e in events
        if e["kind"] == "i2c" and e["addr"] == 0x60 and any(m["op"] == "w" and m["data"] == "0fff" for m in e["msgs"])
    ]


def test_no_calibrate_skips_the_compass_calibration_and_the_report_says_so(tmp_path, fig3):
    out = tmp_path / "nocal"
    assert cli.main(["run", "paper-fig3", "--stops", "2", "--no-calibrate", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["compass"] == {"calibrated": False, "calibration_run": False}
    events = read_trace(out / "trace.jsonl").events
    assert _calibration_writes(events) == [] and not [e for e in events if e["port"] == "drive"]
    assert check_trace(events) == []
    # uncalibrated, the first sweep starts right after setup; calibrated, after five turns
    # (N, E, S, W, back: 90 + 3 * 90 + 180 degrees at 45 deg/s) and five 0.5 s settles
    first = next(e for e in events if e["port"] == "world" and e["kind"] == "truth")
    assert first["t_ns"] < 1_000_000_000
    assert fig3.report["compass"]["sim_s"] >= (90 + 270 + 180) / 45 + 5 * 0.5
    assert len(fig3.stops) == 3 and fig3.stops[0].t_ns > fig3.report["compass"]["sim_s"] * 1e9


def test_cli_rejects_bad_arguments(capsys, tmp_path):
    assert cli.main(["run", "no-such-scenario", "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert "no-such-scenario" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[[stops]]\nx_cm = 0\ny_cm = nan\n")
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert f"{bad}:3: stops[0].y_cm: must be a finite number" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["run", "--method", "laser"])
    with pytest.raises(SystemExit):  # a usage error (tests/test_cli.py has the bounds)
        cli.main(["run", "paper-fig3", "--stops", "0", "--no-progress", "--out", str(tmp_path / "a")])
    assert "argument --stops: must be an integer between 1 and 1000" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("")
    for out, why in ((afile, "exists and is not a directory"), (afile / "sub", "cannot create the directory")):
        assert cli.main(["run", "paper-fig3", "--stops", "1", "--no-progress", "--out", str(out)]) == 2
        assert f"sonarhil run: error: --out {out}: {why}" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()  # nothing written for a refused run


def test_realtime_runs_the_same_stack_over_ptys(tmp_path):
    box = {}
    worker = threading.Thread(
        target=lambda: box.update(
            res=run_scenario(load_scenario("paper-fig3"), realtime=True, max_stops=1, out=tmp_path, calibrate=False)
        ),
        daemon=True,
    )  # the calibration's turns would add 14.5 s of wall time
    worker.start()
    worker.join(120)  # one sweep takes about 6 s of wall time
    assert not worker.is_alive(), "realtime run did not finish in 120 s"
    res = box["res"]
    assert res.report["stops"] == 1 and res.report["realtime"] is True
    assert res.report["acquisition"]["readings"] == 12
    assert res.report["walls"]["precision"] >= 0.3


LATE_NS = 200_000_000


def test_a_realtime_sessions_writes_count_from_the_call_not_from_when_the_bridge_reads_them(tmp_path):
    """The realtime session's host writes are stamped at the call (emulators/session.py
    StampedSerial). The first delivery to the SRF02's endpoint is held back LATE_NS, as a loaded
    machine holds back the thread that delivers it: the ranging command still counts from when
    the driver wrote it, so its 70 ms wait reaches the model whole and the get-range is answered
    (docs/devices/srf02.md SRF02-TIMING-1, SRF02-TIMING-2). Stamped when the bridge read them,
    both commands reached the model LATE_NS late, together: the get-range came while ranging,
    was ignored, and the correct driver timed out (what failed the realtime run under load)."""
    with MissionSession(load_scenario("paper-fig3"), realtime=True, trace_path=tmp_path / "trace.jsonl") as s:
        endpoint = s.rig.serial_endpoints["srf02"]
        inner, calls = endpoint.host_write, []

        def late(data, t_ns=None):
            calls.append(len(data))
            if len(calls) == 1:
                time.sleep(LATE_NS / 1e9)
            return inner(data, t_ns)

        endpoint.host_write = late
        driver = SRF02SerialDriver(s.ports.srf02, s.clock)
        before = s.clock.now_ns()
        cm = driver.range_cm()
    events = read_trace(tmp_path / "trace.jsonl").events
    writes = [e for e in events if e["kind"] == "serial" and e["port"] == "srf02" and e["dir"] == "host>dev"]
    assert [e["data"] for e in writes] == ["0051", "005e"]
    assert before <= writes[0]["t_ns"] < before + LATE_NS  # when the driver wrote, not when it arrived
    assert writes[1]["t_ns"] - writes[0]["t_ns"] >= srf02.READY_NS  # the driver's whole wait
    assert not [e for e in events if e["kind"] == "ignored" and e["port"] == "srf02"]
    assert 0 < cm < 600


def test_rotating_the_whole_world_and_north_leaves_the_start_anchored_map_unchanged(fig3):
    """The canvas is set by the start (the paper), so turning the world, its magnetic north and
    the tour by 90 degrees gives the same readings, bearings and map, cell for cell; expressed in
    the world the map turns with it. (Rotating the poses in the map frame rotates the arrays by
    np.rot90 exactly: test_mapper_mapping.)"""
    turned = run_scenario(load_scenario("paper-fig3").rotated(1), method="paper")
    assert [s.raw_cm for s in turned.stops] == [s.raw_cm for s in fig3.stops]
    assert [s.bearing_deg for s in turned.stops] == [s.bearing_deg for s in fig3.stops]
    for name in ("occupied", "free"):
        assert np.array_equal(turned.arrays[name], fig3.arrays[name]), name
    # in the map frame the true path is the same as well
    assert turned.report["pose"]["per_stop"][2]["true"] == fig3.report["pose"]["per_stop"][2]["true"]


def test_polling_the_mouse_too_slowly_overflows_and_the_rule_sees_it(tmp_path):
    """The 4 ms poll is what keeps the deltas from overflowing: at 100 ms (12.6k counts/s at
    20 cm/s is 1260 counts a poll, ten times what a report holds) they do, the conformance
    rule flags it, and the path data is lost, as on the part (OVF: counts beyond the 8-bit
    buffer are gone): dead reckoning comes up far short of the 100 cm driven."""
    # docs/devices/adns3080.md ADNS-DRV-1, ADNS-MOT-4
    res = run_scenario(
        load_scenario("paper-fig3"), max_stops=2, out=tmp_path, acquisition={"mouse_poll_ns": 100_000_000}
    )
    assert res.report["acquisition"]["mouse_overflows"] > 0
    found = check_trace(read_trace(tmp_path / "trace.jsonl").events, ["adns-no-overflow"])
    assert found and all(f.rule == "adns-no-overflow" for f in found)
    e1 = res.est_poses[1]
    assert e1.x_cm < 50.0  # at most 127 counts of every ~1260 a poll reached the host


def test_the_mission_reaches_the_robot_only_through_its_operator_and_reports_through_its_observer():
    """mapper.mission on the session's ports: the calibration asks the operator for N, E, S, W
    (magnetic bearings 0, 90, 180, 270) and the turn back, the tour for one move a stop after
    the first; the observer sees each turn and each sweep, in order."""
    from emulators.session import MissionSession, robot_mounts
    from mapper.mission import MissionConfig, run_mission

    scenario = load_scenario("paper-fig3")
    calls, seen = [], []
    with MissionSession(scenario) as s:
        world_op, trace_obs = s.operator, s.observer

        class Operator:
            stops = world_op.stops

            def start_move(self, t):
                calls.append("move")
                return world_op.start_move(t)

            def start_turn(self, t, bearing_deg):
                calls.append(bearing_deg)
                return world_op.start_turn(t, bearing_deg)

            def start_turn_back(self, t):
                calls.append("back")
                return world_op.start_turn_back(t)

        class Observer:
            def turned(self, label, t0, t1, bearing):
                seen.append(label)
                trace_obs.turned(label, t0, t1, bearing)

            def swept(self, index, t, est, ranges, bearing):
                seen.append(index)
                trace_obs.swept(index, t, est, ranges, bearing)

        res = run_mission(s.ports, s.clock, MissionConfig.build(**robot_mounts(scenario)), Operator(), Observer())
    assert calls == [0.0, 90.0, 180.0, 270.0, "back", "move", "move"]
    assert seen == ["N", "E", "S", "W", "start", 0, 1, 2]
    assert [m.label for m in res.calibration.turns] == ["N", "E", "S", "W", "start"]
    start = scenario.stop_poses()[0]
    assert s.observer.turns[-1]["end"] == tuple(start)  # back where it started, exactly
    assert [tuple(p) for p in s.observer.stop_poses] == [tuple(p) for p in scenario.stop_poses()]
