# zoo: expect=srf02-address-change bench=i2c
# Address change 0xE0 -> 0xF2 with a "test ranging" between the second and third steps.
import sys
import time

from smbus2 import SMBus

bus = SMBus(int(sys.argv[3].rsplit("-", 1)[1]))
for step in (0xA0, 0xAA):
    bus.write_byte_data(0x70, 0, step)
    time.sleep(0.01)
bus.write_byte_data(0x70, 0, 0x51)
time.sleep(0.07)
for step in (0xA5, 0xF2):
    bus.write_byte_data(0x70, 0, step)
    time.sleep(0.01)
