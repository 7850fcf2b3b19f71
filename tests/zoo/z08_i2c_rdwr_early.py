# zoo: expect=srf02-i2c-wait bench=i2c_ack
# smbus2 i2c_rdwr: reads the range right after the command and prints 0xFFFF as the distance.
import sys

from smbus2 import SMBus, i2c_msg

bus = SMBus(sys.argv[3])
bus.i2c_rdwr(i2c_msg.write(0x70, [0x00, 0x51]))
wr, rd = i2c_msg.write(0x70, [0x02]), i2c_msg.read(0x70, 2)
bus.i2c_rdwr(wr, rd)
data = list(rd)
print("range", data[0] << 8 | data[1])
