# zoo: expect=srf02-serial-frame
# Ported from an I2C sketch: the 8-bit I2C address 0xE0 as the serial address byte.
import sys

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.2)
port.write(bytes([0xE0, 0x54]))
print(port.read(2))
