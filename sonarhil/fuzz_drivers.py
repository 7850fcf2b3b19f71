"""The project's own host drivers under fault schedules, in virtual time.

Used by `sonarhil fuzz` without a command (the self-check) and by the driver state machines
in tests/test_driver_*_faults.py, so both judge the drivers by the same rules. A `Harness`
builds a virtual-time rig whose devices carry a schedule's fault plans, opens one driver
through the ports a program would use (the ``sonarhil://`` pyserial URL, `VirtualSMBus`,
`VirtualSpiDev`), and judges every call (`Harness.call`):

- a returned value is correct (what the device presented: the ranging this very call
  started, the Tic's position, the compass's bearings, the mouse's identity), or wrong only
  when a fault the protocol cannot reveal was injected since the last call that read
  correctly (a fault's effect can outlast its call: a late reply, a device out of step);
  those are the driver's ``undetectable`` kinds, each with its reason in `UNDETECTABLE_WHY`;
- an exception is one the driver documents (``errors``);
- once the faults stop, the driver reads correctly again within a few calls (`recovers`);
- a call ends within ``bound_ns`` of virtual time. The driver's clock raises `Overran`
  (not an `Exception`, so no driver's handler can swallow it) once a call runs past
  10 x its bound, so a driver that would wait forever ends the run instead of hanging it.

This module wires `emulators` to `mapper`, which only the CLI package may do.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import serial

from conformance.fuzz import Outcome
from emulators.clock import VirtualClock
from emulators.devices.adns3080 import ADNS3080Config
from emulators.devices.cmps03 import CMPS03Config
from emulators.devices.sources import ConstantVelocity, FixedHeading, Ping
from emulators.faults import I2C_FAULTS, SERIAL_FAULTS, SPI_FAULTS, FaultSchedule
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.ports.spidev import VirtualSpiDev, cs_line
from emulators.rig import Rig, build_rig
from emulators.trace import Trace
from mapper.drivers.adns3080 import ADNS3080Driver, ADNS3080Error
from mapper.drivers.cmps03 import CMPS03Driver, CMPS03Error
from mapper.drivers.srf02 import SRF02Error, SRF02I2CDriver, SRF02SerialDriver
from mapper.drivers.tic import TicError, TicI2CDriver, TicSerialDriver
from protocol import adns3080 as adns
from protocol import srf02 as p
from protocol import tic as tic_p

MS = 1_000_000
DRIVERS = ("srf02", "srf02-i2c", "tic", "tic-crc", "tic-i2c", "cmps03", "adns3080")
# the device a driver name fuzzes (`sonarhil fuzz --device`), and its fault target in the rig
DEVICE_OF = {"srf02": "srf02", "srf02-i2c": "srf02", "tic": "tic", "tic-crc": "tic", "tic-i2c": "tic"}
DEVICE_OF["cmps03"] = "cmps03"
DEVICE_OF["adns3080"] = "adns3080"
TARGET_OF = {"srf02": "srf02", "srf02-i2c": "srf02@0xe0", "tic": "tic", "tic-crc": "tic", "tic-i2c": "i2c@0x0e"}
TARGET_OF["cmps03"] = "cmps03"
TARGET_OF["adns3080"] = "adns3080"

UNDETECTABLE_WHY = {
    "corrupt": "no checksum on the wire: a flipped bit that keeps the value plausible is data",
    "noise": "a garbled command byte can become another valid command (cm -> inch ranging)",
    "reset": "the part's power-up state is a valid state (range 0 = no echo, Tic position 0)",
    "reopen": "a command lost while the port was closed leaves the last result, which 'get range' returns",
    "drop": "a lost I2C command write leaves the last result in the registers, which reads as valid",
    "duplicate": "a repeated byte can be a plausible value",
    "truncate": "bytes read as 0xFF after a released SDA/MISO can be a plausible value",
    "busy": "a stuck-high MISO reads 0xFF, which some registers may hold",
}


class Overran(BaseException):
    """A driver call ran far past its bound in virtual time: a hang."""


class BoundedClock:
    """The host clock a harness gives its driver: the virtual clock, with a watchdog."""

    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock
        self.deadline_ns: int | None = None

    def now_ns(self) -> int:
        return self.clock.now_ns()

    def sleep_ns(self, ns: int) -> None:
        self.clock.sleep_ns(ns)
        if self.deadline_ns is not None and self.clock.now_ns() > self.deadline_ns:
            raise Overran(f"still waiting at {self.clock.now_ns() / MS:g} ms")


@dataclass
class Stepping:
    """A new distance every ping (so a stale result shows), remembered."""

    pings: list[float] = field(default_factory=list)

    def ping(self, t_ns: int) -> Ping:
        d = 60.0 + 17.0 * (len(self.pings) % 7)
        self.pings.append(d)
        return Ping(d, {"true_cm": d})


@dataclass(frozen=True)
class Verdict:
    ok: bool
    outcome: str  # "correct", "undetectable", an exception's name, or what went wrong
    why: str = ""


_names = itertools.count()


class Harness:
    """One driver on a virtual rig with ``faults`` (a `FaultSchedule.as_dict()` table)."""

    driver_name: str
    errors: tuple[type[BaseException], ...] = ()
    undetectable: frozenset[str] = frozenset()
    # kinds that each alone are caught but together can leave a reply of the right length:
    # a doubled byte and a dropped one in the same reply (a line without a checksum)
    undetectable_together: tuple[frozenset[str], ...] = ()
    bound_ns: int = 0
    ops: tuple[str, ...] = ()
    kinds: tuple[str, ...] = I2C_FAULTS  # what its fault target's bus carries

    @classmethod
    def targets(cls) -> dict[str, tuple[str, ...]]:
        """The fault target this driver's device is in its rig, with its kinds."""
        return {TARGET_OF[cls.driver_name]: cls.kinds}

    def __init__(self, faults: Mapping[str, Any] | None = None, *, seed: int = 0, trace_path: Any = None) -> None:
        self.vclock = VirtualClock()
        self.clock = BoundedClock(self.vclock)
        self.trace = Trace(trace_path, rig={"fuzz": self.driver_name}, seed=seed, keep=True)
        self.rig = self._rig(dict(faults or {}), seed)
        self.rig.attach_trace(self.trace)
        self._seen = 0  # trace events already looked at
        self.suspect: set[str] = set()  # fault kinds injected since the last call that read correctly
        self.calls = 0
        self.outcomes: dict[str, int] = {}
        self._open()

    # -- per driver --------------------------------------------------------------------
    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        raise NotImplementedError

    def _open(self) -> None:
        raise NotImplementedError

    def _run(self, op: str, arg: int) -> Callable[[], bool | None]:
        """Run ``op``; return a check that says whether its result was correct (None: no result)."""
        raise NotImplementedError

    # -- shared ------------------------------------------------------------------------
    @staticmethod
    def _i2c(rig: Rig) -> Any:
        assert rig.i2c_bus is not None  # build_rig always makes one
        return rig.i2c_bus

    def _serial_port(self, endpoint: str, stopbits: int) -> Any:
        name = f"fuzz{next(_names)}-{endpoint}"
        protocol_sonarhil.install()
        protocol_sonarhil.register_endpoint(name, self.rig.serial_endpoints[endpoint])
        self._registered = name
        return serial.serial_for_url(f"sonarhil://{name}", baudrate=9600, stopbits=stopbits, timeout=0.1)

    def _take_injected(self) -> set[str]:
        """Fault kinds injected since the last look; they stay suspect until a correct read."""
        events = self.trace.events or []
        new = {e["fault"] for e in events[self._seen :] if e.get("kind") == "fault" and e.get("injected") is True}
        self._seen = len(events)
        self.suspect |= new
        return new

    @property
    def injected(self) -> int:
        return sum(w.injected for w in self.rig.faults.values())

    def call(self, op: str, arg: int = 0) -> Verdict:
        """Run one driver call and judge it (see the module docstring)."""
        self.calls += 1
        t0 = self.vclock.now_ns()
        self.clock.deadline_ns = t0 + 10 * self.bound_ns
        try:
            check = self._run(op, arg)
            correct = check()
        except self.errors as exc:
            verdict = Verdict(True, type(exc).__name__)
        except Overran as exc:
            verdict = Verdict(False, "hang", f"{op}: {exc} (bound {self.bound_ns / MS:g} ms)")
        except Exception as exc:  # an undocumented exception is a finding
            verdict = Verdict(False, "undocumented exception", f"{op}: {type(exc).__name__}: {exc}")
        else:
            self._take_injected()
            faults = self.suspect
            if correct is None:
                verdict = Verdict(True, "done")
            elif correct:
                verdict = Verdict(True, "correct")
                self.suspect = set()
            elif faults & self.undetectable or any(both <= faults for both in self.undetectable_together):
                verdict = Verdict(True, "undetectable", f"after {sorted(faults)}")
            else:
                since = sorted(faults) or "none"
                why = f"{op}: a wrong value returned as data; faults since the last correct read: {since}"
                verdict = Verdict(False, "silently wrong", why)
        finally:
            self.clock.deadline_ns = None
        self._take_injected()
        took = self.vclock.now_ns() - t0
        if verdict.ok and took > self.bound_ns:
            verdict = Verdict(False, "too slow", f"{op} took {took / MS:g} ms, bound {self.bound_ns / MS:g} ms")
        self.outcomes[verdict.outcome] = self.outcomes.get(verdict.outcome, 0) + 1
        return verdict

    def stop_faults(self) -> None:
        """No fault from now on: the schedule's unfired entries and every rate are dropped."""
        for wrapper in self.rig.faults.values():
            inj = wrapper._inj
            inj.pending.clear()
            inj.plan = dataclasses.replace(inj.plan, rates={})

    def recovers(self, settle_ns: int = 400 * MS, tries: int = 3) -> Verdict:
        """Once the faults stop (and ``settle_ns`` has passed: longer than a delayed reply, a
        busy spell or a closed port at their defaults), every operation reads correctly again within ``tries`` calls:
        a driver must not stay out of step with its device for good."""
        self.stop_faults()
        self.vclock.sleep_ns(settle_ns)
        for op in self.ops:
            tried: list[Verdict] = []
            while len(tried) < tries and (not tried or tried[-1].outcome not in ("correct", "done")):
                tried.append(self.call(op, 1234))
            if tried[-1].outcome not in ("correct", "done"):
                outcomes = ", ".join(v.outcome for v in tried)
                return Verdict(False, "no recovery", f"{op}: {tries} calls after the faults stopped: {outcomes}")
        return Verdict(True, "recovered")

    def close(self) -> None:
        name = getattr(self, "_registered", None)
        if name is not None:
            protocol_sonarhil.unregister_endpoint(name)
        self.rig.close()
        self.trace.close()


class _SRF02(Harness):
    ops: tuple[str, ...] = ("range_cm", "range_inch", "version")
    source: Stepping
    driver: Any
    model: Any

    def _ranging(self, fn: Callable[[], int], unit: str) -> Callable[[], bool]:
        before = len(self.source.pings)
        value = fn()
        if len(self.source.pings) != before + 1:
            return lambda: False  # not this call's ranging
        want = self.source.pings[-1] / (2.54 if unit == p.INCH else 1.0)
        return lambda: abs(value - want) <= 1.5  # the part floors its µs / 58 or / 148 (SRF02-RES-1)

    def _run(self, op: str, arg: int) -> Callable[[], bool | None]:
        if op == "version":
            value = self.driver.version()
            return lambda: value == self.model.config.version
        unit = p.INCH if op == "range_inch" else p.CM
        return self._ranging(getattr(self.driver, op), unit)


class SRF02SerialHarness(_SRF02):
    """`SRF02SerialDriver` at address 0 (docs/faults.md, "What the host drivers make of faults")."""

    driver_name = "srf02"
    kinds = SERIAL_FAULTS
    errors = (SRF02Error,)
    undetectable = frozenset({"corrupt", "noise", "reset", "reopen"})
    undetectable_together = (frozenset({"drop", "duplicate"}),)
    # 70 ms + a reply timeout (100 ms) + the quiet check, after a resync of at most 10 x 100 ms
    # + 70 ms; after an unanswered request, up to two alignment probes of the same cost first
    bound_ns = 3 * (70 * MS + 100 * MS + 3 * MS + 1070 * MS)

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        self.source = Stepping()
        return build_rig(self.vclock, None, seed=seed, sources={"range": self.source}, options={"faults": faults})

    def _open(self) -> None:
        self.model = self.rig.devices["srf02@0"]
        self.driver = SRF02SerialDriver(self._serial_port("srf02", 2), self.clock)


class SRF02I2CHarness(_SRF02):
    """`SRF02I2CDriver(poll=True)` at 0xE0 (docs/faults.md, "What a caller gets")."""

    driver_name = "srf02-i2c"
    errors = (SRF02Error,)
    undetectable = frozenset({"corrupt", "reset", "drop", "duplicate", "truncate"})
    bound_ns = 250 * MS
    ops = ("range_cm", "range_inch")

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        self.source = Stepping()
        options = {"srf02_addresses": [], "srf02_i2c": [0xE0], "faults": faults}
        return build_rig(self.vclock, None, seed=seed, sources={"range": self.source}, options=options)

    def _open(self) -> None:
        self.model = self.rig.devices["srf02@0xe0"]
        self.driver = SRF02I2CDriver(VirtualSMBus(self._i2c(self.rig), self.vclock), self.clock, 0x70, poll=True)


class _Tic(Harness):
    ops = ("set_position", "position", "status")
    errors = (TicError,)
    driver: Any

    def _open(self) -> None:
        self.ctl = self.rig.devices["tic"]

    def _state(self) -> tuple[int, int]:
        t = self.vclock.now_ns()
        return int(self.ctl.operation_state(t)), self.ctl.error_status(t) & 0xFFFF

    def _run(self, op: str, arg: int) -> Callable[[], bool | None]:
        if op == "set_position":
            self.driver.halt_and_set_position(arg)
            return lambda: None  # no value: judged by the reads that follow
        if op == "status":
            # the state before or after the call (an error such as the command timeout can set
            # in while the call waits; the model answers only for the present, so both are
            # taken as they happen); the variable is 16 bits on the wire, the model keeps more
            truths = {self._state()}
            state, _misc, errors = self.driver.status()
            truths.add(self._state())
            return lambda: (state, errors) in truths
        position, velocity = self.driver.position_and_velocity()
        truth = self.ctl.current_position(self.vclock.now_ns())
        return lambda: (position, velocity) == (truth, 0)


class TicSerialHarness(_Tic):
    """`TicSerialDriver` (compact protocol, no CRC) on the Tic's serial line."""

    driver_name = "tic"
    kinds = SERIAL_FAULTS
    undetectable = frozenset({"corrupt", "noise", "reset"})
    # TicSerialDriver(crc=True) catches it (TicSerialCRCHarness)
    undetectable_together: tuple[frozenset[str], ...] = (frozenset({"drop", "duplicate"}),)
    # three tries of: a resync of at most 10 x 100 ms + 100 ms, a 100 ms timeout, the quiet check
    bound_ns = 3 * (1100 * MS + 100 * MS + 3 * MS)

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        return build_rig(self.vclock, None, seed=seed, options={"faults": faults})

    def _open(self) -> None:
        super()._open()
        self.driver = TicSerialDriver(self._serial_port("tic", 1), self.clock)


class TicSerialCRCHarness(TicSerialHarness):
    """`TicSerialDriver(crc=True)` on a Tic with CRC for commands and responses (setting 0x0B):
    what the drop-and-duplicate reply of the plain line cannot show, its CRC-7 does, and a
    garbled command is refused by the Tic, so only a power-up state passes as data."""

    driver_name = "tic-crc"
    undetectable = frozenset({"reset"})
    undetectable_together: tuple[frozenset[str], ...] = ()

    def _open(self) -> None:
        self.ctl = self.rig.devices["tic"]
        self.ctl.config = dataclasses.replace(self.ctl.config, serial_crc=True)
        front: Any = self.rig.serial_endpoints["tic"].model
        front = getattr(front, "inner", front)  # under its fault wrapper
        front.crc = front.crc_responses = True
        front.parser = tic_p.SerialCommandParser(crc=True)
        self.driver = TicSerialDriver(self._serial_port("tic", 1), self.clock, crc=True)


class TicI2CHarness(_Tic):
    """`TicI2CDriver` at address 14."""

    driver_name = "tic-i2c"
    undetectable = frozenset({"corrupt", "reset", "drop", "duplicate", "truncate"})
    bound_ns = 20 * MS

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        return build_rig(self.vclock, None, seed=seed, options={"faults": faults})

    def _open(self) -> None:
        super()._open()
        self.driver = TicI2CDriver(VirtualSMBus(self._i2c(self.rig), self.vclock), self.clock)


class CMPS03Harness(Harness):
    """`CMPS03Driver`: the bearings of a fixed heading, no noise (so one right answer)."""

    driver_name = "cmps03"
    errors = (CMPS03Error,)
    undetectable = frozenset({"corrupt", "duplicate", "truncate", "drop"})
    bound_ns = 20 * MS
    ops = ("bearings", "revision")
    HEADING = 77.3

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        options = {"tic": False, "faults": faults}
        rig = build_rig(self.vclock, None, seed=seed, sources={"heading": FixedHeading(self.HEADING)}, options=options)
        rig.devices["cmps03"].config = CMPS03Config(noise_sigma_deg=0.0)
        return rig

    def _open(self) -> None:
        ref_clock = VirtualClock()
        ref = build_rig(ref_clock, None, sources={"heading": FixedHeading(self.HEADING)}, options={"tic": False})
        ref.devices["cmps03"].config = CMPS03Config(noise_sigma_deg=0.0)
        self.want = CMPS03Driver(VirtualSMBus(self._i2c(ref), ref_clock), ref_clock).bearings()
        self.want_revision = ref.devices["cmps03"].config.revision
        self.driver = CMPS03Driver(VirtualSMBus(self._i2c(self.rig), self.vclock), self.clock)

    def _run(self, op: str, arg: int) -> Callable[[], bool | None]:
        if op == "revision":
            rev = self.driver.revision()
            return lambda: rev == self.want_revision
        got = self.driver.bearings()
        return lambda: got == self.want


class ADNS3080Harness(Harness):
    """`ADNS3080Driver` over `VirtualSpiDev`, the floor still (so every delta is 0), wired as
    the datasheet wants: NCS on a GPIO held across each access, and a part on which NCS high
    aborts an access (docs/devices/adns3080.md ADNS-SPI-3). With spidev's own chip select
    (the emulator's lenient ADNS-DEC-4) a lost transfer leaves the part one byte out of step
    with the driver for good, which no check can see in every case."""

    driver_name = "adns3080"
    kinds = SPI_FAULTS
    errors = (ADNS3080Error,)
    undetectable = frozenset({"corrupt", "duplicate", "truncate", "reset", "drop"})
    bound_ns = 10 * MS
    ops = ("check_product", "read_motion", "burst")

    def _rig(self, faults: dict[str, Any], seed: int) -> Rig:
        options = {"tic": False, "cmps03": False, "faults": faults}
        rig = build_rig(self.vclock, None, seed=seed, sources={"motion": ConstantVelocity(0.0, 0.0)}, options=options)
        rig.devices["adns3080"].config = ADNS3080Config(ncs_aborts=True)
        return rig

    def _open(self) -> None:
        device = self.rig.spi_devices["adns3080"]
        spi = VirtualSpiDev(device, self.vclock, self.trace)
        spi.open(0, 0)
        self.driver = ADNS3080Driver(spi, self.clock, cs=cs_line(device, self.vclock, self.trace))

    def _run(self, op: str, arg: int) -> Callable[[], bool | None]:
        if op == "check_product":
            rev = self.driver.check_product()
            return lambda: rev == adns.REVISION_ID_VALUE
        dx, dy, _squal, overflow = self.driver.read_motion() if op == "read_motion" else self.driver.burst()
        return lambda: (dx, dy, overflow) == (0, 0, False)


HARNESSES: dict[str, type[Harness]] = {
    h.driver_name: h
    for h in (
        SRF02SerialHarness,
        SRF02I2CHarness,
        TicSerialHarness,
        TicSerialCRCHarness,
        TicI2CHarness,
        CMPS03Harness,
        ADNS3080Harness,
    )
}


@dataclass(frozen=True)
class DriverTarget:
    """A fuzz target (conformance/fuzz.py): ``calls`` calls of one driver, the same sequence
    on every run (the driver's operations in turn, a 37 ms pause after every third), so a
    run is decided by its fault schedule alone and a failing one replays exactly."""

    driver: str
    calls: int = 30
    seed: int = 0

    def describe(self) -> dict[str, Any]:
        return {"kind": "driver", "driver": self.driver, "calls": self.calls, "seed": self.seed}

    def __call__(self, schedule: FaultSchedule, run_dir: Path) -> Outcome:
        started = time.monotonic()
        trace_path = run_dir / "trace.jsonl"
        harness = HARNESSES[self.driver](schedule.as_dict(), seed=self.seed, trace_path=trace_path)
        reasons = []
        try:
            for i in range(self.calls):
                op = harness.ops[i % len(harness.ops)]
                verdict = harness.call(op, (i * 7919) % 20001 - 10000)
                if not verdict.ok:
                    reasons.append(f"call {i + 1} ({op}): {verdict.outcome}: {verdict.why}")
                    break
                if i % 3 == 2:
                    harness.vclock.sleep_ns(37 * MS)
            injected = harness.injected
            outcomes = dict(harness.outcomes)
        finally:
            harness.close()
        detail = {"outcomes": outcomes}
        return Outcome(bool(reasons), reasons, injected, time.monotonic() - started, str(trace_path), detail)
