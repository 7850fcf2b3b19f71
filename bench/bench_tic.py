"""Tic stepper in virtual time: a full 12 x 30 degree sweep through each transport.

Measured (best of 3): `StepperAxis.start()` then twelve `move_to_index` + `wait_settled`
at the Tic's defaults (200 microsteps/s, 400 microsteps/s^2, 1600 microsteps a turn),
polling every 20 ms and sending "reset command timeout" every 250 ms, over
(a) I2C through `VirtualSMBus`, (b) the rig's serial endpoint through the pyserial URL
``sonarhil://tic`` (9600 8N1 line model). Prints virtual seconds, wall seconds, their
ratio, the bytes/transactions used, and the final shaft angle. Also times raw profile
evaluation (`shaft_angle_deg`) calls per second.

    .venv/bin/python bench/bench_tic.py
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import os

import serial

from emulators import fastpath
from emulators.buses.i2c import I2CBus
from emulators.clock import VirtualClock
from emulators.devices.tic import TicController, TicI2C
from emulators.ports import protocol_sonarhil
from emulators.ports.smbus import VirtualSMBus
from emulators.rig import build_rig
from emulators.trace import Trace
from mapper.drivers.tic import StepperAxis, TicI2CDriver, TicSerialDriver
from protocol import tic as P


def sweep(axis: StepperAxis) -> None:
    axis.start()
    for k in range(1, 13):
        axis.move_to_index(k)
        axis.wait_settled(5_000_000_000)


def run_i2c() -> tuple[float, float, int, float]:
    clock, trace = VirtualClock(), Trace(keep=True)
    bus = I2CBus(trace)
    ctl = TicController()
    bus.attach(14, TicI2C(ctl))
    axis = StepperAxis(TicI2CDriver(VirtualSMBus(bus, clock), clock), clock)
    w0 = time.perf_counter()
    sweep(axis)
    wall = time.perf_counter() - w0
    n = sum(1 for e in trace.events if e["kind"] == "i2c")
    return clock.now_ns() / 1e9, wall, n, ctl.shaft_angle_deg(clock.now_ns())


def run_serial() -> tuple[float, float, int, float]:
    clock, trace = VirtualClock(), Trace(keep=True)
    rig = build_rig(clock, trace)
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint("tic", rig.serial_endpoints["tic"])
    port = serial.serial_for_url("sonarhil://tic", baudrate=9600, timeout=0.1)
    axis = StepperAxis(TicSerialDriver(port, clock), clock)
    w0 = time.perf_counter()
    sweep(axis)
    wall = time.perf_counter() - w0
    protocol_sonarhil.unregister_endpoint("tic")
    n = sum(len(e["data"]) // 2 for e in trace.events if e["kind"] == "serial")
    return clock.now_ns() / 1e9, wall, n, rig.devices["tic"].shaft_angle_deg(clock.now_ns())


def run_eval(n: int = 200_000) -> float:
    ctl = TicController()
    ctl.command(0, P.EXIT_SAFE_START)
    ctl.command(0, P.SET_TARGET_POSITION, 1600)
    w0 = time.perf_counter()
    for i in range(n):
        ctl.shaft_angle_deg(i * 40_000)  # within the first 8 s of the move
    return n / (time.perf_counter() - w0)


def run_serial_exact() -> tuple[float, float, int, float]:
    """The serial sweep through the bit-level line model (``SONARHIL_EXACT=1``): the baseline."""
    os.environ[fastpath.EXACT_ENV] = "1"
    try:
        return run_serial()
    finally:
        del os.environ[fastpath.EXACT_ENV]


def main() -> None:
    walls = {}
    for name, fn, unit in (
        ("I2C (VirtualSMBus)", run_i2c, "transactions"),
        ("serial, bit-level line", run_serial_exact, "bytes on the line"),
        ("serial (sonarhil://tic)", run_serial, "bytes on the line"),
    ):
        best = min((fn() for _ in range(3)), key=lambda r: r[1])
        virt, wall, n, angle = best
        walls[name] = wall
        print(
            f"{name:26s} sweep: {virt:7.3f} s virtual, {wall:6.3f} s wall, "
            f"{virt / wall:7.1f}x real time, {n} {unit}, final shaft {angle:.3f} deg"
        )
    print(
        f"serial fast path vs the bit-level line (same run): "
        f"x{walls['serial, bit-level line'] / walls['serial (sonarhil://tic)']:.2f}"
    )
    print(f"shaft_angle_deg evaluations: {max(run_eval() for _ in range(3)):,.0f} per second")


if __name__ == "__main__":
    main()
