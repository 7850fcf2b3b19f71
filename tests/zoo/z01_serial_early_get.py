# zoo: expect=srf02-serial-wait
# Starts a ranging and asks for its range in the same write: "the sonar answers quickly at short range".
import sys

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=serial.STOPBITS_TWO, timeout=0.5)
port.write(bytes([0x00, 0x51, 0x00, 0x5E]))  # range in cm, get range
print("range", port.read(2).hex())
