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
docs/shim.md). ``--scenario NAME|PATH``: the devices sense that scenario's world and the robot
tours its stops on a timer (docs/conform.md); without it, the fixed ``--target-cm`` target.
"""

from __future__ import annotations

import argparse
import signal
import string
import subprocess
import sys
from collections.abc import Callable
from typing import Any

from emulators.bench import Bench, load_bench, resolve
from emulators.served import PLACEHOLDERS, ServedRig
from emulators.session import DEFAULT_DWELL_NS
from emulators.world.scenario import Scenario, available_scenarios, load_scenario
from sonarhil.options import BENCH_HELP, HelpFormatter, add_rig_options

WORLD_HELP = """\
--scenario NAME|PATH replaces the fixed target with a world: a scenario file (docs/world.md)
or an embedded one ({}). The robot stands at each stop for {:g} s, then
drives to the next (turn, straight, turn, at the scenario's speeds) until the last stop: the
SRF02 sees the walls along the Tic's shaft (your program's Tic commands turn it), the CMPS03
turns with the robot, the ADNS-3080 sees the floor move (its deltas overflow if you poll too
slowly). The world's truth (every ping's true distance and whether the shaft moved, every
stop and departure) is in the trace. --target-cm and --scenario exclude each other.
""".format(", ".join(available_scenarios()), DEFAULT_DWELL_NS / 1e9)


def add_world_option(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--scenario NAME|PATH`` (exec, serve, conform)."""
    parser.add_argument(
        "--scenario",
        metavar="NAME|PATH",
        default=default,
        help="devices sense this scenario's world, the robot touring its stops on a timer "
        f"(default: {default or 'none, the fixed target'}; see above)",
    )


def bench_and_world(args: argparse.Namespace) -> tuple[Bench, Scenario | None]:
    """The bench (file and overrides) and the scenario of ``--scenario`` (None: none, or
    ``--target-cm`` given, which keeps the fixed target). A bad value is a ValueError."""
    bench = resolve(load_bench(args.bench) if args.bench else {}, seed=args.seed, target_cm=args.target_cm)
    name = getattr(args, "scenario", None)
    if name is None:
        return bench, None
    if args.target_cm is not None:
        raise ValueError("--target-cm (a fixed target) and --scenario (a world) exclude each other: give one")
    return bench, load_scenario(name)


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
        usage="%(prog)s [-h] [--bench FILE] [--trace FILE] [--seed N] [--target-cm CM | --scenario NAME|PATH] "
        "-- CMD [ARGS...]",
        description=DESCRIPTION + WORLD_HELP + "\n" + BENCH_HELP,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    add_rig_options(parser)
    add_world_option(parser)
    parser.add_argument(
        "cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS...", help="the program to run and its arguments"
    )
    parser.set_defaults(func=run)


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
    bench, scenario = bench_and_world(args)
    try:
        with ServedRig(
            bench, {"command": "exec", "argv": cmd}, trace_path=args.trace, client=True, scenario=scenario
        ) as served:
            status = run_program(served, cmd, "sonarhil exec")
    finally:
        sys.stdout.flush()
    return status


def run_program(
    served: ServedRig,
    cmd: list[str],
    who: str,
    *,
    env: dict[str, str] | None = None,
    stdout: Any = None,
    started: Callable[[subprocess.Popen], None] | None = None,
    timeout_s: float | None = None,
    on_timeout: Callable[[], None] | None = None,
) -> int:
    """Run ``cmd`` (placeholders expanded) against ``served`` and return its status as a
    shell gives it: the exit code, 128 + N if signal N killed it, 127 not found, 126 not
    executable. SIGINT / SIGTERM / SIGHUP are passed on to it. ``stdout``: Popen's (None:
    ours); ``started(proc)`` runs once it runs; ``timeout_s``: kill it (SIGKILL) after that,
    calling ``on_timeout()``."""
    argv = [expand(a, served.placeholders) for a in cmd]
    try:
        proc = subprocess.Popen(argv, env={**served.client_env(), **(env or {})}, stdout=stdout)
    except OSError as exc:
        # the shell's statuses: 127 command not found, 126 found but not executable
        found = not isinstance(exc, FileNotFoundError)
        why = exc.strerror or str(exc)
        if not found and "/" not in argv[0]:
            why = "command not found"
        print(f"{who}: {argv[0]}: {why}", file=sys.stderr)
        return 126 if found else 127

    def forward(sig: int, _frame: object) -> None:
        if proc.poll() is None:
            proc.send_signal(sig)

    forwarded: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            forwarded[sig] = signal.signal(sig, forward)
        if started is not None:
            started(proc)
        try:
            status = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            if on_timeout is not None:
                on_timeout()
            proc.kill()
            status = proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for signum, handler in forwarded.items():
            signal.signal(signum, handler)
    return status if status >= 0 else 128 - status
