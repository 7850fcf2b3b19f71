"""The ceiling of the default run's speed: what `sonarhil run` would take if the emulation cost
nothing, whole process, measured.

1. Record (bench/ceiling_record.py, its own process): ``sonarhil run --no-progress`` through
   the CLI's entry (embedded arena, seed 0, 24 stops, grid: the default run), with every
   object the mapper is handed (the SRF02 and Tic pyserial ports, the CMPS03's smbus, the
   ADNS-3080's spidev, the clock, the operator, the observer) seen through a recorder: each
   call with its arguments and the value returned, each attribute read and write, in order
   (bench/ceiling_tape.py). The recorded run's trace must be the plain run's, byte for byte.
2. Verify (bench/ceiling_replay.py --verify): the same mapper code on replay objects that
   check every access against the tape's next entry; the replay must make exactly the
   recorded calls and write the recorded run's map.npz, map.png and report.json (the wall
   times aside). Exit 1 otherwise.
3. Time, each row a separate process from start to exit (median of ``--repeat``, wall and the
   child's CPU, rows alternating): ``python -c pass``; the run's imports alone (every module
   the recorded run had loaded, in its order); the ceiling (bench/ceiling_replay.py: the host
   drivers, the acquisition and mission loop, dead reckoning, the map, the evaluation and the
   outputs on replay objects that hand out the recorded values in order and check nothing;
   no trace, there are no devices); and ``sonarhil run --no-progress --out DIR``, the real
   run (the baseline). The ceiling's outputs must be the recorded run's too.

The ceiling's parts are a timer split, not a profile: ``time.perf_counter()`` and
``time.process_time()`` read at the replay script's first line and at each phase boundary
(perf_counter is CLOCK_MONOTONIC, the parent's clock too, so the start-up is the child's first
line minus the parent's spawn time, the exit the parent's wait minus the last boundary). The
replay reading its recording (JSON) is not part of a run: it is shown and left out of the
ceiling's wall and CPU. What the replay objects themselves cost is shown as a row (their
calls in a bare loop, this process), an upper bound of what the ceiling still holds that a
free emulation would not.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))

from bench_speed import timed  # noqa: E402
from ceiling_tape import CALL, fast_objects, load_streams  # noqa: E402

IMPORTS_ONLY = (
    "import json, sys\n"
    "for name in json.load(open(sys.argv[1])):\n"
    "    try:\n"
    "        __import__(name)\n"
    "    except ImportError:\n"
    "        pass\n"
)
PARTS = [  # (label, phase key); the phases are the replay's perf_counter/process_time stamps
    ("start-up (interpreter, site)", "startup"),
    ("imports (mapper, numpy)", "imports"),
    ("drivers + mission loop on replayed ports", "mission"),
    ("dead reckoning (in the mission)", "localize"),
    ("map integration (in the mission)", "integrate"),
    ("evaluation (report, quality)", "evaluation"),
    ("outputs (map.npz, map.png, report.json)", "outputs"),
    ("exit (interpreter teardown)", "exit"),
]


def same_outputs(a: Path, b: Path) -> str | None:
    """None if ``a`` and ``b`` hold the same map.npz arrays, map.png bytes and report.json (the
    wall-clock fields aside), else what differs."""
    import numpy as np

    def report(d: Path) -> dict[str, Any]:
        r = json.loads((d / "report.json").read_text())
        for k in ("wall_s", "sim_per_wall"):
            r["time"].pop(k)
        return r

    if report(a) != report(b):
        return "report.json"
    if (a / "map.png").read_bytes() != (b / "map.png").read_bytes():
        return "map.png"
    with np.load(a / "map.npz") as x, np.load(b / "map.npz") as y:
        if sorted(x.files) != sorted(y.files):
            return "map.npz (arrays)"
        for k in x.files:
            if x[k].dtype != y[k].dtype or not np.array_equal(x[k], y[k]):
                return f"map.npz ({k})"
    return None


def replay_objects_cost(tape_dir: Path) -> tuple[float, int]:
    """(s, calls): every recorded call and attribute read made on the fast replay objects in a
    bare loop (no mapper): what the ceiling's replayed ports still cost."""
    streams, arity = load_streams(tape_dir / "streams.json")
    objects = fast_objects(streams, arity)
    calls = 0
    t0 = time.perf_counter()
    for obj, s in streams.items():
        inst = objects[obj]
        for name, values in s[CALL].items():
            f, n = getattr(inst, name), len(values)
            args = (0,) * (arity[obj][name] or 0)
            if not args:
                for _ in range(n):
                    f()
            elif len(args) == 1:
                for _ in range(n):
                    f(0)
            else:
                for _ in range(n):
                    f(*args)
            calls += n
        for name, values in s["get"].items():
            for _ in range(len(values)):
                getattr(inst, name)
            calls += len(values)
    return time.perf_counter() - t0, calls


def parts_of(stamps: dict[str, float], cpu: float, spawn: float, exit_: float) -> dict[str, dict[str, float]]:
    """One ceiling process's parts, ``"wall"`` and ``"cpu"`` s, from its stamps (perf_counter by
    name, process_time as ``cpu_<name>``: CPU since the process began, so its start-up is the
    first stamp), the parent's spawn and exit times and the child's whole CPU; ``load``:
    reading the recording, not part of a run."""

    def split(prefix: str, began: float, ended: float) -> dict[str, float]:
        def at(name: str) -> float:
            return stamps[prefix + name]

        inside = at("integrate_s") + at("localize_s")
        return {
            "startup": at("start") - began,
            "imports": at("imported") - at("start"),
            "load": at("loaded") - at("imported"),
            "mission": at("mission") - at("loaded") - inside,
            "integrate": at("integrate_s"),
            "localize": at("localize_s"),
            "evaluation": at("evaluated") - at("mission"),
            "outputs": at("written") - at("evaluated"),
            "exit": ended - at("written"),
        }

    return {"wall": split("", spawn, exit_), "cpu": split("cpu_", 0.0, cpu)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="timed processes of each row (default 3)")
    ap.add_argument("--stops", type=int, default=None, help="only the first N stops (default: the whole tour)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    py = sys.executable
    run_args = [] if args.stops is None else ["--stops", str(args.stops)]
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_ceiling_") as tmp:
        d = Path(tmp)
        tape, rec = d / "tape", d / "recorded"
        subprocess.run(
            [py, str(BENCH / "ceiling_record.py"), str(tape), str(rec), *run_args],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        n_entries = len(json.loads((tape / "tape.json").read_text()))
        verify = subprocess.run([py, str(BENCH / "ceiling_replay.py"), str(tape), str(d / "verified"), "--verify"])
        if verify.returncode != 0:
            print("FAIL: the checked replay is not the recorded run")
            return 1
        if (diff := same_outputs(rec, d / "verified")) is not None:
            print(f"FAIL: the checked replay wrote a different {diff}")
            return 1
        sim = json.loads((rec / "report.json").read_text())["time"]["sim_s"]
        rows: dict[str, list[tuple[float, float]]] = {k: [] for k in ("pass", "imports", "ceiling", "run")}
        parts: list[dict[str, Any]] = []
        for i in range(args.repeat):
            rows["pass"].append(timed([py, "-c", "pass"])[:2])
            rows["imports"].append(timed([py, "-c", IMPORTS_ONLY, str(tape / "modules.json")])[:2])
            phases = d / f"phases{i}.json"
            replay_cmd = [py, str(BENCH / "ceiling_replay.py"), str(tape), str(d / "ceiling"), "--phases", str(phases)]
            wall, cpu, spawn, exit_ = timed(replay_cmd)
            p = parts_of(json.loads(phases.read_text()), cpu, spawn, exit_)
            parts.append(p)
            rows["ceiling"].append((wall - p["wall"]["load"], cpu - p["cpu"]["load"]))
            real = d / f"run{i}"
            rows["run"].append(timed([py, "-m", "sonarhil", "run", "--no-progress", "--out", str(real), *run_args])[:2])
        problems = [f"the ceiling wrote a different {x}" for x in [same_outputs(rec, d / "ceiling")] if x]
        problems += [f"the plain run wrote a different {x}" for x in [same_outputs(rec, d / "run0")] if x]
        if (d / "run0" / "trace.jsonl").read_bytes() != (rec / "trace.jsonl").read_bytes():
            problems.append("the recorded run's trace is not the plain run's (the recorders changed the run)")
        if problems:
            print("FAIL: " + "; ".join(problems))
            return 1
        objects_s, objects_calls = replay_objects_cost(tape)
        n_modules = len(json.loads((tape / "modules.json").read_text()))
        replay_modules = json.loads((d / "phases0.json").read_text())["modules"]
    load_after = os.getloadavg()
    what = "default run" if args.stops is None else f"sonarhil run --stops {args.stops}"
    report(
        what,
        rows,
        parts,
        sim,
        n_entries,
        n_modules,
        replay_modules,
        (objects_s, objects_calls),
        load_before,
        load_after,
    )
    return 0


def report(
    what: str,
    rows: dict[str, list[tuple[float, float]]],
    parts: list[dict[str, Any]],
    sim: float,
    n_entries: int,
    n_modules: int,
    replay_modules: int,
    objects: tuple[float, int],
    load_before: tuple[float, float, float],
    load_after: tuple[float, float, float],
) -> None:
    def med(xs: list[float]) -> float:
        return statistics.median(xs)

    labels = {
        "pass": "python -c pass",
        "imports": f"the run's imports alone ({n_modules} modules)",
        "ceiling": "ceiling: the mapper's whole job on replayed ports",
        "run": "sonarhil run --no-progress --out DIR (baseline)",
    }
    print(f"{what}: {sim:.3f} s simulated; tape: {n_entries} entries; repeat {len(parts)}, medians")
    print(
        f"load average {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} before, "
        f"{load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} after"
    )
    print(f"{'':58s} {'wall s':>8s} {'CPU s':>8s} {'sim/wall':>9s} {'sim/CPU':>9s}")
    for key, label in labels.items():
        wall, cpu = med([r[0] for r in rows[key]]), med([r[1] for r in rows[key]])
        print(f"{label:58s} {wall:8.3f} {cpu:8.3f} {sim / wall:8.0f}x {sim / cpu:8.0f}x")
    c_wall, c_cpu = med([r[0] for r in rows["ceiling"]]), med([r[1] for r in rows["ceiling"]])
    r_wall, r_cpu = med([r[0] for r in rows["run"]]), med([r[1] for r in rows["run"]])
    print(
        f"ceiling ratio: {sim / c_wall:.0f}x real time wall ({sim / c_cpu:.0f}x CPU); 1000x needs "
        f"<= {sim / 1000:.3f} s; the real run is {r_wall / c_wall:.1f}x the ceiling's wall "
        f"({r_cpu / c_cpu:.1f}x its CPU)"
    )
    print("ceiling by part (perf_counter/process_time at phase boundaries; medians per part):")
    print(f"  {'':56s} {'wall s':>8s} {'share':>6s} {'CPU s':>8s} {'share':>6s}")
    for label, key in PARTS:
        w, c = med([p["wall"][key] for p in parts]), med([p["cpu"][key] for p in parts])
        print(f"  {label:56s} {w:8.3f} {100 * w / c_wall:5.1f}% {c:8.3f} {100 * c / c_cpu:5.1f}%")
    lw, lc = med([p["wall"]["load"] for p in parts]), med([p["cpu"]["load"] for p in parts])
    print(f"  {'left out: the replay reading its recording':56s} {lw:8.3f} {'':6s} {lc:8.3f}")
    print(f"  the ceiling process imported {replay_modules} modules (no emulators, CLI or pyserial)")
    print(
        f"replay objects alone (their {objects[1]} calls and reads in a bare loop): {objects[0]:.3f} s, "
        f"inside the mission part"
    )
    print(
        "verified: the checked replay made the recorded calls, in order; the ceiling's and the checked "
        "replay's map.npz, map.png and report.json equal the recorded run's; the recorded trace is the plain run's"
    )


if __name__ == "__main__":
    sys.exit(main())
