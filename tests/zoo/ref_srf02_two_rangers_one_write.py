# zoo: expect=none bench=serial_two
# Two rangers (addresses 0 and 1) on one bus fired together in one write, then both ranges
# fetched 70 ms later: ranger 0, ranging, drops ranger 1's frame, which was not its own.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
for _ in range(3):
    port.write(bytes([0, 0x51, 1, 0x51]))
    time.sleep(0.07)
    for address in (0, 1):
        port.write(bytes([address, 0x5E]))
        hi, lo = port.read(2)
        print(address, hi << 8 | lo)
    time.sleep(0.02)
