"""`sonarhil trace replay TRACE -- CMD ARGS...`: a program against the recorded devices.

The devices are served exactly as `sonarhil exec` serves the emulated ones (ptys, the shim's
/dev/i2c-N and /dev/spidev, the same placeholders and environment), but what answers is the
recording (`emulators.devices.replay`): each request that matches the next recorded one on its
port gets the recorded reply at the recorded delay; the first that does not is reported with
its position and fails the replay. ``--against-emulator`` instead feeds the recording's host
side into the device models (`conformance.trace_replay`) and compares what they answer.
"""

from __future__ import annotations

import argparse
import re
import sys

from emulators.bench import load_bench, resolve
from emulators.devices.replay import Recording, ReplayState, replay_rig
from emulators.served import ServedRig
from protocol.trace import TraceFormatError
from sonarhil.execute import command_of, run_program
from sonarhil.options import HelpFormatter, add_rig_options

UNTIMED_NS = 1 << 62  # a tolerance no trace reaches: content only

DESCRIPTION = """\
Serve the devices of a recorded trace from its device side only (no models) and run one program
against them, as sonarhil exec does (the same {srf02_tty}, {tic_tty}, {i2c_bus}, {i2c_dev},
{spi_dev} placeholders and SONARHIL_* environment). Each host request that matches the next
recorded one on its port (serial bytes, whole I2C transactions, SPI transfers) gets the recorded
reply at the recorded delay; the first request that does not match is reported with its position
(port, request number, the recorded event's trace line) and fails the replay: exit 1, as does a
program that stops before it has made every recorded request. Otherwise the program's own status.

With --against-emulator no program runs: the recording's host side is fed into the device models
in virtual time (--bench, --seed, --target-cm choose them) and what they answer is compared with
what the recording has (the first divergence, as trace diff prints it): exit 0 same, 1 different."""


def add_parser(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "replay",
        usage="%(prog)s [-h] [--against-emulator] [--tolerance-us N] [--bench FILE] [--trace FILE] TRACE -- CMD ...",
        help="serve the recorded devices to a program; fail on the first request that differs",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("recording", metavar="TRACE", help="the recorded session")
    _options(p)
    p.add_argument("cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS...", help="the program to run")
    p.set_defaults(verb=run)


def _options(p: argparse.ArgumentParser) -> None:
    add_rig_options(p)
    p.add_argument(
        "--against-emulator", action="store_true", help="feed the recorded host side into the models instead"
    )
    p.add_argument(
        "--tolerance-us",
        type=int,
        default=None,
        metavar="N",
        help="--against-emulator: also compare reply times, within N us (default: content only; a "
        "real-time recording's replies carry the host's scheduling latency, milliseconds under load)",
    )


def _late_options(args: argparse.Namespace) -> None:
    """Options written after TRACE (before ``--``) are parsed too: argparse would take them
    for the program's arguments."""
    cmd = list(args.cmd)
    if "--" in cmd:
        cut = cmd.index("--")
    else:  # argparse drops a "--" right after TRACE: then what follows is the program
        cut = len(cmd) if cmd and cmd[0].startswith("-") else 0
    if cut:
        late = argparse.ArgumentParser(prog="sonarhil trace replay", add_help=False, argument_default=argparse.SUPPRESS)
        _options(late)
        late.parse_args(cmd[:cut], namespace=args)
    args.cmd = cmd[cut:]


def load_recording(path: str) -> Recording:
    from sonarhil.trace import open_trace

    with open_trace(path) as stream:
        try:
            return Recording.from_events(stream)
        except TraceFormatError as exc:
            raise ValueError(f"{path}: {exc}") from None


_TTY = re.compile(r"(?<!\{)\{(\w+)_tty\}(?!\})")


def _check_ttys(cmd: list[str], recording: Recording) -> None:
    """A ``{srf02_tty}``/``{tic_tty}`` for a port the recording has no serial traffic on would
    be replaced by an empty string (nothing serves it): the program then fails on a path ''
    with its own traceback. Say so before starting anything."""
    for arg in cmd:
        for port in _TTY.findall(arg):
            if port not in recording.serial:
                have = ", ".join(sorted(recording.serial)) or "none"
                raise ValueError(
                    f"{{{port}_tty}}: the recording has no serial traffic on port {port} to serve "
                    f"(its serial ports: {have})"
                )


def run(args: argparse.Namespace) -> int:
    _late_options(args)
    bench = resolve(load_bench(args.bench) if args.bench else {}, seed=args.seed, target_cm=args.target_cm)
    if args.against_emulator:
        from conformance.trace_replay import against_emulator

        if args.cmd:
            raise ValueError("--against-emulator runs no program: leave out -- CMD")
        tolerance_ns = UNTIMED_NS if args.tolerance_us is None else args.tolerance_us * 1000
        return against_emulator(args.recording, bench, trace_path=args.trace, tolerance_ns=tolerance_ns)
    cmd = command_of(args, "sonarhil trace replay [options] TRACE -- CMD ARGS...")
    recording = load_recording(args.recording)
    _check_ttys(cmd, recording)
    state = ReplayState()
    header = {"command": "trace replay", "recording": args.recording, "argv": cmd}
    try:
        with ServedRig(
            bench,
            header,
            trace_path=args.trace,
            client=True,
            build_rig=lambda clock: replay_rig(clock, recording, state),
        ) as served:
            status = run_program(served, cmd, "sonarhil trace replay")
    finally:
        sys.stdout.flush()
    for d in state.divergences[:1]:
        print(f"sonarhil trace replay: diverged: {d.describe()}", file=sys.stderr)
    if not state.divergences:
        for left in state.unconsumed:
            print(f"sonarhil trace replay: the program stopped early: {left}", file=sys.stderr)
    matched = sum(done for done, _ in state.progress.values())
    if state.ok:
        ports = ", ".join(f"{p} {done}" for p, (done, _) in state.progress.items())
        print(f"sonarhil trace replay: all {matched} recorded requests matched ({ports})", file=sys.stderr)
        return status
    return 1
