# zoo: expect=reply-read-complete
# Asks for the version and starts a ranging at once, before the 1-byte reply has come.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
port.write(bytes([0, 0x5D]))  # software version: 1 byte back
port.write(bytes([0, 0x51]))
time.sleep(0.12)
port.write(bytes([0, 0x5E]))
print(port.read(3).hex())
