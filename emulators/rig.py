"""The rig: every emulated device, the buses and serial endpoints they sit on, one clock, one trace.

`build_rig(clock, trace, ...)` assembles it. Serial endpoints (`SerialEndpoint`) are what the
pty bridge and the ``sonarhil://`` pyserial URL serve:

- ``"srf02"``: a serial bus of SRF02s (up to 16 addresses, 9600 8N2), address 0 by default;
- ``"tic"``: the Tic stepper controller on its own 9600 8N1 line (optional, see below).

I2C (`rig.i2c_bus`): CMPS03 at 0x60, the Tic at 14, an SRF02 in I2C mode when configured.
SPI (`rig.spi_devices`): ``"adns3080"`` (spidev0.0).

Names (`rig.devices`, `Rig.endpoints` ``device``, fault targets): a device is named by its
part, ``tic``, ``cmps03``, ``adns3080``; an SRF02 (a bus may hold several) is always
``srf02@<address>``, the address written as the datasheet writes it: ``srf02@0`` ..
``srf02@15`` on the serial bus (the same address twice: ``srf02@0#1``), ``srf02@0xe0`` ..
``srf02@0xfe`` (8-bit) in I2C mode. These
are the names the models put in the trace (``device``, ``src``). A device on two buses (the
Tic) keeps one name; the ``bus`` field says which line an endpoint is. Endpoints: the serial
ones by the device they carry (``srf02``: the whole SRF02 bus, ``tic``), the I2C bus ``i2c``,
SPI devices by device (``adns3080``).

Options (``options``: an `emulators.config.RigOptions` or a dict of its fields; every key optional;
checked there, a bad one is a `RigError` naming it):

- ``srf02_addresses``: list of serial addresses on the "srf02" bus (default ``[0]``; the
  same address twice is allowed and gives collisions, as on real hardware; an empty list
  builds no serial SRF02 and no "srf02" endpoint, as for a ranger wired for I2C mode);
- ``srf02_i2c``: 8-bit I2C address(es) of SRF02s in I2C mode (default none);
- ``srf02``: a dict of `SRF02Config` fields for every SRF02 (e.g. ``{"i2c_busy_policy":
  "ack", "busy": "echo"}``; default: the strict defaults);
- ``tic``, ``cmps03``, ``adns3080``: true / false (default true);
- ``cmps03_config``, ``adns3080_config``: dicts of `CMPS03Config` / `ADNS3080Config` fields
  (a scenario's ``[devices.cmps03]`` / ``[devices.adns3080]``; default: the models' defaults);
- ``tic_serial``: also serve the Tic on a serial endpoint "tic" (default True when the Tic is on);
- ``drop_errors``: drop characters the device UART received with errors instead of
  delivering them flagged (default False, see emulators.buses.serial_line);
- ``faults``: ``{target: fault plan}`` wrapping serial endpoints / I2C devices in fault
  injectors (see emulators.faults; the wrappers are in ``rig.faults``).

``sources`` dict: ``range`` (a RangeSource, default FixedTarget(target_cm)),
``range_factory`` (callable(shaft) -> RangeSource, e.g. World.range_source), ``heading``,
``motion``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from emulators import config
from emulators.buses.i2c import I2CBus
from emulators.buses.serial_bus import SerialBus
from emulators.buses.serial_line import SRF02_LINE, TIC_LINE, SerialLine
from emulators.clock import Clock
from emulators.config import RigError, RigOptions
from emulators.devices.adns3080 import ADNS3080, ADNS3080Config
from emulators.devices.cmps03 import CMPS03, CMPS03Config
from emulators.devices.sources import ConstantVelocity, FixedHeading, FixedTarget
from emulators.devices.srf02 import SRF02I2C, SRF02Config, SRF02Serial
from emulators.devices.tic import TicController, TicI2C, TicSerial
from emulators.ports.serial_port import SerialEndpoint
from emulators.trace import Trace

KNOWN_OPTIONS = set(RigOptions.__struct_fields__)
__all__ = ["KNOWN_OPTIONS", "Rig", "RigError", "RigOptions", "build_rig", "rig_options"]


@dataclass
class Rig:
    clock: Clock
    trace: Trace | None
    serial_endpoints: dict[str, SerialEndpoint] = field(default_factory=dict)
    i2c_bus: I2CBus | None = None
    spi_devices: dict[str, Any] = field(default_factory=dict)
    devices: dict[str, Any] = field(default_factory=dict)
    description: dict[str, Any] = field(default_factory=dict)
    faults: dict[str, Any] = field(default_factory=dict)

    def endpoints(self) -> list[dict[str, Any]]:
        """One description dict per endpoint (what `sonarhil serve` prints, plus a path)."""
        out: list[dict[str, Any]] = []
        for name, ep in self.serial_endpoints.items():
            out.append(
                {
                    "device": ep.description.get("device", name),
                    "bus": "serial",
                    "endpoint": name,
                    "line": ep.line.device.describe(),
                    "addresses": ep.description.get("addresses", []),
                }
            )
        if self.i2c_bus is not None and self.i2c_bus.devices:
            for addr, dev in sorted(self.i2c_bus.devices.items()):
                out.append(
                    {"device": _device_name(self.devices, dev), "bus": "i2c", "endpoint": "i2c", "addresses": [addr]}
                )
        for name in self.spi_devices:
            out.append({"device": name, "bus": "spi", "endpoint": name, "addresses": []})
        return out

    def attach_trace(self, trace: Trace | None) -> None:
        """Point every port at ``trace`` (for a trace whose header needs the built rig)."""
        self.trace = trace
        for ep in self.serial_endpoints.values():
            ep.trace = ep.line.trace = trace
        if self.i2c_bus is not None:
            self.i2c_bus.trace = trace

    def close(self) -> None:
        for ep in self.serial_endpoints.values():
            ep.close()


def _device_name(devices: dict[str, Any], dev: Any) -> str:
    for name, d in devices.items():
        if d is dev or d is getattr(dev, "inner", None) or d is getattr(dev, "controller", None):
            return name
    return type(dev).__name__


def _model_config(model: type, fields: dict[str, Any]) -> Any:
    """``model(**fields)``, a bad field a `RigError` naming the model."""
    try:
        return model(**fields)
    except (TypeError, ValueError) as exc:
        raise RigError(f"{model.__name__} fields: {exc}", path=model.__name__) from None


def rig_options(options: RigOptions | dict[str, Any] | None) -> RigOptions:
    """``options`` as typed `RigOptions` (emulators.config): unknown keys, wrong types and
    out-of-range values are a `RigError` naming the option."""
    if isinstance(options, RigOptions):
        return options
    return config.from_mapping(options if options is not None else {}, "rig options", RigError).convert(RigOptions)


def build_rig(
    clock: Clock,
    trace: Trace | None,
    *,
    target_cm: float = 100.0,
    seed: int = 0,
    sources: dict[str, Any] | None = None,
    options: RigOptions | dict[str, Any] | None = None,
) -> Rig:
    opts = rig_options(options)
    if isinstance(target_cm, bool) or not isinstance(target_cm, (int, float)) or not 0 <= target_cm < math.inf:
        raise RigError(f"must be a finite distance >= 0, got {target_cm!r}", path="target_cm")
    sources = dict(sources or {})
    rig = Rig(clock, trace)
    drop = opts.drop_errors

    # --- stepper first: its shaft turns the sonar -----------------------------------------
    shaft = None
    if opts.tic:
        controller = TicController(seed=seed)
        rig.devices["tic"] = controller
        shaft = controller

    range_source = sources.get("range")
    if range_source is None and sources.get("range_factory") is not None:
        range_source = sources["range_factory"](shaft)
    if range_source is None:
        range_source = FixedTarget(target_cm)

    # --- SRF02 serial bus ----------------------------------------------------------------
    try:
        srf_config = SRF02Config(**opts.srf02)
    except (TypeError, ValueError) as exc:
        raise RigError(f"SRF02Config fields: {exc}", path="srf02") from None
    addresses = list(opts.srf02_addresses)
    if addresses:
        bus = SerialBus()
        for i, addr in enumerate(addresses):
            model = SRF02Serial(addr, range_source, seed=seed + i, config=srf_config)
            name = f"srf02@{addr}" if f"srf02@{addr}" not in bus.members else f"srf02@{addr}#{i}"
            bus.attach(name, model)
            rig.devices[name] = model
        line = SerialLine(SRF02_LINE, trace=trace, port="srf02", drop_errors=drop)
        rig.serial_endpoints["srf02"] = SerialEndpoint(
            "srf02", bus, line, clock, trace, description={"device": "srf02", "addresses": addresses}
        )

    # --- Tic: I2C at 14 and (by default) its own serial line ------------------------------
    rig.i2c_bus = I2CBus(trace, port="i2c")
    if "tic" in rig.devices:
        controller = rig.devices["tic"]
        rig.i2c_bus.attach(14, TicI2C(controller, address7=14))  # both front ends are "tic"
        if opts.tic_serial:
            tic_serial = TicSerial(controller, device_number=14)
            rig.serial_endpoints["tic"] = SerialEndpoint(
                "tic",
                tic_serial,
                SerialLine(TIC_LINE, trace=trace, port="tic", drop_errors=drop),
                clock,
                trace,
                description={"device": "tic", "addresses": [14]},
            )

    # --- CMPS03 compass on I2C 0x60 --------------------------------------------------------
    if opts.cmps03:
        compass = CMPS03(
            sources.get("heading") or FixedHeading(), seed=seed, config=_model_config(CMPS03Config, opts.cmps03_config)
        )
        rig.devices["cmps03"] = compass
        compass.attach(rig.i2c_bus)  # follows a Rev 14 address change on the bus

    # --- SRF02(s) in I2C mode --------------------------------------------------------------
    i2c_srf = [opts.srf02_i2c] if isinstance(opts.srf02_i2c, int) else list(opts.srf02_i2c)
    if i2c_srf:
        for i, addr8 in enumerate(i2c_srf):
            dev = SRF02I2C(addr8, range_source, seed=seed + 100 + i, config=srf_config)
            rig.devices[dev.name] = dev  # srf02@0xe0
            dev.attach(rig.i2c_bus)  # follows an address change on the bus

    # --- ADNS-3080 on SPI ----------------------------------------------------------------
    if opts.adns3080:
        mouse = ADNS3080(
            sources.get("motion") or ConstantVelocity(),
            seed=seed,
            config=_model_config(ADNS3080Config, opts.adns3080_config),
        )
        rig.devices["adns3080"] = mouse
        rig.spi_devices["adns3080"] = mouse

    if opts.faults:  # emulators.faults only when asked for: a plain run never imports it
        from emulators.faults import apply_to_rig

        rig.faults = apply_to_rig(rig, opts.faults)
    rig.description = {
        "serial": {n: {"line": ep.line.device.describe(), **ep.description} for n, ep in rig.serial_endpoints.items()},
        "i2c": [f"{a:#04x}" for a in rig.i2c_bus.addresses()],
        "spi": list(rig.spi_devices),
        "target_cm": target_cm,
        "seed": seed,
    }
    if rig.faults:
        rig.description["faults"] = {name: w.plan.as_dict() for name, w in rig.faults.items()}
    return rig
