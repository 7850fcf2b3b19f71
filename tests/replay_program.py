"""An external program for the replay tests: the mapper's drivers over real ports (a pty,
/dev/i2c-N and /dev/spidev through the shim), printing their readings as one JSON line.

    python replay_program.py SRF02_TTY I2C_BUS [--extra]

``--extra`` asks the SRF02 for its version once more before ranging: one extra command,
the change a replay must catch at the right place.
"""

from __future__ import annotations

import json
import sys

import serial
import spidev
from smbus2 import SMBus

from mapper.clock import SystemClock
from mapper.drivers.adns3080 import ADNS3080Driver
from mapper.drivers.cmps03 import CMPS03Driver
from mapper.drivers.srf02 import SRF02SerialDriver


def main(argv: list[str]) -> int:
    tty, bus = argv[0], int(argv[1])
    clock = SystemClock()
    out: dict[str, object] = {}
    with serial.Serial(tty, 9600, stopbits=2, timeout=0.5) as port:
        srf = SRF02SerialDriver(port, clock, 0)
        out["version"] = srf.version()
        if "--extra" in argv:
            srf.version()
        out["range_cm"] = srf.range_cm()
    with SMBus(bus) as smbus:
        out["bearing_word"] = CMPS03Driver(smbus, clock).bearing_word()
    spi = spidev.SpiDev()
    spi.open(0, 0)
    try:
        mouse = ADNS3080Driver(spi, clock)
        out["motion"] = list(mouse.read_motion())
    finally:
        spi.close()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
