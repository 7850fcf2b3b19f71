# zoo: expect=tic-still-while-ranging
# Spins the sonar with set target velocity, "stops" it with velocity 0 and pings at once: the
# Tic is still decelerating (about 0.5 s at the power-up acceleration).
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.5)
sonar = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)


def velocity(v):
    v &= 0xFFFFFFFF
    msbs = ((v >> 7) & 1) | ((v >> 14) & 2) | ((v >> 21) & 4) | ((v >> 28) & 8)
    tic.write(bytes([0xE3, msbs, v & 0x7F, (v >> 8) & 0x7F, (v >> 16) & 0x7F, (v >> 24) & 0x7F]))


tic.write(b"\x83\x85")
for _ in range(2):
    velocity(2_000_000)
    for _ in range(6):
        tic.write(b"\x8c")
        time.sleep(0.1)
    velocity(0)
    sonar.write(bytes([0, 0x54]))
    print("range", sonar.read(2).hex())
    for _ in range(6):
        tic.write(b"\x8c")
        time.sleep(0.1)
tic.write(b"\x86")
