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
from mapper.localization_corrected import make_localizer
from mapper.mapping import MapBuilder, Pose, make_builder, sonar_origin
from mapper.mission import SRF02_MAX_CM, MissionConfig, MissionResult, run_mission
from mapper.quality import QualityTruth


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
    scenario: Scenario,
    *,
    out: str | Path | None = None,
    method: str = "grid",
    realtime: bool = False,
    seed: int | None = None,
    **options: Any,
) -> Run:
    """``options``: MissionConfig.build's (``max_stops``, ``calibrate``, ``acquisition``, ...)."""
    t0 = time.perf_counter()
    config = MissionConfig.build(**robot_mounts(scenario), method=method, **options)
    trace_path = None if out is None else Path(out) / "trace.jsonl"
    with MissionSession(scenario, seed=seed, realtime=realtime, trace_path=trace_path, header={"command": "run"}) as s:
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


def relocalize(run: Run, localization: str) -> list[Pose]:
    """The run's stop poses again from its own moves and bearings, by another localization."""
    dr = make_localizer(localization, run.result.config.mouse)
    stops, moves = run.result.stops, run.result.moves
    refine = getattr(dr, "refine", None)  # as the mission does (mapper/mission.py)
    poses = []
    for i, s in enumerate(stops):
        if i == 0:
            pose = dr.start(s.bearing_deg)
        else:
            m = moves[i - 1]
            pose = dr.move(m.t_start_ns, m.polls, m.compass, s.bearing_deg, squals=m.squals)
        poses.append(refine(s.sweep, pose) if refine is not None else pose)
    return poses


def remap(run: Run, method: str, poses: list[Pose]) -> MapBuilder:
    """The run's sweeps mapped again by ``method`` at ``poses`` (the sweeps do not depend on either)."""
    builder = make_builder(method, run.result.builder.canvas)
    for stop, pose in zip(run.result.stops, poses):
        builder.integrate(stop.sweep, pose)
    return builder


def quality_truth(run: Run) -> QualityTruth:
    """The truth the run's quality block was scored against (the sonar at its mount, true poses)."""
    acq = run.result.config.acquisition
    origins = [sonar_origin(s.sweep, p) for s, p in zip(run.result.stops, run.evaluation.true_poses)]
    return QualityTruth.build(run.result.builder.canvas, run.evaluation.truth_walls, origins, acq.max_cm)
