"""The default run with the compass calibration skipped scores below the calibrated thresholds.

This keeps tests/test_mapper_run_arena.py honest: its thresholds (calibrated figures less a
margin) must be ones that an uncalibrated compass misses, or breaking the calibration would pass.
A separate module so that each file's arena run stays within the per-file time budget.
"""

from __future__ import annotations

import pytest

from emulators.session import DEFAULT_SCENARIO
from emulators.world.scenario import load_scenario
from mission_support import run_scenario
from test_mapper_run_arena import PAPER_THRESHOLDS, POSE_MAX_CM, PRE_GLOSSY_MAX_CM, THRESHOLDS, paper_accuracy, score


@pytest.fixture(scope="module")
def uncalibrated(tmp_path_factory):
    return run_scenario(
        load_scenario(DEFAULT_SCENARIO), out=tmp_path_factory.mktemp("uncal"), calibrate=False, localization="paper"
    )


def test_the_report_says_the_compass_was_not_calibrated(uncalibrated):
    c = uncalibrated.report["compass"]
    assert c["calibrated"] is False and c["calibration_run"] is False


def test_without_calibration_every_map_score_misses_its_threshold(uncalibrated):
    r = uncalibrated.report
    missed = {key: score(r, key) for key, least in THRESHOLDS.items() if score(r, key) < least}
    assert set(missed) == set(THRESHOLDS), {k: (score(r, k), THRESHOLDS[k]) for k in THRESHOLDS}
    paper = paper_accuracy(uncalibrated)
    assert all(score(paper, k) < least for k, least in PAPER_THRESHOLDS.items()), paper["free"]


def test_without_calibration_dead_reckoning_misses_its_bounds(uncalibrated):
    per = uncalibrated.report["pose"]["per_stop"]
    glossy = min(uncalibrated.report["acquisition"]["moves_with_low_squal"])
    assert max(p["err_cm"] for p in per[:glossy]) > PRE_GLOSSY_MAX_CM
    assert uncalibrated.report["pose"]["max_err_cm"] > POSE_MAX_CM
