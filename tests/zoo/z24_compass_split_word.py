# zoo: expect=cmps03-word-read
# Reads the bearing word as two single bytes.
import sys

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
high = bus.read_byte_data(0x60, 2)
low = bus.read_byte_data(0x60, 3)
print((high << 8 | low) / 10)
