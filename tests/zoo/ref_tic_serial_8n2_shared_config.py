# zoo: expect=none
# One serial config for both ports (9600 8N2, the SRF02's) also used for the Tic at 9600 8N1:
# the Tic's receiver checks the first stop bit only (UART-RX-2), so every byte arrives. Exit safe
# start, energize, a short move, keep-alives while it moves, de-energize.
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, stopbits=serial.STOPBITS_TWO, timeout=0.5)


def target(v):
    v &= 0xFFFFFFFF
    msbs = ((v >> 7) & 1) | ((v >> 14) & 2) | ((v >> 21) & 4) | ((v >> 28) & 8)
    tic.write(bytes([0xE0, msbs, v & 0x7F, (v >> 8) & 0x7F, (v >> 16) & 0x7F, (v >> 24) & 0x7F]))


tic.write(b"\x83\x85")
target(50)
for _ in range(6):
    tic.write(b"\x8c")
    time.sleep(0.1)
tic.write(bytes([0xA1, 0x22, 4]))
print("position", int.from_bytes(tic.read(4), "little", signed=True))
tic.write(b"\x86")
