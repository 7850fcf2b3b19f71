# zoo: expect=srf02-busy-command
# "Make sure": sends the ranging command twice in one write, then waits 70 ms.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
port.write(bytes([0, 0x51, 0, 0x51]))
time.sleep(0.07)
port.write(bytes([0, 0x5E]))
print(port.read(2).hex())
