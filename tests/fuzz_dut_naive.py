"""A deliberately naive SRF02 serial driver, for `sonarhil fuzz` to find its bug (README, "Fuzzing").

Five rangings on the pty given as argv[1] (9600 8N2): "range in cm", 70 ms, "get range",
then it takes the first two bytes that come as the answer without checking how many came.
A short or missing reply (a dropped or truncated byte) makes it crash with an IndexError,
a doubled byte shifts every later answer. Prints one JSON line a reading.
"""

import json
import sys
import time

import serial

port = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.2)
for _ in range(5):
    port.write(bytes((0x00, 0x51)))  # address 0: real ranging, result in cm
    time.sleep(0.07)
    port.write(bytes((0x00, 0x5E)))  # get range
    data = port.read(2)
    print(json.dumps({"device": "srf02", "value": data[0] << 8 | data[1], "unit": "cm"}), flush=True)
