# zoo: expect=tic-command-timeout
# "Fire and forget": sets a long move and exits; with no keep-alive the Tic stops with a
# command-timeout error 1 s later, far short of its target.
import sys

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.5)
v = 1600
tic.write(b"\x83\x85")
tic.write(bytes([0xE0, ((v >> 7) & 1), v & 0x7F, (v >> 8) & 0x7F, 0, 0]))
tic.flush()
