"""Conformance rules: each fires on a host that breaks the rule and stays quiet on one that keeps it.

The traces come from real runs of the models through the ports a host uses (pyserial URL,
smbus2-compatible bus, spidev-compatible SPI), plus hand-written events where the rule's
edge matters.
"""

import json
import subprocess
import sys

import pytest
import serial

from conformance.rules import RULES, check_trace
from emulators.clock import VirtualClock
from emulators.devices.sources import ConstantVelocity
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.ports.spidev import VirtualSpiDev
from emulators.rig import build_rig
from emulators.trace import Trace
from mapper.drivers.adns3080 import ADNS3080Driver
from mapper.drivers.srf02 import SRF02I2CDriver, SRF02SerialDriver

MS = 1_000_000


def rules_hit(events, *names):
    return {f.rule for f in check_trace(events, names)}


def serial_rig(name, **port_settings):
    clock, trace = VirtualClock(), Trace()
    rig = build_rig(clock, trace, target_cm=150.0, seed=1, options={"tic": False})
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint(name, rig.serial_endpoints["srf02"])
    settings = dict(baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0.1) | port_settings
    return clock, trace, serial.serial_for_url(f"sonarhil://{name}", **settings)


def test_serial_driver_that_waits_passes_every_serial_rule():
    clock, trace, port = serial_rig("conf-good")
    SRF02SerialDriver(port, clock, 0).range_cm()
    assert rules_hit(trace.events, "srf02-serial-wait", "serial-line-settings", "serial-clean-reception") == set()


def test_asking_for_the_range_too_early_is_found():
    # docs/devices/srf02.md SRF02-TIMING-1
    clock, trace, port = serial_rig("conf-early")
    port.write(bytes([0x00, 0x51]))
    clock.sleep_ns(10 * MS)  # the ranger is still ranging at 10 ms
    port.write(bytes([0x00, 0x5E]))
    port.read(2)
    findings = check_trace(trace.events, ["srf02-serial-wait"])
    assert len(findings) == 1 and "after ranging started" in findings[0].message


def test_wrong_baud_is_found_in_line_and_reception_rules():
    # docs/devices/srf02.md SRF02-SER-1
    clock, trace, port = serial_rig("conf-baud", baudrate=19200)
    port.write(bytes([0x00, 0x51]))
    clock.sleep_ns(80 * MS)
    assert rules_hit(trace.events, "serial-line-settings", "serial-clean-reception") == {
        "serial-line-settings",
        "serial-clean-reception",
    }


def i2c_rig(**srf02):
    clock, trace = VirtualClock(), Trace()
    rig = build_rig(clock, trace, seed=2, options={"tic": False, "srf02_i2c": [0xE0], "srf02": srf02})
    return clock, trace, VirtualSMBus(rig.i2c_bus, clock)


@pytest.mark.parametrize("poll", [True, False])
def test_i2c_driver_passes_whether_it_polls_or_waits(poll):
    clock, trace, bus = i2c_rig()
    SRF02I2CDriver(bus, clock, 0x70, poll=poll).range_cm()
    assert check_trace(trace.events, ["srf02-i2c-wait"]) == []


def test_reading_i2c_range_registers_while_ranging_is_found():
    # docs/devices/srf02.md SRF02-I2C-4, SRF02-I2C-5
    clock, trace, bus = i2c_rig(i2c_busy_policy="ack")  # the option where a busy part ACKs
    bus.write_byte_data(0x70, 0, 0x51)
    assert bus.read_byte_data(0x70, 2) == 0xFF  # busy: the device answers 0xFF, the host took it as data
    assert [f.rule for f in check_trace(trace.events, ["srf02-i2c-wait"])] == ["srf02-i2c-wait"]


def mouse(poll_hz, seconds=0.2):
    clock, trace = VirtualClock(), Trace()
    floor = ConstantVelocity(vx_m_s=0.5, vy_m_s=0.0)  # ~31,500 counts/s at 1600 cpi
    rig = build_rig(clock, trace, seed=3, sources={"motion": floor}, options={"tic": False})
    spi = VirtualSpiDev(rig.spi_devices["adns3080"], clock, trace)
    spi.open(0, 0)
    spi.max_speed_hz = 1_000_000
    drv = ADNS3080Driver(spi, clock)
    drv.check_product()
    drv.set_resolution(1600)
    start = clock.now_ns()
    while clock.now_ns() - start < seconds * 1e9:
        drv.read_motion()
        clock.sleep_ns(int(1e9 / poll_hz))
    return trace.events


def test_mouse_polled_fast_enough_never_overflows():
    assert check_trace(mouse(500), ["adns-no-overflow"]) == []


def test_mouse_polled_too_slowly_overflows_and_is_found():
    # docs/devices/adns3080.md ADNS-DRV-1, ADNS-MOT-1
    findings = check_trace(mouse(25), ["adns-no-overflow"])
    assert len(findings) >= 4  # every 40 ms poll carries ~1260 counts, far over 127


def synthetic(*events):
    return [dict(t_ns=t, port=p, kind=k, **f) for t, p, k, f in events]


def test_line_settings_compare_as_settings_and_garbage_is_a_finding_not_a_crash():
    """Settings are judged on the bytes sent at them (docs/devices/tic.md TIC-LINK-1): a line
    event alone is no finding, a byte at 8N1.5 to a 2-stop-bit receiver is (UART-RX-2: fewer stop
    bits than the receiver's; more are idle line); unreadable settings are a finding, not a crash."""
    events = synthetic(
        (1, "srf02", "line", {"baud": 9600, "bits": 8, "parity": "N", "stop": 2.0, "device": "9600 8N2"}),
        (2, "tic", "line", {"baud": 9600, "bits": 8, "parity": "N", "stop": 1.5, "device": "9600 8N2"}),
        (3, "srf02", "line", {"baud": "fast", "bits": 8, "parity": "N", "stop": 2, "device": "9600 8N2"}),
        (4, "tic", "serial", {"dir": "host>dev", "data": "83"}),
    )
    findings = check_trace(events, ["serial-line-settings"])
    assert [f.t_ns for f in findings] == [3, 4]
    assert "unreadable" in findings[0].message and "8N1.5" in findings[1].message


def test_ping_while_the_shaft_moves_is_found_only_when_it_moved():
    # docs/devices/tic.md TIC-DEC-6
    events = synthetic(
        (1, "srf02", "truth", {"shaft_moving": False, "shaft_deg": 30.0}),
        (2, "srf02", "truth", {"shaft_moving": True, "shaft_deg": 41.5}),
    )
    findings = check_trace(events, ["still-while-ranging"])
    assert [f.t_ns for f in findings] == [2]


def test_split_and_single_transfer_motion_reads_are_both_decoded():
    events = synthetic(
        (1, "spi0.0", "spi", {"tx": "02", "rx": "00"}),
        (2, "spi0.0", "spi", {"tx": "00", "rx": "90"}),  # split read of Motion: MOT|OVF
        (3, "spi0.0", "spi", {"tx": "0200", "rx": "0080"}),  # one transfer: MOT only
        (4, "spi0.0", "spi", {"tx": "8a10", "rx": "0000"}),  # a write is not a read
        (5, "spi0.0", "spi", {"tx": "00", "rx": "ff"}),
    )
    assert [f.t_ns for f in check_trace(events, ["adns-no-overflow"])] == [2]


def test_unknown_rule_names_are_refused():
    with pytest.raises(ValueError, match="unknown rule"):
        check_trace([], ["no-such-rule"])


def test_every_rule_has_a_summary():
    assert all(rule.summary for rule in RULES.values()) and len(RULES) >= 6


def test_check_cli_exit_status_follows_findings(tmp_path):
    good, bad = tmp_path / "good.jsonl", tmp_path / "bad.jsonl"
    for path, wait in ((good, 70), (bad, 5)):
        clock = VirtualClock()
        with Trace(path, seed=0) as trace:
            # the "ack" option: a busy ranger that answers 0xFF, so the early read is data
            rig = build_rig(
                clock, trace, seed=0, options={"tic": False, "srf02_i2c": [0xE0], "srf02": {"i2c_busy_policy": "ack"}}
            )
            bus = VirtualSMBus(rig.i2c_bus, clock)
            bus.write_byte_data(0x70, 0, 0x51)
            clock.sleep_ns(wait * MS)
            bus.read_i2c_block_data(0x70, 2, 2)

    def ok_events(path):
        return len(path.read_text().splitlines()) - 1

    def run(path):
        return subprocess.run(
            [sys.executable, "-m", "sonarhil", "check", str(path), "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )

    ok, found = run(good), run(bad)
    assert ok.returncode == 0 and [json.loads(line) for line in ok.stdout.splitlines()] == [
        {
            "summary": {
                "events": ok_events(good),
                "findings": 0,
                "error": 0,
                "warning": 0,
                "info": 0,
                "rules": {},
                "torn_tail": False,
                "fail_on": "error",
                "failed": False,
            }
        }
    ]
    assert found.returncode == 1 and '"srf02-i2c-wait"' in found.stdout
    missing = subprocess.run(
        [sys.executable, "-m", "sonarhil", "check", str(tmp_path / "nope.jsonl")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert missing.returncode == 2 and "error" in missing.stderr
