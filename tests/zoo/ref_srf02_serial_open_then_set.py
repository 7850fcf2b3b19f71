# zoo: expect=none
# pyserial: open with the defaults, then set 2 stop bits before the first byte; range twice,
# once with 0x51 + 0x5E after 150 ms and once with the send-back command 0x54.
import sys
import time

import serial

port = serial.Serial(sys.argv[1])
port.baudrate = 9600
port.stopbits = serial.STOPBITS_TWO
port.timeout = 0.5
port.write(bytes([0x00, 0x51]))
time.sleep(0.15)
port.write(bytes([0x00, 0x5E]))
print("range", port.read(2).hex())
port.write(bytes([0x00, 0x54]))
print("send-back", port.read(2).hex())
time.sleep(0.01)
