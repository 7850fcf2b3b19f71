# zoo: expect=adns-motion-order
# Reads Delta_X and Delta_Y directly, skipping the Motion register that freezes them.
import time

import spidev

spi = spidev.SpiDev()
spi.open(0, 0)
spi.mode = 3
spi.max_speed_hz = 1_000_000


def read(reg):
    spi.xfer2([reg])
    time.sleep(0.0001)  # tSRAD
    return spi.xfer2([0])[0]


for _ in range(3):
    print(read(0x03), read(0x04))
    time.sleep(0.005)
