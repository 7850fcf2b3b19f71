"""Tic controller + motor model: state machine against a reference, motion profile
properties, command timeout, safe start, sweep geometry, presets, missed steps, front ends."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from emulators.devices.model import Emit
from emulators.devices.tic import BYJ48, BYJ48_64, PM_48, TicConfig, TicController, TicI2C, TicSerial, plan
from examples_budget import examples
from protocol import tic as P

MS = 1_000_000
S = 1_000_000_000


def var(ctl: TicController, t: int, offset: int) -> int:
    return P.decode_field(offset, ctl.variables(t)[offset:])


def ready(ctl: TicController, t: int = 0) -> None:
    ctl.command(t, P.ENERGIZE)
    ctl.command(t, P.EXIT_SAFE_START)
    ctl.command(t, P.HALT_AND_SET_POSITION, 0)


def settle_with_keepalive(ctl: TicController, t: int, seconds: float, every_ms: int = 200) -> int:
    end = t + round(seconds * S)
    while t < end:
        t += every_ms * MS
        ctl.command(t, P.RESET_COMMAND_TIMEOUT)
    return t


# --- reference model for the state machine ------------------------------------------------

SOFT = {P.ErrorBit.SERIAL_ERROR, P.ErrorBit.COMMAND_TIMEOUT, P.ErrorBit.SAFE_START_VIOLATION}
KEEPALIVE = {
    P.SET_TARGET_POSITION,
    P.HALT_AND_SET_POSITION,
    P.HALT_AND_HOLD,
    P.ENERGIZE,
    P.EXIT_SAFE_START,
    P.RESET_COMMAND_TIMEOUT,
    P.RESET,
}


class Reference:
    """The notes' rules, written small: errors, safe start, timeout, uncertain, targets."""

    def __init__(self, t: int = 0) -> None:
        self.power_up(t)

    def power_up(self, t: int) -> None:
        self.deenergized = False
        self.safe_start = True
        self.timeout = False
        self.last = t
        self.uncertain = True
        self.planning = P.PlanningMode.OFF
        self.target = 0
        self.position = 0  # only known when settled or just set
        self.errors_occurred = 0
        self.occur()

    def errors(self) -> int:
        bits = 0
        if self.deenergized:
            bits |= 1 << P.ErrorBit.INTENTIONALLY_DEENERGIZED
        if self.timeout:
            bits |= 1 << P.ErrorBit.COMMAND_TIMEOUT
        if self.safe_start:
            bits |= 1 << P.ErrorBit.SAFE_START_VIOLATION
        return bits

    def state(self) -> int:
        if self.deenergized:
            return P.OperationState.DEENERGIZED
        return P.OperationState.SOFT_ERROR if self.errors() else P.OperationState.NORMAL

    def occur(self) -> None:
        if self.deenergized or self.timeout:
            self.safe_start = True  # not normal: safe start violated
        self.errors_occurred |= self.errors()

    def change(self, fn) -> None:
        before = self.state()
        fn()
        self.occur()
        after = self.state()
        # docs/devices/tic.md TIC-ERR-5, TIC-ERR-6: a soft error (decelerate to hold) changes
        # neither "position uncertain" nor the input
        if before == P.OperationState.NORMAL and after == P.OperationState.DEENERGIZED:
            self.uncertain = True

    def advance(self, t: int) -> None:
        if not self.timeout and t >= self.last + 1000 * MS:
            self.change(lambda: setattr(self, "timeout", True))

    def command(self, t: int, cmd: int, value=None) -> None:
        self.advance(t)

        def apply():
            if cmd in KEEPALIVE:
                self.last = t
                self.timeout = False
            if cmd == P.ENERGIZE:
                self.deenergized = False
            elif cmd == P.DEENERGIZE:
                self.deenergized = True
            elif cmd == P.EXIT_SAFE_START:
                if not self.deenergized:
                    self.safe_start = False
            elif cmd == P.ENTER_SAFE_START:
                self.safe_start = True
            elif cmd == P.HALT_AND_SET_POSITION:
                self.planning, self.position, self.uncertain = P.PlanningMode.OFF, value, False
            elif cmd == P.HALT_AND_HOLD:
                self.planning, self.uncertain = P.PlanningMode.OFF, True
            elif cmd == P.SET_TARGET_POSITION:
                self.planning, self.target = P.PlanningMode.TARGET_POSITION, value

        if cmd == P.DEENERGIZE:
            apply()
            self.occur()
            self.uncertain = True
            return
        self.change(apply)


class TicMachine(RuleBasedStateMachine):
    @initialize()
    def start(self):
        self.t = 0
        self.ctl = TicController()
        self.ref = Reference()

    def _both(self, cmd, value=None):
        self.ctl.command(self.t, cmd, value)
        self.ref.command(self.t, cmd, value)

    @rule(dt=st.integers(0, 600))
    def wait(self, dt):
        self.t += dt * MS
        self.ref.advance(self.t)
        self.ctl.advance(self.t)

    @rule(
        cmd=st.sampled_from(
            [P.ENERGIZE, P.DEENERGIZE, P.EXIT_SAFE_START, P.ENTER_SAFE_START, P.RESET_COMMAND_TIMEOUT, P.HALT_AND_HOLD]
        )
    )
    def quick(self, cmd):
        self._both(cmd)

    @rule(pos=st.integers(-3000, 3000))
    def set_target(self, pos):
        self._both(P.SET_TARGET_POSITION, pos)

    @rule(pos=st.integers(-3000, 3000))
    def halt_and_set(self, pos):
        self._both(P.HALT_AND_SET_POSITION, pos)
        assert self.ctl.current_position(self.t) == pos

    @rule()
    def reset(self):
        self.ctl.command(self.t, P.RESET)
        self.ref.power_up(self.t)

    @rule()
    def read_and_clear(self):
        got = P.decode_field(
            P.Var.ERRORS_OCCURRED, self.ctl.block(self.t, P.GET_VARIABLE_AND_CLEAR_ERRORS, P.Var.ERRORS_OCCURRED, 4)
        )
        assert got == self.ref.errors_occurred
        self.ref.errors_occurred = self.ref.errors()

    @precondition(
        lambda self: self.ref.state() == P.OperationState.NORMAL and self.ref.planning == P.PlanningMode.TARGET_POSITION
    )
    @rule()
    def settle(self):
        # worst case for <= 6000 microsteps from any motion at the defaults: well under 40 s
        for _ in range(200):
            self.t += 200 * MS
            self._both(P.RESET_COMMAND_TIMEOUT)
        assert var(self.ctl, self.t, P.Var.CURRENT_VELOCITY) == 0
        if self.ref.state() == P.OperationState.NORMAL and self.ref.planning == P.PlanningMode.TARGET_POSITION:
            assert self.ctl.current_position(self.t) == self.ref.target
            self.ref.position = self.ref.target
        else:
            # the first keep-alive came at or after the 1000 ms timeout: the soft error latched safe
            # start again, so the motor holds where it stopped; the target stays stored until the
            # host exits safe start (docs/devices/tic.md TIC-ERR-6)
            assert self.ref.state() != P.OperationState.NORMAL
            assert self.ref.errors_occurred & (1 << P.ErrorBit.COMMAND_TIMEOUT)

    @invariant()
    def agrees(self):
        if not hasattr(self, "ctl"):
            return
        assert self.ctl.next_deadline() == self.ctl._deadline()  # the kept deadline is never stale
        v = self.ctl.variables(self.t)
        assert v[P.Var.OPERATION_STATE] == self.ref.state()
        assert P.decode_field(P.Var.ERROR_STATUS, v[2:]) == self.ref.errors()
        assert bool(v[1] & P.MISC_POSITION_UNCERTAIN) == self.ref.uncertain
        assert bool(v[1] & P.MISC_ENERGIZED) == (not self.ref.deenergized)
        assert v[P.Var.PLANNING_MODE] == self.ref.planning
        if self.ref.planning == P.PlanningMode.TARGET_POSITION:
            assert P.decode_field(P.Var.TARGET_POSITION, v[P.Var.TARGET_POSITION :]) == self.ref.target
        if self.ref.state() != P.OperationState.NORMAL:
            # an error never lets the motor speed up
            x0, v0 = self.ctl.motion_state(self.t)
            x1, v1 = self.ctl.motion_state(self.t + 10 * MS)
            assert abs(v1) <= abs(v0) + 1e-9


TicMachine.TestCase.settings = settings(max_examples=examples(80), stateful_step_count=40, deadline=None)
test_tic_state_machine = TicMachine.TestCase


def test_tic_settle_whose_first_keepalive_lands_exactly_at_the_timeout():
    """The sequence the state machine found: a move starts at 0 with its keep-alive, the host waits
    800 ms, and settle's first keep-alive (200 ms later) is exactly the 1000 ms command timeout."""
    m = TicMachine()
    m.start()
    m.quick(P.ENERGIZE)
    m.quick(P.EXIT_SAFE_START)
    m.set_target(2000)
    m.wait(600)
    m.wait(200)
    m.agrees()
    assert m.ref.state() == P.OperationState.NORMAL and m.ref.planning == P.PlanningMode.TARGET_POSITION
    moved = m.ctl.current_position(m.t)
    assert 0 < moved < 2000  # on its way at 800 ms
    m.settle()
    m.agrees()
    # the timeout (a soft error: decelerate to hold) stopped the move short of its target
    assert m.ref.state() == P.OperationState.SOFT_ERROR
    assert moved < m.ctl.current_position(m.t) < 2000


# --- motion profile ------------------------------------------------------------------------------

speeds = st.integers(1_000, 50_000_000)  # 0.1 .. 5000 microsteps/s
accels = st.integers(100, 20_000_000)


@settings(max_examples=examples(80))
@given(
    x0=st.integers(-5000, 5000),
    v0=st.integers(-3_000_000, 3_000_000),
    target=st.integers(-5000, 5000),
    vmax=speeds,
    vs=st.integers(0, 2_000_000),
    a=accels,
    d=accels,
)
def test_trapezoid_invariants(x0, v0, target, vmax, vs, a, d):
    kw = dict(
        vmax=P.speed_to_steps_s(vmax), vs=P.speed_to_steps_s(vs), a=P.accel_to_steps_s2(a), d=P.accel_to_steps_s2(d)
    )
    prof = plan(0, float(x0), P.speed_to_steps_s(v0), "position", float(target), **kw)
    limit = max(kw["vmax"], abs(P.speed_to_steps_s(v0))) * (1 + 1e-9) + 1e-9
    end = prof.end_ns
    assert prof.state(end)[0] == target and prof.state(end + S)[0] == target and prof.state(end)[1] == 0
    # continuity: between segments position and velocity agree (velocity may jump by the starting speed)
    prev = None
    for seg in prof.segments:
        assert seg.dur_s >= 0
        if prev is not None:
            xe, ve = prev.at(prev.dur_s)
            assert math.isclose(xe, seg.x, rel_tol=1e-9, abs_tol=1e-6)
            assert abs(abs(ve) - abs(seg.v)) <= kw["vs"] + 1e-6 or math.isclose(ve, seg.v, abs_tol=1e-6)
        prev = seg
        xe, ve = seg.at(seg.dur_s)
        assert abs(seg.v) <= limit and abs(ve) <= limit
        if seg.a:  # within a segment |v| is monotonic, so the ends bound it
            assert abs(seg.a) in (kw["a"], kw["d"])
    if prev is not None:
        assert math.isclose(prev.at(prev.dur_s)[0], target, abs_tol=1e-6)
        assert abs(prev.at(prev.dur_s)[1]) <= kw["vs"] + 1e-6
    # sampled: position moves at most limit * dt (+1 for rounding to microsteps)
    n = 50
    times = [end * i // n for i in range(n + 1)]
    for t0, t1 in zip(times, times[1:]):
        assert abs(prof.state(t1)[0] - prof.state(t0)[0]) <= limit * (t1 - t0) / S + 1e-6


@given(target=st.integers(1, 4000))
def test_rest_to_rest_time_is_the_trapezoid_formula(target):
    # defaults: 200 microsteps/s, 400 microsteps/s^2, accel = decel, no starting speed
    prof = plan(0, 0.0, 0.0, "position", float(target), vmax=200.0, vs=0.0, a=400.0, d=400.0)
    if target >= 100:  # 200^2 / 400 = 100 microsteps to reach and leave full speed
        expected = target / 200.0 + 200.0 / 400.0
    else:
        expected = 2 * math.sqrt(target / 400.0)
    assert math.isclose(prof.duration_s, expected, rel_tol=1e-9)


@given(v=st.integers(-5_000_000, 5_000_000))
def test_velocity_mode_reaches_and_holds_speed(v):
    prof = plan(0, 0.0, 0.0, "velocity", P.speed_to_steps_s(v), vmax=200.0, vs=0.0, a=400.0, d=400.0)
    want = max(-200.0, min(200.0, P.speed_to_steps_s(v)))
    assert math.isclose(prof.state(prof.end_ns + S)[1], want, abs_tol=1e-9)


# --- the notes' behaviours -------------------------------------------------------------------------


def test_power_up_state():
    # docs/devices/tic.md TIC-ERR-5 (uncertain at power-up), TIC-ERR-3, TIC-DEC-7
    ctl = TicController()
    v = ctl.variables(0)
    assert v[P.Var.OPERATION_STATE] == P.OperationState.SOFT_ERROR
    assert P.decode_field(P.Var.ERROR_STATUS, v[2:]) == 1 << P.ErrorBit.SAFE_START_VIOLATION
    assert v[1] == P.MISC_ENERGIZED | P.MISC_POSITION_UNCERTAIN
    assert v[P.Var.STEP_MODE] == 3  # 1/8
    assert P.decode_field(P.Var.MAX_SPEED, v[P.Var.MAX_SPEED :]) == 2_000_000


def test_safe_start_blocks_motion_until_exit_safe_start():
    # docs/devices/tic.md TIC-ERR-3, TIC-DEC-2
    ctl = TicController()
    ctl.command(0, P.SET_TARGET_POSITION, 400)
    for t in range(1, 9):
        ctl.command(t * 100 * MS, P.RESET_COMMAND_TIMEOUT)
    assert ctl.current_position(800 * MS) == 0 and ctl.shaft_angle_deg(800 * MS) == 0.0
    held = [n for n in ctl.take_notes() if n.kind == "ignored"]
    assert held and "motor held" in held[0].fields["why"] and "0x0080" in held[0].fields["why"]
    ctl.command(800 * MS, P.EXIT_SAFE_START)
    t = settle_with_keepalive(ctl, 800 * MS, 3.0)
    assert ctl.current_position(t) == 400
    assert ctl.shaft_angle_deg(t) == 90.0


def test_command_timeout_stops_the_motor_when_the_host_goes_quiet():
    # docs/devices/tic.md TIC-ERR-2, TIC-ERR-4
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 1600)  # 8.5 s at the defaults
    assert ctl.next_deadline() == 1000 * MS
    t = 1000 * MS
    # the deadline passes with no command: decelerate (400/s^2 from 200/s: 0.5 s, 50 steps)
    pos_at_timeout = round(ctl.motion_state(t)[0])
    state = ctl.operation_state(t + 1)
    assert state == P.OperationState.SOFT_ERROR
    assert ctl.error_status(t + 1) & (1 << P.ErrorBit.COMMAND_TIMEOUT)
    later = t + 5 * S
    assert var(ctl, later, P.Var.CURRENT_VELOCITY) == 0
    assert abs(ctl.current_position(later) - (pos_at_timeout + 50)) <= 1
    assert ctl.current_position(later) < 1600
    notes = ctl.take_notes()
    assert any(n.kind == "violation" and "timeout" in n.fields["why"] and n.t_ns == t for n in notes)
    # reset command timeout clears the error; safe start still holds the motor
    ctl.command(later, P.RESET_COMMAND_TIMEOUT)
    assert ctl.error_status(later) == 1 << P.ErrorBit.SAFE_START_VIOLATION
    ctl.command(later, P.EXIT_SAFE_START)
    assert ctl.operation_state(later) == P.OperationState.NORMAL
    # docs/devices/tic.md TIC-ERR-5, TIC-ERR-6: the input survives, the position stays certain
    assert var(ctl, later, P.Var.PLANNING_MODE) == P.PlanningMode.TARGET_POSITION
    assert not var(ctl, later, P.Var.MISC_FLAGS1) & P.MISC_POSITION_UNCERTAIN


def test_keepalive_prevents_the_timeout_and_any_keepalive_command_clears_it():
    # docs/devices/tic.md TIC-DEC-1
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 1600)
    t = settle_with_keepalive(ctl, 0, 9.0, every_ms=999)
    assert ctl.current_position(t) == 1600 and ctl.error_status(t) == 0
    ctl.advance(t + 1000 * MS)
    assert ctl.error_status(t + 1000 * MS) & (1 << P.ErrorBit.COMMAND_TIMEOUT)
    ctl.command(t + 2 * S, P.SET_TARGET_POSITION, 0)  # clears the timeout error itself
    assert not ctl.error_status(t + 2 * S) & (1 << P.ErrorBit.COMMAND_TIMEOUT)


def test_get_variable_does_not_keep_the_timeout_alive():
    # docs/devices/tic.md TIC-DEC-1
    ctl = TicController()
    ready(ctl)
    for i in range(1, 12):
        ctl.block(i * 100 * MS, P.GET_VARIABLE, 0, 4)
    assert ctl.error_status(1100 * MS) & (1 << P.ErrorBit.COMMAND_TIMEOUT)


def test_timeout_disabled():
    # docs/devices/tic.md TIC-SET-2: 0 disables
    ctl = TicController(TicConfig(command_timeout_ns=0))
    ready(ctl)
    assert ctl.next_deadline() is None
    assert ctl.error_status(3600 * S) == 0


def _sweep(ctl: TicController, targets) -> tuple[int, int]:
    t = 0
    for target in targets:
        ctl.command(t, P.SET_TARGET_POSITION, target)
        t = settle_with_keepalive(ctl, t, 1.5)
    return t, ctl.current_position(t)


def test_sweep_from_the_index_closes_the_circle():
    # docs/devices/tic.md TIC-DEC-5
    ctl = TicController()
    ready(ctl)
    targets = [(2 * k * 1600 + 12) // 24 for k in range(1, 13)]  # round(k * 1600 / 12)
    assert targets[-1] == 1600
    t, pos = _sweep(ctl, targets)
    assert pos % 1600 == 0
    assert ctl.shaft_angle_deg(t) % 360.0 == 0.0


def test_adding_rounded_increments_drifts_four_microsteps():
    # docs/devices/tic.md TIC-DEC-5
    ctl = TicController()
    ready(ctl)
    step = round(1600 / 12)  # 133
    t, pos = _sweep(ctl, [step * k for k in range(1, 13)])
    assert pos == 1596 and 1600 - pos == 4
    assert math.isclose(ctl.shaft_angle_deg(t), 360.0 - 4 * 360.0 / 1600)  # 0.9 degrees short


def test_shaft_angle_history_answers_past_instants():
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 400)
    mid = ctl.shaft_angle_deg(1 * S)
    t = settle_with_keepalive(ctl, 1 * S, 2.0)
    ctl.command(t, P.SET_TARGET_POSITION, 0)
    t = settle_with_keepalive(ctl, t, 3.0)
    assert ctl.shaft_angle_deg(1 * S) == mid
    assert 0 < mid < 90.0


def test_presets_geometry():
    # docs/devices/tic.md TIC-DEC-3
    pm = TicController(TicConfig(motor=PM_48))
    assert pm.config.microsteps_per_rev == 48  # full steps
    ready(pm)
    pm.command(0, P.SET_TARGET_POSITION, 4)  # 30 degrees = 4 full steps exactly
    t = settle_with_keepalive(pm, 0, 1.0)
    assert pm.shaft_angle_deg(t) == 30.0
    assert math.isclose(TicConfig(motor=BYJ48).microsteps_per_rev, 4075.7728)
    assert TicConfig(motor=BYJ48_64).microsteps_per_rev == 4096
    assert TicConfig().microsteps_per_rev == 1600


def test_step_mode_change_keeps_the_angle_and_scales_new_steps():
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 400)  # 90 degrees at 1/8
    t = settle_with_keepalive(ctl, 0, 3.0)
    ctl.command(t, P.SET_STEP_MODE, 4)  # 1/16: 3200 per turn
    assert ctl.shaft_angle_deg(t) == 90.0
    ctl.command(t, P.SET_TARGET_POSITION, 800)
    t = settle_with_keepalive(ctl, t, 4.0)
    assert math.isclose(ctl.shaft_angle_deg(t), 90.0 + 400 * 360.0 / 3200)
    assert var(ctl, t, P.Var.STEP_MODE) == 4


def test_missed_step_fault_when_acceleration_exceeds_the_motor():
    # 200-step motor limit 2000 full steps/s^2 = 16000 microsteps/s^2 at 1/8; ask for 20000
    # docs/devices/tic.md TIC-DEC-4
    cfg = TicConfig(missed_step_fault=True, max_accel=2_000_000, max_speed=20_000_000)
    ctl = TicController(cfg)
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 800)
    t = settle_with_keepalive(ctl, 0, 2.0)
    assert ctl.current_position(t) == 800  # the controller does not know
    assert math.isclose(ctl.shaft_angle_deg(t), 180.0 - 4 * 1.8)  # 4 full steps lost
    faults = [n for n in ctl.take_notes() if n.kind == "fault"]
    assert len(faults) == 1 and "missed steps" in faults[0].fields["why"]
    # within the limit: no fault
    ok = TicController(TicConfig(missed_step_fault=True, max_accel=1_000_000))
    ready(ok)
    ok.command(0, P.SET_TARGET_POSITION, 800)
    t = settle_with_keepalive(ok, 0, 5.0)
    assert ok.shaft_angle_deg(t) == 180.0 and not [n for n in ok.take_notes() if n.kind == "fault"]


def test_deenergize_and_driver_error():
    # docs/devices/tic.md TIC-ERR-1, TIC-ERR-5
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.DEENERGIZE)
    assert ctl.operation_state(0) == P.OperationState.DEENERGIZED
    assert not var(ctl, 0, P.Var.MISC_FLAGS1) & P.MISC_ENERGIZED
    ctl.command(0, P.ENERGIZE)
    ctl.command(0, P.EXIT_SAFE_START)
    assert ctl.operation_state(0) == P.OperationState.NORMAL
    ctl.inject_driver_error(0)
    assert ctl.operation_state(0) == P.OperationState.RESET
    ctl.command(0, P.CLEAR_DRIVER_ERROR)
    ctl.command(0, P.EXIT_SAFE_START)
    assert ctl.operation_state(0) == P.OperationState.NORMAL


# --- front ends ----------------------------------------------------------------------------------


def test_serial_front_end_both_protocols_and_replies():
    ctl = TicController()
    tic = TicSerial(ctl, device_number=14)
    out = tic.receive(0, P.encode_pololu(14, P.SET_STEP_MODE, 4) + P.encode_pololu(15, P.SET_STEP_MODE, 1))
    assert var(ctl, 0, P.Var.STEP_MODE) == 4  # device 15's command is not ours
    out = tic.receive(0, P.encode_compact(P.GET_VARIABLE, P.Var.STEP_MODE, 1))
    assert [o.data for o in out if isinstance(o, Emit)] == [b"\x04"]
    out = tic.receive(0, P.encode_pololu(14, P.GET_VARIABLE, P.Var.TARGET_POSITION, 4))
    assert [o.data for o in out if isinstance(o, Emit)] == [b"\x00\x00\x00\x00"]


def test_serial_crc_and_format_errors():
    # docs/devices/tic.md TIC-CRC-1, TIC-ERR-8
    ctl = TicController()
    tic = TicSerial(ctl, crc=True)
    tic.receive(0, P.encode_compact(P.ENERGIZE, crc=True))
    bad = bytearray(P.encode_compact(P.SET_TARGET_POSITION, 5, crc=True))
    bad[-1] ^= 0x01
    assert tic.receive(0, bytes(bad)) == []
    assert any(n.kind == "ignored" and "crc" in n.fields["why"] for n in tic.take_notes())
    errs = ctl.error_status(0)
    assert errs & (1 << P.ErrorBit.SERIAL_ERROR)
    occurred = var(ctl, 0, P.Var.ERRORS_OCCURRED)
    assert occurred & (1 << P.ErrorBit.SERIAL_CRC)
    out = tic.receive(0, P.encode_compact(P.GET_VARIABLE, 0, 1, crc=True))
    reply = [o.data for o in out if isinstance(o, Emit)][0]
    assert len(reply) == 2 and P.crc7(reply[:1]) == reply[1]
    tic.receive(0, P.encode_compact(P.EXIT_SAFE_START, crc=True))  # clears the serial error
    assert not ctl.error_status(0) & (1 << P.ErrorBit.SERIAL_ERROR)
    tic.receive(0, bytes([0xE0, 0x01, 0x83]) + bytes([P.crc7(b"\x83")]))  # interrupted packet
    assert var(ctl, 0, P.Var.ERRORS_OCCURRED) & (1 << P.ErrorBit.SERIAL_FORMAT)


def test_serial_front_end_follows_the_crc_setting():
    """One "serial CRC" setting: what get setting 0x0B reports is what the line requires."""
    # docs/devices/tic.md TIC-CRC-2 (serial_crc: both bits)
    for setting in (False, True):
        ctl = TicController(TicConfig(serial_crc=setting))
        tic = TicSerial(ctl)
        request = P.encode_compact(P.GET_SETTING, P.SETTING_SERIAL_CRC, 1, crc=setting)
        (reply,) = [o.data for o in tic.receive(0, request) if isinstance(o, Emit)]
        assert reply[0] == 3 * setting and len(reply) == 1 + setting
        # a packet without CRC on a CRC line waits for its CRC byte: nothing runs
        tic.receive(0, P.encode_compact(P.ENERGIZE) + P.encode_compact(P.EXIT_SAFE_START))
        normal = ctl.operation_state(0) == P.OperationState.NORMAL
        assert normal is not setting


def test_serial_poll_reports_the_timeout_at_the_deadline():
    ctl = TicController()
    tic = TicSerial(ctl)
    assert tic.next_deadline() == 1000 * MS
    assert tic.poll(1000 * MS) == []
    assert any(n.kind == "violation" for n in tic.take_notes())
    assert tic.next_deadline() is None


def test_i2c_front_end():
    # docs/devices/tic.md TIC-I2C-1, TIC-DEC-8
    ctl = TicController()
    dev = TicI2C(ctl)
    assert dev.ack_address(0, False)
    dev.write(0, P.encode_i2c(P.EXIT_SAFE_START))
    dev.write(0, P.encode_i2c(P.HALT_AND_SET_POSITION, -123456))
    dev.write(0, bytes([P.GET_VARIABLE, P.Var.CURRENT_POSITION]))
    assert dev.read(0, 4) == (-123456).to_bytes(4, "little", signed=True)
    dev.write(0, bytes([P.SET_STEP_MODE, 2]))
    dev.write(0, bytes([P.GET_VARIABLE, P.Var.STEP_MODE]))
    assert dev.read(0, 1) == b"\x02"
    dev.write(0, bytes([P.SET_TARGET_POSITION, 1, 2]))  # wrong length
    assert any("needs 5 bytes" in n.fields["why"] for n in dev.take_notes())
    assert dev.read(0, 2) == b"\x00\x00"  # no pending block read
    dev.write(0, bytes([P.GET_SETTING, P.SETTING_COMMAND_TIMEOUT]))
    assert dev.read(0, 2) == (1000).to_bytes(2, "little")


def test_reset_keeps_the_shaft_where_it_is():
    # docs/devices/tic.md TIC-ERR-7 (reset leaves device reset alone)
    ctl = TicController()
    ready(ctl)
    ctl.command(0, P.SET_TARGET_POSITION, 400)
    t = settle_with_keepalive(ctl, 0, 3.0)
    ctl.command(t, P.RESET)
    assert ctl.current_position(t) == 0 and ctl.shaft_angle_deg(t) == 90.0
    assert ctl.operation_state(t) == P.OperationState.SOFT_ERROR  # safe start again
    assert var(ctl, t, P.Var.DEVICE_RESET) == P.RESET_POWER_UP
    ready(ctl, t)
    ctl.command(t, P.SET_TARGET_POSITION, 400)
    t2 = settle_with_keepalive(ctl, t, 3.0)
    assert ctl.shaft_angle_deg(t2) == 180.0
    assert ctl.shaft_angle_deg(t - 1) == 90.0  # history across the reset
