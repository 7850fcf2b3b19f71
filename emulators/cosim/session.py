"""A firmware bench: a scenario's world, the SRF02 on the firmware's UART, the bare stepper
turning it, the link device, and the firmware under s51, all on one VirtualClock.

``FirmwareSession(ihx, scenario)`` builds them; ``link`` is the base station's end
(`VirtualTcpPort`, a TCP connection to the link device); ``sweep()`` asks the firmware for
one sweep and returns its 12 ranges (cm, 0 = no echo) in index order (position k at k * 30
degrees), checking the report frame (docs/firmware.md, "Link protocol").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from emulators.clock import VirtualClock
from emulators.cosim.link import LinkDevice, VirtualTcpPort
from emulators.cosim.runner import FirmwareCosim
from emulators.devices.stepper_phases import PhaseStepper, StepperSpec
from emulators.rig import build_rig
from emulators.trace import Trace
from emulators.world.scenario import Scenario
from emulators.world.world import World

POSITIONS = 12
FRAME_LEN = 2 + 2 * POSITIONS + 1


class LinkFrameError(ValueError):
    """The firmware's report frame is not 'R', n, 12 ranges, checksum."""


def parse_report(frame: bytes) -> tuple[int, list[int]]:
    """(sweep number, ranges) from a report frame; LinkFrameError if it is not one."""
    if len(frame) != FRAME_LEN or frame[:1] != b"R":
        raise LinkFrameError(f"report frame must be {FRAME_LEN} bytes starting with 'R', got {frame.hex()}")
    if sum(frame[:-1]) & 0xFF != frame[-1]:
        raise LinkFrameError(f"report frame checksum {frame[-1]:02x} != {sum(frame[:-1]) & 0xFF:02x}")
    return frame[1], [int.from_bytes(frame[2 + 2 * k : 4 + 2 * k], "big") for k in range(POSITIONS)]


class FirmwareSession:
    def __init__(
        self,
        ihx: str | Path,
        scenario: Scenario,
        *,
        seed: int | None = None,
        trace_path: str | Path | None = None,
        header: dict[str, Any] | None = None,
        spec: StepperSpec | None = None,
        keep: bool = True,
    ) -> None:
        self.world = World.from_scenario(scenario, seed)
        self.clock = VirtualClock()
        self.stepper = PhaseStepper(spec)
        self.rig = build_rig(
            self.clock,
            None,
            seed=self.world.seed,
            sources={"range": self.world.range_source(self.stepper)},
            options={"tic": False, "cmps03": False, "adns3080": False},
        )
        rig_header = {
            **(header or {}),
            **self.rig.description,
            "firmware": Path(ihx).name,
            "stepper": {"full_steps_per_rev": self.stepper.spec.full_steps_per_rev, "driver": "ULN2003", "port": "P1"},
            "link": {"pin": "P3.4", "line": "9600 8N1", "rxd": "shared with the SRF02 Tx"},
        }
        self.trace = Trace(trace_path, rig=rig_header, seed=self.world.seed, keep=keep)
        self.rig.attach_trace(self.trace)
        ep = self.rig.serial_endpoints["srf02"]
        self.device = LinkDevice(self.clock, self.trace, ep)
        core = self.rig.devices["srf02@0"].core
        self.cosim = FirmwareCosim(str(ihx), self.clock, self.trace, ep, self.stepper, self.device, ranging=core.busy)
        self.link = VirtualTcpPort(self.device, self.clock, timeout=1.0)

    def boot(self) -> None:
        """Wait for the firmware's 'B' (it sends it after its 100 ms start-up)."""
        got = self.link.read(1)
        if got != b"B":
            raise LinkFrameError(f"firmware did not boot: expected 'B' on the link, got {got!r}")

    def sweep(self, timeout_s: float = 10.0) -> list[int]:
        self.link.write(b"S")
        self.link.timeout = timeout_s
        frame = self.link.read(FRAME_LEN)
        return parse_report(frame)[1]

    def close(self) -> None:
        self.cosim.close()
        self.link.close()
        self.device.close()
        self.rig.close()
        self.trace.close()

    def __enter__(self) -> FirmwareSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
