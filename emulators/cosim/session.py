"""A firmware bench: a scenario's world, the SRF02 on the firmware's UART, the bare stepper
turning it, the link device, and the firmware under s51, all on one VirtualClock.

``FirmwareSession(ihx, scenario)`` builds them (``faults``: fault plans on the rig's targets,
as a bench's ``[faults.*]``: ``srf02`` is the SRF02's serial line to the 8051); ``link`` is the base station's end
(`VirtualTcpPort`, a TCP connection to the link device); ``sweep()`` asks the firmware for
one sweep and returns its report (protocol/robot_link.py).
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
from protocol.robot_link import BOOT, REPORT_LEN, SWEEP, Report, ReportError, decode_report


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
        devices: bool = False,
        faults: dict[str, Any] | None = None,
    ) -> None:
        self.world = World.from_scenario(scenario, seed)
        self.clock = VirtualClock()
        self.stepper = PhaseStepper(spec)
        self.rig = build_rig(
            self.clock,
            None,
            seed=self.world.seed,
            sources={
                "range": self.world.range_source(self.stepper),
                "heading": self.world.heading_source(),
                "motion": self.world.motion_source(),
            },
            options={"tic": False, "cmps03": devices, "adns3080": devices, "faults": dict(faults or {})},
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
        try:
            self.link = VirtualTcpPort(self.device, self.clock, timeout=1.0)
        except OSError:
            self.cosim.close()  # no s51 left behind
            self.device.close()
            raise

    def boot(self) -> None:
        """Wait for the firmware's 'B' (it sends it after its 100 ms start-up)."""
        got = self.link.read(1)
        if got != BOOT:
            raise ReportError(f"firmware did not boot: expected 'B' on the link, got {got!r}")

    def sweep(self, timeout_s: float = 10.0) -> Report:
        self.link.write(SWEEP)
        self.link.timeout = timeout_s
        return decode_report(self.link.read(REPORT_LEN))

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


class FirmwarePorts:
    """The base station's ports when the robot sweeps by itself: ``robot`` (the TCP link to
    the firmware), ``smbus`` (the CMPS03) and ``spi`` (the ADNS-3080), read as on the robot's
    other controller; no ``srf02`` or ``tic`` (mapper.mission.HostPorts)."""

    srf02 = None
    tic = None

    def __init__(self, robot: VirtualTcpPort, smbus: Any, spi: Any) -> None:
        self.robot, self.smbus, self.spi = robot, smbus, spi


class FirmwareMission(FirmwareSession):
    """A whole mission with the firmware in the loop: `FirmwareSession` plus the CMPS03 and
    the ADNS-3080 sensing the world, the world as operator and the trace as observer, with
    `emulators.session.MissionSession`'s interface (``ports``, ``clock``, ``operator``,
    ``observer``, ``seed``, ``truth()``), so ``sonarhil run --firmware`` runs the same mission."""

    def __init__(self, ihx: str | Path, scenario: Scenario, **kwargs: Any) -> None:
        from emulators.ports.smbus import VirtualSMBus
        from emulators.ports.spidev import VirtualSpiDev
        from emulators.session import TraceObserver, WorldOperator

        if kwargs.pop("realtime", False):
            raise ValueError("--firmware runs in virtual time only (s51 in lockstep): drop --realtime")
        self.scenario = scenario
        super().__init__(ihx, scenario, devices=True, keep=False, **kwargs)
        self.seed = self.world.seed
        spi = VirtualSpiDev(self.rig.spi_devices["adns3080"], self.clock, self.trace, port="spi0.0")
        spi.open(0, 0)
        self.link.timeout = 30.0
        assert self.rig.i2c_bus is not None  # build_rig always makes one
        self.ports = FirmwarePorts(self.link, VirtualSMBus(self.rig.i2c_bus, self.clock), spi)
        self.operator = WorldOperator(self.world)
        self.observer = TraceObserver(self.world, self.trace)

    def truth(self) -> dict[str, Any]:
        from emulators.session import mission_truth

        return mission_truth(self.scenario, self.world, self.observer, self.rig)

    def close(self) -> None:
        self.ports.spi.close()
        self.ports.smbus.close()
        super().close()


def firmware_mission(ihx: str | Path) -> Any:
    """``FirmwareMission`` with its image bound: called like ``MissionSession(scenario, ...)``."""
    if not Path(ihx).is_file():
        raise ValueError(f"--firmware {ihx}: no such file (build it with `make firmware`)")
    return lambda scenario, **kwargs: FirmwareMission(ihx, scenario, **kwargs)
