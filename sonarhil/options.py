"""What the subcommands share: bounded option types, the help formatter and the bench file's help.

The bounds of ``--seed`` and ``--target-cm`` are read from the file models in `emulators.config`
(the ``seed`` of a scenario or bench file, a bench file's ``target_cm``), so a value the command
line accepts is one a file accepts, and the other way round.
"""

from __future__ import annotations

import argparse
import math
import os
import typing
from pathlib import Path

import msgspec

from emulators.config import MAX_STOPS, BenchFile, ScenarioFile
from sonarhil.help_format import HelpFormatter as HelpFormatter  # what the subcommands import


def _bounds(model: type[msgspec.Struct], name: str) -> tuple[float, float]:
    """The inclusive (ge, le) bounds of field ``name`` of a msgspec model."""
    hint = typing.get_type_hints(model, include_extras=True)[name]
    meta = next(m for m in typing.get_args(hint)[1:] if isinstance(m, msgspec.Meta))
    assert meta.ge is not None and meta.le is not None, (model, name)
    return meta.ge, meta.le


SEED_MIN, SEED_MAX = (int(b) for b in _bounds(ScenarioFile, "seed"))
assert (SEED_MIN, SEED_MAX) == _bounds(BenchFile, "seed"), "scenario and bench seeds differ"
TARGET_MIN_CM, TARGET_MAX_CM = _bounds(BenchFile, "target_cm")
CELL_MIN_CM, CELL_MAX_CM = 1.0, 100.0  # the SRF02 ranges in whole cm; 100 cm leaves a 21 x 21 map
STOPS_MIN, STOPS_MAX = 1, MAX_STOPS  # a scenario has at most MAX_STOPS stops


def num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def bounded_int(lo: int, hi: int, note: str = "") -> typing.Callable[[str], int]:
    """An argparse ``type``: a decimal integer in lo..hi, else a usage error saying so."""

    def convert(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer between {lo} and {hi}{note}, got {text!r}")
        return value

    return convert


def bounded_float(lo: float, hi: float, note: str = "") -> typing.Callable[[str], float]:
    """An argparse ``type``: a finite number in lo..hi, else a usage error saying so."""

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"must be a number between {num(lo)} and {num(hi)}{note}, got {text!r}")
        return value

    return convert


seed = bounded_int(SEED_MIN, SEED_MAX, " (as seed in a scenario or bench file)")
target_cm = bounded_float(TARGET_MIN_CM, TARGET_MAX_CM, " (as target_cm in a bench file)")
cell_cm = bounded_float(CELL_MIN_CM, CELL_MAX_CM)
stops = bounded_int(STOPS_MIN, STOPS_MAX)


BENCH_HELP = f"""\
The bench file (--bench FILE) is a TOML file; every key is optional:
  seed = 0                   noise seed of every device, 0..{SEED_MAX} (--seed overrides it)
  target_cm = 100.0          distance of the fixed sonar target in cm, {num(TARGET_MIN_CM)}..{num(TARGET_MAX_CM)}
                             (--target-cm overrides it)
  timeout_ms = 2000          how long the shim waits for the emulator's answer to one call,
                             1..3600000 (default 2000; sets SONARHIL_TIMEOUT_MS)
  [srf02]
  mode = "serial"            "serial": the SRF02 bus on a pty, addresses 0..15;
                             "i2c": the SRF02 on the I2C bus only, 8-bit addresses 0xE0..0xFE
  addresses = [0]            one SRF02 per address (default [0] serial, [0xE0] I2C)
  i2c_busy = "nak"           I2C mode, while ranging: "nak" the address (as the part does) or
                             "ack" and read 0xFF
  busy = "fixed"             ranging time: the "fixed" 65 ms window (as the part does) or "echo"
                             (ends with the echo)
  busy_ms = 65.0             every ranging exactly this long, 0.001..70 ms (default: none, busy
                             decides; selftest --write-bench writes what a part did)
  version = 6                the software version get version and register 0 report, 1..254
  [devices]                  cmps03, tic, adns3080 = true or false (default: all true)
  [i2c]
  path = "/dev/i2c-1"        the emulated i2c-dev node (its N is {{i2c_bus}})
  bus_hz = 100000            I2C bus speed, 1000..5000000 Hz: the wire time of each transaction
  [spi]
  path = "/dev/spidev0.0"    the emulated spidev node of the ADNS-3080
  [faults.<target>]          inject faults on a serial endpoint (srf02, tic), an I2C device
                             (cmps03, srf02@0xe0, ...) or the SPI adns3080: seed, probabilities
                             drop, corrupt, duplicate, delay, truncate, noise, reopen, reset
                             (serial); nak, busy, corrupt, drop, duplicate, truncate, reset
                             (I2C); busy, corrupt, drop, duplicate, truncate, reset (SPI);
                             delay_ms, busy_ms, reopen_ms and a schedule (docs/faults.md)
A wrong key, type or value is refused before anything starts, with the file, line and key."""


def add_rig_options(parser: argparse.ArgumentParser) -> None:
    """serve's and exec's options: the bench file, the trace, the seed and the sonar target."""
    parser.add_argument(
        "--bench", metavar="FILE", help="TOML bench file choosing the devices, node paths and faults (see above)"
    )
    parser.add_argument(
        "--trace", metavar="FILE", help="write every byte on every port to FILE, JSON Lines (default: no trace)"
    )
    parser.add_argument(
        "--seed",
        type=seed,
        default=None,
        metavar="N",
        help=f"noise seed of every device, 0..{SEED_MAX} (default: the bench file's seed, else 0)",
    )
    parser.add_argument(
        "--target-cm",
        type=target_cm,
        default=None,
        metavar="CM",
        help=f"distance of the fixed sonar target in cm, {num(TARGET_MIN_CM)}..{num(TARGET_MAX_CM)} "
        "(default: the bench file's target_cm, else 100)",
    )


def check_report_path(option: str, path: str | None) -> None:
    """A file a command writes when its run is over (conform's reports, selftest's bench), checked
    before the run (a program or a hardware session may take minutes):
    a ValueError naming the option when it is a directory or its directory does not exist."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{option} {path}: is a directory, not a file")
    parent = p.parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: no such directory {str(parent)!r}")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"{option} {path}: the directory {str(parent)!r} is not writable")
