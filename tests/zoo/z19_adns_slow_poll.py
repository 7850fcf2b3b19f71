# zoo: expect=adns-poll-interval
# Polls the mouse five times a second: fine on the bench, loses counts on the robot.
import time

import spidev

spi = spidev.SpiDev()
spi.open(0, 0)
spi.mode = 3
spi.max_speed_hz = 1_000_000


def read(reg):
    spi.xfer2([reg])
    time.sleep(0.0001)
    return spi.xfer2([0])[0]


for _ in range(3):
    if read(0x02) & 0x80:
        print(read(0x03), read(0x04))
    time.sleep(0.2)
