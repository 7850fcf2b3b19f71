"""`sonarhil run`: the main job. A scenario's robot tour through the emulated devices, mapped.

    sonarhil run [SCENARIO] [--scenario NAME|PATH] [--out DIR] [--seed N]
                 [--method grid|paper|arcs] [--localization corrected|paper|matched] [--cell-cm CM]
                 [--stops N] [--no-calibrate] [--compare] [--realtime] [--no-progress]

Builds the world from the scenario (default: the embedded ``arena``), the rig of emulated
devices sensing it, and opens the ports as a user's program would: pyserial URLs
``sonarhil://srf02`` (9600 8N2) and ``sonarhil://tic`` (9600 8N1), an smbus2-compatible
bus for the CMPS03, an spidev-compatible device for the ADNS-3080. The real mapper
(mapper/: host drivers, acquisition, dead reckoning, map building) runs over them; every
byte is traced. At the first stop, before the first sweep, the CMPS03 is calibrated as its
notes say (255 to register 15 facing N, E, S, W in turn): the world turns the robot in
place to each point (the operator's part) while the mouse is polled, then back to the
start heading (``--no-calibrate`` skips it). In virtual time (the default) the run is
deterministic and far faster than real time; ``--realtime`` runs the same stack on the
wall clock, with the two serial devices behind real ptys (pyserial opens /dev/pts/N).

Writes into ``--out`` (default ``out/<scenario>-<method>/``): map.png, map.npz, trace.jsonl,
report.json, with ``--compare`` compare.png (see docs/mapper.md). An earlier run's files there
are removed first and each file is written whole (sonarhil/run_outputs.py); SIGINT or SIGTERM
stop the tour where it is, write what it mapped with ``"status": "interrupted"`` and exit 130.
The pieces: emulators/session.py (world, rig, trace, ports, the operator and observer),
mapper/mission.py (the tour), mapper/evaluation.py (the report and the outputs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

from emulators.clock import NS_PER_S
from emulators.session import DEFAULT_SCENARIO, MissionSession, robot_mounts
from emulators.world.scenario import Scenario, load_scenario
from mapper.evaluation import MissionTruth, accuracy, evaluate_mission, write_outputs
from mapper.localization_corrected import LOCALIZATIONS
from mapper.mapping import METHODS, MapBuilder, make_builder
from mapper.mission import SRF02_MAX_CM, MissionConfig, MissionInterrupted, MissionResult, run_mission
from sonarhil import options
from sonarhil.options import HelpFormatter
from sonarhil.run_outputs import RunDirectory, interrupted_report, interrupts_as_keyboard_interrupt, signals_deferred


def _firmware_session(path: str) -> Any:
    """--firmware's session class (a missing file: refused); the co-simulation (ucsim, the
    robot link) is imported only for it."""
    from emulators.cosim.session import firmware_mission

    return firmware_mission(path)


def _prepare_out(out: str) -> Path:
    outdir = Path(out)
    if outdir.exists() and not outdir.is_dir():
        raise ValueError(f"--out {outdir}: exists and is not a directory")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {outdir}: cannot create the directory: {exc.strerror or exc}") from None
    return outdir


class _Progress:
    """The stops as a rich progress bar on stderr (``mapper.mission.run_mission``'s ``progress``).

    Redrawn at each stop and twice a second for the elapsed time: rich's default, ten redraws a
    second from its own thread, cost the default run about 3 % of its CPU on a terminal."""

    def __init__(self, name: str, clock) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

        self.name, self.clock = name, clock
        self.task: TaskID | None = None
        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=False,
            refresh_per_second=2,
        )
        self.bar.start()

    def __call__(self, done: int, total: int) -> None:
        if self.task is None:
            self.task = self.bar.add_task(f"{self.name}: stop", total=total)
        if done:
            self.bar.update(
                self.task,
                advance=1,
                description=f"{self.name}: stop {done}/{total}, sim {self.clock.now_ns() / NS_PER_S:7.1f} s",
                refresh=True,
            )


DESCRIPTION = """\
The main job: drive the robot of a scenario on its tour through the emulated devices, build a
map from what they report, and score it against the scenario's ground truth.

At each stop the mapper turns the SRF02 with the Tic stepper through 12 readings 30 degrees
apart, reads the heading from the CMPS03 and, while driving to the next stop, the displacement
from the ADNS-3080; it reaches the devices only through their ports, as on the robot (pyserial
URLs sonarhil://srf02 at 9600 8N2 and sonarhil://tic at 9600 8N1, an smbus2-compatible I2C bus,
an spidev-compatible SPI device). At the first stop it first calibrates the compass: the robot
faces magnetic N, E, S and W in turn and 255 is written to register 15 at each.

By default the run is in virtual time: deterministic (same seed, same trace, byte for byte)
and far faster than real time. --realtime runs the same stack on the wall clock, with the two
serial devices behind real ptys.

Writes into the output directory (default out/SCENARIO-METHOD/, e.g. out/arena-grid/): map.png
(the map in the scenario's frame, axes in metres, with the true walls, the true and estimated
paths, a legend, a scale bar and magnetic north), map.npz (the map arrays), trace.jsonl (every
byte on every port) and report.json ("status": "complete", wall precision and recall within
5 cm, free-space IoU, pose error per stop, simulated and wall time); with --compare also
compare.png, the grid and paper maps of the same sweeps side by side. An earlier run's files
in that directory are removed first. Ctrl-C (SIGINT) or SIGTERM stops the tour where it is:
what was mapped so far is written, report.json says "status": "interrupted", exit status 130.
Embedded scenarios: arena (5 rooms, doorways, rubble, a glossy floor, 24 stops; the default)
and paper-fig3 (the paper's Fig. 3: three sweeps). A scenario file is TOML (docs/world.md)."""

EPILOG = """\
examples:
  sonarhil run                                   the embedded arena, into out/arena-grid/
  sonarhil run paper-fig3 --method paper         the paper's Fig. 3 with the paper's algorithm
  sonarhil run paper-fig3 --compare              and its grid and paper maps side by side
  sonarhil run my-arena.toml --out out/mine --seed 3
  sonarhil run --stops 2 --no-calibrate          a quick look: two stops, no compass calibration
  sonarhil run --realtime                        the same over real ptys, in wall time"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "run",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    parser.add_argument(
        "scenario",
        nargs="?",
        default=None,
        metavar="SCENARIO",
        help=f"an embedded scenario's name or a scenario TOML file (default: {DEFAULT_SCENARIO})",
    )
    parser.add_argument(
        "--scenario", dest="scenario_opt", metavar="NAME|PATH", default=None, help="the same, as an option"
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory (default: out/SCENARIO-METHOD, e.g. out/arena-grid); an earlier run's outputs "
        "there are removed first",
    )
    parser.add_argument(
        "--seed",
        type=options.seed,
        default=None,
        metavar="N",
        help=f"noise seed of the world and every device, 0..{options.SEED_MAX} (default: the scenario's "
        "seed, 0 if its file sets none)",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="grid",
        help="map method: grid, a log-odds occupancy grid; paper, the paper's algorithm exactly; arcs, wall and "
        "corner hypotheses from arcs across stops (default: grid)",
    )
    parser.add_argument(
        "--localization",
        choices=LOCALIZATIONS,
        default="corrected",
        help="corrected: dead reckoning that distrusts low-SQUAL mouse polls and a compass the mouse's turn "
        "disagrees with; paper: the paper's open-loop dead reckoning (default: corrected)",
    )
    parser.add_argument(
        "--cell-cm",
        type=options.cell_cm,
        default=5.0,
        metavar="CM",
        help=f"map cell size in cm, {options.num(options.CELL_MIN_CM)}..{options.num(options.CELL_MAX_CM)} "
        "(default: 5)",
    )
    parser.add_argument(
        "--stops",
        type=options.stops,
        default=None,
        metavar="N",
        help=f"only the first N stops of the tour, {options.STOPS_MIN}..{options.STOPS_MAX} (default: all)",
    )
    parser.add_argument(
        "--no-calibrate", action="store_true", help="skip the compass calibration (N, E, S, W turns) at the first stop"
    )
    parser.add_argument(
        "--realtime", action="store_true", help="run on the wall clock, the serial devices on real ptys"
    )
    parser.add_argument(
        "--compare",
        action="store_true",
        help="also draw compare.png: the grid and the paper map of this run's sweeps side by side",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument(
        "--firmware",
        metavar="FILE.ihx",
        default=None,
        help="the robot's 8051 firmware under s51 sweeps; the base station maps its reports (docs/firmware.md)",
    )
    parser.set_defaults(func=run)


def default_out(scenario: str, method: str) -> Path:
    """out/<scenario>-<method>/: runs of different scenarios or methods never share a directory."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", scenario).strip("._") or "scenario"
    return Path("out") / f"{safe}-{method}"


def _other_maps(result: MissionResult, truth: MissionTruth) -> dict[str, tuple[MapBuilder, dict[str, Any] | None]]:
    """--compare: every method's map of the same sweeps at the same estimated poses, with its accuracy."""
    maps: dict[str, tuple[MapBuilder, dict[str, Any] | None]] = {}
    canvas = result.builder.canvas
    for method in METHODS:
        if method == result.config.method:
            maps[method] = (result.builder, None)
            continue
        builder = make_builder(method, canvas)
        for stop, pose in zip(result.stops, result.est_poses):
            builder.integrate(stop.sweep, pose)
        acc = None
        if result.est_poses:
            acc = accuracy(
                canvas,
                builder.occupied(),
                builder.free(),
                result.est_poses,
                truth.stop_poses,
                truth.walls,
                sonar_offset_cm=truth.sonar_offset_cm,
                max_range_cm=SRF02_MAX_CM,
            )
        maps[method] = (builder, acc)
    return maps


def _tour(
    scenario: Scenario, config: MissionConfig, args: argparse.Namespace, outputs: RunDirectory, session_cls: Any
) -> tuple[str, MissionResult | None, dict[str, Any] | None, int | None]:
    """The mission in its session (``session_cls``: `MissionSession`, or the firmware's): (status,
    the result or what was done, the truth, the seed). A KeyboardInterrupt (SIGINT, SIGTERM)
    ends it early with status "interrupted"."""
    header = {"command": "run", "scenario": scenario.name, "method": args.method, "realtime": args.realtime}
    status, result, truth, seed = "complete", None, None, args.seed
    try:
        with session_cls(
            scenario, seed=args.seed, realtime=args.realtime, trace_path=outputs.partial("trace.jsonl"), header=header
        ) as session:
            progress = None if args.no_progress else _Progress(scenario.name, session.clock)
            try:
                result = run_mission(
                    session.ports, session.clock, config, session.operator, session.observer, progress=progress
                )
            except MissionInterrupted as exc:
                result, status = exc.partial, "interrupted"
            finally:
                if progress:
                    progress.bar.stop()
            truth, seed = session.truth(), session.seed
    except KeyboardInterrupt:  # while the session started or closed
        status = "interrupted"
    return status, result, truth, seed


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    if args.scenario and args.scenario_opt and args.scenario != args.scenario_opt:
        raise ValueError(f"two scenarios given: {args.scenario!r} and --scenario {args.scenario_opt!r}")
    scenario = load_scenario(args.scenario_opt or args.scenario or DEFAULT_SCENARIO)
    mounts = robot_mounts(scenario)
    config = MissionConfig.build(
        sonar=mounts["sonar"],
        mouse=mounts["mouse"],
        method=args.method,
        cell_cm=args.cell_cm,
        max_stops=args.stops,
        calibrate=not args.no_calibrate,
        localization=args.localization,
    )
    outdir = _prepare_out(args.out or str(default_out(scenario.name, args.method)))
    session_cls = MissionSession if args.firmware is None else _firmware_session(args.firmware)
    outputs = RunDirectory(outdir)
    outputs.clear()  # an earlier run's files go before this run writes any
    with interrupts_as_keyboard_interrupt():
        status, result, truth, seed = _tour(scenario, config, args, outputs, session_cls)
        with signals_deferred() as deferred:  # the outputs are written whole, then a signal counts
            outputs.commit("trace.jsonl")
            n = 0 if result is None or truth is None else min(len(result.est_poses), len(truth["stop_poses"]))
            if result is None or truth is None or n == 0:
                report = interrupted_report(scenario.name, args.method, seed, started)
                outputs.write_text("report.json", json.dumps(report, indent=2) + "\n")
                print(
                    f"{scenario.name}: interrupted before the first sweep; wrote {outdir}/report.json", file=sys.stderr
                )
                return 130
            result = dataclasses.replace(result, est_poses=result.est_poses[:n], stops=result.stops[:n])
            truth["stop_poses"] = truth["stop_poses"][:n]
            meta = {
                "status": status,
                "scenario": scenario.name,
                "method": args.method,
                "localization": args.localization,
                "seed": seed,
                "realtime": args.realtime,
            }
            mission_truth = MissionTruth(**truth)
            evaluation = evaluate_mission(
                result, mission_truth, meta=meta, wall_s=time.perf_counter() - started, max_range_cm=SRF02_MAX_CM
            )
            written = write_outputs(
                outdir,
                result,
                evaluation,
                north_deg=scenario.north_deg,
                compare=_other_maps(result, mission_truth) if args.compare else None,
                started=started,
            )
    r = evaluation.report
    print(
        f"{r['scenario']}: {r['stops']} stop{'' if r['stops'] == 1 else 's'}"
        f"{'' if status == 'complete' else ' (interrupted)'}, method {r['method']}, "
        f"walls precision {r['walls']['precision']:.2f} recall {r['walls']['recall']:.2f}, "
        f"free IoU {r['free']['iou']:.2f}, quality score {r['quality']['score']:.2f}, "
        f"pose error mean {r['pose']['mean_err_cm']:.1f} cm "
        f"max {r['pose']['max_err_cm']:.1f} cm; compass "
        f"{'calibrated' if r['compass']['calibrated'] else 'not calibrated'}; simulated {r['time']['sim_s']:.1f} s "
        f"in {r['time']['wall_s']:.1f} s wall"
    )
    print(f"wrote {outdir}/{', '.join(['trace.jsonl', *written])}")
    return 130 if status == "interrupted" or deferred.fired else 0
