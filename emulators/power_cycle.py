"""A power glitch on a device: back to its power-up state, mid-transaction (the ``reset`` fault).

The fault injectors (emulators/faults.py) call `power_cycle(model, t_ns)` when a ``reset``
fires. What survives a power cycle is what the part keeps in non-volatile memory; the rest
returns to its power-up value:

- SRF02 (serial or I2C): the ranging in progress is lost (the part is ready at once), the
  last result reads 0 and the auto-tune minimum starts over (docs/devices/srf02.md
  SRF02-TUNE-1); the address (kept in EEPROM) and the serial parser's half-read frame do
  not survive as such: the frame is lost, the address stays; replies not yet sent are lost.
- Tic (either front end): the controller's own power-up (`TicController._power_up` with the
  power-up reset cause: settings back to their defaults, safe start latched, position
  uncertain); a half-received serial command or a pending I2C block read is lost.
- CMPS03: the register pointer and any half-written unlock sequence are lost; the
  calibration is kept (the module stores it).
- ADNS-3080: what its RESET pin does (registers back to their defaults, the delta
  buffers emptied), as an instant glitch: the part answers at once, since a driver cannot
  know it must wait the 500 us after a reset nobody asked for (that wait is not judged).

A model of another kind may offer ``power_up(t_ns)``; one that offers neither is refused
(`TypeError`) rather than silently left alone. The device models know nothing of this:
the knowledge of each part's volatile state is kept here, next to the fault that uses it.
"""

from __future__ import annotations

from typing import Any

from emulators.devices.adns3080 import ADNS3080
from emulators.devices.cmps03 import CMPS03
from emulators.devices.srf02 import SRF02I2C, SRF02Core, SRF02Serial, _AddressChange
from emulators.devices.tic import TicI2C, TicSerial
from protocol import adns3080 as adns
from protocol import srf02 as p
from protocol import tic as tic_p

__all__ = ["power_cycle"]


def _srf02_core(core: SRF02Core) -> None:
    core.busy_until_ns = 0
    core.unit = p.CM
    core._value = 0
    core._pings = 0
    core._fake_start = None
    core._heard = []


def power_cycle(model: Any, t_ns: int) -> list[str]:
    """Power-cycle ``model`` (a serial bus of them, a front end, a bare model) at ``t_ns``;
    returns the names of what was reset."""
    members = getattr(model, "members", None)
    if isinstance(members, dict):  # a SerialBus: the glitch is on the bus's supply
        return [name for inner in members.values() for name in power_cycle(inner, t_ns)]
    if isinstance(model, SRF02Serial):
        _srf02_core(model.core)
        model._parser = p.SerialCommandParser()
        model._change = _AddressChange()
        model._out.clear()
        model._queued.clear()
        return [model.name]
    if isinstance(model, SRF02I2C):
        _srf02_core(model.core)
        model.pointer = 0
        model._change = _AddressChange()
        return [model.name]
    if isinstance(model, (TicSerial, TicI2C)):
        ctl = model.controller
        with ctl._lock:
            ctl._power_up(t_ns, tic_p.RESET_POWER_UP)
        if isinstance(model, TicSerial):
            model.parser = tic_p.SerialCommandParser(crc=model.crc)
        else:
            model._pending = None
        return ["tic"]
    if isinstance(model, CMPS03):
        model.pointer = 0
        model._unlock = []
        return ["cmps03"]
    if isinstance(model, ADNS3080):
        model.reset(t_ns, t_ns + adns.T_RESET_PULSE_NS)
        model._ready_ns = t_ns  # an instant glitch: the fuzz judges the driver, not the reset's timing
        return ["adns3080"]
    power_up = getattr(model, "power_up", None)
    if callable(power_up):
        power_up(t_ns)
        return [type(model).__name__]
    raise TypeError(f"no power-up state known for {type(model).__name__}: cannot inject a reset")
