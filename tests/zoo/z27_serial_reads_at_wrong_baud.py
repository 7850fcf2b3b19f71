# zoo: expect=serial-host-reception
# Sends at 9600 8N2, then "speeds up" the port to 19200 to read the reply.
import sys

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.3)
port.write(bytes([0x00, 0x54]))
port.flush()
port.baudrate = 19200
print(port.read(2).hex())
