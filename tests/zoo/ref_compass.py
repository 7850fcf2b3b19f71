# zoo: expect=none
# The bearing word (registers 2-3 in one read) and byte, every 100 ms.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
print("revision", bus.read_byte_data(0x60, 0))
for _ in range(3):
    high, low = bus.read_i2c_block_data(0x60, 2, 2)
    print((high << 8 | low) / 10, bus.read_byte_data(0x60, 1))
    time.sleep(0.1)
