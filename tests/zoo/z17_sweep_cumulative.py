# zoo: expect=tic-sweep-bearing
# Steps the sweep by adding a rounded 30 degrees (133 microsteps) each time: the error grows.
import sys
import time

import serial

sonar = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
tic = serial.Serial(sys.argv[2], 9600, timeout=0.5)


def cmd32(cmd, value):
    b = value.to_bytes(4, "little", signed=True)
    msbs = sum(((x >> 7) & 1) << i for i, x in enumerate(b))
    return bytes([cmd, msbs] + [x & 0x7F for x in b])


def position():
    tic.reset_input_buffer()
    tic.write(bytes([0xA1, 0x22, 0x04]))
    return int.from_bytes(tic.read(4), "little", signed=True)


tic.write(bytes([0x83]))
tic.write(cmd32(0xE6, 50_000_000))  # max speed 5000 steps/s
tic.write(cmd32(0xEA, 5_000_000))  # max accel 50000 steps/s^2
target = 0
for k in range(3):
    tic.write(cmd32(0xE0, target))
    while position() != target:
        tic.write(bytes([0x8C]))
        time.sleep(0.02)
    sonar.write(bytes([0, 0x54]))
    print(k, target, sonar.read(2).hex())
    target += 133
