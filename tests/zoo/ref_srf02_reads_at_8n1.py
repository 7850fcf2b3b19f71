# zoo: expect=none
# Sends its commands at 9600 8N2 and reads the replies at 8N1: a receiver checks only the first
# stop bit, so every 2-stop-bit reply byte arrives intact (docs/devices/uart.md UART-RX-2).
import sys
import time

import serial

port = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
port.write(bytes([0x00, 0x54]))
port.flush()
time.sleep(0.002)
port.stopbits = 1  # the reader only
print("range", port.read(2).hex())
time.sleep(0.01)
