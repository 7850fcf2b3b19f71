"""`sonarhil selftest`'s hardware paths, with the served emulators standing in for the parts:
the SRF02 and the Tic on real ptys (--port, --tic-port), the CMPS03, an I2C SRF02 and the
ADNS-3080 on /dev/i2c-1 and /dev/spidev0.0 through the LD_PRELOAD shim (--i2c-bus, --spi): the
same kernel interfaces a real part is reached through, in real time (docs/selftest.md)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from emulators.bench import load_bench, resolve
from shim_support import shim_lib  # noqa: F401  (the fixture)
from sonarhil.testing import ServedDevices

SETUP_CHECKS = {
    "srf02/units",
    "srf02/known_distance",
    "srf02/address_change_round_trip",
    "cmps03/word_range_full_turn",
    "cmps03/update_period",
    "adns3080/motion_latching",
    "adns3080/delta_clearing",
    "tic/motion_to_target",
}


def selftest(served: ServedDevices, *args: str) -> tuple[int, dict]:
    """The command in its own process, as a user runs it on a machine with the parts attached."""
    argv = [sys.executable, "-m", "sonarhil", "selftest", "--no-emulator", "--json", *args]
    proc = subprocess.run(served.expand(argv), env=served.env, capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 1), proc.stderr
    doc = json.loads(proc.stdout)
    if any(row["hardware"]["detail"].startswith("needs: ") for row in doc["checks"]):
        assert "--yes" in doc["notes"][0]  # says how to run them once set up
    return proc.returncode, {row["key"]: row["hardware"] for row in doc["checks"]}


@pytest.mark.usefixtures("shim_lib")
def test_every_port_of_a_served_bench_passes_and_set_ups_are_not_run_without_a_terminal():
    with ServedDevices() as served:
        status, rows = selftest(
            served, "--port", "{srf02_tty}", "--tic-port", "{tic_tty}", "--i2c-bus", "{i2c_bus}", "--spi", "{spi_dev}"
        )
    not_run = {k for k, r in rows.items() if r["status"] == "not run"}
    assert not_run == SETUP_CHECKS | {k for k in rows if k.startswith("srf02-i2c/")}  # a serial-mode bench
    assert rows["cmps03/word_range_full_turn"]["detail"].startswith("needs: turn the compass slowly")
    assert rows["srf02/units"]["detail"] == "needs: a flat target 30..300 cm straight in front of the SRF02"
    assert rows["srf02-i2c/registers"]["detail"] == "no SRF02 answers at 0x70 on the I2C bus"
    failed = {k: r["detail"] for k, r in rows.items() if r["status"] == "fail"}
    assert failed == {} and status == 0
    assert rows["srf02/reply_lengths"]["detail"].startswith("version 6;")
    assert rows["adns3080/product_ids"]["detail"] == "Product_ID 0x17, Inverse 0xe8"


@pytest.mark.usefixtures("shim_lib")
def test_set_ups_confirmed_with_yes_run_and_a_wrong_target_distance_fails():
    """The served target is 100 cm away; told it is 150 cm, the known-distance check fails with
    the measured value (SRF02-RES-1); the units and the address change pass."""
    with ServedDevices() as served:
        status, rows = selftest(served, "--port", "{srf02_tty}", "--device", "srf02", "--yes", "--target-cm", "150")
    assert status == 1
    assert rows["srf02/known_distance"] == {"status": "fail", "detail": "100 cm for a target at 150 cm"}
    assert {k for k, r in rows.items() if r["status"] == "pass"} == {k for k in rows if k != "srf02/known_distance"}


@pytest.mark.usefixtures("shim_lib")
def test_a_part_that_differs_is_written_into_a_bench_that_makes_the_emulator_match(tmp_path):
    """A 'part' (served) with an echo-dependent window, acknowledging while ranging, version 9:
    the hardware run fails SRF02-TIMING-2 and SRF02-I2C-4 and writes those decisions into a
    bench file that serve accepts; the emulators set up from it fail the same checks."""
    part = {"srf02": {"mode": "i2c", "busy": "echo", "i2c_busy": "ack", "version": 9}}
    out = tmp_path / "my-part.toml"
    with ServedDevices(part) as served:
        status, rows = selftest(served, "--i2c-bus", "{i2c_bus}", "--device", "srf02-i2c", "--write-bench", str(out))
    assert status == 1
    assert {k for k, r in rows.items() if r["status"] == "fail"} == {
        "srf02-i2c/busy_65ms",
        "srf02-i2c/silent_while_ranging",
    }
    bench = resolve(load_bench(out))  # what `sonarhil serve --bench` reads
    srf = bench.options.srf02
    assert (srf["version"], srf["busy"], srf["i2c_busy_policy"]) == (9, "echo", "ack")
    assert 5_000_000 <= srf["busy_ns"] <= 20_000_000  # 100 cm: 5.8 ms of flight + 1 ms, seen through the shim
    assert bench.options.srf02_i2c == [0xE0]
    proc = subprocess.run(
        [sys.executable, "-m", "sonarhil", "selftest", "--bench", str(out), "--device", "srf02-i2c", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    emulated = {row["key"]: row["emulator"]["status"] for row in json.loads(proc.stdout)["checks"]}
    assert {k for k, s in emulated.items() if s == "fail"} == {"srf02-i2c/busy_65ms", "srf02-i2c/silent_while_ranging"}


@pytest.mark.usefixtures("shim_lib")
def test_a_set_up_is_asked_for_and_a_no_is_not_run():
    """On a terminal each set-up is asked for in words; declined, the check is not run."""
    from sonarhil.selftest.runner import all_checks, run_checks
    from sonarhil.selftest.targets import HardwareTarget

    asked = []

    def confirm(what: str) -> bool:
        asked.append(what)
        return what.startswith("a flat target")

    wanted = {"srf02/units", "srf02/address_change_round_trip"}
    with ServedDevices() as served:
        target = HardwareTarget(port=served.placeholders["srf02_tty"], confirm=confirm)
        try:
            outcomes = run_checks(target, [c for c in all_checks() if c.key in wanted])
        finally:
            target.close()
    assert asked == [
        "a flat target 30..300 cm straight in front of the SRF02",
        "only this SRF02 on the serial line, at address 0: its stored address goes to 1 and back to 0",
    ]
    assert outcomes["srf02/units"].status == "pass"
    assert outcomes["srf02/address_change_round_trip"].as_dict() == {
        "status": "not run",
        "detail": "skipped by the user: only this SRF02 on the serial line, at address 0: its stored address goes "
        "to 1 and back to 0",
    }
