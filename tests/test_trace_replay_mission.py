"""The mapping job replayed: the mapper's mission (SRF02 and Tic on serial, CMPS03 on I2C,
ADNS-3080 on SPI, through the same in-process ports as `sonarhil run`) recorded in virtual
time, then run again against the recorded devices only (emulators.devices.replay): the same
readings and the same map, bit for bit, and every recorded request made."""

from __future__ import annotations

import numpy as np

from emulators.clock import VirtualClock
from emulators.devices.replay import Recording, ReplayState, replay_rig
from emulators.session import HostPorts, MissionSession, TraceObserver, WorldOperator, robot_mounts
from emulators.trace import Trace
from emulators.world.scenario import load_scenario
from emulators.world.world import World
from mapper.mission import MissionConfig, MissionResult, run_mission
from protocol.trace import read_trace

STOPS = 2


def replay(scenario, config, recorded) -> tuple[MissionResult, ReplayState]:
    clock = VirtualClock()
    state = ReplayState()
    rig = replay_rig(clock, Recording.from_events(read_trace(recorded).events), state)
    trace = Trace(None, keep=False)
    rig.attach_trace(trace)
    world = World.from_scenario(scenario, 1)  # the operator's moves; the devices do not see it
    ports = HostPorts(rig, clock, trace, realtime=False)
    try:
        return run_mission(ports, clock, config, WorldOperator(world), TraceObserver(world, trace)), state
    except Exception:  # a driver giving up after the replay stopped answering
        return None, state  # type: ignore[return-value]
    finally:
        ports.close()
        rig.close()


def test_the_mission_replayed_against_its_recording_maps_bit_for_bit(tmp_path):
    scenario = load_scenario("arena")
    config = MissionConfig.build(**robot_mounts(scenario), max_stops=STOPS)
    recorded = tmp_path / "mission.jsonl"
    with MissionSession(scenario, seed=1, trace_path=recorded) as session:
        first = run_mission(session.ports, session.clock, config, session.operator, session.observer)

    second, state = replay(scenario, config, recorded)
    assert state.ok, [d.describe() for d in state.divergences] + state.unconsumed
    assert len(first.stops) == STOPS and first.builder.occupied().any()
    assert [s.raw_cm for s in second.stops] == [s.raw_cm for s in first.stops]
    assert [s.bearing_deg for s in second.stops] == [s.bearing_deg for s in first.stops]
    for name, array in first.builder.arrays().items():
        assert np.array_equal(second.builder.arrays()[name], array), name
    assert second.sim_ns == first.sim_ns

    # one stop more than recorded: the first request past the recording is the divergence
    longer = MissionConfig.build(**robot_mounts(scenario), max_stops=STOPS + 1)
    _, state = replay(scenario, longer, recorded)
    assert state.divergences and "the recording has the end of the recording" in state.divergences[0].describe()
