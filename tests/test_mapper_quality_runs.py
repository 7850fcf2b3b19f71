"""The fair score on both embedded scenarios, end to end: the default run (grid, corrected
localization) with its quality block and baselines, and the same sweeps mapped again by the
arcs method and localized again by the paper's dead reckoning (the sweeps and moves do not
depend on either, so one mission per scenario serves every comparison).

Thresholds are the issue's targets (sensorless baselines at least 0.3 below the real map; arcs
above grid with true poses), not measured figures; docs/mapper.md has the measured ones.
"""

from __future__ import annotations

import math

import pytest

from emulators.world.scenario import load_scenario
from mapper.quality import quality
from mission_support import quality_truth, relocalize, remap, run_scenario

SENSORLESS = ("empty", "all_free", "stop_discs")


@pytest.fixture(scope="module", params=["arena", "paper-fig3"])
def run(request):
    r = run_scenario(load_scenario(request.param))
    r.qt = quality_truth(r)
    return r


def score(run, method, poses):
    b = remap(run, method, poses)
    return quality(run.qt, b.occupied(), b.free())["score"]


def test_the_report_carries_the_score_its_baselines_and_the_true_pose_block(run):
    r = run.report
    assert r["localization"] == "corrected" and r["method"] == "grid"
    for block in (r["quality"], r["with_true_poses"]["quality"]):
        assert 0.0 <= block["score"] <= 1.0
        assert set(block["baselines"]) == set(SENSORLESS) | {"shoebox"}
        for part in ("wall_accuracy", "wall_completeness"):
            assert {"mean_cm", "p90_cm", "within_5cm", "within_10cm"} <= set(block[part])
    # the report's figure is the one its own map gives against the same truth
    assert r["quality"]["score"] == pytest.approx(quality(run.qt, run.builder.occupied(), run.builder.free())["score"])
    assert "precision" in r["walls"] and "iou" in r["free"]  # the old figures stay, secondary


@pytest.mark.parametrize("method", ["grid", "arcs"])
def test_every_sensorless_baseline_scores_at_least_0_3_below_the_real_map(run, method):
    q = run.report["quality"]
    real = score(run, method, run.est_poses)
    worst = max(q["baselines"][k]["score"] for k in SENSORLESS)
    assert real - worst >= 0.3, (method, real, {k: q["baselines"][k]["score"] for k in SENSORLESS})


def test_arcs_beats_grid_with_true_poses(run):
    true = run.evaluation.true_poses
    grid, arcs = score(run, "grid", true), score(run, "arcs", true)
    assert grid == pytest.approx(run.report["with_true_poses"]["quality"]["score"])
    assert arcs > grid + 0.02, (arcs, grid)


def test_the_corrected_localization_is_no_worse_than_the_papers_and_much_better_on_the_arena(run):
    """The arena's glossy patch and steel cabinet put the paper's dead reckoning 30+ cm off;
    paper-fig3 has neither, and there both are within a few cm."""
    true = run.evaluation.true_poses
    paper = relocalize(run, "paper")

    def max_err(poses):
        return max(math.hypot(p.x_cm - t.x_cm, p.y_cm - t.y_cm) for p, t in zip(poses, true))

    assert max_err(run.est_poses) <= max_err(paper) + 0.5
    assert max_err(run.est_poses) < 6.0
    s_corr, s_paper = score(run, "grid", run.est_poses), score(run, "grid", paper)
    if run.report["scenario"] == "arena":
        assert max_err(paper) > 25.0 and s_corr > s_paper + 0.2, (s_corr, s_paper)
    else:
        assert s_corr > s_paper - 0.03
