"""Bench files: what the rig would refuse is refused when the file is read, naming the file, the
line and the field (a misspelled fault target, a fault the device's bus cannot carry, an option
that nothing in the chosen mode reads)."""

from __future__ import annotations

import pytest

from emulators.bench import load_bench
from emulators.config import BenchError


@pytest.mark.parametrize(
    "text, where, why",
    [
        ("seed = 1\n\n[faults.nosuch]\ndrop = 0.1\n", ":3: faults.nosuch:", "no such serial endpoint or I2C device"),
        # in I2C mode the ranger is srf02@0xe0 on the I2C bus: there is no serial "srf02" endpoint
        ('[srf02]\nmode = "i2c"\n\n[faults.srf02]\ndrop = 0.05\n', ":4: faults.srf02:", "'srf02@0xe0'"),
        # drop is a serial fault; the I2C ranger takes nak/busy/corrupt
        ('[srf02]\nmode = "i2c"\n\n[faults."srf02@0xe0"]\nnoise = 0.05\n', ':4: faults."srf02@0xe0":', "do not apply"),
        ('[srf02]\ni2c_busy = "ack"\n', ":2: srf02.i2c_busy:", "i2c mode only"),
    ],
)
def test_refused_when_read_with_file_line_and_field(tmp_path, text, where, why):
    path = tmp_path / "bench.toml"
    path.write_text(text)
    with pytest.raises(BenchError) as err:
        load_bench(path)
    assert f"{path}{where}" in str(err.value) and why in str(err.value)


def test_the_same_faults_on_targets_the_bench_builds_are_accepted(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text('[srf02]\nmode = "i2c"\ni2c_busy = "ack"\n\n[faults."srf02@0xe0"]\nnak = 0.05\n')
    assert set(load_bench(path).faults) == {"srf02@0xe0"}


def test_two_i2c_rangers_at_one_address_are_refused_with_the_line(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text('[srf02]\nmode = "i2c"\naddresses = [0xE0, 0xE0]\n')
    with pytest.raises(BenchError, match=r"bench.toml:3: srf02.addresses: two I2C rangers at one address"):
        load_bench(path)


def test_served_rigs_stream_their_trace_and_keep_no_events_in_memory(tmp_path):
    """serve and exec run as long as their user wants: their trace goes to the file only."""
    from emulators.bench import resolve
    from emulators.served import ServedRig

    path = tmp_path / "t.jsonl"
    with ServedRig(resolve({}), {"command": "exec"}, trace_path=path) as served:
        assert served.trace.events is None
    assert path.read_text().startswith('{"format":"sonarhil-trace"')
