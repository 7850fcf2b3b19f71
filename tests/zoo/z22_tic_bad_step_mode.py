# zoo: expect=device-ignored
# Asks the Tic for 1/64 step with the code from another driver's table (7): the Tic ignores it.
import sys

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.2)
tic.write(bytes([0x94, 0x07]))
tic.write(bytes([0x83]))
