"""Campaigns on Dask distributed (conformance/fuzz_cluster.py), on a local cluster of two
worker processes: the campaign finds and shrinks a failure there, and the example database
on the scheduler makes a chunk on the other worker replay it first. Kept short: one
cluster for the module."""

from __future__ import annotations

import sys

import cloudpickle
import pytest

from conformance.fuzz import run_chunk
from conformance.fuzz_campaign import run_campaign
from conformance.fuzz_cluster import DaskExampleDatabase, dask_executor
from test_fuzz_campaign import SPACE, ResetLate

# the workers cannot import the tests: send this module's (and the campaign test's) targets by value
cloudpickle.register_pickle_by_value(sys.modules["test_fuzz_campaign"])


@pytest.fixture(scope="module")
def executor():
    with dask_executor(workers=2) as ex:
        yield ex


def test_a_local_cluster_finds_and_shrinks_the_failure(executor, tmp_path):
    assert executor.slots() == 2
    db = DaskExampleDatabase.create(executor.client, "test-find")
    result = run_campaign(ResetLate(), SPACE, executor, tmp_path, runs=400, chunk_runs=50, database=db, seed=3)
    assert result.found is not None
    assert result.found.schedule["srf02"]["schedule"] == [{"fault": "reset", "at": 10}]
    assert result.totals.runs >= 1 and result.totals.failures >= 1


def test_a_failure_found_on_one_worker_is_replayed_first_on_the_other(executor, tmp_path):
    client = executor.client
    first, second = sorted(client.scheduler_info()["workers"])
    db = DaskExampleDatabase.create(client, "test-replay")
    alone = client.submit(run_chunk, ResetLate(), SPACE, 11, 1, str(tmp_path / "a"), workers=[second], pure=False)
    assert alone.result().found is None  # seed 11's one run does not fail by itself
    found = client.submit(run_chunk, ResetLate(), SPACE, 3, 200, str(tmp_path / "b"), database=db, workers=[first])
    assert found.result().found is not None
    again = client.submit(
        run_chunk, ResetLate(), SPACE, 11, 1, str(tmp_path / "c"), database=db, workers=[second], pure=False
    )
    report = again.result()
    assert report.found is not None and report.found.schedule["srf02"]["schedule"] == [{"fault": "reset", "at": 10}]


def test_the_database_keeps_values_per_key(executor):
    DaskExampleDatabase.create(executor.client, "test-kv")

    def exercise():
        db = DaskExampleDatabase("test-kv")
        db.save(b"k", b"\x01")
        db.save(b"k", b"\x01")
        db.save(b"k", b"\x02")
        db.delete(b"k", b"\x01")
        return sorted(db.fetch(b"k")), list(db.fetch(b"other"))

    assert executor.client.submit(exercise).result() == ([b"\x02"], [])
