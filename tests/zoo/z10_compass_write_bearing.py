# zoo: expect=no-readonly-writes
# "Zeroes" the compass by writing 0 to its bearing register.
import sys

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
bus.write_byte_data(0x60, 1, 0)
print(bus.read_byte_data(0x60, 1))
