# zoo: expect=cmps03-read-rate
# Polls the bearing every 5 ms; it changes every 66 ms at most.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
for _ in range(8):
    word = bus.read_i2c_block_data(0x60, 2, 2)
    print((word[0] << 8 | word[1]) / 10)
    time.sleep(0.005)
