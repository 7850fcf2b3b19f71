"""Replay a recorded `sonarhil run` (bench/ceiling_record.py's TAPE_DIR): the mapper's whole job
with no emulation behind its ports.

    python bench/ceiling_replay.py TAPE_DIR OUT_DIR [--verify] [--phases FILE]

The very code `sonarhil run` runs on the mapper's side: `mapper.mission.run_mission` (the host
drivers, the acquisition, the mission loop, dead reckoning, the map), then
`mapper.evaluation.evaluate_mission` and `write_outputs` (map.npz, map.png, report.json), with
the mission configuration, ground truth and report fields the recorded run had (run.json).
Its ports, clock, operator and observer are bench/ceiling_tape.py's replay objects:

- default: the fast replay (streams.json), each method the next value it returned, nothing
  checked: the least the emulation could cost;
- ``--verify``: the checked replay (tape.json), every call, read and write compared with the
  tape's next entry; a difference, or a tape not used up, exits 1 with the entry.

No trace is written (there are no devices to trace). Imported: the standard library, numpy,
the mapper (and what it imports, Pillow for the figure when it draws it), not the emulators,
the CLI or pyserial. ``--phases FILE``: ``time.perf_counter()`` (CLOCK_MONOTONIC, the same
clock as the parent's on Linux) and ``time.process_time()`` at the script's first line and at
each phase boundary, as JSON.
"""

import time

T_START, CPU_START = time.perf_counter(), time.process_time()  # before any other import

import contextlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from ceiling_tape import Divergence, Ports, Tape, checked_objects, decode, fast_objects, load_streams  # noqa: E402

import mapper.mission as mission_mod  # noqa: E402
from mapper.evaluation import MissionTruth, evaluate_mission, write_outputs  # noqa: E402
from mapper.mission import MissionConfig, run_mission  # noqa: E402

T_IMPORTED, CPU_IMPORTED = time.perf_counter(), time.process_time()


def truth_of(data: dict[str, Any]) -> MissionTruth:
    walls = data["walls"]
    return MissionTruth(
        walls=np.array(walls["rows"], dtype=walls["dtype"]).reshape(walls["shape"]),
        stop_poses=decode(data["stop_poses"]),
        sonar_offset_cm=decode(data["sonar_offset_cm"]),
        turns=decode(data["turns"]),
        compass_calibrated=data["compass_calibrated"],
    )


# what run_mission makes through these factories gets the named methods timed (24-ish calls a run)
TIMED_IN_MISSION = {"make_builder": ("integrate", ("integrate",)), "make_localizer": ("localize", ("start", "move"))}


def _timing(fn: Any, spent: list[float]) -> Any:
    def timed(*args: Any, **kwargs: Any) -> Any:
        t, c = time.perf_counter(), time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t
            spent[1] += time.process_time() - c

    return timed


@contextlib.contextmanager
def timed_in_mission(spent: dict[str, list[float]]) -> Iterator[None]:
    """The map integration's and the dead reckoning's own time inside `run_mission` (wall,
    CPU s into ``spent["integrate"]``, ``spent["localize"]``): the builder and the localizer
    ``mapper.mission`` makes get those methods wrapped in a timer; restored afterwards."""
    real = {name: getattr(mission_mod, name) for name in TIMED_IN_MISSION}

    def factory(name: str) -> Any:
        key, methods = TIMED_IN_MISSION[name]
        spent[key] = [0.0, 0.0]

        def make(*args: Any) -> Any:
            made = real[name](*args)
            for m in methods:
                setattr(made, m, _timing(getattr(made, m), spent[key]))
            return made

        return make

    for name in TIMED_IN_MISSION:
        setattr(mission_mod, name, factory(name))
    try:
        yield
    finally:
        for name, fn in real.items():
            setattr(mission_mod, name, fn)


def replay(tape_dir: Path, out: Path, *, verify: bool) -> dict[str, float]:
    """The replayed run into ``out``; its phase boundaries (perf_counter s, and process_time s
    as ``cpu_<name>``) and the totals `timed_in_mission` kept (``integrate_s``, ``localize_s``).
    Raises `Divergence` (``verify``) if it is not the recorded run."""
    stamps = {"start": T_START, "imported": T_IMPORTED, "cpu_start": CPU_START, "cpu_imported": CPU_IMPORTED}

    def stamp(name: str) -> None:
        stamps[name], stamps[f"cpu_{name}"] = time.perf_counter(), time.process_time()

    run = json.loads((tape_dir / "run.json").read_text())
    finished = None
    if verify:
        objects, finished = checked_objects(Tape.load(tape_dir / "tape.json"))
    else:
        objects = fast_objects(*load_streams(tape_dir / "streams.json"))
    truth = truth_of(run["truth"])
    config_kwargs = {k: decode(v) for k, v in run["config_kwargs"].items()}
    spent: dict[str, list[float]] = {}
    stamp("loaded")
    config = MissionConfig.build(**config_kwargs)  # as `sonarhil run` builds it
    with timed_in_mission(spent):
        result = run_mission(Ports(objects), objects["clock"], config, objects["operator"], objects["observer"])
    stamp("mission")
    if finished is not None:
        finished()
    if len(result.est_poses) != len(truth.stop_poses):
        raise Divergence(f"{len(result.est_poses)} stops mapped, the recorded run had {len(truth.stop_poses)}")
    evaluation = evaluate_mission(
        result, truth, meta=run["meta"], wall_s=time.perf_counter() - T_START, max_range_cm=run["max_range_cm"]
    )
    stamp("evaluated")
    write_outputs(out, result, evaluation, north_deg=run["north_deg"], started=T_START)
    stamp("written")
    for key, (wall, cpu) in spent.items():
        stamps[f"{key}_s"], stamps[f"cpu_{key}_s"] = wall, cpu
    return stamps


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    verify = "--verify" in argv
    phases = argv[argv.index("--phases") + 1] if "--phases" in argv else None
    if phases is not None:
        args.remove(phases)
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(args[1])
    out.mkdir(parents=True, exist_ok=True)
    try:
        stamps = replay(Path(args[0]), out, verify=verify)
    except Divergence as exc:
        print(f"ceiling_replay: not the recorded run: {exc}", file=sys.stderr)
        return 1
    emulated = sorted(m for m in sys.modules if m.split(".")[0] in ("emulators", "sonarhil", "serial", "conformance"))
    if emulated:
        print(f"ceiling_replay: imported {', '.join(emulated)}", file=sys.stderr)
        return 1
    if phases is not None:
        stamps["modules"] = len(sys.modules)
        Path(phases).write_text(json.dumps(stamps))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
