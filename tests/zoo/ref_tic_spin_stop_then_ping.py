# zoo: expect=none
# Spins the sonar with set target velocity, stops it with velocity 0, reads current velocity
# (variable 0x26) until it is 0, then pings: the shaft is still.
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.5)
sonar = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)


def velocity(v):
    v &= 0xFFFFFFFF
    msbs = ((v >> 7) & 1) | ((v >> 14) & 2) | ((v >> 21) & 4) | ((v >> 28) & 8)
    tic.write(bytes([0xE3, msbs, v & 0x7F, (v >> 8) & 0x7F, (v >> 16) & 0x7F, (v >> 24) & 0x7F]))


def current_velocity():
    tic.write(bytes([0xA1, 0x26, 4]))
    return int.from_bytes(tic.read(4), "little", signed=True)


tic.write(b"\x83\x85")
for _ in range(2):
    velocity(2_000_000)
    for _ in range(6):
        tic.write(b"\x8c")
        time.sleep(0.1)
    velocity(0)
    while current_velocity() != 0:
        tic.write(b"\x8c")
        time.sleep(0.02)
    sonar.write(bytes([0, 0x54]))
    print("range", sonar.read(2).hex())
tic.write(b"\x86")
