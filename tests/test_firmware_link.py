"""The robot-link codec (protocol/robot_link.py) and the base station's driver and sweep hook
(mapper/drivers/robot_link.py, mapper.acquisition), without s51."""

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper.acquisition import Acquisition, AcquisitionConfig
from mapper.drivers.robot_link import RobotLinkDriver
from protocol.robot_link import REPORT_LEN, ReportError, decode_report, encode_report
from tests.examples_budget import examples

ranges = st.lists(st.integers(0, 0xFFFF), min_size=12, max_size=12)


@settings(max_examples=examples(60))
@given(sweep=st.integers(0, 255), values=ranges, minimum=st.integers(0, 0xFFFF))
def test_report_round_trip_and_every_single_byte_change_is_refused_or_read_differently(sweep, values, minimum):
    frame = encode_report(sweep, values, minimum)
    assert len(frame) == REPORT_LEN == 29
    report = decode_report(frame)
    assert (report.sweep, list(report.ranges_cm), report.minimum_cm) == (sweep, values, minimum)
    for i in range(len(frame)):
        bad = bytearray(frame)
        bad[i] ^= 0x01
        with pytest.raises(ReportError):  # a one-bit change breaks the checksum (or the 'R')
            decode_report(bytes(bad))


def test_report_by_hand():
    """'R', sweep 1, 12 ranges high first, minimum 16, the sum mod 256 (docs/firmware.md)."""
    frame = bytes([0x52, 1] + [0, 100] * 12 + [0, 16])
    frame += bytes([sum(frame) & 0xFF])
    report = decode_report(frame)
    assert report.ranges_cm == (100,) * 12 and report.minimum_cm == 16 and report.sweep == 1
    with pytest.raises(ReportError):
        decode_report(frame[:-1])


class FakeLink:
    """A robot that has booted and answers every 'S' with one report."""

    def __init__(self, frames: list[bytes]) -> None:
        self.rx = bytearray(b"B")
        self.frames, self.sent, self.timeout = frames, bytearray(), 1.0

    def write(self, data: bytes) -> int:
        self.sent += data
        if data == b"S":
            self.rx += self.frames.pop(0)
        return len(data)

    def read(self, n: int) -> bytes:
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out


class Clock:
    def now_ns(self) -> int:
        return 0

    def sleep_ns(self, dt_ns: int) -> None:
        pass


class Compass:
    def bearing_deg(self) -> float:
        return 90.0


def test_acquisition_takes_the_robots_sweep_at_k_times_30_degrees():
    values = [100 + k for k in range(12)]
    link = FakeLink([encode_report(0, values, 20)])
    acq = Acquisition(None, None, Compass(), None, Clock(), AcquisitionConfig(), sweeper=RobotLinkDriver(link))
    stop = acq.sweep()
    assert link.sent == b"S"
    assert stop.raw_cm == values and stop.shaft_deg == [30.0 * k for k in range(12)]
    assert stop.sweep.min_cm == 20 and stop.bearing_deg == 90.0


def test_a_robot_that_does_not_boot_is_a_clear_error():
    link = FakeLink([])
    link.rx = bytearray(b"?")
    with pytest.raises(ReportError, match="boot"):
        RobotLinkDriver(link).sweep()


def test_uart_line_from_the_8051s_sfrs():
    """The frame an 8051 UART sends (docs/firmware.md, "The firmware's UART"): mode 3 + TB8 = 1
    is 8N2 (SRF02-SER-1), TB8 = 0 a space bit, mode 1 8N1; Timer 1 mode 2 at 11.0592 MHz with
    TH1 = 0xFD is 9600 baud, SMOD doubles it, 0xFA is 4800."""
    from emulators.cosim.runner import FirmwareLineError, uart_line
    from protocol.uart import LineConfig

    xtal = 11_059_200
    assert uart_line(0xD8, 0x00, 0x21, 0xFD, xtal) == LineConfig(9600, 8, "N", 2)
    assert uart_line(0xD0, 0x00, 0x21, 0xFD, xtal) == LineConfig(9600, 8, "S", 1)
    assert uart_line(0x50, 0x00, 0x21, 0xFD, xtal) == LineConfig(9600, 8, "N", 1)
    assert uart_line(0xD8, 0x80, 0x21, 0xFD, xtal) == LineConfig(19200, 8, "N", 2)
    assert uart_line(0xD8, 0x00, 0x21, 0xFA, xtal) == LineConfig(4800, 8, "N", 2)
    assert uart_line(0x98, 0x00, 0x00, 0x00, xtal).baud == round(xtal / 64)  # mode 2
    with pytest.raises(FirmwareLineError):
        uart_line(0x10, 0x00, 0x21, 0xFD, xtal)  # mode 0: a shift register
    with pytest.raises(FirmwareLineError):
        uart_line(0xD8, 0x00, 0x11, 0xFD, xtal)  # Timer 1 in mode 1: no steady baud


def test_s51_runs_with_the_wake_library_and_watches_its_uart_only_while_a_byte_is_due():
    """emulators/cosim/wake.py is built and preloaded (s51's idle loop wakes on console
    input); ``uart0_check_often`` is on from a delivered byte until watch_rx(False)."""
    from emulators.cosim.ucsim import Ucsim
    from tests.test_firmware import BUILD

    sim = Ucsim(BUILD / "sonar.ihx")
    try:
        assert sim.fast_console
        env = Path(f"/proc/{sim.proc.pid}/environ").read_bytes().split(b"\0")
        assert any(e.startswith(b"LD_PRELOAD=") and b"s51_wake.so" in e for e in env)

        def often() -> str:
            return sim.batch(["expression uart0_check_often"]).split()[-1]

        assert often() == "0"
        sim.receive(b"S")
        assert often() == "1"
        sim.watch_rx(False)
        assert often() == "0"
    finally:
        sim.close()
