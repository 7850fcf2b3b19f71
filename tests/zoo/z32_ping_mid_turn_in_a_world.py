# zoo: expect=still-while-ranging world=paper-fig3
# Unwinds the sonar's cable with a fast full turn and pings 0.3 s in, "it must be nearly there".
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
tic.write(cmd32(0xE6, 50_000_000))  # 5000 microsteps/s
tic.write(cmd32(0xEA, 5_000_000))
tic.write(cmd32(0xE0, 1600))  # a full turn: 0.62 s
time.sleep(0.3)
sonar.write(bytes([0, 0x54]))
print(sonar.read(2).hex())
tic.write(bytes([0x8C]))
