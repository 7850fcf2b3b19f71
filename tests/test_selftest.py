"""`sonarhil selftest` on the emulators (sonarhil/selftest/, docs/selftest.md): every datasheet
check passes on the default (strict) emulators; a bench that sets a decision against the
datasheet fails exactly the checks of the facts it breaks; the checks are collected by pytest."""

from __future__ import annotations

import json

import pytest

import emulators.world.world  # noqa: F401  (before pytester's sys.modules snapshot: numpy imports once)
from emulators.bench import check_bench, resolve
from emulators.config import BenchError, read_toml
from sonarhil.cli import main
from sonarhil.selftest.runner import DEVICES, Outcome, all_checks, bench_text, run_checks
from sonarhil.selftest.targets import EmulatorTarget, HardwareTarget, parse_spi

pytest_plugins = ["pytester"]


def failing(bench=None) -> dict[str, str]:
    outcomes = run_checks(EmulatorTarget(bench), all_checks())
    assert not [k for k, o in outcomes.items() if o.status == "not run"]  # the emulator makes every set-up
    return {k: o.detail for k, o in outcomes.items() if o.status == "fail"}


def test_every_check_passes_on_the_default_emulators():
    assert failing() == {}


def test_the_checks_cover_every_device_and_cite_fact_ids():
    checks = all_checks()
    assert {c.device for c in checks} == set(DEVICES)
    assert len({c.key for c in checks}) == len(checks) == 24
    for c in checks:
        assert c.facts and all(f.split("-")[0] in ("SRF02", "CMPS03", "ADNS", "TIC") for f in c.facts), c.key


def test_an_echo_dependent_busy_time_fails_the_fixed_window_checks():
    """docs/devices/srf02.md SRF02-TIMING-2: the window is fixed at 65 ms; with busy="echo" a
    100 cm target answers after about 7 ms, and the ranger is not busy 10-20 ms in."""
    bad = failing({"srf02": {"busy": "echo"}})
    assert set(bad) == {"srf02/busy_65ms", "srf02/silent_while_ranging", "srf02-i2c/busy_65ms",
                        "srf02-i2c/silent_while_ranging"}  # fmt: skip
    assert "before the 65 ms window ended" in bad["srf02/busy_65ms"]


def test_acknowledging_while_ranging_fails_only_the_i2c_silence_check():
    """SRF02-I2C-4: the part does not acknowledge while ranging; i2c_busy="ack" reads 0xFF."""
    bad = failing({"srf02": {"mode": "i2c", "i2c_busy": "ack"}})
    assert bad == {"srf02-i2c/silent_while_ranging": "acknowledged its address 10 ms into a ranging and read 0xff"}


def test_a_wrong_version_or_window_from_a_bench_shows_in_the_measurements():
    outcomes = run_checks(EmulatorTarget({"srf02": {"version": 9, "busy_ms": 68.0}}), all_checks())
    assert outcomes["srf02/reply_lengths"].detail.startswith("version 9;")
    ready_ms = float(outcomes["srf02-i2c/busy_65ms"].detail.removeprefix("ready after ").removesuffix(" ms"))
    assert 68.0 <= ready_ms <= 69.5  # polled every 1 ms plus each poll's own wire time (about 0.3 ms at 100 kHz)
    bad = failing({"srf02": {"busy_ms": 64.0}})  # 1 ms short of SRF02-TIMING-2
    assert set(bad) == {"srf02/busy_65ms", "srf02-i2c/busy_65ms"}


def test_the_checks_run_under_pytest(pytester):
    result = pytester.runpytest("-p", "no:cacheprovider", "--pyargs", "sonarhil.selftest")
    result.assert_outcomes(passed=24)


def test_a_hardware_target_without_ports_runs_nothing_and_says_which_option():
    outcomes = run_checks(HardwareTarget(), all_checks())
    assert {o.status for o in outcomes.values()} == {"not run"}
    assert outcomes["srf02/units"].detail == "no SRF02 serial port (--port)"
    assert outcomes["cmps03/registers"].detail == "no I2C bus (--i2c-bus N)"
    assert outcomes["adns3080/product_ids"].detail == "no SPI device (--spi /dev/spidevB.C)"
    assert outcomes["tic/safe_start"].detail == "no Tic serial port (--tic-port)"


def test_spi_paths_are_checked():
    assert parse_spi("/dev/spidev1.2") == (1, 2)
    with pytest.raises(ValueError, match="/dev/spidevB.C"):
        parse_spi("/dev/spi0")


def test_the_bench_text_says_what_the_part_did_and_serve_accepts_it():
    ran = {"srf02/busy_65ms": Outcome("pass", ""), "cmps03/registers": Outcome("not run", "")}
    text = bench_text({"srf02.version": 9, "srf02.busy_ns": 7_300_000}, ran, "test")
    bench = resolve(check_bench(read_toml(text, "b.toml", BenchError).data))
    assert bench.options.srf02 == {"busy": "echo", "version": 9, "busy_ns": 7_300_000}
    assert not bench.options.cmps03
    near = bench_text({"srf02.busy_ns": 65_800_000}, ran, "test")  # the datasheet's window: no busy_ms
    assert 'busy = "fixed"' in near and "busy_ms" not in near
    with pytest.raises(ValueError, match="needs an SRF02 check run"):
        bench_text({}, {"cmps03/registers": Outcome("pass", "")}, "test")


def test_the_command_prints_a_table_and_json_and_exits_1_on_a_fail(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("COLUMNS", raising=False)  # pytest-xdist workers get COLUMNS=80: cells would wrap
    assert main(["selftest", "--device", "cmps03"]) == 0
    out = capsys.readouterr().out
    assert "byte and word agree" in out and "emulator: 4 pass, 0 fail, 0 not run" in out
    bench = tmp_path / "echo.toml"
    bench.write_text('[srf02]\nbusy = "echo"\n')
    assert main(["selftest", "--bench", str(bench), "--device", "srf02", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    row = next(r for r in doc["checks"] if r["key"] == "srf02/busy_65ms")
    assert row["emulator"]["status"] == "fail" and row["facts"] == ["SRF02-TIMING-2", "SRF02-CMD-2"]
    assert doc["summary"]["emulator"] == {"pass": 6, "fail": 2, "not run": 0}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--write-bench", "x.toml"], "--write-bench needs a hardware run"),
        # found in review: nothing ran, an empty table, exit 0 (a silent pass)
        (["--no-emulator"], "--no-emulator needs a hardware run"),
        (["--no-emulator", "--json"], "--no-emulator needs a hardware run"),
        (["--i2c-bus", "1000", "--write-bench", "/nonexistent/b.toml"], "--write-bench /nonexistent/b.toml: no such"),
        (["--spi", "/dev/spi"], "--spi must be /dev/spidevB.C"),
        (["--target-cm", "0"], "--target-cm must be a distance above 0 and at most 1000 cm, got 0"),
        (["--i2c-bus", "-1"], "--i2c-bus must be 0..1023"),
        (["--port", "/nonexistent/ttyUSB9"], "--port /nonexistent/ttyUSB9: cannot open:"),
        (["--i2c-bus", "1000"], "--i2c-bus 1000: cannot open: No such file or directory"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(capsys, argv, message):
    assert main(["selftest", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("answer", "confirmed"), [("", True), ("y", True), ("s", False), ("no", False), (None, False)])
def test_the_terminal_prompt_says_the_set_up_and_takes_enter_as_yes(monkeypatch, capsys, answer, confirmed):
    from sonarhil.selftest import targets

    def fake_input() -> str:
        if answer is None:
            raise EOFError
        return answer

    monkeypatch.setattr("builtins.input", fake_input)
    assert targets.ask("turn the compass") is confirmed
    assert "set-up needed: turn the compass" in capsys.readouterr().err


@pytest.mark.parametrize("device", ["adns3080", "cmps03", "tic"])
def test_a_device_the_bench_leaves_out_is_not_run_on_the_emulators_not_failed(device):
    """Found in review: --write-bench writes `[devices] adns3080 = false` for a device whose checks
    did not run (no --spi, or no spidev module), and `selftest --bench` that file then failed the
    four ADNS-3080 checks ("ValueError: no SPI device 'adns3080' on this rig"), exit 1. A device
    the bench does not have has nothing to check: its checks are "not run" and say why."""
    outcomes = run_checks(EmulatorTarget({"devices": {device: False}}), all_checks())
    mine = {k: o for k, o in outcomes.items() if k.split("/")[0] == device}
    assert mine and all(o.status == "not run" for o in mine.values()), mine
    assert all(f"[devices] {device} = false" in o.detail for o in mine.values())
    others = {k: o.status for k, o in outcomes.items() if k.split("/")[0] != device}
    assert set(others.values()) == {"pass"}, others
