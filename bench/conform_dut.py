"""A hobbyist's SRF02 + CMPS03 reader, the program under test of bench/bench_conform.py and of
docs/conform.md's example session: serial SRF02 on TTY (9600 8N2), CMPS03 on I2C-DEV (smbus2),
for SECONDS, printing each reading as a JSON line (docs/conform.md, Readings).

    python3 bench/conform_dut.py TTY I2C-DEV SECONDS [--early]

``--early`` is the bug: it asks for the range 40 ms after the ranging command (the SRF02 is
busy for 65 ms, docs/devices/srf02.md SRF02-TIMING-2), and prints the last value it got.
"""

import json
import sys
import time

import serial
import smbus2

tty, i2c_dev, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
early = "--early" in sys.argv
port = serial.Serial(tty, 9600, stopbits=2, timeout=0.2)
bus = smbus2.SMBus(i2c_dev)
last = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    port.write(bytes([0x00, 0x51]))  # range, result in cm
    time.sleep(0.04 if early else 0.07)
    port.write(bytes([0x00, 0x5E]))  # get range: 2 bytes, high first
    reply = port.read(2)
    if len(reply) == 2:
        last = reply[0] << 8 | reply[1]
    print(json.dumps({"device": "srf02", "value": last, "unit": "cm"}))
    hi, lo = bus.read_i2c_block_data(0x60, 2, 2)  # bearing word, tenths of a degree
    print(json.dumps({"device": "cmps03", "value": (hi << 8 | lo) / 10, "unit": "deg"}))
    time.sleep(0.05)
