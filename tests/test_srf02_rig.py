"""The SRF02 drivers through the ports real programs use: the sonarhil:// pyserial URL and the
rig's I2C bus, in virtual time."""

import re

import pytest
import serial

from emulators.clock import VirtualClock
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.rig import build_rig
from emulators.trace import Trace
from mapper.drivers.srf02 import SRF02Error, SRF02I2CDriver, SRF02SerialDriver

MS = 1_000_000
OPTIONS = {"tic": False, "cmps03": False, "adns3080": False, "srf02_addresses": [0, 5], "srf02_i2c": [0xE4]}


def _rig(target_cm):
    clock, trace = VirtualClock(), Trace()
    rig = build_rig(clock, trace, target_cm=target_cm, seed=3, options=OPTIONS)
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint("srf02-test", rig.serial_endpoints["srf02"])
    return clock, trace, rig


@pytest.mark.parametrize("send_back", [False, True])
def test_serial_driver_through_the_pyserial_url(send_back):
    clock, trace, rig = _rig(250.0)
    port = serial.serial_for_url(
        "sonarhil://srf02-test", baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0.1
    )
    for address in (0, 5):
        drv = SRF02SerialDriver(port, clock, address, send_back=send_back)
        t0 = clock.now_ns()
        assert abs(drv.range_cm() - 250) <= 2  # 15 us noise is a quarter of a centimetre
        assert clock.now_ns() - t0 <= 80 * MS
        assert drv.version() == 6
    truths = [e for e in trace.events if e["kind"] == "truth"]
    assert {e["device"] for e in truths} == {"srf02@0", "srf02@5"}
    assert all(e["true_cm"] == 250.0 for e in truths)


def test_wrong_line_settings_give_no_valid_range():
    # docs/devices/srf02.md SRF02-SER-1: 9600 8N2
    clock, trace, rig = _rig(250.0)
    port = serial.serial_for_url(
        "sonarhil://srf02-test", baudrate=19200, bytesize=8, parity="N", stopbits=2, timeout=0.1
    )
    with pytest.raises(SRF02Error):
        SRF02SerialDriver(port, clock, 0).range_cm()


def test_i2c_driver_on_the_rig_bus():
    clock, trace, rig = _rig(120.0)
    drv = SRF02I2CDriver(VirtualSMBus(rig.i2c_bus, clock), clock, 0x72)
    assert abs(drv.range_cm() - 120) <= 2
    assert abs(drv.range_us() - 6993) <= 90
    assert any(e["kind"] == "truth" and e["device"] == "srf02@0xe4" for e in trace.events)


def test_i2c_address_change_on_the_rig_bus():
    clock, trace, rig = _rig(120.0)
    drv = SRF02I2CDriver(VirtualSMBus(rig.i2c_bus, clock), clock, 0x72)
    drv.change_address(0xEE)
    assert 0x77 in rig.i2c_bus.addresses() and 0x72 not in rig.i2c_bus.addresses()
    assert abs(drv.range_cm() - 120) <= 2


def _serial_events(trace, direction):
    return [e for e in trace.events if e["kind"] == "serial" and e["dir"] == direction]


def test_serial_send_back_leaves_after_the_fixed_65ms_window_through_the_pyserial_url():
    """SRF02: the listen window is fixed (no range register): an automatic send-back (0x54)
    for a 250 cm target (14.6 ms of flight) leaves only after the whole 65 ms, and a get
    range (0x5E) 10 ms into the ranging, or just before its end, is ignored and traced."""
    clock, trace, rig = _rig(250.0)
    port = serial.serial_for_url("sonarhil://srf02-test", baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0)
    port.write(bytes([0, 0x54]))
    clock.sleep_ns(5 * MS)
    (ping,) = [e for e in trace.events if e["kind"] == "truth"]
    start = ping["t_ns"]
    clock.advance_to(start + 10 * MS)
    port.write(bytes([0, 0x5E]))  # 10 ms in: the part does not listen
    clock.advance_to(start + 62 * MS)
    port.write(bytes([0, 0x5E]))  # arrives at ~64.3 ms: still ranging
    clock.advance_to(start + 65 * MS - 1)
    assert port.read(8) == b"" and not _serial_events(trace, "dev>host")
    ignored = [e for e in trace.events if e["kind"] == "ignored" and e["why"] == "bytes while ranging"]
    assert len(bytes.fromhex("".join(e["data"] for e in ignored))) == 4
    clock.advance_to(start + 70 * MS)
    reply = _serial_events(trace, "dev>host")
    assert reply and reply[0]["t_ns"] >= start + 65 * MS
    value = int.from_bytes(port.read(2), "big")
    assert abs(value - 250) <= 2


@pytest.mark.parametrize("inter_byte_timeout", [None, 0.0005, 0.1])
def test_inter_byte_timeout_does_not_end_a_read_early_as_with_pyserial_on_linux(inter_byte_timeout):
    """pyserial on POSIX opens the port O_NONBLOCK and times reads with select; its
    inter_byte_timeout only sets VMIN/VTIME, which a non-blocking read ignores. So a read(4)
    of a 2-byte reply whose bytes are a frame (1.146 ms) apart returns the 2 bytes at the
    whole timeout, not 0.5 or 100 ms after the last byte: the sonarhil:// port does the same."""
    clock, trace, rig = _rig(250.0)
    port = serial.serial_for_url(
        "sonarhil://srf02-test", baudrate=9600, bytesize=8, parity="N", stopbits=2, timeout=0.2
    )
    port.inter_byte_timeout = inter_byte_timeout
    port.write(bytes([0, 0x54]))
    t0 = clock.now_ns()
    reply = port.read(4)
    assert len(reply) == 2 and abs(int.from_bytes(reply, "big") - 250) <= 2
    assert clock.now_ns() == t0 + 200 * MS


def test_bench_i2c_mode_builds_only_the_i2c_ranger_and_its_busy_policy(tmp_path):
    """SRF02 wired for I2C mode is not on a serial bus: `[srf02] mode = "i2c"` builds only
    the I2C ranger. `i2c_busy` picks the policy while ranging: "nak" (default: the part
    "will not respond to any I2C activity") or "ack" (acknowledge and read 0xFF)."""
    from emulators.bench import BenchError, load_bench, resolve

    for text, policy in (("", "nak"), ('i2c_busy = "nak"\n', "nak"), ('i2c_busy = "ack"\n', "ack")):
        path = tmp_path / "b.toml"
        path.write_text('[srf02]\nmode = "i2c"\naddresses = [0xE0]\n' + text)
        clock = VirtualClock()
        rig = resolve(load_bench(path)).build_rig(clock)
        assert "srf02" not in rig.serial_endpoints
        assert not [n for n in rig.devices if re.fullmatch(r"srf02@\d+", n)]  # no serial ranger
        dev = rig.devices["srf02@0xe0"]
        assert dev.config.i2c_busy_policy == policy and dev.config.busy == "fixed"
        bus = VirtualSMBus(rig.i2c_bus, clock)
        bus.write_byte_data(0x70, 0, 0x51)
        if policy == "nak":
            with pytest.raises(OSError):
                bus.read_byte_data(0x70, 0)
        else:
            assert bus.read_byte_data(0x70, 0) == 0xFF
    path.write_text('[srf02]\nmode = "serial"\nbusy = "echo"\n')
    rig = resolve(load_bench(path)).build_rig(VirtualClock())
    assert rig.devices["srf02@0"].config.busy == "echo" and "srf02" in rig.serial_endpoints
    for bad, field in (
        ('i2c_busy = "ff"\n', "srf02.i2c_busy"),
        ('busy = "soon"\n', "srf02.busy"),
        ("i2c_busy = 1\n", "srf02.i2c_busy"),
    ):
        path.write_text("[srf02]\n" + bad)
        with pytest.raises(BenchError, match=field):
            load_bench(path)


def test_endpoint_and_device_names_follow_one_scheme():
    """<part> for a device, <part>@<address> for one of several (serial address decimal,
    I2C address 8-bit, as the datasheet writes them): the names the models trace."""
    clock, trace = VirtualClock(), Trace()
    rig = build_rig(clock, trace, seed=3, options={"srf02_addresses": [0, 5], "srf02_i2c": [0xE4]})
    eps = {(e["device"], e["bus"], e["endpoint"]) for e in rig.endpoints()}
    assert eps == {
        ("srf02", "serial", "srf02"),
        ("tic", "serial", "tic"),
        ("tic", "i2c", "i2c"),
        ("cmps03", "i2c", "i2c"),
        ("srf02@0xe4", "i2c", "i2c"),
        ("adns3080", "spi", "adns3080"),
    }
    assert set(rig.devices) == {"tic", "srf02@0", "srf02@5", "srf02@0xe4", "cmps03", "adns3080"}
    SRF02I2CDriver(VirtualSMBus(rig.i2c_bus, clock), clock, 0x72).range_cm()
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint("srf02-names", rig.serial_endpoints["srf02"])
    try:
        port = serial.serial_for_url("sonarhil://srf02-names", baudrate=9600, stopbits=2, timeout=0.1)
        SRF02SerialDriver(port, clock, 5).range_cm()
    finally:
        protocol_sonarhil.unregister_endpoint("srf02-names")
    traced = {e["device"] for e in trace.events if e["kind"] == "truth"}
    assert traced == {"srf02@0xe4", "srf02@5"} <= set(rig.devices)
