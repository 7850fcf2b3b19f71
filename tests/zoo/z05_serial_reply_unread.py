# zoo: expect=reply-read-complete
# Batches "version, then range" into one write: the ranging command goes out before the
# 1-byte version reply has come, let alone been read.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
port.write(bytes([0, 0x5D, 0, 0x51]))  # software version (1 byte back), then range in cm
time.sleep(0.12)
port.write(bytes([0, 0x5E]))
print(port.read(3).hex())
