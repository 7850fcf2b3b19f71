# zoo: expect=serial-line-settings
# pyserial's defaults (8N1) on the SRF02's 9600 8N2 line.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, timeout=0.5)
port.write(bytes([0, 0x51]))
time.sleep(0.12)
port.write(bytes([0, 0x5E]))
print(port.read(2).hex())
