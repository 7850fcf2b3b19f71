"""A scenario's mission end to end for the tests, wired as `sonarhil run` wires it: the
emulators' session (world, rig, trace, ports, operator, observer), the mapper's mission on
those ports, and the evaluation against the session's ground truth."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emulators.session import MissionSession, robot_mounts
from emulators.world.scenario import Scenario
from mapper.evaluation import Evaluation, MissionTruth, evaluate_mission, write_outputs
from mapper.mission import SRF02_MAX_CM, MissionConfig, MissionResult, run_mission


@dataclass
class Run:
    result: MissionResult
    evaluation: Evaluation
    out: Path | None

    @property
    def report(self) -> dict[str, Any]:
        return self.evaluation.report

    @property
    def arrays(self) -> dict[str, Any]:
        return self.evaluation.arrays

    def __getattr__(self, name: str) -> Any:  # est_poses, stops, moves, builder, ...
        return getattr(self.result, name)


def run_scenario(
    scenario: Scenario, *, out: str | Path | None = None, method: str = "grid", realtime: bool = False, **options: Any
) -> Run:
    """``options``: MissionConfig.build's (``max_stops``, ``calibrate``, ``acquisition``, ...)."""
    t0 = time.perf_counter()
    config = MissionConfig.build(**robot_mounts(scenario), method=method, **options)
    trace_path = None if out is None else Path(out) / "trace.jsonl"
    with MissionSession(scenario, realtime=realtime, trace_path=trace_path, header={"command": "run"}) as s:
        result = run_mission(s.ports, s.clock, config, s.operator, s.observer)
    evaluation = evaluate_mission(
        result,
        MissionTruth(**s.truth()),
        meta={"scenario": scenario.name, "method": method, "localization": config.localization, "realtime": realtime},
        wall_s=time.perf_counter() - t0,
        max_range_cm=SRF02_MAX_CM,
    )
    if out is not None:
        write_outputs(out, result, evaluation)
    return Run(result, evaluation, None if out is None else Path(out))
