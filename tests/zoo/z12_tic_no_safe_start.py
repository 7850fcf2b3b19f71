# zoo: expect=tic-safe-start
# Sets a target without ever exiting safe start: the motor never moves.
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.2)


def cmd32(cmd, value):
    b = value.to_bytes(4, "little", signed=True)
    msbs = sum(((x >> 7) & 1) << i for i, x in enumerate(b))
    return bytes([cmd, msbs] + [x & 0x7F for x in b])


tic.write(cmd32(0xE0, 200))
time.sleep(0.2)
tic.write(bytes([0x8C]))
