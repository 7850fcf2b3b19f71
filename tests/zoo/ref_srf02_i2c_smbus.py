# zoo: expect=none bench=i2c
# smbus2: command, wait 150 ms, read registers 2-3 in one block read.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
for _ in range(2):
    bus.write_byte_data(0x70, 0, 0x51)
    time.sleep(0.15)
    high, low = bus.read_i2c_block_data(0x70, 2, 2)
    print("range", high << 8 | low)
