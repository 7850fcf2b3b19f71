"""`sonarhil` entry point. Each subcommand is a module here with ``add_parser(subparsers)`` and
``run(args) -> int``; `main` turns a refused input (ValueError, OSError) into one line and exit 2,
and any other exception into one line too (the traceback with SONARHIL_DEBUG=1)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from sonarhil import __version__
from sonarhil.options import HelpFormatter

# subcommand name -> module in this package; the order is the order of the help
SUBCOMMANDS = {
    "run": "run",
    "serve": "serve",
    "exec": "execute",
    "check": "check",
    "conform": "conform",
    "golden": "golden",
    "trace": "trace",
    "selftest": "selftest_cmd",
    "fuzz": "fuzz",
}

DESCRIPTION = """\
sonarhil emulates, byte for byte, the devices of a sonar-mapping robot (the SRF02 ultrasonic
ranger, the Tic stepper controller that turns it, the CMPS03 compass and the ADNS-3080 optical
mouse sensor) behind the ports real programs open: serial ptys, /dev/i2c-N and /dev/spidev
through an LD_PRELOAD shim, and in-process pyserial, smbus2 and spidev look-alikes. Every byte
is recorded in a trace, and conformance rules check traces."""

EPILOG = """\
examples:
  sonarhil run                                  map the embedded arena into out/arena-grid/
  sonarhil serve --bench bench.toml             serve the devices until Ctrl-C
  sonarhil exec -- i2cdetect -y {i2c_bus}       run one program against the devices
  sonarhil conform -- ./driver {srf02_tty}      run a program and judge it: every rule
  sonarhil check out/arena-grid/trace.jsonl     check a recorded trace
  sonarhil COMMAND --help                       what a command does, its options and defaults

exit status: 0 done; 1 findings or a failed check (check, conform, golden, selftest);
2 a usage error or a refused input (a bad option, file or trace); 130 an interrupted run;
exec exits with the program's own status.
Set SONARHIL_DEBUG=1 to see the traceback behind an error."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sonarhil", description=DESCRIPTION, epilog=EPILOG, formatter_class=HelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, title="commands", metavar="COMMAND")
    for module in SUBCOMMANDS.values():
        importlib.import_module(f"sonarhil.{module}").add_parser(sub)
    return parser


def _one_line(text: str) -> str:
    return " ".join(text.split())


def describe_error(exc: BaseException) -> str:
    """A refused input in words: an OSError as ``file: reason``, not ``[Errno 2] ...``."""
    if isinstance(exc, OSError) and exc.strerror:
        return _one_line(exc.strerror if exc.filename is None else f"{exc.filename}: {exc.strerror}")
    return _one_line(str(exc))


def _debug() -> bool:
    return os.environ.get("SONARHIL_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prefix = f"sonarhil {args.command}: error:"
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (``sonarhil ... | head``): stop quietly, as a shell tool does;
        # stdout goes to /dev/null so the interpreter's final flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, the shell's status for a writer whose reader closed
    except (ValueError, OSError) as exc:
        if _debug():
            traceback.print_exc()
        print(f"{prefix} {describe_error(exc) or type(exc).__name__}", file=sys.stderr)
        return 2
    except Exception as exc:
        if _debug():
            traceback.print_exc()
            hint = ""
        else:
            hint = " (unexpected; set SONARHIL_DEBUG=1 for the traceback)"
        what = ": ".join(part for part in (type(exc).__name__, describe_error(exc)) if part)
        print(f"{prefix} {what}{hint}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
