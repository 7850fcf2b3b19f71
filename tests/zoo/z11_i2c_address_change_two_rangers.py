# zoo: expect=srf02-address-change bench=i2c_two
# Renumbers the first ranger while the second is still on the bus.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
for step in (0xA0, 0xAA, 0xA5, 0xF2):
    bus.write_byte_data(0x70, 0, step)
    time.sleep(0.05)
