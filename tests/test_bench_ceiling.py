"""bench/bench_ceiling.py measures the run it says it measures.

A shortened default run (the embedded arena, seed 0, the compass calibration and three stops)
is recorded through the CLI with the mapper's ports, clock, operator and observer behind
recorders (bench/ceiling_record.py). The recorders must not change the run (the trace is the
plain run's, byte for byte, and so are the outputs); the checked replay must make the recorded
calls and the fast replay, which checks nothing, must write the same map and report; a tape
with one call dropped, one argument changed or one entry too many must be caught.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sonarhil.cli import main as cli_main
from tests.examples_budget import examples

BENCH = Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_ceiling  # noqa: E402
import ceiling_record  # noqa: E402
import ceiling_replay  # noqa: E402
import ceiling_tape  # noqa: E402

RUN_ARGS = ["--stops", "3"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(tape dir, the recorded run's outputs, a plain run's outputs)."""
    d = tmp_path_factory.mktemp("ceiling")
    assert ceiling_record.record(d / "tape", d / "recorded", RUN_ARGS) == 0
    assert cli_main(["run", "--out", str(d / "plain"), "--no-progress", *RUN_ARGS]) == 0
    return d / "tape", d / "recorded", d / "plain"


def _mutant(tape_dir: Path, to: Path, change) -> Path:
    """A copy of the tape dir with tape.json's entries changed by ``change(entries)``."""
    to.mkdir()
    for name in ("run.json", "streams.json"):
        (to / name).write_bytes((tape_dir / name).read_bytes())
    entries = json.loads((tape_dir / "tape.json").read_text())
    change(entries)
    (to / "tape.json").write_text(json.dumps(entries))
    return to


def test_the_recorders_leave_the_run_as_it_is(recorded):
    _tape, rec, plain = recorded
    assert (rec / "trace.jsonl").read_bytes() == (plain / "trace.jsonl").read_bytes()
    assert bench_ceiling.same_outputs(rec, plain) is None


def test_the_tape_holds_every_kind_of_request_the_mapper_makes(recorded):
    tape_dir, _rec, _plain = recorded
    seen = {(o, k, n) for o, k, n, _a, _r in json.loads((tape_dir / "tape.json").read_text())}
    for want in [
        ("spi", "call", "xfer2"),  # ADNS-3080 Motion_Burst
        ("spi", "set", "mode"),
        ("tic", "call", "write"),
        ("tic", "get", "in_waiting"),
        ("srf02", "call", "read"),
        ("smbus", "call", "read_i2c_block_data"),  # CMPS03 bearing
        ("smbus", "call", "write_byte_data"),  # CMPS03 calibration (255 to register 15)
        ("clock", "call", "now_ns"),
        ("clock", "call", "sleep_ns"),
        ("operator", "call", "start_move"),
        ("operator", "call", "start_turn"),
        ("observer", "call", "swept"),
    ]:
        assert want in seen


@pytest.mark.parametrize("verify", [True, False], ids=["checked", "fast"])
def test_a_replay_is_the_recorded_run(recorded, tmp_path, verify):
    tape_dir, rec, _plain = recorded
    stamps = ceiling_replay.replay(tape_dir, tmp_path, verify=verify)
    assert bench_ceiling.same_outputs(rec, tmp_path) is None
    assert stamps["start"] <= stamps["imported"] <= stamps["loaded"] <= stamps["mission"] <= stamps["written"]
    assert 0 < stamps["integrate_s"] < stamps["mission"] - stamps["loaded"]


def _drop_an_xfer(entries):
    i = max(i for i, e in enumerate(entries) if e[:3] == ["spi", "call", "xfer2"]) // 2
    del entries[i]


def _change_a_sleep(entries):
    i = next(i for i, e in enumerate(entries) if e[:3] == ["clock", "call", "sleep_ns"])
    entries[i][3][0][0] += 1


def _one_more(entries):
    entries.append(list(entries[-1]))


@pytest.mark.parametrize("change", [_drop_an_xfer, _change_a_sleep, _one_more], ids=lambda f: f.__name__)
def test_the_checked_replay_catches_a_different_run(recorded, tmp_path, change):
    tape_dir, _rec, _plain = recorded
    mutant = _mutant(tape_dir, tmp_path / "tape", change)
    with pytest.raises(ceiling_tape.Divergence):
        ceiling_replay.replay(mutant, tmp_path / "out", verify=True)


def test_the_outputs_check_sees_a_different_run(recorded, tmp_path, monkeypatch):
    """The fast replay checks nothing, so the bench compares its outputs: the compass's
    readings handed out in the reverse order must give another report."""
    tape_dir, rec, _plain = recorded
    streams, arity = ceiling_tape.load_streams(tape_dir / "streams.json")
    streams["smbus"]["call"]["read_i2c_block_data"].reverse()
    objects = ceiling_tape.fast_objects(streams, arity)
    monkeypatch.setattr(ceiling_replay, "fast_objects", lambda *_a: objects)
    ceiling_replay.replay(tape_dir, tmp_path, verify=False)
    assert bench_ceiling.same_outputs(rec, tmp_path) == "report.json"


def test_the_replay_process_imports_no_emulation(recorded, tmp_path):
    """The script's own check (it exits 1 if the emulators, the CLI or pyserial were imported)."""
    import subprocess

    tape_dir, _rec, _plain = recorded
    cmd = [sys.executable, str(BENCH / "ceiling_replay.py"), str(tape_dir), str(tmp_path / "out")]
    phases = tmp_path / "phases.json"
    assert subprocess.run([*cmd, "--phases", str(phases)], check=False).returncode == 0
    assert json.loads(phases.read_text())["modules"] > 0
    mutant = _mutant(tape_dir, tmp_path / "tape", _drop_an_xfer)
    cmd[2] = str(mutant)
    assert subprocess.run([*cmd, "--verify"], check=False, capture_output=True).returncode == 1
    # the same replay in a process that has an emulator module loaded: refused, the module named
    cmd[2] = str(tape_dir)
    preload = (
        "import os, runpy, sys; import emulators.clock; sys.argv = sys.argv[1:]; "
        "sys.path.insert(0, os.path.dirname(sys.argv[0])); runpy.run_path(sys.argv[0], run_name='__main__')"
    )
    loaded = subprocess.run([sys.executable, "-c", preload, *cmd[1:]], check=False, capture_output=True, text=True)
    assert loaded.returncode == 1 and "emulators.clock" in loaded.stderr


values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text() | st.binary(),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.lists(inner, max_size=4).map(tuple)
        | st.binary().map(bytearray)
        | st.dictionaries(st.text(max_size=3), inner, max_size=3)
    ),
    max_leaves=12,
)


def _typed(v):
    """``v`` with every value's type beside it (bytes vs bytearray, tuple vs list, True vs 1)."""
    if isinstance(v, (list, tuple)):
        return (type(v), [_typed(x) for x in v])
    if isinstance(v, dict):
        return (dict, {k: _typed(x) for k, x in v.items()})
    return (type(v), v)


@settings(max_examples=examples(200))
@given(values)
def test_a_tape_value_comes_back_equal_and_of_its_type(v):
    back = ceiling_tape.decode(json.loads(json.dumps(ceiling_tape.encode(v))))
    assert _typed(back) == _typed(v)
