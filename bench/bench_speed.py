"""The default run's speed, whole process, trace written: the fast paths against the exact
models measured in the same run, the trace bytes compared, and where the time goes.

1. ``sonarhil run --out DIR --no-progress`` (embedded arena, seed 0, 24 stops, grid) as a
   separate process, timed from start to exit (imports, tour, map, report, trace file):
   ``--repeat`` times with the fast paths and with ``SONARHIL_EXACT=1`` (the baseline),
   alternating, medians; CPU time (user + sys of the child) beside wall time, because on a
   loaded machine CPU time moves less. Ratio = simulated s / wall s of the whole process.
2. The two trace files must be byte-identical (exit 1 otherwise).
3. ``--profile``: one cProfile of each path's whole process, time by component (the module
   that spends it, own time; shared code such as Python's built-ins, numpy and the protocol/
   codecs counted as its callers') and by phase (the mission step that includes it).
"""

from __future__ import annotations

import argparse
import json
import os
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMPONENTS = [  # (label, path fragments of the modules whose own time counts)
    (
        "serial line + port",
        ("emulators/buses/serial", "emulators/ports/serial_port", "protocol/uart", "protocol_sonarhil"),
    ),
    ("ADNS-3080 model + SPI port", ("emulators/devices/adns3080", "emulators/ports/spidev")),
    ("floor / drive (mouse motion, SQUAL)", ("emulators/world/floor", "emulators/world/drive", "geometry")),
    ("Tic model", ("emulators/devices/tic",)),
    ("SRF02 / CMPS03 models, sonar, i2c", ("devices/srf02", "devices/cmps03", "world/sonar", "buses/i2c", "smbus")),
    ("trace writer (JSON)", ("emulators/trace", "protocol/trace", "json/")),
    ("virtual clock", ("emulators/clock",)),
    ("host drivers (mapper/drivers)", ("mapper/drivers",)),
    ("mission + acquisition (orchestration)", ("mapper/mission", "mapper/acquisition", "mapper/clock")),
    (
        "mapping + evaluation + render",
        ("mapper/mapping", "mapper/evaluation", "mapper/render", "mapper/local", "mapper/quality", "PIL/"),
    ),
    (IMPORTS := "imports (finding, compiling, running modules)", ("<frozen importlib", "importlib/")),
    ("start-up and the rest of ours (cli, session, rig, world)", ("/sonarhil/", "/emulators/", "/mapper/")),
]
# code whose own time is its callers' (by the time each caller spent in it): Python's
# built-ins, the standard library and numpy, the codecs in protocol/ (a model's or a driver's
# work), dataclass-generated methods (``<string>``)
SHARED = ("~", "<string>", "/lib/python3", "site-packages/numpy", "/protocol/")
PHASES = [
    ("mouse polling while driving/turning (Acquisition._track)", "acquisition.py", "_track"),
    ("Tic wait_settled (sweeps)", "drivers/tic.py", "wait_settled"),
    ("ranging (SRF02 driver)", "drivers/srf02.py", "range_cm"),
    ("map integration", "mapper/mapping", "integrate"),
    ("evaluation", "evaluation.py", "evaluate_mission"),
    ("outputs (png, npz, report)", "run.py", "write_outputs"),
]


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, float, float]:
    """(wall s, child CPU s, spawn perf_counter, exit perf_counter) of one whole process (also
    bench/bench_ceiling.py's)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    t1 = time.perf_counter()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return t1 - t0, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), t0, t1


def run_once(out: Path, exact: bool) -> tuple[float, float, float]:
    """(wall s, child CPU s, simulated s) of one whole `sonarhil run` process."""
    env = dict(os.environ, SONARHIL_EXACT="1" if exact else "0")
    wall, cpu, _, _ = timed([sys.executable, "-m", "sonarhil", "run", "--out", str(out), "--no-progress"], env)
    sim = json.loads((out / "report.json").read_text())["time"]["sim_s"]
    return wall, cpu, sim


def profile(out: Path, exact: bool) -> pstats.Stats:
    """cProfile of one whole `sonarhil run` process (imports included, as in the timing)."""
    env = dict(os.environ, SONARHIL_EXACT="1" if exact else "0")
    stats = out.with_suffix(".pstats")
    run = ["-m", "sonarhil", "run", "--out", str(out), "--no-progress"]
    cmd = [sys.executable, "-m", "cProfile", "-o", str(stats), *run]
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return pstats.Stats(str(stats))


def _own_component(file: str) -> str | None:
    """The component whose own time a function of ``file`` is; None: its callers' (`SHARED`)."""
    f = file.replace("\\", "/")
    for label, frags in COMPONENTS[:-1]:
        if any(fr in f for fr in frags):
            return label
    if f.startswith(SHARED[:2]) or any(fr in f for fr in SHARED[2:]):
        return None
    last_label, last_frags = COMPONENTS[-1]
    return last_label if any(fr in f for fr in last_frags) else "other"


def _components_of(raw: dict, func: tuple, memo: dict, active: set) -> dict[str, float]:
    """Shares (summing to 1) of the components ``func``'s own time belongs to: its own, or
    for shared code its callers', weighted by the time each caller spent in it."""
    if func in memo:
        return memo[func]
    own = IMPORTS if func[2] == "<module>" else _own_component(func[0])  # a module's body: its import
    if own is not None:
        return memo.setdefault(func, {own: 1.0})
    callers = raw[func][4]
    weight = sum(edge[2] for edge in callers.values())
    if func in active or not callers or weight <= 0:
        return {"other": 1.0}  # a cycle of shared code, or called only from the top
    active.add(func)
    shares: dict[str, float] = {}
    for caller, edge in callers.items():
        if caller not in raw:
            continue
        for label, part in _components_of(raw, caller, memo, active).items():
            shares[label] = shares.get(label, 0.0) + part * edge[2] / weight
    active.discard(func)
    return memo.setdefault(func, shares or {"other": 1.0})


def breakdown(stats: pstats.Stats) -> tuple[float, dict[str, float], dict[str, float]]:
    """cProfile's own time by component (shared code counted as its callers', so "other" is
    what no component calls: the top level) and inclusive time by phase."""
    raw = stats.stats  # type: ignore[attr-defined]
    total = sum(tt for (_, _, tt, _, _) in raw.values())
    comp = {label: 0.0 for label, _ in COMPONENTS}
    comp["other"] = 0.0
    memo: dict = {}
    for func, (_, _, tt, _, _) in raw.items():
        for label, part in _components_of(raw, func, memo, set()).items():
            comp[label] += tt * part
    phase = {}
    for label, file_frag, func in PHASES:
        phase[label] = sum(ct for (f, _, fn), (_, _, _, ct, _) in raw.items() if file_frag in f and fn == func)
    return total, comp, phase


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="whole runs of each path (default 3)")
    ap.add_argument("--profile", action="store_true", help="also profile each path's whole process (slow)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows: dict[bool, list[tuple[float, float, float]]] = {True: [], False: []}
        for i in range(args.repeat):
            for exact in (True, False):
                rows[exact].append(run_once(Path(tmp) / f"{'exact' if exact else 'fast'}{i}", exact))
        same = (Path(tmp) / "exact0" / "trace.jsonl").read_bytes() == (Path(tmp) / "fast0" / "trace.jsonl").read_bytes()
        size = (Path(tmp) / "fast0" / "trace.jsonl").stat().st_size
        med = {
            k: (statistics.median(r[0] for r in v), statistics.median(r[1] for r in v), v[0][2])
            for k, v in rows.items()
        }
        load = os.getloadavg()[0]
        print(f"default run (arena, seed 0, 24 stops, grid), whole process, trace written; load average {load:.1f}")
        for exact, label in ((True, "exact (SONARHIL_EXACT=1)"), (False, "fast paths (default)")):
            wall, cpu, sim = med[exact]
            print(
                f"  {label:26s} simulated {sim:.1f} s in {wall:6.2f} s wall ({cpu:5.2f} s CPU) -> "
                f"{sim / wall:6.1f}x real time ({sim / cpu:6.1f}x per CPU s)"
            )
        print(
            f"  fast / exact: x{med[True][0] / med[False][0]:.2f} wall, x{med[True][1] / med[False][1]:.2f} CPU; "
            f"trace {size:,} bytes, byte-identical: {'yes' if same else 'NO'}"
        )
        if args.profile:
            for exact in (True, False):
                total, comp, phase = breakdown(profile(Path(tmp) / f"prof{exact}", exact))
                print(f"profile ({'exact' if exact else 'fast'}), cProfile total {total:.2f} s:")
                print("  by component (own time): " + ", ".join(f"{k} {v / total:.0%}" for k, v in comp.items()))
                print("  by phase (inclusive):    " + ", ".join(f"{k} {v / total:.0%}" for k, v in phase.items()))
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
