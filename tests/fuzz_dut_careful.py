"""A careful SRF02 serial driver: the same five rangings as tests/fuzz_dut_naive.py, through
the project's `SRF02SerialDriver` in send-back mode (a reply counts only once the line stays
quiet after it, a resync after any failed exchange), retried up to three times; a reading that still fails
is left out (said on stderr), never made up. Exits 0 (README, "Fuzzing")."""

import json
import sys

import serial

from mapper.clock import SystemClock
from mapper.drivers.srf02 import SRF02Error, SRF02SerialDriver

port = serial.Serial(sys.argv[1], baudrate=9600, stopbits=2, timeout=0.2)
# send-back: the ranger answers when its ranging is done, so no 65 ms wait is left to the
# host's timing (a loaded machine can delay the command's bytes more than the answer's)
driver = SRF02SerialDriver(port, SystemClock(), send_back=True)
for _ in range(5):
    for _attempt in range(3):
        try:
            print(json.dumps({"device": "srf02", "value": driver.range_cm(), "unit": "cm"}), flush=True)
            break
        except SRF02Error as exc:
            print(f"retrying: {exc}", file=sys.stderr)
    else:
        print("no reading after 3 tries", file=sys.stderr)  # a null value would claim "no echo"
