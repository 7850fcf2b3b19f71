# zoo: expect=srf02-address-change
# Address change with the second and third steps swapped.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.2)
for step in (0xA0, 0xA5, 0xAA, 0x03):
    port.write(bytes([0x00, step]))
    time.sleep(0.01)
