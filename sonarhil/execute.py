"""`sonarhil exec [--bench FILE] [--trace FILE] [--seed N] -- CMD ARGS...`

Starts the emulated rig in real time (serial endpoints on ptys, I2C and SPI through the
LD_PRELOAD shim), runs CMD with the environment set, streams its output, stops
everything when it exits and exits with its status (128 + N if a signal N killed it).

Placeholders in CMD and ARGS: {srf02_tty}, {tic_tty} (pty paths), {i2c_bus} (N of
/dev/i2c-N), {i2c_dev}, {spi_dev} (device paths), {socket} (the shim's socket). The
same values are in the environment as SONARHIL_SRF02_TTY, SONARHIL_TIC_TTY,
SONARHIL_I2C_BUS, SONARHIL_I2C_DEV, SONARHIL_SPI_DEV, next to LD_PRELOAD and
SONARHIL_SOCKET. ``{{`` and ``}}`` stand for literal braces.

``--bench FILE``: a TOML bench file choosing devices and options (`emulators.bench`,
docs/shim.md).
"""

from __future__ import annotations

import argparse
import signal
import string
import subprocess
import sys
from typing import Any

from emulators.bench import load_bench, resolve
from emulators.served import PLACEHOLDERS, ServedRig
from sonarhil.options import BENCH_HELP, HelpFormatter, add_rig_options


def expand(arg: str, values: dict[str, str]) -> str:
    """Replace {name} placeholders; an unknown name is an error naming it."""
    out = []
    for literal, field, spec, conv in string.Formatter().parse(arg):
        out.append(literal)
        if field is None:
            continue
        if field not in values or spec or conv:
            raise ValueError(
                f"unknown placeholder {{{field}}} in {arg!r}; known: " + ", ".join("{" + k + "}" for k in PLACEHOLDERS)
            )
        out.append(values[field])
    return "".join(out)


DESCRIPTION = """\
Start the emulated devices in real time, run one program against them, stream its output,
stop everything when it exits and exit with its status (128 + N if signal N killed it; 127 if
the program is not found, 126 if it cannot be executed). The devices are those of
sonarhil serve (by default the SRF02 and the Tic on ptys, the Tic, the CMPS03 on /dev/i2c-1
and the ADNS-3080 on /dev/spidev0.0; the sonar target 100 cm away); the program runs with the
LD_PRELOAD shim in its environment, so its /dev/i2c-1 and /dev/spidev0.0 are the emulators.

In CMD and ARGS these placeholders are replaced: {srf02_tty} and {tic_tty} (the pty paths),
{i2c_bus} (the N of /dev/i2c-N), {i2c_dev} and {spi_dev} (the node paths), {socket} (the
emulator's socket); write {{ and }} for literal braces. The same values are in the program's
environment as SONARHIL_SRF02_TTY, SONARHIL_TIC_TTY, SONARHIL_I2C_BUS, SONARHIL_I2C_DEV,
SONARHIL_SPI_DEV and SONARHIL_SOCKET.

"""

EPILOG = """\
examples:
  sonarhil exec -- i2cdetect -y {i2c_bus}
  sonarhil exec -- i2ctransfer -y {i2c_bus} w1@0x60 2 r2      read the CMPS03's bearing
  sonarhil exec --trace run.jsonl -- python3 my_driver.py {srf02_tty} {i2c_dev} {spi_dev}
  sonarhil exec --bench bench.toml --seed 3 -- ./firmware-test"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "exec",
        usage="%(prog)s [-h] [--bench FILE] [--trace FILE] [--seed N] [--target-cm CM] -- CMD [ARGS...]",
        help="run one program against the emulated devices and exit with its status",
        description=DESCRIPTION + BENCH_HELP,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    add_rig_options(parser)
    parser.add_argument(
        "cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS...", help="the program to run and its arguments"
    )
    parser.set_defaults(func=run)


def run_program(served: ServedRig, cmd: list[str], name: str = "exec") -> int:
    """Run ``cmd`` (placeholders expanded) against ``served`` with the client environment,
    forwarding SIGINT/SIGTERM/SIGHUP; its exit status (128 + N for signal N, 127 not found,
    126 not executable). `trace replay` runs its program the same way."""
    argv = [expand(a, served.placeholders) for a in cmd]
    try:
        proc = subprocess.Popen(argv, env=served.client_env())
    except OSError as exc:
        # the shell's statuses: 127 command not found, 126 found but not executable
        found = not isinstance(exc, FileNotFoundError)
        why = exc.strerror or str(exc)
        if not found and "/" not in argv[0]:
            why = "command not found"
        print(f"sonarhil {name}: {argv[0]}: {why}", file=sys.stderr)
        return 126 if found else 127

    def forward(sig: int, _frame: object) -> None:
        if proc.poll() is None:
            proc.send_signal(sig)

    forwarded: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            forwarded[sig] = signal.signal(sig, forward)
        status = proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for signum, handler in forwarded.items():
            signal.signal(signum, handler)
    return status if status >= 0 else 128 - status


def command_of(args: argparse.Namespace, usage: str) -> list[str]:
    """The program after ``--`` (an error when there is none)."""
    cmd = list(args.cmd)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    if not cmd:
        raise ValueError(f"no command given: {usage}")
    return cmd


def run(args: argparse.Namespace) -> int:
    cmd = command_of(args, "sonarhil exec [options] -- CMD ARGS...")
    bench = resolve(load_bench(args.bench) if args.bench else {}, seed=args.seed, target_cm=args.target_cm)
    try:
        with ServedRig(bench, {"command": "exec", "argv": cmd}, trace_path=args.trace, client=True) as served:
            status = run_program(served, cmd)
    finally:
        sys.stdout.flush()
    return status
