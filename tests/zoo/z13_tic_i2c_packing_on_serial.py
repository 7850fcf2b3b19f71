# zoo: expect=tic-packet-format
# Packs the 32-bit target as the Tic's I2C format does (4 bytes little-endian) on the serial line.
import struct
import sys
import time

import serial

tic = serial.Serial(sys.argv[2], 9600, timeout=0.2)
tic.write(bytes([0x83]))
tic.write(bytes([0xE0]) + struct.pack("<i", 400))
time.sleep(0.1)
tic.write(bytes([0x8C]))
