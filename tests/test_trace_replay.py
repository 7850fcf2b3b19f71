"""`sonarhil trace replay`: an external program (the mapper's drivers over a pty, /dev/i2c-N and
/dev/spidev through the shim) recorded with `sonarhil exec --trace` and replayed against the
recording reproduces its readings; one extra command fails the replay at the right place; a
program that stops early fails; --against-emulator finds a reply the models would not give."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from emulators.buses.i2c import I2CMsg, I2CNak
from emulators.devices.replay import Recording, ReplayI2CBus, ReplaySerial, ReplayState
from protocol.trace import dumps, read_trace
from sonarhil import cli

HERE = Path(__file__).resolve().parent
PROGRAM = [sys.executable, str(HERE / "replay_program.py"), "{srf02_tty}", "{i2c_bus}"]
SONARHIL = [sys.executable, "-m", "sonarhil"]


def sonarhil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*SONARHIL, *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("replay") / "session.jsonl"
    proc = sonarhil("exec", "--trace", str(path), "--", *PROGRAM)
    assert proc.returncode == 0, proc.stderr
    return path, json.loads(proc.stdout)


def test_replay_reproduces_the_recorded_readings(recorded, tmp_path):
    path, readings = recorded
    again = tmp_path / "replayed.jsonl"
    proc = sonarhil("trace", "replay", str(path), "--trace", str(again), "--", *PROGRAM)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == readings
    assert "all 11 recorded requests matched (srf02 6, i2c 1, spi0.0 4)" in proc.stderr
    # the replayed session's wires carry what the recorded one's did (times: real time, not compared)
    diff = sonarhil("trace", "diff", str(path), str(again), "--bus-only", "--tolerance-us", "10000000")
    assert diff.returncode == 0, diff.stdout


def test_one_extra_command_fails_at_the_right_place(recorded):
    path, _ = recorded
    proc = sonarhil("trace", "replay", str(path), "--", *PROGRAM, "--extra")
    assert proc.returncode == 1
    lines = path.read_text().splitlines()
    ranging = next(n for n, line in enumerate(lines, 1) if '"data":"0051"' in line)
    # requests 1..3 are 00 5d 00 (version, then the address byte of the next frame); the 4th
    # byte should be 0x51 (range cm) and is the extra 0x5d (get version)
    assert (
        f"diverged: srf02: request 4 (trace line {ranging}): the recording has host byte 0x51, "
        "the program sent 0x5d" in proc.stderr
    )


def test_a_program_that_stops_early_fails(recorded):
    path, _ = recorded
    proc = sonarhil("trace", "replay", str(path), "--", "true")
    assert proc.returncode == 1
    assert "the program stopped early: srf02: 0 of 6 requests made" in proc.stderr


def test_against_emulator_same_and_a_changed_reply(recorded, tmp_path):
    path, _ = recorded
    proc = sonarhil("trace", "replay", "--against-emulator", str(path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("equal:")
    # the models' own answers, recorded in virtual time, replay against them to the nanosecond
    virtual = tmp_path / "virtual.jsonl"
    assert sonarhil("trace", "replay", "--against-emulator", "--trace", str(virtual), str(path)).returncode == 0
    proc = sonarhil("trace", "replay", "--against-emulator", "--tolerance-us", "0", str(virtual))
    assert proc.returncode == 0 and "within 0 us" in proc.stdout, proc.stdout
    changed = tmp_path / "changed.jsonl"
    changed.write_text(path.read_text().replace('"dir":"dev>host","data":"0064"', '"dir":"dev>host","data":"0065"'))
    proc = sonarhil("trace", "replay", str(changed), "--against-emulator")
    assert proc.returncode == 1
    assert "on port srf02 (content differs" in proc.stdout and "range -> 101" in proc.stdout


def test_serial_replies_keep_their_recorded_delay():
    events = read_trace(HERE.parent / "traces" / "srf02-serial.jsonl").events
    rec = Recording.from_events(events)
    model = ReplaySerial("srf02", rec.serial["srf02"], ReplayState())
    assert model.receive(1_000, b"\x00") == []
    # the version reply starts as long after the command's stop-bit sample as it did recorded
    (emit,) = model.receive(2_000_000, b"\x5d")
    assert emit.data == b"\x06" and emit.t_ns == 2_000_002
    # a reply due later than a frame time (the send-back after a 0x54 ranging) waits for poll
    steps = [s for s in rec.serial["srf02"]]
    while model.pos < len(steps) - 2:  # up to the send-back command's two bytes
        step = steps[model.pos]
        assert step.host is not None
        model.receive(10_000_000 + model.pos, bytes([step.host]))
    assert model.receive(20_000_000, bytes([steps[model.pos].host])) == []
    assert steps[-1].host is None and steps[-1].delay_ns > 60_000_000
    deadline = model.next_deadline()
    assert deadline == 20_000_000 + steps[-1].delay_ns
    assert model.poll(deadline - 1) == [] and model.poll(deadline)[0].data == steps[-1].reply


def test_i2c_replays_whole_transactions_and_a_recorded_nak():
    head = {"t_ns": 0, "port": "i2c", "kind": "i2c", "addr": 0x60, "ack": True}
    events = [
        {**head, "msgs": [{"addr": 0x60, "op": "w", "data": "02"}, {"addr": 0x60, "op": "r", "data": "04d2"}]},
        {**head, "addr": 0x61, "msgs": [{"addr": 0x61, "op": "w", "nak": True}], "ack": False},
    ]
    state = ReplayState()
    bus = ReplayI2CBus("i2c", Recording.from_events(events).i2c["i2c"], state)
    assert bus.transfer(5, [I2CMsg(0x60, data=b"\x02"), I2CMsg(0x60, read=True, length=2)]) == [b"\x04\xd2"]
    with pytest.raises(I2CNak):
        bus.transfer(6, [I2CMsg(0x61, data=b"\x00")])
    assert state.ok
    with pytest.raises(I2CNak):  # past the end of the recording
        bus.transfer(7, [I2CMsg(0x60, data=b"\x02")])
    assert state.divergences[0].describe().startswith("i2c: request 3: the recording has the end of the recording")


def test_an_unreadable_recording_is_exit_2(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text(dumps({"format": "other"}) + "\n")
    proc = sonarhil("trace", "replay", str(bad), "--", "true")
    assert proc.returncode == 2 and "not a sonarhil-trace header" in proc.stderr


def test_a_tty_placeholder_for_a_port_the_recording_lacks_is_exit_2(capsys):
    """{srf02_tty} against a recording with no SRF02 serial traffic became '' and the program
    died on an empty path with its own traceback (exit 1, "stopped early"); now a one-line
    error before anything starts."""
    i2c_only = str(HERE.parent / "traces" / "srf02-i2c.jsonl")
    assert cli.main(["trace", "replay", i2c_only, "--", "true", "--port={srf02_tty}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "{srf02_tty}: the recording has no serial traffic on port srf02 to serve" in err
    assert err.endswith("(its serial ports: none)")
    assert len(err.splitlines()) == 1


def test_against_emulator_feeds_the_requests_in_time_order_not_file_order(recorded, tmp_path, capsys):
    """A recorder writes each port in time order, not across ports (a run's trace has the Tic's
    first 21 ms before the ADNS-3080's transfers at 0 ms). Fed in file order, the SRF02's
    requests written after the other ports' all came at the clock those had reached: its
    get-range the same instant as its ranging command, unanswered, and the replay failed."""
    path, _ = recorded
    head, *rest = path.read_text().splitlines()
    events = [json.loads(x) for x in rest]
    moved = [e for e in events if e["port"] != "srf02"] + [e for e in events if e["port"] == "srf02"]
    reordered = tmp_path / "reordered.jsonl"
    reordered.write_text("\n".join([head, *map(dumps, moved)]) + "\n")
    assert cli.main(["trace", "replay", str(reordered), "--against-emulator"]) == 0
    assert capsys.readouterr().out.startswith("equal:")
