"""`sonarhil serve`: the emulated rig behind real ports, in real time, until SIGINT/SIGTERM.

Prints one JSON line per endpoint on stdout, then ``{"ready": true}``. Serial endpoints
are served on ptys: ``{"device": "srf02", "bus": "serial", "endpoint": "srf02",
"path": "/dev/pts/N", "line": "9600 8N2", "addresses": [0]}``. On SIGINT or SIGTERM it
closes every port, completes the trace and exits 0.

``--bench FILE`` takes the same TOML as ``sonarhil exec`` (`emulators.bench`): the
SRF02 in serial or I2C mode, which devices, the I2C/SPI node paths, faults. The rig's
start-up and teardown (ptys, then the I2C/SPI shim server) are `emulators.served.ServedRig`'s.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from emulators.served import ServedRig
from sonarhil.execute import WORLD_HELP, add_world_option, bench_and_world
from sonarhil.options import BENCH_HELP, HelpFormatter, add_rig_options

DESCRIPTION = """\
Serve the emulated devices in real time for programs you start yourself, until Ctrl-C
(SIGINT) or SIGTERM; then close every port, complete the trace and exit 0.

By default: the SRF02 (serial address 0) and the Tic on their own ptys, and the Tic (I2C
address 14), the CMPS03 (0x60) on /dev/i2c-1 and the ADNS-3080 on /dev/spidev0.0, the last two
reached through the LD_PRELOAD shim. The sonar sees a fixed target 100 cm away.

On stdout, one JSON line per endpoint, then {"ready": true}. A serial endpoint's line has the
pty's "path" and its "line" settings (9600 8N2 for the SRF02, 9600 8N1 for the Tic): open it
with pyserial or anything else. An I2C or SPI endpoint's line has the node's "path" and an "env"
(LD_PRELOAD = the shim, SONARHIL_SOCKET = the emulator's socket): run your program with that
environment and the node behaves like the kernel's i2c-dev or spidev, no device file needed.

"""

EPILOG = """\
examples:
  sonarhil serve                                 the default rig, no trace
  sonarhil serve --trace run.jsonl --seed 3      record every byte; then: sonarhil check run.jsonl
  sonarhil serve --bench bench.toml --target-cm 42.5
  sonarhil serve --scenario paper-fig3 --trace run.jsonl   a moving robot in the paper's room

a bench.toml that puts one SRF02 on the I2C bus at 0xE0 and drops 5% of the Tic's reply bytes:
  [srf02]
  mode = "i2c"
  addresses = [0xE0]
  [faults.tic]
  drop = 0.05"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "serve",
        description=DESCRIPTION + WORLD_HELP + "\n" + BENCH_HELP,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    add_rig_options(parser)
    add_world_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    bench, scenario = bench_and_world(args)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with ServedRig(bench, {"command": "serve"}, trace_path=args.trace, scenario=scenario) as served:
            for desc in served.endpoints:
                print(json.dumps(desc), flush=True)
            print(json.dumps({"ready": True}), flush=True)
            while not stop.wait(0.2):
                pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        sys.stdout.flush()
    return 0
