# zoo: expect=tic-still-while-ranging
# Starts the stepper towards 30 degrees and pings at once.
import sys
import time

import serial

sonar = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
tic = serial.Serial(sys.argv[2], 9600, timeout=0.2)


def cmd32(cmd, value):
    b = value.to_bytes(4, "little", signed=True)
    msbs = sum(((x >> 7) & 1) << i for i, x in enumerate(b))
    return bytes([cmd, msbs] + [x & 0x7F for x in b])


tic.write(bytes([0x83]))
tic.write(cmd32(0xE0, 133))
time.sleep(0.01)
sonar.write(bytes([0, 0x54]))  # range, send back
print(sonar.read(2).hex())
tic.write(bytes([0x8C]))
