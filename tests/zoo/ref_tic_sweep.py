# zoo: expect=none
# A short sweep: targets round(k * 1600 / 12), each confirmed by reading the position (with
# keep-alives) before the SRF02 pings with its send-back command.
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
    tic.write(bytes([0xA1, 0x22, 0x04]))
    return int.from_bytes(tic.read(4), "little", signed=True)


tic.write(bytes([0x83]))
tic.write(cmd32(0xE6, 50_000_000))
tic.write(cmd32(0xEA, 5_000_000))
for k in range(3):
    target = round(k * 1600 / 12)
    tic.write(cmd32(0xE0, target))
    while position() != target:
        tic.write(bytes([0x8C]))
        time.sleep(0.02)
    sonar.write(bytes([0, 0x54]))
    print(k, target, sonar.read(2).hex())
    tic.write(bytes([0x8C]))
