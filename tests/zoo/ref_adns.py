# zoo: expect=none
# spidev mode 3 at 1 MHz; every read split into address, a tSRAD wait and data; 400 cpi with the
# LED always on; Motion, then Delta_X and Delta_Y, every 5 ms.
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


def write(reg, value):
    spi.xfer2([reg | 0x80, value])
    time.sleep(0.0001)


assert read(0x00) == 0x17
write(0x0A, read(0x0A) | 0x40)
for _ in range(30):
    motion = read(0x02)
    dx, dy = read(0x03), read(0x04)
    time.sleep(0.005)
print("ok")
