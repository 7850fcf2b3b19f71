# zoo: expect=srf02-serial-wait
# Asks for the range right after starting it: "the sonar answers quickly at short range".
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=serial.STOPBITS_TWO, timeout=0.5)
port.write(bytes([0x00, 0x51]))  # range in cm
time.sleep(0.002)
port.write(bytes([0x00, 0x5E]))  # get range
print("range", port.read(2).hex())
