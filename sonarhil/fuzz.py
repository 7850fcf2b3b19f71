"""`sonarhil fuzz`: fault campaigns against a program (or the project's own drivers), minimal
reproductions, replay. Argument parsing and printing; the campaign is conformance/fuzz*.py,
the self-check's drivers sonarhil/fuzz_drivers.py."""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emulators.bench import load_bench, resolve
from emulators.faults import ALL_FAULTS, FaultSchedule
from sonarhil.execute import expand
from sonarhil.options import HelpFormatter, bounded_float, bounded_int

if TYPE_CHECKING:
    from conformance.fuzz import Found, Target
    from conformance.fuzz_campaign import CampaignResult, Totals
    from conformance.fuzz_space import FuzzSpace

DEVICES = ("srf02", "tic", "cmps03", "adns3080")  # conformance.fuzz_space.DEVICES (a test keeps them equal)

DESCRIPTION = """\
Run a program again and again against the emulated devices, each run under a different
fault schedule drawn by Hypothesis (which faults, at which reply byte, address phase or
transfer), until the budget is spent or a run fails. A run fails when the program exits
non-zero or is killed, still runs after --timeout, breaks a conformance rule of severity
error (the faults themselves are not findings), or reports a reading other than what the
device presented (when this install has the readings check of sonarhil conform).

On a failure Hypothesis shrinks the schedule to a minimal one, and --out gets repro.json
(the schedule, the seed, the bench, the command), the failing run's trace.jsonl, summary.txt
and faults.toml (the schedule as [faults.*] tables for a bench file); the exit status is 1.
When the budget ends without a failure the exit status is 0.

The devices are served as under sonarhil exec (the same placeholders {srf02_tty} {tic_tty}
{i2c_bus} {i2c_dev} {spi_dev} {socket} and environment); faults go on the --device's buses:
srf02 (its serial bus, or its I2C address in I2C mode), tic (its serial line and I2C
address 14), cmps03 (I2C), adns3080 (SPI). Fault kinds (--faults, default: every kind that
applies): drop, duplicate, corrupt, delay, truncate, noise, reopen (serial); nak, busy,
corrupt, drop, duplicate, truncate (I2C); busy, corrupt, drop, duplicate, truncate (SPI);
reset on every bus (docs/faults.md).

Without -- CMD it fuzzes the project's own drivers in virtual time (a self-check, fast):
those of --device, or all seven (srf02 serial and I2C, tic serial without and with CRC and
I2C, cmps03, adns3080).

--firmware FILE.ihx fuzzes the robot's 8051 firmware instead of a program: each run
co-simulates it under s51 in virtual time (as conform --firmware), boots it and asks for two
sweeps, with the faults on the SRF02's serial line (drop, duplicate, corrupt, delay,
truncate, noise, reset). A run fails when a report does not come within --timeout virtual
seconds (default 6 here), a reported range is not what the SRF02 presented (0, the
firmware's "no echo", is right where a fault hit the reply), or a rule of severity error
breaks that no injected fault explains (docs/firmware.md).

--replay FILE runs the schedule of a reproduction file once (with CMD, or the file's own
command) and exits 1 if the failure reproduces, 0 if it does not.
"""

EPILOG = """\
examples:
  sonarhil fuzz --device srf02 --seconds 60 -- python3 my_driver.py {srf02_tty}
  sonarhil fuzz --device cmps03 --faults nak,busy --runs 200 -- ./compass-test {i2c_dev}
  sonarhil fuzz --replay out/fuzz/repro.json -- python3 my_driver.py {srf02_tty}
  sonarhil fuzz --device srf02 --workers 4 --seconds 300 -- python3 my_driver.py {srf02_tty}
  sonarhil fuzz --cluster tcp://127.0.0.1:8786 --device tic --seconds 600 -- ./tic-test {tic_tty}
  sonarhil fuzz --firmware firmware/build/sonar.ihx --runs 50    the 8051 firmware under s51
  sonarhil fuzz                                   self-check: the project's drivers, 100 runs each"""

runs_type = bounded_int(1, 10_000_000)
seconds_type = bounded_float(0.001, 30 * 86400.0)
workers_type = bounded_int(1, 256)
TIMEOUT_DEFAULT = 30.0


def faults_type(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in ALL_FAULTS]
    if not kinds or unknown:
        raise argparse.ArgumentTypeError(f"must be fault kinds from {', '.join(ALL_FAULTS)}, got {text!r}")
    return kinds


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "fuzz",
        usage="%(prog)s [-h] [--device DEV] [--faults KIND,...] [--seconds N | --runs N] [--seed N] "
        "[--bench FILE] [--out DIR] [--firmware FILE.ihx]\n            "
        "[--workers N | --cluster ADDRESS] [--replay FILE] [-- CMD ARGS...]",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    parser.add_argument(
        "--firmware",
        metavar="FILE.ihx",
        help="fuzz the robot's 8051 firmware under s51 in virtual time (faults on the SRF02's serial line; no CMD)",
    )
    parser.add_argument(
        "--scenario", default="paper-fig3", metavar="NAME", help="the world of --firmware (default paper-fig3)"
    )
    parser.add_argument("--device", choices=DEVICES, help="the device whose buses get the faults (needed with CMD)")
    parser.add_argument("--faults", type=faults_type, metavar="KIND,...", help="only these fault kinds")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument(
        "--seconds",
        type=seconds_type,
        metavar="N",
        help="budget in wall seconds (default with CMD: 60; without: per driver)",
    )
    budget.add_argument(
        "--runs", type=runs_type, metavar="N", help="budget in runs (default without CMD: 100 a driver)"
    )
    parser.add_argument(
        "--seed", type=bounded_int(0, 2**63 - 1), default=0, metavar="N", help="campaign seed (default 0)"
    )
    parser.add_argument(
        "--bench", metavar="FILE", help="TOML bench file (as sonarhil exec; its faults stay where not drawn)"
    )
    parser.add_argument("--target-cm", type=bounded_float(0.0, 1e6), metavar="CM", help="the sonar target (as exec)")
    parser.add_argument("--out", metavar="DIR", default="out/fuzz", help="where a failure is saved (default out/fuzz)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=workers_type, default=1, metavar="N", help="N rigs in parallel on a local cluster"
    )
    where.add_argument("--cluster", metavar="ADDRESS", help="run the chunks on the Dask scheduler at ADDRESS")
    parser.add_argument(
        "--timeout",
        type=seconds_type,
        default=TIMEOUT_DEFAULT,
        metavar="S",
        help="a run still going after S s hangs (--firmware: S virtual seconds without a report; default 6)",
    )
    parser.add_argument(
        "--shrink-seconds", type=seconds_type, default=120.0, metavar="S", help="time to shrink a failure (default 120)"
    )
    parser.add_argument("--replay", metavar="FILE", help="rerun a reproduction file's schedule once")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, metavar="-- CMD ARGS...", help="the program to fuzz")
    parser.set_defaults(func=run)


def _command(args: argparse.Namespace) -> list[str]:
    cmd = list(args.cmd)
    return cmd[1:] if cmd and cmd[0] == "--" else cmd


def _program_target(args: argparse.Namespace, cmd: list[str], device: str, bench_text: str, bench_name: str) -> Any:
    from conformance.fuzz_external import ExternalTarget

    return ExternalTarget(
        tuple(cmd), device, expand, bench_text, bench_name, seed=None, target_cm=args.target_cm, timeout_s=args.timeout
    )


def target_from(desc: dict[str, Any], cmd: list[str] | None, timeout_s: float | None = None) -> Target:
    """Rebuild a reproduction file's target (``cmd``, when given, replaces its command)."""
    from sonarhil.fuzz_drivers import HARNESSES, DriverTarget

    if desc.get("kind") == "driver":
        if desc.get("driver") not in HARNESSES:
            raise ValueError(f"reproduction file: unknown driver {desc.get('driver')!r}")
        return DriverTarget(str(desc["driver"]), int(desc.get("calls", 30)), int(desc.get("seed", 0)))
    if desc.get("kind") == "firmware":
        from conformance.fuzz_firmware import FirmwareTarget

        return FirmwareTarget.from_dict({**desc, **({"timeout_s": timeout_s} if timeout_s else {})})
    if desc.get("kind") != "program":
        kind = desc.get("kind")
        raise ValueError(f"reproduction file: target kind {kind!r} is not 'program', 'driver' or 'firmware'")
    from conformance.fuzz_external import ExternalTarget

    bench = desc.get("bench") or {}
    return ExternalTarget(
        tuple(cmd or desc["command"]),
        str(desc["device"]),
        expand,
        str(bench.get("text", "")),
        str(bench.get("name", "")),
        seed=desc.get("seed"),
        target_cm=desc.get("target_cm"),
        timeout_s=float(timeout_s or desc.get("timeout_s", 30.0)),
    )


def _executor(args: argparse.Namespace) -> AbstractContextManager[Any]:
    from conformance.fuzz_campaign import InProcess

    if args.cluster is None and args.workers == 1:
        return nullcontext(InProcess())
    from conformance.fuzz_cluster import dask_executor

    return dask_executor(workers=None if args.cluster else args.workers, address=args.cluster)


class Progress:
    """The progress line on stderr: redrawn twice a second on a terminal, else a line every
    10 s (a log); none with --quiet."""

    def __init__(self, label: str, quiet: bool) -> None:
        self.label = label
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.last = 0.0
        self.drawn = False

    def __call__(self, totals: Totals) -> None:
        if self.quiet or totals.seconds - self.last < (0.5 if self.tty else 10.0):
            return
        self.last = totals.seconds
        self.drawn = True
        if self.tty:
            print(f"\r{self.label}: {totals.line()}", end="", file=sys.stderr, flush=True)
        else:
            print(f"{self.label}: {totals.line()}", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.tty and self.drawn:
            print(file=sys.stderr)


def _campaign(
    args: argparse.Namespace, target: Target, space: FuzzSpace, label: str, runs: int | None
) -> CampaignResult:
    from conformance.fuzz_campaign import run_campaign
    from sonarhil.fuzz_drivers import DriverTarget

    work = Path(tempfile.mkdtemp(prefix="sonarhil-fuzz-"))
    progress = Progress(label, args.quiet)
    try:
        with _executor(args) as executor:
            database: Any
            if executor.local:
                database = str(Path(args.out) / ".hypothesis")
                slots = 1
            else:
                from conformance.fuzz_cluster import DaskExampleDatabase

                database = DaskExampleDatabase.create(executor.client)
                slots = executor.slots()
            external = not isinstance(target, DriverTarget)
            result = run_campaign(
                target,
                space,
                executor,
                work,
                runs=runs,
                seconds=args.seconds if runs is None else None,
                seed=args.seed,
                slots=slots,
                chunk_runs=4 if external else 25,
                shrink_s=args.shrink_seconds,
                database=database,
                progress=progress,
            )
            if result.found is not None:
                if result.totals.first_failure is not None:
                    n, s = result.totals.first_failure
                    print(f"{label}: first failing run after {n} run(s), {s:.1f} s; then shrinking")
                _save(args, result.found, target, label)
    finally:
        progress.done()
        shutil.rmtree(work, ignore_errors=True)
    print(f"{label}: {result.totals.line()}")
    return result


def _save(args: argparse.Namespace, found: Found, target: Target, label: str) -> None:
    from conformance.fuzz import save_found

    out = Path(args.out) if not label.startswith("driver ") else Path(args.out) / label.split(" ", 1)[1]
    path = save_found(found, target, out)
    schedule = FaultSchedule.from_dict(found.schedule)
    print(f"{label}: FAILED: {'; '.join(found.outcome.reasons)}")
    print(f"{label}: minimal schedule ({len(schedule.entries())} fault(s)): {schedule.describe()}")
    print(f"{label}: saved {path} (+ trace.jsonl, summary.txt, faults.toml)")


def _replay(args: argparse.Namespace, cmd: list[str]) -> int:
    from conformance.fuzz import read_reproduction

    doc = read_reproduction(args.replay)
    target = target_from(doc["target"], cmd or None, args.timeout if cmd else None)
    schedule = FaultSchedule.from_dict(doc["schedule"])
    work = Path(args.out) / "replay"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    outcome = target(schedule, work)
    print(f"replay: schedule {schedule.describe()}; faults injected {outcome.injected}; run files in {work}")
    if outcome.failed:
        print(f"replay: the failure reproduces: {'; '.join(outcome.reasons)}")
        return 1
    print("replay: no failure (the recorded one was: " + "; ".join(doc.get("reasons", [])) + ")")
    return 0


def _fuzz_firmware(args: argparse.Namespace, cmd: list[str]) -> int:
    """`fuzz --firmware`: the same campaign with the co-simulation as its runner."""
    from conformance.fuzz_firmware import FirmwareTarget, firmware_targets
    from conformance.fuzz_space import FuzzSpace
    from emulators.world.scenario import load_scenario

    if cmd:
        raise ValueError("--firmware fuzzes the firmware itself: give no CMD after it")
    if args.device not in (None, "srf02") or args.bench or args.target_cm is not None:
        raise ValueError("--firmware builds its own rig (the SRF02 on the 8051's UART): no --device, --bench, --target")
    if not Path(args.firmware).is_file():
        raise ValueError(f"--firmware {args.firmware}: no such file (build it with `make firmware`)")
    load_scenario(args.scenario)  # a bad name fails here, once, not in every run
    timeout = args.timeout if args.timeout != TIMEOUT_DEFAULT else 6.0
    target = FirmwareTarget(str(args.firmware), args.scenario, seed=None, timeout_s=timeout)
    space = FuzzSpace(firmware_targets(args.faults), max_at=target.max_at())
    runs = args.runs
    if runs is None and args.seconds is None:
        args.seconds = 60.0
    result = _campaign(args, target, space, "firmware", runs)
    return 1 if result.found is not None else 0


def _needs_hypothesis() -> None:
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        raise ValueError("sonarhil fuzz needs Hypothesis: pip install 'sonarhil[fuzz]'") from None


def run(args: argparse.Namespace) -> int:
    _needs_hypothesis()
    from conformance.fuzz_space import FuzzSpace, device_targets
    from sonarhil.fuzz_drivers import DEVICE_OF, DRIVERS, HARNESSES, DriverTarget

    cmd = _command(args)
    if args.replay:
        return _replay(args, cmd)
    if args.firmware is not None:
        return _fuzz_firmware(args, cmd)
    if cmd:
        if args.device is None:
            raise ValueError("--device is needed with a command: which device's buses get the faults")
        bench_text = Path(args.bench).read_text(encoding="utf-8") if args.bench else ""
        bench = resolve(load_bench(args.bench) if args.bench else {}, target_cm=args.target_cm)
        targets = device_targets(args.device, bench.options, args.faults)
        target = _program_target(args, cmd, args.device, bench_text, args.bench or "")
        runs = args.runs if args.runs is not None or args.seconds is not None else None
        if runs is None and args.seconds is None:
            args.seconds = 60.0
        result = _campaign(args, target, FuzzSpace(targets), args.device, runs)
        return 1 if result.found is not None else 0
    drivers = [d for d in DRIVERS if args.device is None or DEVICE_OF[d] == args.device]
    failed = False
    for name in drivers:
        kinds = HARNESSES[name].targets()
        if args.faults:
            kinds = {t: tuple(k for k in ks if k in args.faults) for t, ks in kinds.items()}
            kinds = {t: ks for t, ks in kinds.items() if ks}
            if not kinds:
                print(f"driver {name}: none of {','.join(args.faults)} applies; skipped")
                continue
        runs = args.runs if args.runs is not None or args.seconds is not None else 100
        result = _campaign(args, DriverTarget(name), FuzzSpace(kinds), f"driver {name}", runs)
        failed |= result.found is not None
    return 1 if failed else 0
