# zoo: expect=adns-timing
# Reads each register in one 2-byte transfer: no tSRAD between address and data.
import spidev

spi = spidev.SpiDev()
spi.open(0, 0)
spi.mode = 3
spi.max_speed_hz = 1_000_000
print("product", hex(spi.xfer2([0x00, 0x00])[1]))
print("motion", hex(spi.xfer2([0x02, 0x00])[1]))
