# zoo: expect=tic-packet-format
# Sends the target as a 16-bit value over I2C: [0xE0, lo, hi] instead of four bytes.
import sys
import time

from smbus2 import SMBus

bus = SMBus(int(sys.argv[3].rsplit("-", 1)[1]))
bus.write_byte(14, 0x83)
bus.write_byte(14, 0x85)
bus.write_i2c_block_data(14, 0xE0, [200, 0])
for _ in range(3):
    bus.write_byte(14, 0x8C)
    time.sleep(0.1)
bus.write_byte(14, 0x86)
