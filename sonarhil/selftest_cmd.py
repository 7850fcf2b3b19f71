"""`sonarhil selftest`: the datasheet checks (sonarhil/selftest/) on the emulators, and with
``--port`` / ``--tic-port`` / ``--i2c-bus`` / ``--spi`` on real parts through the kernel's
interfaces; a table device | check | emulator | hardware, or ``--json``; ``--write-bench``
turns the hardware's answers into a bench file for ``sonarhil serve --bench``."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path
from typing import Any

from sonarhil.options import HelpFormatter, check_report_path
from sonarhil.selftest.targets import NEEDS, SETUP_HINT

DESCRIPTION = """\
Run the checks each device's datasheet states (docs/devices/, fact IDs in the last column): the
SRF02's reply lengths, 65 ms busy window, readiness by 70 ms, silence while ranging, units,
auto-tuned minimum and address change; the CMPS03's registers, word range, byte/word agreement
and update period; the ADNS-3080's IDs, Motion latching, delta clearing and timing minimums;
the Tic's variables, command timeout, safe start and motion to a target.

They always run on the emulators (with --bench, on the emulators as that bench configures
them). Given ports, the same checks run on real parts through the real kernel interfaces:
--port (SRF02 in serial mode), --tic-port, --i2c-bus (CMPS03 at 0x60, an SRF02 in I2C mode at
0xE0), --spi (ADNS-3080). A check that needs a physical set-up (a target at a known distance,
turning the compass, moving the mouse sensor) asks for it on a terminal; otherwise it is "not
run" with the set-up in words, or run as set up with --yes. Exit status: 0 no check failed,
1 a check failed, 2 a usage error."""

EPILOG = """\
examples:
  sonarhil selftest                                        the emulators alone
  sonarhil selftest --port /dev/ttyUSB0 --target-cm 100    an SRF02 on a USB serial adapter
  sonarhil selftest --i2c-bus 1 --spi /dev/spidev0.0       CMPS03 (and an I2C SRF02), ADNS-3080
  sonarhil selftest --port /dev/ttyUSB0 --write-bench my-part.toml
                                                           then: sonarhil serve --bench my-part.toml
  sonarhil selftest --bench bench.toml --json              the emulators as a bench sets them up"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "selftest",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--bench", metavar="FILE", help="configure the emulators from this bench file (default: none)")
    p.add_argument("--port", metavar="TTY", help="the real SRF02's serial port (9600 8N2), e.g. /dev/ttyUSB0")
    p.add_argument("--tic-port", metavar="TTY", help="the real Tic's serial port (9600 8N1)")
    p.add_argument("--i2c-bus", metavar="N", type=int, help="the real I2C bus /dev/i2c-N (CMPS03, an I2C SRF02)")
    p.add_argument("--spi", metavar="PATH", help="the real ADNS-3080's spidev node, /dev/spidevB.C")
    p.add_argument(
        "--target-cm", metavar="CM", type=float, default=None, help="the known target distance (default: 100)"
    )
    p.add_argument("--yes", action="store_true", help="every physical set-up is in place: do not ask")
    p.add_argument(
        "--device",
        action="append",
        choices=("srf02", "srf02-i2c", "cmps03", "adns3080", "tic"),
        help="only this device's checks; repeat for more (default: all)",
    )
    p.add_argument("--no-emulator", action="store_true", help="do not run the checks on the emulators")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--write-bench", metavar="FILE", help="write a bench file with what the hardware did")
    p.set_defaults(func=run)


def _hardware(args: argparse.Namespace) -> Any | None:
    from sonarhil.selftest.targets import HardwareTarget, ask

    if args.port is None and args.tic_port is None and args.i2c_bus is None and args.spi is None:
        return None
    if args.i2c_bus is not None and not 0 <= args.i2c_bus <= 1023:
        raise ValueError(f"--i2c-bus must be 0..1023, got {args.i2c_bus}")
    confirm = ask if sys.stdin.isatty() and not args.yes else None
    target_cm = 100.0 if args.target_cm is None else args.target_cm
    return HardwareTarget(
        port=args.port,
        tic_port=args.tic_port,
        i2c_bus=args.i2c_bus,
        spi=args.spi,
        target_cm=target_cm,
        confirm=confirm,
        assume_setup=args.yes,
    )


def run(args: argparse.Namespace) -> int:
    from sonarhil.selftest.runner import all_checks, bench_text, run_checks
    from sonarhil.selftest.targets import EmulatorTarget

    if args.target_cm is not None and not 0 < args.target_cm <= 1000:
        raise ValueError(f"--target-cm must be a distance above 0 and at most 1000 cm, got {args.target_cm:g}")
    checks = [c for c in all_checks() if not args.device or c.device in args.device]
    hardware = _hardware(args)
    if args.write_bench and hardware is None:
        raise ValueError("--write-bench needs a hardware run (--port, --tic-port, --i2c-bus or --spi)")
    check_report_path("--write-bench", args.write_bench)  # before a session that may take minutes
    if args.no_emulator and hardware is None:  # else nothing runs and an empty table "passes"
        raise ValueError("--no-emulator needs a hardware run (--port, --tic-port, --i2c-bus or --spi)")
    if hardware is not None:
        hardware.open_all()  # a wrong path is a usage error, before anything runs
    columns: dict[str, Any] = {}
    measured: dict[str, dict[str, Any]] = {}
    if not args.no_emulator:
        emulator = EmulatorTarget(args.bench, target_cm=args.target_cm)
        columns["emulator"] = run_checks(emulator, checks)
        measured["emulator"] = emulator.records
    if hardware is not None:
        try:
            columns["hardware"] = run_checks(hardware, checks)
        finally:
            hardware.close()
        measured["hardware"] = hardware.records
    bench = None
    if args.write_bench and hardware is not None:
        when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        bench = bench_text(hardware.records, columns["hardware"], f"written by sonarhil selftest, {when}")
        _write_bench(Path(args.write_bench), bench)
    if args.json:
        print(json.dumps({**_as_json(checks, columns, bench, args), "measured": measured}, indent=1))
    else:
        _print_table(checks, columns)
        if bench is not None:
            print(f"bench file written: {args.write_bench} (sonarhil serve --bench {args.write_bench})")
    failed = any(o.status == "fail" for col in columns.values() for o in col.values())
    return 1 if failed else 0


def _write_bench(path: Path, text: str) -> None:
    from emulators.bench import BenchError, check_bench
    from emulators.config import read_toml

    check_bench(read_toml(text, str(path), BenchError).data, str(path))  # serve --bench will accept it
    path.write_text(text, encoding="utf-8")


def _as_json(checks: list[Any], columns: dict[str, Any], bench: str | None, args: argparse.Namespace) -> dict[str, Any]:
    rows = []
    for c in checks:
        row: dict[str, Any] = {"device": c.device, "check": c.name, "key": c.key, "facts": list(c.facts)}
        if c.setup:
            row["setup"] = c.setup
        for name, col in columns.items():
            row[name] = col[c.key].as_dict()
        rows.append(row)
    out: dict[str, Any] = {"checks": rows}
    counts = {name: _counts(col) for name, col in columns.items()}
    out["summary"] = counts
    if _needs_setup(columns):
        out["notes"] = [SETUP_HINT]
    if bench is not None:
        out["bench"] = {"path": args.write_bench, "text": bench}
    return out


def _needs_setup(columns: dict[str, Any]) -> bool:
    return any(o.status == "not run" and o.detail.startswith(NEEDS) for col in columns.values() for o in col.values())


def _counts(col: dict[str, Any]) -> dict[str, int]:
    out = {"pass": 0, "fail": 0, "not run": 0}
    for o in col.values():
        out[o.status] += 1
    return out


def _width() -> int:
    """Not a terminal: $COLUMNS if set (40..400), else 200 (rich's 80 would wrap every cell)."""
    try:
        return min(400, max(40, int(os.environ["COLUMNS"])))
    except (KeyError, ValueError):
        return 200


def _print_table(checks: list[Any], columns: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="sonarhil selftest: datasheet checks", show_lines=False)
    table.add_column("device")
    table.add_column("check")
    for name in ("emulator", "hardware"):
        table.add_column(name, overflow="fold")
    table.add_column("facts (docs/devices)")
    styles = {"pass": "green", "fail": "bold red", "not run": "yellow"}
    for c in checks:
        cells = []
        for name in ("emulator", "hardware"):
            o = columns.get(name, {}).get(c.key)
            cells.append(
                "-" if o is None else f"[{styles[o.status]}]{o.status}[/]" + (f": {o.detail}" if o.detail else "")
            )
        table.add_row(c.device, c.name, *cells, ", ".join(c.facts))
    console = Console(file=sys.stdout, width=None if sys.stdout.isatty() else _width())
    console.print(table)
    summary = "; ".join(
        f"{name}: " + ", ".join(f"{n} {k}" for k, n in _counts(col).items()) for name, col in columns.items()
    )
    console.print(summary)
    if _needs_setup(columns):
        console.print(f"not run (needs: ...): {SETUP_HINT}")
