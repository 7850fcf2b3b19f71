"""Tic rules: packet format, safe start, the command timeout, and the shaft while the SRF02 pings.

The motion the rules expect is the Tic's own, computed from the wire: targets, max speed,
starting speed, acceleration and deceleration as the host set them (power-up values: the
rig's decision docs/devices/tic.md TIC-DEC-7), the trapezoidal profile of TIC-DEC-4 in the
units of TIC-CMD-2; a position read (variable 0x22) that equals the target confirms arrival.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from protocol import srf02
from protocol import tic as T

from . import srf02 as srf02_rules
from .base import Context, Event, Finding, ms, rule
from .wire import TicCmd, TicRead, host_activity_end, is_tic_port, tic_commands, tic_variable_reads

TIMEOUT_NS = 1_000_000_000  # TIC-SET-2: command timeout default 1000 ms
FULL_STEPS_PER_TURN = 200  # TIC-DEC-3
DEFAULT_STEP_MODE = 3  # 1/8 step: 1600 microsteps a turn (TIC-DEC-3)
SWEEP_POSITIONS = 12  # the paper's sweep: 12 readings at 30 degrees (TIC-DEC-5)
TARGETS = (T.SET_TARGET_POSITION, T.SET_TARGET_VELOCITY)


def move_time_ns(distance: float, max_speed: int, start_speed: int, accel: int, decel: int) -> float:
    """Time of a move of ``distance`` microsteps from rest (TIC-DEC-4, units TIC-CMD-2)."""
    if distance <= 0:
        return 0.0
    v = max_speed / T.SPEED_UNITS_PER_STEP_S
    v0 = min(start_speed, max_speed) / T.SPEED_UNITS_PER_STEP_S
    a = max(accel, 1) / T.ACCEL_UNITS_PER_STEP_S2
    d = max(decel or accel, 1) / T.ACCEL_UNITS_PER_STEP_S2
    if v <= 0:
        return math.inf
    if v0 >= v:
        return distance / v * 1e9
    d_acc, d_dec = (v * v - v0 * v0) / (2 * a), (v * v - v0 * v0) / (2 * d)
    if d_acc + d_dec <= distance:
        t = (v - v0) / a + (v - v0) / d + (distance - d_acc - d_dec) / v
    else:
        vp = math.sqrt(v0 * v0 + 2 * distance * a * d / (a + d))
        t = (vp - v0) / a + (vp - v0) / d
    return t * 1e9


@dataclass
class TicState:
    """What the wire says about one Tic."""

    safe_start_exited: bool = False
    energized: bool = True  # auto-energize (TIC-DEC-7); de-energize turns it off until energize
    last_keepalive: int | None = None
    lapsed_at: int | None = None  # when the command timeout last ran out
    max_speed: int = 2_000_000
    start_speed: int = 0
    accel: int = 40_000
    decel: int = 0
    step_mode: int = DEFAULT_STEP_MODE
    position: int = 0  # the target the shaft holds (or heads for)
    arrival: float = 0.0  # when the shaft reaches it (inf while a velocity is set)
    target_ns: int | None = None  # the last target command
    zero: int = 0
    holding: bool = False  # a target was set and the motor should hold
    pending: TicCmd | None = None  # a target stored while not normal, obeyed once it is (TIC-DEC-2, TIC-ERR-6)
    velocity: int = 0  # the target velocity in force (0: position mode or stopped)
    velocity_ns: int = 0  # when it was set
    stopping: bool = False  # decelerating after "set target velocity 0" from a spin
    position_known: bool = True  # False after a spin until a target or a position read says where it is

    def moving(self, t: int) -> bool:
        return t < self.arrival

    def microsteps_per_turn(self) -> int:
        return FULL_STEPS_PER_TURN * T.STEP_MODES.get(self.step_mode, 8)


def timeline(events: Sequence[Event], ctx: Context) -> list[tuple[int, int, str, Any]]:
    """Tic commands, Tic variable reads and SRF02 ranging starts, in trace order."""
    index = {id(ev): i for i, ev in enumerate(events)}
    items: list[tuple[int, int, str, Any]] = []
    for c in tic_commands(events, ctx):
        items.append((c.t_ns, index[id(c.ev)], "cmd", c))
    for r in tic_variable_reads(events, ctx):
        items.append((r.t_ns, len(events), "read", r))
    for p in srf02_rules.commands(events):
        if p.accepted and p.command in srf02.RANGING:
            items.append((p.t_ns, index[id(p.ev)], "ping", p))
    items.sort(key=lambda x: (x[0], x[1]))
    return items


def lapse(state: TicState, t: int, timeout_ns: int = TIMEOUT_NS) -> None:
    """The command timeout running out before ``t`` (TIC-ERR-2; TIC-DEC-1: at exactly last +
    timeout it has): a soft error, which sets the safe-start violation (TIC-ERR-3) and makes the
    motor decelerate to hold (TIC-ERR-4)."""
    if state.last_keepalive is not None and t - state.last_keepalive >= timeout_ns:
        state.lapsed_at = state.last_keepalive + timeout_ns
        state.safe_start_exited = False
        if state.moving(state.lapsed_at):
            state.arrival = state.lapsed_at  # it stops about where it is


def apply(state: TicState, c: TicCmd, timeout_ns: int = TIMEOUT_NS) -> None:
    """Advance one Tic's state by a well-formed command (TIC-ERR-2/3, TIC-DEC-1/2)."""
    t, cmd, value = c.t_ns, c.cmd, c.value
    lapse(state, t, timeout_ns)
    if cmd in T.KEEPALIVE_COMMANDS:
        state.last_keepalive = t
    if cmd == T.EXIT_SAFE_START:
        state.safe_start_exited = True
        if state.pending is not None and state.energized:
            held, state.pending = state.pending, None
            _move(state, TicCmd(t, held.key, held.cmd, held.value, held.raw, None, held.ev))
    elif cmd == T.ENTER_SAFE_START:
        state.safe_start_exited = False
    elif cmd == T.RESET:
        fresh = TicState()
        fresh.last_keepalive = t
        state.__dict__.update(fresh.__dict__)
    elif cmd == T.DEENERGIZE:
        state.energized, state.holding, state.arrival = False, False, min(state.arrival, t)
    elif cmd == T.ENERGIZE:
        state.energized = True
    elif cmd == T.SET_MAX_SPEED:
        state.max_speed = int(value)
    elif cmd == T.SET_STARTING_SPEED:
        state.start_speed = int(value)
    elif cmd == T.SET_MAX_ACCEL:
        state.accel = int(value)
    elif cmd == T.SET_MAX_DECEL:
        state.decel = int(value)
    elif cmd == T.SET_STEP_MODE:
        state.step_mode = int(value)
    elif cmd == T.HALT_AND_SET_POSITION:
        state.position, state.arrival, state.zero = int(value), t, 0
        state.velocity, state.stopping, state.position_known = 0, False, True
    elif cmd == T.HALT_AND_HOLD:
        state.arrival, state.velocity, state.stopping = min(state.arrival, t), 0, False
    elif cmd in TARGETS:
        if state.safe_start_exited and state.energized:
            _move(state, c)
        else:
            state.pending = c


def _move(state: TicState, c: TicCmd) -> None:
    t = c.t_ns
    state.target_ns, state.holding = t, True
    spinning = state.velocity != 0 and state.arrival == math.inf
    if c.cmd == T.SET_TARGET_VELOCITY and c.value:
        state.arrival, state.velocity, state.velocity_ns, state.stopping = math.inf, int(c.value), t, False
        state.position_known = False
    elif c.cmd == T.SET_TARGET_VELOCITY:
        # from a spin the Tic decelerates to a stop at max decel (TIC-DEC-4), it does not halt
        state.arrival = t + stop_time_ns(state, t) if spinning else min(state.arrival, float(t))
        state.velocity, state.stopping = 0, spinning
    else:
        distance = abs(int(c.value) - state.position)
        state.arrival = t + move_time_ns(distance, state.max_speed, state.start_speed, state.accel, state.decel)
        state.position, state.velocity, state.stopping, state.position_known = int(c.value), 0, False, True


def stop_time_ns(state: TicState, t: int) -> float:
    """How long a Tic spinning at its target velocity takes to stop after "set target velocity
    0" at ``t``: it reached min(|velocity|, max speed) at max accel from the starting speed and
    slows at max decel (0: the accel) down to the starting speed, below which it stops at once
    (TIC-DEC-4, units TIC-CMD-2)."""
    v_set = min(abs(state.velocity), state.max_speed) / T.SPEED_UNITS_PER_STEP_S
    v0 = min(state.start_speed, state.max_speed) / T.SPEED_UNITS_PER_STEP_S
    a = max(state.accel, 1) / T.ACCEL_UNITS_PER_STEP_S2
    d = max(state.decel or state.accel, 1) / T.ACCEL_UNITS_PER_STEP_S2
    v_now = min(v_set, v0 + a * (t - state.velocity_ns) / 1e9)
    return max(0.0, v_now - v0) / d * 1e9


def _i32_at(r: TicRead, var: int) -> int | None:
    at = var - r.offset
    return int.from_bytes(r.data[at : at + 4], "little", signed=True) if 0 <= at <= len(r.data) - 4 else None


def see_read(state: TicState, r: TicRead) -> None:
    """A current-position read (alone or in a block, TIC-VAR-1) confirms arrival, or shows the
    shaft still on its way; while stopping from a spin, a current-velocity read of 0 confirms
    the stop."""
    if state.stopping and _i32_at(r, T.Var.CURRENT_VELOCITY) == 0:
        state.arrival, state.stopping = min(state.arrival, r.t_ns), False
    pos = _i32_at(r, T.Var.CURRENT_POSITION)
    if pos is None or state.stopping or state.velocity:
        return
    if not state.position_known:  # after a spin: where it stopped, learnt once it has
        if state.arrival <= r.t_ns:
            state.position, state.position_known = pos, True
        return
    if pos == state.position:
        state.arrival = min(state.arrival, r.t_ns)
    elif state.arrival <= r.t_ns:
        state.arrival = math.inf  # not there yet although the profile says so: moving until a read says so


def _cmd_name(c: TicCmd) -> str:
    return T.COMMANDS[c.cmd][0] if c.cmd in T.COMMANDS else "?"


def _ev(c: TicCmd, **more: Any) -> dict[str, Any]:
    return {"tic": c.key, "packet": c.raw.hex(), "command": _cmd_name(c), **more}


@rule(
    "tic-packet-format",
    "every Tic packet is well formed: bit 7 only on the command byte, the top-bits byte, exact I2C lengths",
    facts=("TIC-LINK-3", "TIC-LINK-5", "TIC-LINK-6", "TIC-I2C-1", "TIC-ERR-8", "TIC-DEC-8"),
    fix="serial: command byte, then the top-bits byte and the 4 low 7-bit groups for 32-bit values (Tic.h's "
    "encoding); I2C: the command then 4 bytes little-endian, no top-bits byte",
)
def _packet_format(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _packet_format
    busy: dict[str, Event] = {}
    errors: dict[int, list[TicCmd]] = {}  # one finding per host write, listing its malformed packets
    for c in tic_commands(events, ctx):
        serial = is_tic_port(c.key)
        if c.cmd is None:
            errors.setdefault(id(c.ev), []).append(c)
            continue
        if serial and T.COMMANDS[c.cmd][1] is T.Format.W32 and len(c.raw) >= 2 and c.raw[1] & 0x70:
            yield me.finding(
                c.ev,
                f"{_cmd_name(c)}: top-bits byte 0x{c.raw[1]:02x} uses bits 4-6 (only bits 0-3 carry data)",
                **_ev(c),
            )
    for bad in errors.values():
        first = bad[0]
        what = "; ".join(f"{c.raw.hex()}: {c.why}" for c in bad)
        yield me.finding(
            first.ev,
            f"malformed Tic packet(s) on {first.key}: {what}",
            tic=first.key,
            packets=[c.raw.hex() for c in bad],
        )
    parsers: dict[str, T.SerialCommandParser] = {}
    for ev in events:
        if ev["kind"] == "serial" and ev.get("dir") == "host>dev" and is_tic_port(str(ev["port"])):
            parser = parsers.setdefault(str(ev["port"]), T.SerialCommandParser())
            parser.feed(bytes.fromhex(str(ev.get("data", ""))))
            if parser.busy:
                busy[str(ev["port"])] = ev
            else:
                busy.pop(str(ev["port"]), None)
    for port, ev in busy.items():
        if parsers[port].busy:
            yield me.finding(ev, "the last Tic packet was never completed", severity="warning")


@rule(
    "tic-safe-start",
    "a target is sent only after exit safe start (again after a command timeout) and with the motor energized",
    facts=("TIC-ERR-1", "TIC-ERR-2", "TIC-ERR-3", "TIC-DEC-2", "TIC-DEC-7"),
    fix="send exit safe start (0x83) before the first target and after any lapse of the command timeout; "
    "energize (0x85) after a de-energize",
)
def _safe_start(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    states: dict[str, TicState] = {}
    exited: dict[str, int] = {}  # key -> the last exit safe start (the lapse may come after it)
    me = _safe_start
    for c in tic_commands(events, ctx):
        if c.cmd is None:
            continue
        st = states.setdefault(c.key, TicState())
        if c.cmd in TARGETS and not (c.cmd == T.SET_TARGET_VELOCITY and c.value == 0):
            lapse(st, c.t_ns)
            if not st.safe_start_exited:
                last_exit = exited.get(c.key)
                why = (
                    f"the command timeout ran out at {ms(st.lapsed_at)} and safe start was not exited again"
                    if st.lapsed_at is not None and last_exit is not None and st.lapsed_at > last_exit
                    else "safe start was never exited"
                    if last_exit is None
                    else "safe start was entered again"
                )
                yield me.finding(c.ev, f"{_cmd_name(c)} on {c.key} while safe start holds the motor: {why}", **_ev(c))
            elif not st.energized:
                yield me.finding(c.ev, f"{_cmd_name(c)} on {c.key} while de-energized", **_ev(c))
        if c.cmd == T.EXIT_SAFE_START:
            exited[c.key] = c.t_ns
        apply(st, c)


@rule(
    "tic-command-timeout",
    "while the motor should hold, a keep-alive command reaches the Tic within its command timeout (1000 ms)",
    facts=("TIC-ERR-2", "TIC-SET-2", "TIC-DEC-1"),
    fix="send reset command timeout (0x8C) or any keep-alive at least every 1000 ms (every 500 ms to be safe), also "
    "while waiting for a move or ranging; get variable does not count",
)
def _command_timeout(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    """One finding per lapse: the first command after it is the evidence; the get-variable polls
    that follow in the same lapse (no keep-alives, TIC-DEC-1) are the same timeout."""
    states: dict[str, TicState] = {}
    reported: dict[str, int] = {}  # key -> the last keep-alive whose lapse is already a finding
    me = _command_timeout
    for c in tic_commands(events, ctx):
        if c.cmd is None:
            continue
        st = states.setdefault(c.key, TicState())
        last, holding, moving_until = st.last_keepalive, st.holding, st.arrival
        apply(st, c)
        if holding and last is not None and c.t_ns - last >= TIMEOUT_NS and reported.get(c.key) != last:
            reported[c.key] = last
            yield me.finding(
                c.ev,
                f"no keep-alive to {c.key} for {ms(c.t_ns - last)} (timeout {ms(TIMEOUT_NS)}): the Tic stopped with "
                "a command-timeout error" + (" while the shaft was moving" if moving_until > last + TIMEOUT_NS else ""),
                last_keepalive_ns=last,
                **_ev(c),
            )
    # the trace ends with the host (exec, conform, serve): no keep-alive comes after it, so a move
    # that ends more than the timeout after the last one is cut short even when the host stopped
    # at once (a script that sets a long move and exits); a set velocity runs until the host's end
    end = host_activity_end(events)
    for key, st in states.items():
        last = st.last_keepalive
        if last is None or not st.holding or reported.get(key) == last:
            continue
        horizon = st.arrival if st.arrival != math.inf else end
        if horizon - last >= TIMEOUT_NS:
            yield me.finding(
                last + TIMEOUT_NS,
                f"{key} timed out while its shaft was still moving (last keep-alive {ms(last)}, the "
                f"move ends at {ms(int(horizon))}): it stops with a command-timeout error short of its target",
                port=key.split(":")[0],
                tic=key,
            )


def _shaft_check(events: Sequence[Event], ctx: Context) -> Iterator[tuple[str, Any, TicState, str]]:
    """("ping", srf02 Cmd, state, key) at each ranging while a Tic's shaft moves, and ("target", TicCmd,
    state, key) for a target sent during a ranging."""
    states: dict[str, TicState] = {}
    last_ping: int | None = None
    for _t, _i, kind, obj in timeline(events, ctx):
        if kind == "cmd" and obj.cmd is not None:
            st = states.setdefault(obj.key, TicState())
            before = st.position
            apply(st, obj)
            moved = obj.cmd in TARGETS and (st.position != before or st.arrival == math.inf)
            if moved and last_ping is not None and obj.t_ns - last_ping < srf02.MAX_RANGING_NS:
                yield "target", obj, st, obj.key
        elif kind == "read":
            if obj.key in states:
                see_read(states[obj.key], obj)
        elif kind == "ping":
            last_ping = obj.t_ns
            for key, st in states.items():
                if st.moving(obj.t_ns):
                    yield "ping", obj, st, key


@rule(
    "tic-still-while-ranging",
    "no ranging while the Tic turns the shaft, judged from the wire (targets, speeds, position reads)",
    facts=("TIC-DEC-6", "TIC-DEC-4", "TIC-CMD-2", "SRF02-TIMING-1", "TIC-VAR-1"),
    fix="after a target, read current position (variable 0x22) until it equals the target, or wait the move's "
    "time, before the ranging command; send no target during the 65 ms ranging",
)
def _still_wire(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    me = _still_wire
    for kind, obj, st, key in _shaft_check(events, ctx):
        if kind == "ping":
            left = st.arrival - obj.t_ns
            if st.stopping:
                what = f"slows its shaft to a stop after a spin (stopped in {ms(int(left))})"
            elif left == math.inf:
                what = "turns its shaft" + (" at a set velocity" if st.velocity else f" towards {st.position}")
            else:
                what = f"moves its shaft to {st.position} (it arrives in {ms(int(left))})"
            yield me.finding(
                obj.ev,
                f"ranging on {obj.name} while {key} {what}: the reading is smeared",
                tic=key,
                target=st.position,
                target_ns=st.target_ns,
            )
        else:
            yield me.finding(
                obj.ev, f"target on {key} during a ranging: the shaft turns while the SRF02 listens", **_ev(obj)
            )


@rule(
    "tic-sweep-bearing",
    "each sweep reading is taken at an intended bearing k*360/12, within half a microstep",
    severity="warning",
    facts=("TIC-DEC-5", "TIC-DEC-3", "TIC-CMD-3"),
    fix="compute each target from the index, round(k * steps_per_turn / 12), instead of adding a rounded step",
)
def _sweep_bearing(events: Sequence[Event], ctx: Context) -> Iterator[Finding]:
    states: dict[str, TicState] = {}
    pings: list[tuple[Any, str, int, int]] = []
    for _t, _i, kind, obj in timeline(events, ctx):
        if kind == "cmd" and obj.cmd is not None:
            apply(states.setdefault(obj.key, TicState()), obj)
        elif kind == "read" and obj.key in states:
            see_read(states[obj.key], obj)
        elif kind == "ping":
            for key, st in states.items():
                if st.target_ns is not None and not st.moving(obj.t_ns) and st.arrival != math.inf:
                    pings.append((obj, key, st.position, st.microsteps_per_turn()))
    for key in {k for _, k, _, _ in pings}:
        mine = [p for p in pings if p[1] == key]
        if len({p[2] for p in mine}) < 2:
            continue  # not a sweep
        for ping, _, pos, per_turn in mine:
            step = per_turn / SWEEP_POSITIONS
            k = round(pos / step)
            off = pos - k * step
            if abs(off) > 0.5:
                yield _sweep_bearing.finding(
                    ping.ev,
                    f"reading at {key} position {pos}: {off:+.2f} microsteps from bearing {k} "
                    f"({k * 360 / SWEEP_POSITIONS:g} deg = {k * step:.2f} of {per_turn} a turn)",
                    tic=key,
                    position=pos,
                    intended=round(k * step, 3),
                )
