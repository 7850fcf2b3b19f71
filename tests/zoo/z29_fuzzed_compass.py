# zoo: expect=no-injected-faults bench=faults
# A careful compass reader under a fuzz run: retries once when the bus fails.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
for _attempt in range(3):
    try:
        word = bus.read_i2c_block_data(0x60, 2, 2)
        print((word[0] << 8 | word[1]) / 10)
        break
    except OSError:
        time.sleep(0.1)
