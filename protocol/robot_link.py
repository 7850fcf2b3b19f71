"""The robot's link protocol between the sonar firmware and the base station (docs/firmware.md).

Base station to robot: ``S`` (sweep now). Robot to base station: ``B`` once after reset; per
sweep a report: ``R``, the sweep number (mod 256), 12 ranges as (high, low) in cm in index
order (position k at k * 30 degrees; 0 = no echo), the SRF02's auto-tune minimum (high, low,
cm), then the sum of all previous bytes of the frame mod 256. Pure codec: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

SWEEP = b"S"
BOOT = b"B"
REPORT = b"R"
POSITIONS = 12
REPORT_LEN = 2 + 2 * POSITIONS + 2 + 1


class ReportError(ValueError):
    """Bytes that are not a report frame; the message says why."""


@dataclass(frozen=True)
class Report:
    sweep: int
    ranges_cm: tuple[int, ...]
    minimum_cm: int


def encode_report(sweep: int, ranges_cm: list[int] | tuple[int, ...], minimum_cm: int) -> bytes:
    if len(ranges_cm) != POSITIONS:
        raise ReportError(f"a report holds {POSITIONS} ranges, got {len(ranges_cm)}")
    body = bytearray(REPORT) + bytes([sweep & 0xFF])
    for value in (*ranges_cm, minimum_cm):
        if not 0 <= value <= 0xFFFF:
            raise ReportError(f"range {value} does not fit two bytes")
        body += value.to_bytes(2, "big")
    return bytes(body) + bytes([sum(body) & 0xFF])


def decode_report(frame: bytes) -> Report:
    if len(frame) != REPORT_LEN or frame[:1] != REPORT:
        raise ReportError(f"a report is {REPORT_LEN} bytes starting with 'R', got {len(frame)}: {frame.hex()}")
    if sum(frame[:-1]) & 0xFF != frame[-1]:
        raise ReportError(f"report checksum 0x{frame[-1]:02x}, the bytes sum to 0x{sum(frame[:-1]) & 0xFF:02x}")
    values = [int.from_bytes(frame[2 + 2 * k : 4 + 2 * k], "big") for k in range(POSITIONS + 1)]
    return Report(frame[1], tuple(values[:POSITIONS]), values[POSITIONS])
