"""End to end: the default run (embedded arena, grid method) reaches the accuracy in docs/mapper.md.

Thresholds are the figures measured on this scenario and seed with the compass calibrated, less
a stated margin (see THRESHOLDS); they lie above what the same run scores without calibration, so
breaking the calibration fails here. The run is deterministic: a drop below them is a regression.
"""

from __future__ import annotations

import pytest

from conformance.rules import check_trace
from emulators.session import DEFAULT_SCENARIO
from emulators.world.scenario import load_scenario
from emulators.world.world import World, compass_bearing
from mapper.evaluation import accuracy
from mapper.mapping import make_builder
from mapper.mission import SRF02_MAX_CM
from mission_support import run_scenario
from protocol.trace import read_trace


@pytest.fixture(scope="module")
def arena(tmp_path_factory):
    # the paper's open-loop dead reckoning: these figures measure the compass calibration, which the
    # corrected localization (the default now) mostly makes up for; its own tests use this run's sweeps
    return run_scenario(load_scenario(DEFAULT_SCENARIO), out=tmp_path_factory.mktemp("arena"), localization="paper")


def test_the_tours_trace_passes_every_conformance_rule(arena):
    """The mapper's acquisition, as the trace shows it: right line settings, 65 ms waits,
    no ranging while the shaft turns, mouse read before overflow, no device violations."""
    trace = read_trace(arena.out / "trace.jsonl")
    assert len(trace.events) > 10_000 and not trace.torn_tail
    assert check_trace(trace.events) == []


def test_default_run_covers_the_tour(arena):
    r = arena.report
    assert r["scenario"] == "arena" and r["method"] == "grid" and r["stops"] >= 20
    assert r["acquisition"]["readings"] == 12 * r["stops"]
    assert r["acquisition"]["mouse_overflows"] == 0  # polled often enough
    assert r["acquisition"]["moves_with_low_squal"]  # the glossy patch is on the tour


# Measured on this scenario with its seed (1), compass calibrated (grid, 5 cm cells), 2026-12-15:
#   walls precision 0.412, recall 0.338; free IoU 0.833, IoU within the known cells 0.929;
#   dead reckoning before the glossy floor max 3.0 cm, whole tour max 31.9 cm, 13.1 deg.
# With the calibration skipped (test_mapper_run_arena_uncalibrated.py): 0.334, 0.277; 0.781,
#   0.900; 12.9 cm, 40.6 cm, 12.0 deg.
# Margin: each threshold is 5 % below the calibrated figure (2 % for the IoU within the known
# cells, which is near 1), a few cm above the calibrated pose errors; all of them are beyond the
# uncalibrated figures, so a run whose calibration does nothing fails here.
CALIBRATED = {"walls.precision": 0.412, "walls.recall": 0.338, "free.iou": 0.833, "free.iou_known": 0.929}
MARGIN = {"walls.precision": 0.05, "walls.recall": 0.05, "free.iou": 0.05, "free.iou_known": 0.02}
THRESHOLDS = {k: round(v * (1 - MARGIN[k]), 3) for k, v in CALIBRATED.items()}
PRE_GLOSSY_MAX_CM = 5.0  # calibrated 3.0, uncalibrated 12.9
POSE_MAX_CM = 36.0  # calibrated 31.9, uncalibrated 40.6
# with the true poses the compass does not matter: 0.664, 0.630; 0.874, 0.944, same margins
IDEAL = {"walls.precision": 0.63, "walls.recall": 0.60, "free.iou": 0.83, "free.iou_known": 0.925}


def score(report, key):
    part, name = key.split(".")
    return report[part][name]


def test_default_run_accuracy(arena):
    r = arena.report
    for key, least in THRESHOLDS.items():
        assert score(r, key) >= least, (key, score(r, key))
    for key, least in IDEAL.items():
        assert score(r["with_true_poses"], key) >= least, (key, score(r["with_true_poses"], key))


def test_default_run_pose_error(arena):
    per = arena.report["pose"]["per_stop"]
    # before the glossy floor (moves 10, 11) dead reckoning stays within a few cm with the
    # calibrated compass (13 cm without); losing tracking there costs most of the final error
    glossy = min(arena.report["acquisition"]["moves_with_low_squal"])
    assert max(p["err_cm"] for p in per[:glossy]) <= PRE_GLOSSY_MAX_CM
    assert arena.report["pose"]["max_err_cm"] <= POSE_MAX_CM
    assert arena.report["pose"]["max_err_deg"] <= 16.0  # the cabinet's disturbance (measured 13.1)


# The paper's OR map from the same sweeps and poses, measured the same way: free IoU 0.838, within
# the known cells 0.965 (calibration skipped: 0.789, 0.943); the same margins.
PAPER_CALIBRATED = {"free.iou": 0.838, "free.iou_known": 0.965}
PAPER_THRESHOLDS = {k: round(v * (1 - MARGIN[k]), 3) for k, v in PAPER_CALIBRATED.items()}


def paper_accuracy(arena):
    canvas = arena.builder.canvas
    m = make_builder("paper", canvas)
    for stop, pose in zip(arena.stops, arena.est_poses):
        m.integrate(stop.sweep, pose)
    true_world = [tuple(p) for p in _true_world(arena)]
    return accuracy(
        canvas,
        m.occupied(),
        m.free(),
        arena.est_poses,
        true_world,
        load_scenario(DEFAULT_SCENARIO).segments(),
        max_range_cm=SRF02_MAX_CM,
    )


def test_paper_method_on_the_same_sweeps(arena):
    """The paper's OR map from the same sweeps and poses: fewer, sharper wall marks."""
    acc = paper_accuracy(arena)
    assert acc["walls"]["occupied_cells"] <= 12 * len(arena.stops)
    for key, least in PAPER_THRESHOLDS.items():
        assert score(acc, key) >= least, (key, score(acc, key))


def _true_world(arena):
    sc = load_scenario(DEFAULT_SCENARIO)
    return sc.stop_poses()[: len(arena.stops)]


def test_the_compass_is_calibrated_at_the_first_stop_before_the_first_sweep(arena):
    """The CMPS03 notes: level, 255 to register 15 facing N, E, S, W in turn. The trace holds
    the four writes, each made facing its point (the module's own truth notes), all before
    the first sweep; then the robot is back at the start pose."""
    c = arena.report["compass"]
    assert c["calibrated"] is True and c["calibration_run"] is True and c["back_at_start"] is True
    assert [p["point"] for p in c["points"]] == ["N", "E", "S", "W", "start"]
    trace = read_trace(arena.out / "trace.jsonl").events
    first_stop = next(e for e in trace if e["port"] == "world" and e["kind"] == "truth")
    writes = [
        e
        for e in trace
        if e["kind"] == "i2c" and e["addr"] == 0x60 and any(m["op"] == "w" and m["data"] == "0fff" for m in e["msgs"])
    ]
    assert len(writes) == 4 and all(w["t_ns"] < first_stop["t_ns"] for w in writes)
    points = [e for e in trace if e["kind"] == "truth" and "cmps03_cal_point" in e]
    assert [e["cmps03_cal_point"] for e in points] == ["N", "E", "S", "W"]
    for e in points:
        want = {"N": 0.0, "E": 90.0, "S": 180.0, "W": 270.0}[e["cmps03_cal_point"]]
        assert abs((e["true_deg"] - want + 180) % 360 - 180) < 1e-6  # the world faced it exactly
    assert not [e for e in trace if e["kind"] == "violation"]
    assert first_stop["pose"] == list(load_scenario(DEFAULT_SCENARIO).stop_poses()[0])
    # the turns' own dead reckoning: an 8 cm offset mouse swept its arc through a full turn,
    # and the centre stayed put
    assert c["dr_residual_cm"] < 3.0 and abs(c["dr_residual_deg"]) < 2.0
    assert all(p["mouse_overflows"] == 0 for p in c["points"])


def test_the_calibrated_compass_reads_within_the_calibrated_deviation(arena):
    """At every stop outside the cabinet's zone the bearing read is the true magnetic bearing
    plus A sin(...) + noise with A = 0.5 deg after calibration (sigma 0.5: RMS about 0.6 deg;
    uncalibrated, A = 3 deg gives about 2.2)."""
    sc = load_scenario(DEFAULT_SCENARIO)
    world = World.from_scenario(sc)
    errs = []
    for e in read_trace(arena.out / "trace.jsonl").events:
        if e["port"] == "world" and e["kind"] == "truth":
            x, y, h = e["pose"]
            if world.magnetic_offset_at(x, y) == 0.0:
                errs.append((e["bearing"] - compass_bearing(h, sc.north_deg) + 180) % 360 - 180)
    assert len(errs) >= 20
    rms = (sum(d * d for d in errs) / len(errs)) ** 0.5
    assert rms <= 1.0 and max(abs(d) for d in errs) <= 2.5
