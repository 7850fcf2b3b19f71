"""The base station's driver for the robot's link (the sonar firmware's reports over TCP).

With the firmware in the loop (docs/firmware.md) the sweep is the robot's own: the base
station sends ``S`` and gets a report with 12 ranges (position k at k * 30 degrees) and the
SRF02's minimum, in protocol/robot_link.py's frame. ``port`` is anything with pyserial's
``read``/``write``/``timeout`` (a TCP connection to the link device).
"""

from __future__ import annotations

from typing import Any

from protocol.robot_link import BOOT, REPORT_LEN, SWEEP, Report, ReportError, decode_report


class RobotLinkDriver:
    def __init__(self, port: Any, *, sweep_timeout_s: float = 30.0) -> None:
        self.port = port
        self.sweep_timeout_s = sweep_timeout_s
        self.booted = False

    def wait_boot(self) -> None:
        """The firmware's ``B`` (sent once after its reset)."""
        got = self.port.read(1)
        if got != BOOT:
            raise ReportError(f"no boot byte from the robot: expected 'B', got {got!r}")
        self.booted = True

    def sweep(self) -> Report:
        if not self.booted:
            self.wait_boot()
        self.port.write(SWEEP)
        saved, self.port.timeout = self.port.timeout, self.sweep_timeout_s
        try:
            frame = self.port.read(REPORT_LEN)
        finally:
            self.port.timeout = saved
        return decode_report(frame)
