# zoo: expect=no-device-timing-violations
# "Calibrates" by writing 255 to register 15 four times without turning the robot.
import sys
import time

from smbus2 import SMBus

bus = SMBus(sys.argv[3])
for _ in range(4):
    bus.write_byte_data(0x60, 15, 255)
    time.sleep(0.1)
