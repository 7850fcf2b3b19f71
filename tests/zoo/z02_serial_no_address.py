# zoo: expect=srf02-serial-frame
# Forgets the address byte: sends the command alone, as for a single sensor on I2C.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.3)
port.write(b"\x51")
time.sleep(0.1)
port.write(b"\x5e")
print("range", port.read(2).hex())
