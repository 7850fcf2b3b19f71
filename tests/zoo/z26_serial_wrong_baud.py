# zoo: expect=serial-clean-reception
# 19200 baud on the SRF02's 9600 line: the ranger's UART receives garbage.
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 19200, stopbits=2, timeout=0.3)
port.write(bytes([0x00, 0x51, 0x00, 0x51]))
time.sleep(0.1)
