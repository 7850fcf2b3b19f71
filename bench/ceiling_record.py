"""Record one `sonarhil run` onto a tape (bench/ceiling_tape.py): the CLI's own entry, with
what the mapper is handed seen through recorders.

    python bench/ceiling_record.py TAPE_DIR OUT_DIR [sonarhil run options...]

runs ``sonarhil run --out OUT_DIR --no-progress [options]`` in this process through
``sonarhil.cli.main`` (the same scenario, seed, stops and method as the command line gives).
Wrapped from outside, in ``sonarhil.run``'s namespace: ``run_mission`` gets the session's four
ports, its clock, operator and observer as `Recorder` s (the emulation behind them is today's,
so the trace and the outputs are the real run's); ``MissionConfig.build``, ``evaluate_mission``
and ``write_outputs`` are seen to keep what a replay needs besides the tape (the mission's
configuration, the ground truth, the report's meta fields, the figure's north). Writes into
TAPE_DIR: tape.json (every entry, for the checked replay), streams.json (the values per
method, for the fast replay), run.json (the rest) and modules.json (the modules the run
imported, in import order, without this script's own).

Only the standard library and the tape are imported before the CLI, so modules.json is what
`sonarhil run` imports.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ceiling_tape import PORTS, Ports, Tape, encode, recorders, save_streams

OWN_MODULES = ("__main__", "ceiling_record", "ceiling_tape")


def _walls(walls: Any) -> dict[str, Any]:
    return {"rows": walls.tolist(), "dtype": str(walls.dtype), "shape": list(walls.shape)}


def record(tape_dir: Path, out: Path, run_args: list[str]) -> int:
    """Run ``sonarhil run`` recorded (see the module docstring); its exit status."""
    import sonarhil.run as run_cmd
    from sonarhil.cli import main as cli_main

    tape = Tape()
    kept: dict[str, Any] = {}
    real = {n: getattr(run_cmd, n) for n in ("run_mission", "MissionConfig", "evaluate_mission", "write_outputs")}

    class SeenConfig:
        @staticmethod
        def build(**kwargs: Any) -> Any:
            kept["config_kwargs"] = {k: encode(v) for k, v in kwargs.items()}
            kept["config"] = real["MissionConfig"].build(**kwargs)
            return kept["config"]

    def run_mission(ports: Any, clock: Any, config: Any, operator: Any, observer: Any, *, progress: Any = None) -> Any:
        if progress is not None or getattr(ports, "robot", None) is not None:
            raise SystemExit("ceiling_record: record with --no-progress and without --firmware")
        seen_ports = {name: getattr(ports, name) for name in PORTS}
        objs = recorders(tape, **seen_ports, clock=clock, operator=operator, observer=observer)
        return real["run_mission"](Ports(objs), objs["clock"], config, objs["operator"], objs["observer"])

    def evaluate_mission(result: Any, truth: Any, *, meta: dict[str, Any], wall_s: float, max_range_cm: float) -> Any:
        kept["truth"] = {
            "walls": _walls(truth.walls),
            "stop_poses": encode([tuple(p) for p in truth.stop_poses]),
            "sonar_offset_cm": encode(tuple(truth.sonar_offset_cm)),
            "turns": encode(list(truth.turns)),
            "compass_calibrated": bool(truth.compass_calibrated),
        }
        kept["meta"], kept["max_range_cm"] = meta, max_range_cm
        return real["evaluate_mission"](result, truth, meta=meta, wall_s=wall_s, max_range_cm=max_range_cm)

    def write_outputs(outdir: Any, result: Any, evaluation: Any, **kwargs: Any) -> Any:
        if kwargs.get("compare"):
            raise SystemExit("ceiling_record: record without --compare")
        kept["north_deg"] = kwargs.get("north_deg")
        return real["write_outputs"](outdir, result, evaluation, **kwargs)

    seen = {
        "run_mission": run_mission,
        "MissionConfig": SeenConfig,
        "evaluate_mission": evaluate_mission,
        "write_outputs": write_outputs,
    }
    for name, wrapper in seen.items():
        setattr(run_cmd, name, wrapper)
    try:
        rc = cli_main(["run", "--out", str(out), "--no-progress", *run_args])
    finally:
        for name, fn in real.items():
            setattr(run_cmd, name, fn)
    modules = [m for m in sys.modules if m not in OWN_MODULES]
    if rc != 0:
        return rc
    tape_dir.mkdir(parents=True, exist_ok=True)
    tape.save(tape_dir / "tape.json")
    extra = {k: kept[k] for k in ("config_kwargs", "truth", "meta", "max_range_cm", "north_deg")}
    (tape_dir / "run.json").write_text(json.dumps(extra))
    save_streams(tape, tape_dir / "streams.json")
    (tape_dir / "modules.json").write_text(json.dumps(modules))
    return 0


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    sys.exit(record(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]))
