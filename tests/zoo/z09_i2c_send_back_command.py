# zoo: expect=srf02-i2c-command bench=i2c
# Uses the serial mode's "range and send back" command on I2C.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
bus.write_byte_data(0x70, 0, 0x54)
time.sleep(0.1)
print(bus.read_i2c_block_data(0x70, 2, 2))
