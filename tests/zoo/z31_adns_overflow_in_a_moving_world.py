# zoo: expect=adns-no-overflow world=paper-fig3
# 1600 cpi for "more precision", polled five times a second while the robot drives (the world's
# robot stands 2 s at its first stop, then drives at 20 cm/s).
import time

import spidev

spi = spidev.SpiDev()
spi.open(0, 0)
spi.mode = 3
spi.max_speed_hz = 1_000_000


def read(reg):
    spi.xfer2([reg])
    time.sleep(0.0001)
    value = spi.xfer2([0])[0]
    time.sleep(0.0001)
    return value


spi.xfer2([0x0A | 0x80, read(0x0A) | 0x10])
time.sleep(2.1)  # until the robot drives
for _ in range(7):
    motion = read(0x02)
    print(hex(motion), read(0x03), read(0x04))
    time.sleep(0.2)
