# zoo: expect=tic-command-timeout
# Moves, then thinks for 1.3 s without a keep-alive before the next target.
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.2)


def cmd32(cmd, value):
    b = value.to_bytes(4, "little", signed=True)
    msbs = sum(((x >> 7) & 1) << i for i, x in enumerate(b))
    return bytes([cmd, msbs] + [x & 0x7F for x in b])


tic.write(bytes([0x83]))
tic.write(cmd32(0xE0, 100))
time.sleep(1.3)
tic.write(cmd32(0xE0, 0))
