# zoo: expect=none
# The Tic on I2C through plain smbus2 calls: write_byte for quick commands, write_i2c_block_data
# for the target (little-endian), and get variable in the SMBus form: write byte [0xA1, 0x22],
# then read_i2c_block_data(14, 0xA1, 4) (TIC-I2C-2).
import sys
import time

from smbus2 import SMBus

bus = SMBus(int(sys.argv[3].rsplit("-", 1)[1]))
bus.write_byte(14, 0x83)
bus.write_byte(14, 0x85)
bus.write_i2c_block_data(14, 0xE0, list((40).to_bytes(4, "little")))
for _ in range(40):
    bus.write_byte_data(14, 0xA1, 0x22)
    position = int.from_bytes(bytes(bus.read_i2c_block_data(14, 0xA1, 4)), "little", signed=True)
    if position == 40:
        break
    bus.write_byte(14, 0x8C)
    time.sleep(0.05)
print("position", position)
bus.write_byte(14, 0x86)
