"""Pololu Tic stepper motor controller and its motor, as a sans-I/O model.

`TicController` is the controller core (settings, errors, safe start, command timeout,
position/velocity planning) plus the motor it drives. Motion is a piecewise
constant-acceleration profile (trapezoid or triangle) computed once per change of target
or setting and evaluated exactly at any instant, so `current_position(t_ns)` and
`shaft_angle_deg(t_ns)` never need ticking. The only time-driven event, the command
timeout, is applied lazily at the next input (or by `poll` at `next_deadline()`).

Front ends: `TicSerial` (a `model.SerialModel`: compact and Pololu protocol, optional
CRC) and `TicI2C` (a `model.I2CModel`). Both may share one controller, as a real Tic's
TTL serial and I2C interfaces do. Decisions are in ``docs/tic.md``.
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Any

from emulators.devices.model import Emit, Note
from protocol import tic as P

NS = 1_000_000_000
MS = 1_000_000


# --- motor ----------------------------------------------------------------------------


@dataclass(frozen=True)
class MotorPreset:
    """A stepper motor. ``full_steps_per_rev`` is per motor-shaft turn; ``gear_ratio`` motor
    turns per output turn. ``max_accel_full_steps_s2`` is the torque limit above which
    the missed-step fault (if enabled) slips the rotor."""

    name: str
    full_steps_per_rev: int
    gear_ratio: float = 1.0
    default_step_mode: int = 3  # Tic step-mode code (3 = 1/8)
    max_accel_full_steps_s2: float = 2000.0

    def microsteps_per_rev(self, step_mode: int) -> float:
        """Microsteps per output-shaft turn at Tic step-mode code ``step_mode``."""
        return self.full_steps_per_rev * P.STEP_MODES[step_mode] * self.gear_ratio


NEMA17_200 = MotorPreset("200-step", 200, 1.0, 3, 2000.0)
BYJ48 = MotorPreset("28BYJ-48", 32, 63.68395, 1, 1000.0)  # 64 half steps a motor turn, ~4076 a shaft turn
BYJ48_64 = MotorPreset("28BYJ-48-64", 32, 64.0, 1, 1000.0)  # the 64:1 variant, 4096 half steps
PM_48 = MotorPreset("7.5deg-PM", 48, 1.0, 0, 1000.0)  # 30 deg = 4 full steps
MOTOR_PRESETS = {m.name: m for m in (NEMA17_200, BYJ48, BYJ48_64, PM_48)}


@dataclass(frozen=True)
class TicConfig:
    """Power-up settings and emulator decisions (Tic units: speed in microsteps per
    10,000 s, acceleration in microsteps per 100 s^2)."""

    motor: MotorPreset = NEMA17_200
    step_mode: int | None = None  # None: the motor preset's default
    max_speed: int = 2_000_000  # 200 microsteps/s
    starting_speed: int = 0
    max_accel: int = 40_000  # 400 microsteps/s^2
    max_decel: int = 0  # 0: same as max_accel
    command_timeout_ns: int = 1_000_000_000  # 0 disables; whole ms (the Tic's setting is in ms)
    safe_start: bool = True  # False: "disable safe start"
    auto_energize: bool = True
    current_limit: int = 0
    decay_mode: int = 0
    serial_crc: bool = False  # shorthand: CRC for commands and for responses (both bits of setting 0x0B)
    serial_crc_for_commands: bool = False  # setting 0x0B bit 0: commands must end with a CRC byte
    serial_crc_for_responses: bool = False  # setting 0x0B bit 1: replies end with a CRC byte
    device_number: int = P.DEFAULT_DEVICE_NUMBER  # setting 0x07; the front ends' default address
    homing_speed_towards: int = 1_000_000  # 100 microsteps/s: the go home command's speed
    missed_step_fault: bool = False
    slip_full_steps: int = 4  # full steps lost per over-limit acceleration
    vin_mv: int = 12_000

    def __post_init__(self) -> None:
        if self.step_mode is not None and self.step_mode not in P.STEP_MODES:
            raise ValueError(f"TicConfig.step_mode must be a code in {sorted(P.STEP_MODES)}, got {self.step_mode}")
        if not 0 <= self.max_speed <= P.MAX_SPEED_LIMIT:
            raise ValueError(f"TicConfig.max_speed must be 0..{P.MAX_SPEED_LIMIT}, got {self.max_speed}")
        if not 0 <= self.starting_speed <= P.MAX_SPEED_LIMIT:
            raise ValueError(f"TicConfig.starting_speed must be 0..{P.MAX_SPEED_LIMIT}")
        if not P.MIN_ACCEL <= self.max_accel <= P.MAX_ACCEL_LIMIT:
            raise ValueError(f"TicConfig.max_accel must be {P.MIN_ACCEL}..{P.MAX_ACCEL_LIMIT}, got {self.max_accel}")
        if self.max_decel and not P.MIN_ACCEL <= self.max_decel <= P.MAX_ACCEL_LIMIT:
            raise ValueError(f"TicConfig.max_decel must be 0 or {P.MIN_ACCEL}..{P.MAX_ACCEL_LIMIT}")
        t = self.command_timeout_ns
        if isinstance(t, bool) or not isinstance(t, int) or not 0 <= t <= 60 * NS or t % MS:
            raise ValueError(f"TicConfig.command_timeout_ns must be a whole number of ms in 0..60 s, in ns, got {t!r}")
        if not 0 <= self.device_number <= 127:
            raise ValueError(f"TicConfig.device_number must be 0..127, got {self.device_number}")
        if not 0 <= self.homing_speed_towards <= P.MAX_SPEED_LIMIT:
            raise ValueError(f"TicConfig.homing_speed_towards must be 0..{P.MAX_SPEED_LIMIT}")

    @property
    def crc_for_commands(self) -> bool:
        """Setting 0x0B bit 0 ("CRC for commands"), ``serial_crc`` included."""
        return self.serial_crc or self.serial_crc_for_commands

    @property
    def crc_for_responses(self) -> bool:
        """Setting 0x0B bit 1 ("CRC for responses"), ``serial_crc`` included."""
        return self.serial_crc or self.serial_crc_for_responses

    @property
    def microsteps_per_rev(self) -> float:
        mode = self.motor.default_step_mode if self.step_mode is None else self.step_mode
        return self.motor.full_steps_per_rev * P.STEP_MODES[mode] * self.motor.gear_ratio


# --- motion profile ---------------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """Constant acceleration from ``t_s`` (seconds after the profile's origin) for ``dur_s``."""

    t_s: float
    dur_s: float
    x: float
    v: float
    a: float

    def at(self, dt: float) -> tuple[float, float]:
        return self.x + self.v * dt + 0.5 * self.a * dt * dt, self.v + self.a * dt


@dataclass
class Profile:
    """Motion from ``t0_ns``: segments, then a final state moving at ``v_end`` forever from
    ``x_end`` (``v_end == 0``: holding). Units: microsteps, seconds."""

    t0_ns: int
    segments: list[Segment]
    x_end: float
    v_end: float
    slips: list[tuple[int, float]] = field(default_factory=list)  # (t_ns, degrees lost, signed)
    noted: int = 0  # slips already reported as fault notes

    @property
    def duration_s(self) -> float:
        if not self.segments:
            return 0.0
        last = self.segments[-1]
        return last.t_s + last.dur_s

    @property
    def end_ns(self) -> int:
        """When the last segment ends (the move is complete if ``v_end == 0``)."""
        return self.t0_ns + math.ceil(self.duration_s * NS)

    def state(self, t_ns: int) -> tuple[float, float]:
        if t_ns >= self.end_ns:
            return self.x_end + self.v_end * ((t_ns - self.t0_ns) / NS - self.duration_s), self.v_end
        dt = max(0.0, (t_ns - self.t0_ns) / NS)
        for seg in self.segments:
            if dt < seg.t_s + seg.dur_s:
                return seg.at(dt - seg.t_s)
        tail = dt - self.duration_s
        return self.x_end + self.v_end * tail, self.v_end


class _Planner:
    def __init__(self, x: float, v: float, vmax: float, vs: float, a: float, d: float) -> None:
        self.x, self.v = x, v
        self.vmax, self.vs, self.a, self.d = vmax, vs, a, d
        self.t = 0.0
        self.segs: list[Segment] = []

    def ramp(self, v_to: float, rate: float) -> None:
        """Constant-acceleration change of velocity from self.v to v_to at |rate|."""
        if v_to == self.v:
            return
        dur = abs(v_to - self.v) / rate
        acc = math.copysign(rate, v_to - self.v)
        self.segs.append(Segment(self.t, dur, self.x, self.v, acc))
        self.x += self.v * dur + 0.5 * acc * dur * dur
        self.v = v_to
        self.t += dur

    def cruise(self, dist: float) -> None:
        if dist <= 0 or self.v == 0:
            return
        dur = dist / abs(self.v)
        self.segs.append(Segment(self.t, dur, self.x, self.v, 0.0))
        self.x += self.v * dur
        self.t += dur

    def stop(self) -> None:
        """Decelerate to the starting speed, then drop to 0 (a stepper may stop from there)."""
        if abs(self.v) > self.vs:
            self.ramp(math.copysign(self.vs, self.v), self.d)
        self.v = 0.0

    def to_position(self, target: float) -> tuple[float, float]:
        for _ in range(4):
            dist_signed = target - self.x
            if dist_signed == 0 and self.v == 0:
                break
            if self.vmax <= 0:
                self.stop()
                return self.x, 0.0
            s = 1.0 if dist_signed > 0 else -1.0 if dist_signed < 0 else (-1.0 if self.v > 0 else 1.0)
            u = self.v * s
            dist = abs(dist_signed)
            ve = min(self.vs, self.vmax)
            stop_dist = 0.0 if u <= ve else (u * u - ve * ve) / (2 * self.d)
            if u < 0 or stop_dist > dist:
                self.stop()  # moving away, or cannot stop in time: stop, then come back
                continue
            u1 = max(u, ve)
            self.v = s * u1  # a stepper may jump to the starting speed
            if u1 > self.vmax:  # max speed was lowered under the present speed: slow down to it
                vp = self.vmax
                accel_dist = (u1 * u1 - vp * vp) / (2 * self.d)
                self.ramp(s * vp, self.d)
            else:
                vp2 = (2 * self.a * self.d * dist + self.d * u1 * u1 + self.a * ve * ve) / (self.a + self.d)
                vp = min(math.sqrt(max(vp2, u1 * u1)), self.vmax)
                accel_dist = (vp * vp - u1 * u1) / (2 * self.a)
                self.ramp(s * vp, self.a)
            decel_dist = (vp * vp - ve * ve) / (2 * self.d)
            self.cruise(dist - accel_dist - decel_dist)
            self.ramp(s * ve, self.d)
            break
        self.x, self.v = target, 0.0
        return self.x, 0.0

    def to_velocity(self, target_v: float) -> tuple[float, float]:
        vt = max(-self.vmax, min(self.vmax, target_v))
        if self.v != 0 and (vt == 0 or (self.v > 0) != (vt > 0)):
            self.stop()
        if vt == 0:
            return self.x, 0.0
        u, w = abs(self.v), abs(vt)
        if u < w:
            self.v = math.copysign(max(u, min(self.vs, w)), vt)
            self.ramp(vt, self.a)
        elif u > w:
            self.ramp(vt, self.d)
        return self.x, vt


def plan(
    t0_ns: int, x: float, v: float, mode: str, target: float, *, vmax: float, vs: float, a: float, d: float
) -> Profile:
    """A profile from state (x, v) at ``t0_ns``: ``mode`` is "position", "velocity" or "hold"."""
    planner = _Planner(x, v, vmax, vs, a, d)
    if mode == "position":
        x_end, v_end = planner.to_position(target)
    elif mode == "velocity":
        x_end, v_end = planner.to_velocity(target)
    else:
        x_end, v_end = planner.to_velocity(0.0)
    return Profile(t0_ns, planner.segs, x_end, v_end)


@dataclass
class _Epoch:
    """One profile and the map from its microstep positions to shaft degrees."""

    start_ns: int  # from when this epoch holds
    profile: Profile
    angle_base: float  # net shaft angle at start_ns
    pos_base: int  # the position count that angle corresponds to
    ustep_per_rev: float

    def angle(self, t_ns: int) -> float:
        x, _v = self.profile.state(t_ns)
        slip = sum(deg for ts, deg in self.profile.slips if ts <= t_ns)
        return self.angle_base + (_round(x) - self.pos_base) * 360.0 / self.ustep_per_rev - slip


_COMMAND_TIMEOUT_BIT = 1 << P.ErrorBit.COMMAND_TIMEOUT  # asked at every deadline query: an enum lookup each time


def _round(x: float) -> int:
    return math.floor(x + 0.5)


def _wrap32(value: int) -> int:
    return (value + (1 << 31)) % (1 << 32) - (1 << 31)


# --- the controller ------------------------------------------------------------------------

SERIAL_ERROR_BITS = {
    "format": P.ErrorBit.SERIAL_FORMAT,
    "crc": P.ErrorBit.SERIAL_CRC,
    "framing": P.ErrorBit.SERIAL_FRAMING,
    "overrun": P.ErrorBit.SERIAL_RX_OVERRUN,
}

_HISTORY = 256


# `TicController.variables` names its fields through plain ints and module constants: an
# IntEnum member looked up on its class costs a descriptor call (Python 3.11), about thirty of
# them a block read
_VAR = SimpleNamespace(**{v.name: int(v) for v in P.Var})
_UNENERGIZED = (P.OperationState.RESET, P.OperationState.DEENERGIZED)
_TARGET_POSITION_MODE = P.PlanningMode.TARGET_POSITION
_INPUT_STATE = {P.PlanningMode.OFF: 2, P.PlanningMode.TARGET_POSITION: 3, P.PlanningMode.TARGET_VELOCITY: 4}

_SPAN_FIELDS: dict[tuple[int, int], tuple[int, ...]] = {}
_SPAN_FIELDS_MAX = 1024  # the drivers read a few spans; a fuzz may ask many: bounded, emptied when full


def _overlapping(offsets: Any, span: tuple[int, int]) -> tuple[int, ...]:
    """The variable offsets among ``offsets`` whose fields overlap ``span`` = (start, end)."""
    lo, hi = span
    return tuple(int(o) for o in offsets if o < hi and o + P.VAR_LAYOUT[o][0] > lo)


def _span_fields(values: dict[int, int], span: tuple[int, int]) -> tuple[int, ...]:
    """`_overlapping` for `TicController.variables`, cached by span: its fields (the keys of
    ``values``) are the same at every read, and a poll reads the same span again and again."""
    fields = _SPAN_FIELDS.get(span)
    if fields is None:
        if len(_SPAN_FIELDS) >= _SPAN_FIELDS_MAX:
            _SPAN_FIELDS.clear()
        fields = _SPAN_FIELDS[span] = _overlapping(values, span)
    return fields


class TicController:
    """The Tic core. Every method takes the instant of the event (``t_ns``, monotonic;
    an earlier time is treated as the latest one seen). Thread-safe."""

    def __init__(self, config: TicConfig | None = None, *, seed: int = 0) -> None:
        self.config = config or TicConfig()
        self.seed = seed  # the model is deterministic; kept for the rig's bookkeeping
        self._lock = threading.RLock()
        self._notes: list[Note] = []
        self._deadline_ns: int | None = None  # `_deadline()`, kept by `_update_errors`
        self._power_up(0, P.RESET_POWER_UP)

    # -- power-up / reset
    def _power_up(self, t_ns: int, cause: int) -> None:
        c = self.config
        self._t = t_ns
        self._t_boot = t_ns
        self.max_speed = c.max_speed
        self.starting_speed = c.starting_speed
        self.max_accel = c.max_accel
        self.max_decel = c.max_decel
        self.step_mode = c.motor.default_step_mode if c.step_mode is None else c.step_mode
        self.current_limit = c.current_limit
        self.decay_mode = c.decay_mode
        self.agc_option = 0
        self.command_timeout_ns = c.command_timeout_ns
        self.device_reset = cause
        self.errors = 0
        self.errors_occurred = 0
        self._safe_start_latch = c.safe_start
        self._driver_error = False
        self._deenergized = not c.auto_energize
        self.position_uncertain = True
        self.homing = False  # go home running (misc flags 1 bit 4)
        self.planning = P.PlanningMode.OFF
        self.target_position = 0
        self.target_velocity = 0
        self._last_keepalive = t_ns
        hold = Profile(t_ns, [], 0.0, 0.0)
        if getattr(self, "_epochs", None):  # a reset: the shaft stays where it is, counted as 0
            self._new_epoch(t_ns, hold, pos_base=0)
        else:
            self._epochs: list[_Epoch] = [
                _Epoch(t_ns, hold, 0.0, 0, self.config.motor.microsteps_per_rev(self.step_mode))
            ]
        self._state = P.OperationState.STARTING_UP  # no soft-error response right after start-up
        self._update_errors(t_ns)

    # -- helpers
    @property
    def _epoch(self) -> _Epoch:
        return self._epochs[-1]

    def _rates(self) -> dict[str, float]:
        decel = self.max_decel or self.max_accel
        return {
            "vmax": P.speed_to_steps_s(self.max_speed),
            "vs": P.speed_to_steps_s(self.starting_speed),
            "a": P.accel_to_steps_s2(self.max_accel),
            "d": P.accel_to_steps_s2(decel),
        }

    def _new_epoch(
        self, t_ns: int, profile: Profile, *, pos_base: int | None = None, angle_base: float | None = None
    ) -> None:
        old = self._epoch
        x, _ = old.profile.state(t_ns)
        self._epochs.append(
            _Epoch(
                t_ns,
                profile,
                old.angle(t_ns) if angle_base is None else angle_base,
                _round(x) if pos_base is None else pos_base,
                self.config.motor.microsteps_per_rev(self.step_mode),
            )
        )
        if len(self._epochs) > _HISTORY:
            del self._epochs[: len(self._epochs) - _HISTORY]

    def _replan(self, t_ns: int, mode: str | None = None, target: float = 0.0) -> None:
        """Plan from the motor's state at ``t_ns`` towards the intended target (or ``mode``)."""
        x, v = self._epoch.profile.state(t_ns)
        if mode is None:
            if self._state != P.OperationState.NORMAL:
                mode = "hold"
            elif self.planning == P.PlanningMode.TARGET_POSITION:
                mode, target = "position", float(self.target_position)
            elif self.planning == P.PlanningMode.TARGET_VELOCITY:
                mode, target = "velocity", P.speed_to_steps_s(self.target_velocity)
            else:
                mode = "hold"
        profile = plan(t_ns, x, v, mode, target, **self._rates())
        self._add_slips(profile)
        self._new_epoch(t_ns, profile)

    def _halt(self, t_ns: int, position: int | None = None) -> None:
        """Stop abruptly (no deceleration)."""
        x, _ = self._epoch.profile.state(t_ns)
        pos = _round(x) if position is None else position
        self._new_epoch(t_ns, Profile(t_ns, [], float(pos), 0.0), pos_base=pos)

    def _add_slips(self, profile: Profile) -> None:
        c = self.config
        if not c.missed_step_fault:
            return
        limit = c.motor.max_accel_full_steps_s2 * P.STEP_MODES[self.step_mode]  # microsteps/s^2
        deg_per_full = 360.0 / (c.motor.full_steps_per_rev * c.motor.gear_ratio)
        for seg in profile.segments:
            speeding_up = seg.a != 0 and (seg.v == 0 or (seg.a > 0) == (seg.v > 0))
            if speeding_up and abs(seg.a) > limit:
                t_slip = profile.t0_ns + round(seg.t_s * NS)
                # the rotor falls behind the field: it loses steps against the motion
                profile.slips.append((t_slip, math.copysign(c.slip_full_steps * deg_per_full, seg.a)))

    # -- error state machine
    def _compute_state(self) -> P.OperationState:
        if self._driver_error:
            return P.OperationState.RESET
        if self._deenergized:
            return P.OperationState.DEENERGIZED
        if self.errors & ~((1 << P.ErrorBit.INTENTIONALLY_DEENERGIZED) | (1 << P.ErrorBit.MOTOR_DRIVER_ERROR)):
            return P.OperationState.SOFT_ERROR
        return P.OperationState.NORMAL

    def _set_error(self, bit: int, on: bool = True) -> None:
        if on:
            self.errors |= 1 << bit
            self.errors_occurred |= 1 << bit
        else:
            self.errors &= ~(1 << bit)

    def _update_errors(self, t_ns: int) -> None:
        """Recompute error bits and the operation state; apply the transition effects."""
        self._set_error(P.ErrorBit.MOTOR_DRIVER_ERROR, self._driver_error)
        self._set_error(P.ErrorBit.INTENTIONALLY_DEENERGIZED, self._deenergized)
        others = self.errors & ~(1 << P.ErrorBit.SAFE_START_VIOLATION)
        if self.config.safe_start and others:
            self._safe_start_latch = True  # not normal: safe start is violated again
        self._set_error(P.ErrorBit.SAFE_START_VIOLATION, self.config.safe_start and self._safe_start_latch)
        old, new = self._state, self._compute_state()
        self._state = new
        self._deadline_ns = self._deadline()
        if old == new:
            return
        if new in (P.OperationState.RESET, P.OperationState.DEENERGIZED):
            self._halt(t_ns)
            self.position_uncertain = True
        elif old == P.OperationState.NORMAL:
            # soft error response "decelerate to hold": a state, not an input. The motor
            # decelerates and holds; the input (planning mode, target) stays as it was, and
            # the position stays certain (no steps are lost at max decel).
            self._replan(t_ns, "hold")
        elif new == P.OperationState.NORMAL:
            self._replan(t_ns)  # heads for the last target again

    # -- lazy time
    def _deadline(self) -> int | None:
        if self.command_timeout_ns == 0 or self.errors & _COMMAND_TIMEOUT_BIT:
            return None
        return self._last_keepalive + self.command_timeout_ns

    def next_deadline(self) -> int | None:
        # `_deadline()` as of the last input: every input ends in `_update_errors`, which
        # refreshes it (tests/test_speed_uart_tic.py checks it after random inputs). One
        # attribute, so no lock: a reader sees the deadline before or after an input, whole.
        return self._deadline_ns

    def advance(self, t_ns: int) -> int:
        """Apply every time-driven event due by ``t_ns``; returns the effective time."""
        with self._lock:
            t_ns = max(int(t_ns), self._t)
            deadline = self._deadline_ns
            if deadline is not None and deadline <= t_ns:
                self._commit_slips(deadline)  # before the timeout replaces the profile
                self._set_error(P.ErrorBit.COMMAND_TIMEOUT)
                self._notes.append(
                    Note(
                        deadline,
                        "violation",
                        {"why": f"command timeout: no command for {self.command_timeout_ns // MS} ms", "device": "tic"},
                    )
                )
                self._update_errors(deadline)
            prof = self._epochs[-1].profile
            if prof.noted < len(prof.slips):  # the usual case, no missed steps: no call
                self._commit_slips(t_ns)
            self._t = t_ns
            return t_ns

    def _commit_slips(self, t_ns: int) -> None:
        prof = self._epoch.profile
        while prof.noted < len(prof.slips) and prof.slips[prof.noted][0] <= t_ns:
            ts, deg = prof.slips[prof.noted]
            prof.noted += 1
            self._notes.append(
                Note(
                    ts,
                    "fault",
                    {
                        "why": "missed steps: commanded acceleration exceeds the motor's limit",
                        "device": "tic",
                        "lost_deg": deg,
                        "accel": self.max_accel,
                    },
                )
            )

    def take_notes(self) -> list[Note]:
        if not self._notes:  # asked after every byte; a note added meanwhile waits for the next ask
            return []
        with self._lock:
            notes, self._notes = self._notes, []
            return notes

    # -- inputs
    def serial_error(self, t_ns: int, kind: str) -> None:
        """A serial framing/overrun/format/CRC error: sets the bit in "errors occurred" and
        the "serial error" error (a soft error until a keep-alive command clears it)."""
        with self._lock:
            t_ns = self.advance(t_ns)
            self._set_error(SERIAL_ERROR_BITS[kind])
            self._set_error(P.ErrorBit.SERIAL_ERROR)
            self._update_errors(t_ns)

    def inject_driver_error(self, t_ns: int) -> None:
        """Fault injection: the motor driver reports an error (cleared by 0x8A)."""
        with self._lock:
            t_ns = self.advance(t_ns)
            self._driver_error = True
            self._notes.append(Note(t_ns, "fault", {"why": "injected motor driver error", "device": "tic"}))
            self._update_errors(t_ns)

    def command(self, t_ns: int, cmd: int, value: Any = None) -> None:
        """Apply one decoded command (``value`` as `protocol.tic.Command.value`)."""
        with self._lock:
            t_ns = self.advance(t_ns)
            if cmd in P.KEEPALIVE_COMMANDS:
                self._last_keepalive = t_ns
                self._set_error(P.ErrorBit.SERIAL_ERROR, False)
                self._set_error(P.ErrorBit.COMMAND_TIMEOUT, False)
            handler = getattr(self, "_cmd_" + P.COMMANDS[cmd][0])
            handler(t_ns, value)
            self._update_errors(t_ns)

    def _note_held(self, t_ns: int, what: str) -> None:
        if self._state != P.OperationState.NORMAL:
            self._notes.append(
                Note(
                    t_ns,
                    "ignored",
                    {
                        "why": f"{what} stored; motor held: operation state {self._state.name.lower()}, "
                        f"errors 0x{self.errors:04x}",
                        "device": "tic",
                    },
                )
            )

    def _cmd_set_target_position(self, t_ns: int, value: int) -> None:
        self.homing = False
        self.planning = P.PlanningMode.TARGET_POSITION
        self.target_position = _wrap32(int(value))
        self._note_held(t_ns, "target position")
        if self._state == P.OperationState.NORMAL:
            self._replan(t_ns)

    def _cmd_set_target_velocity(self, t_ns: int, value: int) -> None:
        self.homing = False
        self.planning = P.PlanningMode.TARGET_VELOCITY
        self.target_velocity = max(-P.MAX_SPEED_LIMIT, min(P.MAX_SPEED_LIMIT, int(value)))
        self._note_held(t_ns, "target velocity")
        if self._state == P.OperationState.NORMAL:
            self._replan(t_ns)

    def _cmd_halt_and_set_position(self, t_ns: int, value: int) -> None:
        self.homing = False
        self.planning = P.PlanningMode.OFF
        self._halt(t_ns, _wrap32(int(value)))
        self.position_uncertain = False

    def _cmd_halt_and_hold(self, t_ns: int, value: None) -> None:
        self.homing = False
        self.planning = P.PlanningMode.OFF
        self._halt(t_ns)
        self.position_uncertain = True

    def _cmd_go_home(self, t_ns: int, value: int) -> None:
        # Tic guide 5.6: set "position uncertain", then move towards the limit switch at the
        # "homing speed towards" until it is active. This Tic has no limit switches, so the
        # procedure never gets past that step: the motor turns on until a motion command
        # (set target, halt and set position, halt and hold) or a reset ends it.
        if value not in (0, 1):
            self._notes.append(Note(t_ns, "ignored", {"why": f"go home direction {value} not 0 or 1", "device": "tic"}))
            return
        self.homing = True
        self.position_uncertain = True
        self.planning = P.PlanningMode.TARGET_VELOCITY
        speed = self.config.homing_speed_towards
        self.target_velocity = speed if value == 1 else -speed
        self._notes.append(
            Note(t_ns, "truth", {"why": "go home: no limit switch is fitted, homing never finishes", "device": "tic"})
        )
        self._note_held(t_ns, "go home")
        if self._state == P.OperationState.NORMAL:
            self._replan(t_ns)

    def _cmd_reset_command_timeout(self, t_ns: int, value: None) -> None:
        pass  # handled as a keep-alive

    def _cmd_deenergize(self, t_ns: int, value: None) -> None:
        self._deenergized = True
        self.position_uncertain = True  # the Tic no longer holds the shaft

    def _cmd_energize(self, t_ns: int, value: None) -> None:
        self._deenergized = False

    def _cmd_exit_safe_start(self, t_ns: int, value: None) -> None:
        # the keep-alive part already cleared the serial and timeout errors
        if not self.errors & ~(1 << P.ErrorBit.SAFE_START_VIOLATION):
            self._safe_start_latch = False

    def _cmd_enter_safe_start(self, t_ns: int, value: None) -> None:
        if self.config.safe_start:
            self._safe_start_latch = True

    def _cmd_reset(self, t_ns: int, value: None) -> None:
        self._notes.append(Note(t_ns, "truth", {"why": "reset command: power-up state", "device": "tic"}))
        # device reset (0x32) and up time (0x35) describe the last real power-up / reset pin
        boot, cause = self._t_boot, self.device_reset
        self._power_up(t_ns, cause)
        self._t_boot = boot

    def _cmd_clear_driver_error(self, t_ns: int, value: None) -> None:
        self._driver_error = False

    def _cmd_set_max_speed(self, t_ns: int, value: int) -> None:
        self.max_speed = min(int(value) & 0xFFFFFFFF, P.MAX_SPEED_LIMIT)
        self._replan_if_moving(t_ns)

    def _cmd_set_starting_speed(self, t_ns: int, value: int) -> None:
        self.starting_speed = min(int(value) & 0xFFFFFFFF, P.MAX_SPEED_LIMIT)
        self._replan_if_moving(t_ns)

    def _cmd_set_max_accel(self, t_ns: int, value: int) -> None:
        self.max_accel = max(P.MIN_ACCEL, min(int(value) & 0xFFFFFFFF, P.MAX_ACCEL_LIMIT))
        self._replan_if_moving(t_ns)

    def _cmd_set_max_decel(self, t_ns: int, value: int) -> None:
        value = int(value) & 0xFFFFFFFF
        self.max_decel = 0 if value == 0 else max(P.MIN_ACCEL, min(value, P.MAX_ACCEL_LIMIT))
        self._replan_if_moving(t_ns)

    def _cmd_set_step_mode(self, t_ns: int, value: int) -> None:
        if value not in P.STEP_MODES:
            self._notes.append(Note(t_ns, "ignored", {"why": f"step mode code {value} not in 0..5", "device": "tic"}))
            return
        self.step_mode = value
        # the same motion in counts, with the new microstep size from here on
        old = self._epoch.profile
        self._new_epoch(t_ns, replace(old, slips=[s for s in old.slips if s[0] > t_ns], noted=0))

    def _cmd_set_current_limit(self, t_ns: int, value: int) -> None:
        self.current_limit = value

    def _cmd_set_decay_mode(self, t_ns: int, value: int) -> None:
        self.decay_mode = value

    def _cmd_set_agc_option(self, t_ns: int, value: int) -> None:
        self.agc_option = value  # accepted and kept; the T249's AGC is not modelled

    def _replan_if_moving(self, t_ns: int) -> None:
        if self._state == P.OperationState.NORMAL:
            self._replan(t_ns)
        elif self._state == P.OperationState.SOFT_ERROR and self.moving(t_ns):
            self._replan(t_ns, "hold")  # still decelerating: with the new rates

    def _cmd_get_variable(self, t_ns: int, value: Any) -> None:  # block reads go through block()
        pass

    _cmd_get_variable_and_clear_errors_occurred = _cmd_get_variable
    _cmd_get_setting = _cmd_get_variable

    # -- block reads
    def block(self, t_ns: int, cmd: int, offset: int, length: int) -> bytes:
        """The reply to get variable / get variable and clear errors occurred / get setting."""
        with self._lock:
            t_ns = self.advance(t_ns)
            if cmd == P.GET_SETTING:
                image = self.settings_image()
            else:
                image = self.variables(t_ns, span=(offset, offset + length))
            data = image[offset : offset + length]
            data += bytes(length - len(data))
            if cmd == P.GET_VARIABLE_AND_CLEAR_ERRORS:
                self.errors_occurred = self.errors  # errors still active occur again at once
            return data

    def variables(self, t_ns: int, span: tuple[int, int] | None = None) -> bytes:
        """The whole variable block at ``t_ns`` (little-endian fields); with ``span``
        (start, end) only the fields overlapping it are encoded (a block read's slice)."""
        with self._lock:
            t_ns = self.advance(t_ns)
            x, v = self._epoch.profile.state(t_ns)
            energized = self._state not in _UNENERGIZED
            misc = (
                (P.MISC_ENERGIZED if energized else 0)
                | (P.MISC_POSITION_UNCERTAIN if self.position_uncertain else 0)
                | (P.MISC_HOMING_ACTIVE if self.homing else 0)
            )
            pos = _wrap32(_round(x))
            values = {
                _VAR.OPERATION_STATE: int(self._state),
                _VAR.MISC_FLAGS1: misc,
                _VAR.ERROR_STATUS: self.errors & 0xFFFF,
                _VAR.ERRORS_OCCURRED: self.errors_occurred & 0xFFFFFFFF,
                _VAR.PLANNING_MODE: int(self.planning),
                _VAR.TARGET_POSITION: self.target_position,
                _VAR.TARGET_VELOCITY: self.target_velocity,
                _VAR.STARTING_SPEED: self.starting_speed,
                _VAR.MAX_SPEED: self.max_speed,
                _VAR.MAX_DECEL: self.max_decel,
                _VAR.MAX_ACCEL: self.max_accel,
                _VAR.CURRENT_POSITION: pos,
                _VAR.CURRENT_VELOCITY: max(-P.MAX_SPEED_LIMIT, min(P.MAX_SPEED_LIMIT, P.steps_s_to_speed(v))),
                _VAR.ACTING_TARGET_POSITION: self.target_position if self.planning == _TARGET_POSITION_MODE else pos,
                _VAR.TIME_SINCE_LAST_STEP: 0,
                _VAR.DEVICE_RESET: self.device_reset,
                _VAR.VIN_VOLTAGE: self.config.vin_mv,
                _VAR.UP_TIME: ((t_ns - self._t_boot) // 1_000_000) & 0xFFFFFFFF,
                _VAR.STEP_MODE: self.step_mode,
                _VAR.CURRENT_LIMIT: self.current_limit & 0xFF,
                _VAR.DECAY_MODE: self.decay_mode & 0xFF,
                _VAR.INPUT_STATE: _INPUT_STATE[self.planning],
            }
            for unavailable in P.UNAVAILABLE_INPUTS:  # nothing behind them in serial control mode
                values[unavailable] = P.INPUT_NULL
            image = bytearray(P.VARIABLES_SIZE)
            for offset in _span_fields(values, (0, P.VARIABLES_SIZE) if span is None else span):
                raw = P.field_bytes(offset, values[offset])
                image[offset : offset + len(raw)] = raw
            return bytes(image)

    def settings_image(self) -> bytes:
        image = bytearray(P.SETTINGS_SIZE)
        c = self.config
        image[P.SETTING_CONTROL_MODE] = 0  # serial / I2C / USB
        image[P.SETTING_SERIAL_DEVICE_NUMBER] = c.device_number
        image[P.SETTING_COMMAND_TIMEOUT : P.SETTING_COMMAND_TIMEOUT + 2] = (self.command_timeout_ns // MS).to_bytes(
            2, "little"
        )
        image[P.SETTING_SERIAL_CRC] = (P.SERIAL_CRC_FOR_COMMANDS if c.crc_for_commands else 0) | (
            P.SERIAL_CRC_FOR_RESPONSES if c.crc_for_responses else 0
        )
        return bytes(image)

    # -- observers (ground truth for tests, the world and the trace).
    # operation_state / error_status / current_position / variables advance the model to
    # t_ns like an input does; motion_state / moving / shaft_angle_deg never change it.
    def operation_state(self, t_ns: int) -> P.OperationState:
        with self._lock:
            self.advance(t_ns)
            return self._state

    def error_status(self, t_ns: int) -> int:
        with self._lock:
            self.advance(t_ns)
            return self.errors

    def current_position(self, t_ns: int) -> int:
        return P.decode_field(P.Var.CURRENT_POSITION, self.variables(t_ns)[P.Var.CURRENT_POSITION :])

    def motion_state(self, t_ns: int) -> tuple[float, float]:
        """Exact (position in microsteps, velocity in microsteps/s) of the profile."""
        with self._lock:
            return self._epoch_at(t_ns).profile.state(t_ns)

    def profile(self) -> Profile:
        with self._lock:
            return self._epoch.profile

    def moving(self, t_ns: int) -> bool:
        with self._lock:
            p = self._epoch_at(t_ns).profile
            return p.state(t_ns)[1] != 0 or t_ns < p.end_ns

    def _epoch_at(self, t_ns: int) -> _Epoch:
        """The epoch in force at ``t_ns``, without changing the model: a later instant is
        answered as if no input came before it (a command timeout due by then included)."""
        if t_ns >= self._t:
            deadline = self._deadline()
            if deadline is None or deadline > t_ns or self._state != P.OperationState.NORMAL:
                return self._epoch
            ep = self._epoch  # the soft-error response the timeout would start at the deadline
            x, v = ep.profile.state(deadline)
            return _Epoch(
                deadline,
                plan(deadline, x, v, "hold", 0.0, **self._rates()),
                ep.angle(deadline),
                _round(x),
                ep.ustep_per_rev,
            )
        starts = [ep.start_ns for ep in self._epochs]
        i = bisect.bisect_right(starts, t_ns) - 1
        return self._epochs[max(i, 0)]

    def shaft_angle_deg(self, t_ns: int) -> float:
        """Output-shaft angle in degrees (counter-clockwise positive, not wrapped) at
        ``t_ns``: the profile's microstep count times the step angle, minus missed steps.
        Earlier instants are answered from the recent history of profiles."""
        with self._lock:
            return self._epoch_at(int(t_ns)).angle(int(t_ns))


# --- serial front end -------------------------------------------------------------------------


class TicSerial:
    """The Tic's TTL serial interface (`model.SerialModel`): compact protocol and Pololu
    protocol for ``device_number`` (default: ``TicConfig.device_number``).

    CRC follows the controller's two settings (setting 0x0B, what "get setting" reports):
    ``TicConfig.serial_crc_for_commands`` (every command must end with a CRC-7 byte) and
    ``serial_crc_for_responses`` (every reply ends with one); both off by default.
    ``crc=True`` / ``False`` overrides both at once."""

    def __init__(self, controller: TicController, device_number: int | None = None, crc: bool | None = None) -> None:
        if device_number is None:
            device_number = controller.config.device_number
        if not 0 <= device_number <= 127:
            raise ValueError(f"device_number must be 0..127, got {device_number}")
        self.controller = controller
        self.device_number = device_number
        self.crc = controller.config.crc_for_commands if crc is None else crc
        self.crc_responses = controller.config.crc_for_responses if crc is None else crc
        self.parser = P.SerialCommandParser(crc=self.crc)
        self._notes: list[Note] = []

    def receive(self, t_ns: int, data: bytes) -> list[Emit]:
        ctl = self.controller
        out: list[Emit] = []
        with ctl._lock:
            t_ns = ctl.advance(t_ns)
            for event in self.parser.feed(bytes(data)):
                if isinstance(event, P.ParseError):
                    if event.device is not None and event.device != self.device_number:
                        continue  # another device's packet
                    self._notes.append(
                        Note(
                            t_ns,
                            "ignored",
                            {"why": f"{event.kind}: {event.why}", "data": event.raw.hex(), "device": "tic"},
                        )
                    )
                    if event.kind != "stray":
                        ctl.serial_error(t_ns, event.kind)
                    continue
                if event.device is not None and event.device != self.device_number:
                    continue
                if P.COMMANDS[event.cmd][1] is P.Format.BLOCK_READ:
                    offset, length = event.value  # type: ignore[misc]
                    reply = ctl.block(t_ns, event.cmd, offset, length)
                    if self.crc_responses:
                        reply += bytes([P.crc7(reply)])
                    out.append(Emit(t_ns, reply))
                else:
                    ctl.command(t_ns, event.cmd, event.value)
        return out

    def poll(self, t_ns: int) -> list[Emit]:
        self.controller.advance(t_ns)
        return []

    def take_notes(self) -> list[Note]:
        """This front end's notes, then the controller's (shared with `TicI2C`)."""
        ctl = self.controller
        if not self._notes and not ctl._notes:  # asked after every byte: usually nothing
            return []
        notes, self._notes = self._notes, []
        return notes + ctl.take_notes()

    def next_deadline(self) -> int | None:
        return self.controller._deadline_ns  # asked at every serial wake-up: an attribute, no call

    def note_line_error(self, t_ns: int, kind: str) -> None:
        """For the line model: a framing or overrun error on the Tic's receiver."""
        self.parser.reset()
        self.controller.serial_error(t_ns, kind)


# --- I2C front end ----------------------------------------------------------------------------


class TicI2C:
    """The Tic's I2C interface (`model.I2CModel`) at 7-bit ``address7`` (default: the
    device number, ``TicConfig.device_number``).

    A block read is a write of ``[cmd, offset]`` and then a read; the read's length is the
    reply's length. Also accepted, as on the Tic: the guide's SMBus-compatible form (a write
    of ``[cmd]`` alone, the same block-read command, between the set-up and the read), and a
    set-up with a third byte, ``[cmd, offset, n]`` (python ticlib sends the length there; the
    Tic takes the offset and the read decides the length, so the third byte is ignored)."""

    def __init__(self, controller: TicController, address7: int | None = None) -> None:
        if address7 is None:
            address7 = controller.config.device_number
        if not 0 <= address7 <= 0x7F:
            raise ValueError(f"address7 must be 0..127, got {address7}")
        self.controller = controller
        self.address7 = address7
        self._pending: tuple[int, int] | None = None
        self._notes: list[Note] = []

    def ack_address(self, t_ns: int, read: bool) -> bool:
        return True

    def _bad(self, t_ns: int, why: str, data: bytes) -> None:
        self._notes.append(Note(t_ns, "ignored", {"why": why, "data": data.hex(), "device": "tic"}))
        self.controller.serial_error(t_ns, "format")

    def write(self, t_ns: int, data: bytes) -> None:
        data = bytes(data)
        if not data:
            return  # an address probe
        cmd = data[0]
        if cmd not in P.COMMANDS:
            self._bad(t_ns, f"unknown command 0x{cmd:02X}", data)
            return
        fmt = P.COMMANDS[cmd][1]
        if fmt is P.Format.BLOCK_READ:
            if len(data) == 1 and self._pending is not None and self._pending[0] == cmd:
                return  # SMBus-compatible block read: the read's command byte, set-up kept
            if len(data) in (2, 3):
                self._pending = (cmd, data[1])  # a third byte (ticlib's length) is ignored
                return
            self._bad(t_ns, f"block read 0x{cmd:02X} needs [cmd, offset] (then a read), got {len(data)} bytes", data)
            return
        want = {P.Format.QUICK: 1, P.Format.W7: 2, P.Format.W32: 5}[fmt]
        if len(data) != want:
            self._bad(t_ns, f"command 0x{cmd:02X} needs {want} bytes, got {len(data)}", data)
            return
        if fmt is P.Format.W32:
            value: Any = P.decode_i2c32(data[1:], signed=cmd in P.SIGNED_32)
        elif fmt is P.Format.W7:
            value = data[1]
        else:
            value = None
        self.controller.command(t_ns, cmd, value)

    def read(self, t_ns: int, length: int) -> bytes:
        if self._pending is None:
            self._notes.append(Note(t_ns, "ignored", {"why": "read without a block-read command", "device": "tic"}))
            return bytes(length)
        cmd, offset = self._pending
        self._pending = None
        return self.controller.block(t_ns, cmd, offset, length)

    def take_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes + self.controller.take_notes()
