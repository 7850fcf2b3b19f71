# zoo: expect=adns-timing
# Trusts spidev's xfer2(values, speed, delay_usecs) for tSRAD: the delay comes after the whole
# transfer, so the data byte follows the address at once.
import time

import spidev

spi = spidev.SpiDev()
spi.open(0, 0)
spi.mode = 3
spi.max_speed_hz = 1_000_000
for _ in range(30):
    if spi.xfer2([0x02, 0x00], 1_000_000, 75)[1] & 0x80:
        spi.xfer2([0x03, 0x00], 1_000_000, 75)
        spi.xfer2([0x04, 0x00], 1_000_000, 75)
    time.sleep(0.005)
