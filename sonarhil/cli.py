"""`sonarhil` entry point. Each subcommand is a module here with ``add_parser(subparsers)`` and
``run(args) -> int``; `main` turns a refused input (ValueError, OSError) into one line and exit 2,
and any other exception into one line too (the traceback with SONARHIL_DEBUG=1).

`main` imports only the module of the command on its command line: importing them all (the
emulators, numpy, the conformance rules) took most of a ``sonarhil --help``. The others are
listed by their one-line `SUMMARIES`, kept here for that reason; a command without a summary
is imported to be listed."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any

from sonarhil.help_format import HelpFormatter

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
# each command's line in `sonarhil --help` (its parser's ``help``), so that listing needs no import
SUMMARIES = {
    "run": "tour a scenario through the emulated devices, map it and score the map (the main job)",
    "serve": "serve the emulated devices on ptys, /dev/i2c-N and spidev for your programs, until Ctrl-C",
    "exec": "run one program against the emulated devices and exit with its status",
    "check": "check a recorded trace against the conformance rules (exit 1 on findings at --fail-on)",
    "conform": "run a program against the emulators and judge it: every rule, its readings, one report",
    "golden": "check the golden traces in traces/ against fresh recordings, or re-record them",
    "trace": "show, diff, export (VCD), import and replay recorded traces",
    "selftest": "the datasheet checks on the emulators and, given ports, on real parts",
    "fuzz": "fault campaigns: find the smallest fault schedule that breaks a program, and replay it",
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


class _Commands(argparse._SubParsersAction):
    """The subcommands' action: a command's parser gets its `SUMMARIES` line as its ``help``."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        if name in SUMMARIES:
            kwargs.setdefault("help", SUMMARIES[name])
        return super().add_parser(name, **kwargs)


class _Version(argparse.Action):
    """``--version`` as argparse's, the version looked up only when asked for."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, nargs=0, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any) -> None:
        from sonarhil import version

        formatter = parser._get_formatter()
        formatter.add_text(f"{parser.prog} {version()}")
        parser._print_message(formatter.format_help(), sys.stdout)
        parser.exit()


def build_parser(command: str | None = "") -> argparse.ArgumentParser:
    """The whole parser (every command's module imported), or with ``command`` (a name, or None
    for none) only that command's: the others are listed, by their summary, with no options."""
    parser = argparse.ArgumentParser(
        prog="sonarhil", description=DESCRIPTION, epilog=EPILOG, formatter_class=HelpFormatter
    )
    parser.add_argument("--version", action=_Version, help="show program's version number and exit")
    sub = parser.add_subparsers(dest="command", required=True, title="commands", metavar="COMMAND", action=_Commands)
    for name, module in SUBCOMMANDS.items():
        if command in ("", name) or name not in SUMMARIES:
            importlib.import_module(f"sonarhil.{module}").add_parser(sub)
        else:
            sub.add_parser(name, add_help=False)
    return parser


def command_of(argv: Sequence[str]) -> str | None:
    """The command a command line names: its first word that is not an option (the top level
    has only -h and --version, which take no value), if it is a command."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in SUBCOMMANDS else None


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
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(command_of(argv)).parse_args(argv)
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
            import traceback

            traceback.print_exc()
        print(f"{prefix} {describe_error(exc) or type(exc).__name__}", file=sys.stderr)
        return 2
    except Exception as exc:
        if _debug():
            import traceback

            traceback.print_exc()
            hint = ""
        else:
            hint = " (unexpected; set SONARHIL_DEBUG=1 for the traceback)"
        what = ": ".join(part for part in (type(exc).__name__, describe_error(exc)) if part)
        print(f"{prefix} {what}{hint}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
