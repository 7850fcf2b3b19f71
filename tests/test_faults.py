"""Fault injection: plans, transparency at rate 0, every fault in the trace, determinism, and
what the host drivers make of faulty devices.

Reference models here are written in the test (an echoing serial device, a register-file
I2C device), so expected outputs do not come from the code under test.
"""

from __future__ import annotations

import collections

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.rules import check_trace
from emulators.buses.i2c import I2CBus, I2CMsg, I2CNak
from emulators.buses.serial_line import SRF02_LINE, SerialLine
from emulators.clock import VirtualClock
from emulators.devices.cmps03 import CMPS03, CMPS03Config
from emulators.devices.model import Emit, Note
from emulators.devices.sources import FixedHeading, FixedTarget
from emulators.devices.srf02 import SRF02I2C, SRF02Config, SRF02Serial
from emulators.faults import (
    FaultPlan,
    FaultPlanError,
    FaultyI2C,
    FaultySerial,
    injected_faults,
    parse_plans,
    plans_from_toml,
)
from emulators.ports import protocol_sonarhil
from emulators.ports.serial_port import SerialEndpoint
from emulators.ports.smbus import VirtualSMBus
from emulators.rig import build_rig
from emulators.trace import Trace
from examples_budget import examples
from mapper.drivers.cmps03 import CMPS03Driver, CMPS03Error
from mapper.drivers.srf02 import SRF02BadReply, SRF02Error, SRF02I2CDriver, SRF02SerialDriver, SRF02Timeout

MS = 1_000_000


# --- reference models written for these tests ------------------------------------------------


class Echo:
    """Answers every received byte b with (b, b ^ 0xff) 1 ms later; nothing else."""

    def __init__(self) -> None:
        self.pending: list[tuple[int, bytes]] = []

    def receive(self, t_ns, data):
        self.pending += [(t_ns + MS, bytes((b, b ^ 0xFF))) for b in data]
        return self.poll(t_ns)

    def poll(self, t_ns):
        due = [p for p in self.pending if p[0] <= t_ns]
        self.pending = [p for p in self.pending if p[0] > t_ns]
        return [Emit(t, d) for t, d in due]

    def next_deadline(self):
        return min((t for t, _ in self.pending), default=None)

    def take_notes(self):
        return []


class Registers:
    """An I2C register file: a write sets the pointer (first byte) and stores the rest; reads auto-increment."""

    def __init__(self) -> None:
        self.regs = bytearray(range(256))
        self.pointer = 0

    def ack_address(self, t_ns, read):
        return True

    def write(self, t_ns, data):
        if data:
            self.pointer = data[0]
            for b in data[1:]:
                self.regs[self.pointer] = b
                self.pointer = (self.pointer + 1) & 0xFF

    def read(self, t_ns, length):
        out = bytes(self.regs[(self.pointer + i) & 0xFF] for i in range(length))
        self.pointer = (self.pointer + length) & 0xFF
        return out

    def take_notes(self):
        return []


def drive_serial(model, steps):
    """Feed (gap_ns, data) steps, polling due deadlines first; every output in order."""
    out, t = [], 0
    for gap, data in steps:
        t += gap
        while (d := model.next_deadline()) is not None and d <= t:
            emits = model.poll(d)
            out.append(("poll", d, model.take_notes() + emits))
        emits = model.receive(t, data)
        out.append(("receive", t, model.take_notes() + emits))
    while (d := model.next_deadline()) is not None:
        emits = model.poll(d)
        out.append(("poll", d, model.take_notes() + emits))
    return out


steps_st = st.lists(st.tuples(st.integers(0, 80 * MS), st.binary(min_size=1, max_size=4)), max_size=25)
# SRF02 serial frames (address 0 and a stranger at 1): ranging, send-back, get range/version/minimum
frame_st = st.tuples(
    st.sampled_from([0, 0, 0, 1]), st.sampled_from([0x50, 0x51, 0x52, 0x53, 0x54, 0x55, 0x5D, 0x5E, 0x5F])
).map(bytes)
srf02_steps_st = st.lists(
    st.tuples(st.integers(0, 80 * MS), st.one_of(frame_st, st.binary(min_size=1, max_size=3))), max_size=25
)
ZERO = {"seed": 5, "drop": 0.0, "corrupt": 0.0, "duplicate": 0.0, "delay": 0.0}


# --- plans -----------------------------------------------------------------------------------


def test_a_plan_parses_rates_durations_and_a_schedule():
    plan = FaultPlan.from_dict(
        {
            "seed": 9,
            "drop": 0.25,
            "delay_ms": 12.5,
            "schedule": [{"fault": "corrupt", "at": 3, "bit": 7}, {"fault": "nak", "at_ms": 2}],
        }
    )
    assert plan.seed == 9 and plan.rate("drop") == 0.25 and plan.rate("corrupt") == 0.0
    assert plan.delay_ns == 12_500_000
    assert [(s.fault, s.at, s.at_ns, s.bit) for s in plan.schedule] == [
        ("corrupt", 3, None, 7),
        ("nak", None, 2 * MS, None),
    ]
    assert plan.faults() == {"drop", "corrupt", "nak"}
    assert FaultPlan.from_dict(plan.as_dict()) == plan  # round trip


@pytest.mark.parametrize(
    "table,field",
    [
        ({"drop": 1.5}, "x.drop"),
        ({"drop": True}, "x.drop"),
        ({"nak": "often"}, "x.nak"),
        ({"drop": float("nan")}, "x.drop"),
        ({"bogus": 1}, "bogus"),
        ({"seed": "s"}, "x.seed"),
        ({"delay_ms": 0}, "x.delay_ms"),
        ({"busy_ms": -1}, "x.busy_ms"),
        ({"schedule": {"fault": "drop"}}, "x.schedule"),
        ({"schedule": [{"fault": "drop"}]}, "x.schedule[0]"),
        ({"schedule": [{"fault": "drop", "at": 1, "at_ms": 1}]}, "exactly one"),
        ({"schedule": [{"fault": "drop", "at": 0}]}, "x.schedule[0].at"),
        ({"schedule": [{"fault": "melt", "at": 1}]}, "x.schedule[0].fault"),
        ({"schedule": [{"fault": "drop", "at": 1, "bit": 1}]}, "bit: only applies"),
        ({"schedule": [{"fault": "corrupt", "at": 1, "bit": 8}]}, "bit"),
        ({"schedule": [{"fault": "nak", "at_ms": -2}]}, "at_ms"),
        ({"schedule": ["drop"]}, "x.schedule[0]"),
        (["drop"], "table"),
    ],
)
def test_bad_plans_are_refused_naming_the_field(table, field):
    with pytest.raises(FaultPlanError, match=field.replace("[", r"\[").replace("]", r"\]")):
        FaultPlan.from_dict(table, "x")


def test_a_fault_that_does_not_apply_to_the_bus_is_refused():
    with pytest.raises(FaultPlanError, match="nak"):
        FaultySerial(Echo(), {"nak": 0.5})
    with pytest.raises(FaultPlanError, match="noise"):
        FaultyI2C(Registers(), {"schedule": [{"fault": "noise", "at": 1}]})


def test_plans_from_toml():
    plans = plans_from_toml(
        '[faults.srf02]\nseed = 3\ndrop = 0.1\n[faults.cmps03]\nschedule = [{fault = "nak", at = 2}]\n'
    )
    assert plans["srf02"].rate("drop") == 0.1 and plans["srf02"].seed == 3
    assert plans["cmps03"].schedule[0].at == 2
    with pytest.raises(FaultPlanError, match="TOML"):
        plans_from_toml("[faults.srf02\n")
    with pytest.raises(FaultPlanError, match="faults.srf02.drop"):
        parse_plans({"srf02": {"drop": 2}})


def test_rig_option_wraps_targets_and_refuses_unknown_ones():
    clock = VirtualClock()
    rig = build_rig(
        clock,
        None,
        options={
            "srf02_i2c": [0xE0],
            "faults": {
                "srf02": {"drop": 0.1},
                "cmps03": {"nak": 0.1},
                "srf02@0xe0": {"busy": 0.1},
                "i2c@0x0e": {"corrupt": 0.1},
            },
        },
    )
    assert isinstance(rig.serial_endpoints["srf02"].model, FaultySerial)
    assert all(isinstance(rig.i2c_bus.devices[a], FaultyI2C) for a in (0x60, 0x70, 0x0E))
    assert rig.i2c_bus.devices[0x60].inner is rig.devices["cmps03"]
    assert set(rig.faults) == {"srf02", "cmps03", "srf02@0xe0", "i2c@0x0e"}
    assert rig.description["faults"]["srf02"]["drop"] == 0.1
    assert {e["device"] for e in rig.endpoints() if e["bus"] == "i2c"} >= {"cmps03", "srf02@0xe0"}
    with pytest.raises(FaultPlanError, match="no such serial endpoint.*known"):
        build_rig(VirtualClock(), None, options={"faults": {"sonar": {"drop": 0.1}}})
    with pytest.raises(FaultPlanError, match="do not apply"):
        build_rig(VirtualClock(), None, options={"faults": {"cmps03": {"noise": 0.1}}})
    with pytest.raises(FaultPlanError, match="already has a plan"):  # one device named twice
        build_rig(VirtualClock(), None, options={"faults": {"cmps03": {"nak": 0.1}, "i2c@0x60": {"busy": 0.1}}})


# --- transparency at probability 0 -------------------------------------------------------------


@given(steps=srf02_steps_st)
def test_zero_rates_are_transparent_for_a_serial_model(steps):
    bare = drive_serial(SRF02Serial(0, FixedTarget(120.0), seed=4), steps)
    wrapped = drive_serial(FaultySerial(SRF02Serial(0, FixedTarget(120.0), seed=4), ZERO), steps)
    assert wrapped == bare


@given(steps=steps_st)
def test_zero_rates_are_transparent_for_the_echo_reference(steps):
    assert drive_serial(FaultySerial(Echo(), ZERO), steps) == drive_serial(Echo(), steps)


i2c_ops = st.lists(
    st.one_of(
        st.tuples(st.just("w"), st.binary(min_size=1, max_size=4)),
        st.tuples(st.just("r"), st.integers(1, 8)),
        st.tuples(st.just("sleep"), st.integers(0, 200 * MS)),
    ),
    max_size=30,
)


def run_i2c(device, ops):
    bus, t, out = I2CBus(Trace()), 0, []
    bus.attach(0x60, device)
    for op, arg in ops:
        if op == "sleep":
            t += arg
            continue
        msg = I2CMsg(0x60, data=arg) if op == "w" else I2CMsg(0x60, read=True, length=arg)
        try:
            out.append(bus.transfer(t, [msg]))
        except I2CNak as exc:
            out.append(("nak", exc.index))
        t += MS
    return out, bus.trace.events


@given(ops=i2c_ops)
def test_zero_rates_are_transparent_for_i2c_models(ops):
    zero = {"nak": 0.0, "busy": 0.0, "corrupt": 0.0, "seed": 2}
    assert run_i2c(FaultyI2C(CMPS03(FixedHeading(77.0), seed=1), zero), ops) == run_i2c(
        CMPS03(FixedHeading(77.0), seed=1), ops
    )
    assert run_i2c(FaultyI2C(Registers(), zero), ops) == run_i2c(Registers(), ops)


def test_zero_rates_through_the_rig_give_the_same_trace():
    def trace_of(faults):
        clock, trace = VirtualClock(), Trace()
        rig = build_rig(clock, trace, seed=3, options={"tic": False, "srf02_i2c": [0xE0]} | faults)
        port = open_url(rig.serial_endpoints["srf02"], "zero")
        SRF02SerialDriver(port, clock).range_cm()
        SRF02I2CDriver(VirtualSMBus(rig.i2c_bus, clock), clock).range_cm()
        CMPS03Driver(VirtualSMBus(rig.i2c_bus, clock), clock).bearing_deg()
        return trace.events

    zero = {"faults": {"srf02": ZERO, "cmps03": {"nak": 0.0}, "srf02@0xe0": {"busy": 0}}}
    assert trace_of(zero) == trace_of({})


# --- every fault is in the trace, and explains the bytes ---------------------------------------


def replay_faults(sent: list[bytes], notes: list[Note]) -> list[bytes]:
    """Apply the recorded byte faults to the Echo's replies (a reference of what the host must see)."""
    by_reply = collections.defaultdict(dict)
    for n in notes:
        if n.fields["fault"] != "delay":
            by_reply[n.fields["reply_no"]][n.fields["byte"]] = n.fields
    out = []
    for k, (_t, reply) in enumerate(sent, 1):
        data = bytearray()
        for i, b in enumerate(reply):
            f = by_reply[k].get(i)
            if f is None:
                data.append(b)
            elif f["fault"] == "corrupt":
                data.append(b ^ (1 << f["bit"]))
            elif f["fault"] == "duplicate":
                data += bytes((b, b))
        out.append(bytes(data))
    return out


@settings(max_examples=examples(40))
@given(steps=steps_st, seed=st.integers(0, 2**32), rates=st.tuples(*[st.sampled_from([0, 0.1, 0.5, 1])] * 4))
def test_every_serial_fault_is_a_note_that_explains_the_bytes(steps, seed, rates):
    plan = {"seed": seed, **dict(zip(("drop", "corrupt", "duplicate", "delay"), rates)), "delay_ms": 3}
    wrapped = FaultySerial(Echo(), plan)
    outputs = [o for _, _, outs in drive_serial(wrapped, steps) for o in outs]
    notes = [o for o in outputs if isinstance(o, Note)]
    emits = [o for o in outputs if isinstance(o, Emit)]
    assert len(notes) == wrapped.injected and all(n.kind == "fault" and n.fields["injected"] for n in notes)
    # what the Echo sent, independently: each received byte b -> (b, b^0xff) 1 ms later
    t, sent = 0, []
    for gap, data in steps:
        t += gap
        sent += [(t + MS, bytes((b, b ^ 0xFF))) for b in data]
    expected = replay_faults(sent, notes)
    delayed = {n.fields["reply_no"] for n in notes if n.fields["fault"] == "delay"}
    want = sorted((t + (3 * MS if k in delayed else 0), e) for k, ((t, _), e) in enumerate(zip(sent, expected), 1) if e)
    assert sorted((e.t_ns, e.data) for e in emits) == want
    if rates == (0, 0, 0, 0):
        assert not notes


@settings(max_examples=examples(40))
@given(ops=i2c_ops, seed=st.integers(0, 2**32), rate=st.sampled_from([0.1, 0.5, 1.0]))
def test_every_i2c_corruption_is_a_note_naming_the_flipped_bit(ops, seed, rate):
    (faulty, events), (clean, _) = (
        run_i2c(FaultyI2C(Registers(), {"seed": seed, "corrupt": rate}), ops),
        run_i2c(Registers(), ops),
    )
    notes = iter(injected_faults(events))
    for got, want in zip(faulty, clean):
        for g, w in zip(got[0] if got else b"", want[0] if want else b""):
            if g != w:
                note = next(notes)
                assert note["fault"] == "corrupt" and g == w ^ (1 << note["bit"])
    assert next(notes, None) is None  # no note without a changed byte


def fuzz_rig(seed, plans, calls=12):
    """A rig with faults, the serial SRF02 driver and the compass driver; (trace, results)."""
    clock, trace = VirtualClock(), Trace()
    rig = build_rig(clock, trace, seed=1, options={"tic": False, "faults": plans})
    port = open_url(rig.serial_endpoints["srf02"], "fuzz")
    srf, compass = SRF02SerialDriver(port, clock), CMPS03Driver(VirtualSMBus(rig.i2c_bus, clock), clock)
    results = []
    for _ in range(calls):
        for call in (srf.range_cm, srf.version, compass.bearing_deg):
            try:
                results.append(call())
            except (SRF02Error, CMPS03Error) as exc:
                results.append(type(exc).__name__)
    return rig, trace, results


MIXED = {"drop": 0.1, "corrupt": 0.1, "duplicate": 0.1, "delay": 0.1}


def test_every_injected_fault_reaches_the_trace_and_the_rule_lists_them():
    rig, trace, _ = fuzz_rig(
        0, {"srf02": {"seed": 1, **MIXED}, "cmps03": {"seed": 2, "nak": 0.2, "busy": 0.3, "corrupt": 0.1}}
    )
    events = injected_faults(trace.events)
    injected = {name: w.injected for name, w in rig.faults.items()}
    assert injected["srf02"] > 5 and injected["cmps03"] > 5
    assert collections.Counter(e["target"] for e in events) == injected
    assert {e["fault"] for e in events} == {"drop", "corrupt", "duplicate", "delay", "nak", "busy"}
    assert [e["port"] for e in events if e["target"] == "cmps03"] == ["i2c"] * injected["cmps03"]
    found = check_trace(trace.events, ["no-injected-faults"])
    assert len(found) == len(events) and all("injected" in f.message for f in found)
    clean = fuzz_rig(0, {"srf02": ZERO})[1]
    assert check_trace(clean.events, ["no-injected-faults"]) == []


def test_same_seed_same_faults_other_seed_other_faults():
    plans = lambda s: {"srf02": {"seed": s, **MIXED}, "cmps03": {"seed": s, "nak": 0.2, "corrupt": 0.1}}  # noqa: E731
    a, b, c = (fuzz_rig(0, plans(s))[1].events for s in (7, 7, 8))
    assert a == b
    assert injected_faults(a) != injected_faults(c)


def open_url(endpoint, name):
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint(name, endpoint)
    return serial.serial_for_url(f"sonarhil://{name}", baudrate=9600, stopbits=2, timeout=0.1)


# --- schedules ---------------------------------------------------------------------------------


def test_a_scheduled_drop_hits_exactly_the_nth_reply_byte():
    wrapped = FaultySerial(Echo(), {"schedule": [{"fault": "drop", "at": 3}, {"fault": "corrupt", "at": 4, "bit": 0}]})
    out = drive_serial(wrapped, [(0, b"\x10\x20")])
    emits = [o.data for _, _, outs in out for o in outs if isinstance(o, Emit)]
    assert emits == [bytes((0x10, 0xEF)), bytes((0xDE,))]  # byte 3 (0x20) dropped, byte 4 (0xdf) bit 0 flipped


def test_scheduled_i2c_nak_and_stuck_busy():
    # opportunities are address phases: a write-then-read transaction has two
    plan = {"busy_ms": 10, "schedule": [{"fault": "nak", "at": 3}, {"fault": "busy", "at_ms": 5}]}
    dev = FaultyI2C(Registers(), plan, "regs")
    bus = I2CBus(Trace())
    bus.attach(0x60, dev)
    read = lambda t: bus.transfer(t, [I2CMsg(0x60, data=b"\x05"), I2CMsg(0x60, read=True, length=2)])[0]  # noqa: E731
    assert read(0) == b"\x05\x06"
    with pytest.raises(I2CNak):
        read(1 * MS)  # the third address phase: the write of the second transaction
    assert read(2 * MS) == b"\x05\x06"
    assert read(6 * MS) == b"\xff\xff" and read(15 * MS) == b"\xff\xff"  # stuck from 6 ms for 10 ms
    assert read(16 * MS) == b"\x05\x06"
    faults = injected_faults(bus.trace.events)
    assert [(f["t_ns"], f["fault"]) for f in faults] == [
        (MS, "nak"),
        (6 * MS, "busy"),
        (6 * MS, "busy"),
        (15 * MS, "busy"),
    ]


# --- the host drivers against faulty devices ---------------------------------------------------


def quiet_srf02_port(plan, name):
    clock, trace = VirtualClock(), Trace()
    model = FaultySerial(SRF02Serial(0, FixedTarget(100.0), config=SRF02Config(noise_ns=0)), plan, "srf02")
    ep = SerialEndpoint("srf02", model, SerialLine(SRF02_LINE, trace=trace, port="srf02"), clock, trace)
    return clock, trace, model, open_url(ep, name)


@pytest.mark.parametrize("fault", ["drop", "delay", "duplicate"])
def test_srf02_serial_driver_never_returns_wrong_ranges_for_lost_late_or_doubled_bytes(fault):
    """A dropped byte gives a short reply, a reply later than the timeout none, a doubled byte
    an extra one inside the driver's quiet window: all are detected, and after a failure the
    driver waits for a quiet line, so a late reply is never taken for the next answer."""
    outcomes, injected = collections.Counter(), 0
    for seed in range(12):
        clock, trace, model, port = quiet_srf02_port({"seed": seed, fault: 0.3}, f"drv-{fault}")
        drv = SRF02SerialDriver(port, clock)
        for _ in range(6):
            try:
                outcomes["ok" if drv.range_cm() == 100 else "wrong"] += 1
            except (SRF02BadReply, SRF02Timeout) as exc:
                outcomes[type(exc).__name__] += 1
        injected += model.injected
    assert outcomes["wrong"] == 0 and outcomes["ok"] > 0
    assert injected > 0 and outcomes["SRF02BadReply"] + outcomes["SRF02Timeout"] > 0


def test_srf02_serial_driver_raises_only_its_errors_and_every_wrong_reading_has_a_fault():
    """No checksum on the SRF02 wire: a flipped bit can give a plausible wrong range. The
    contract that holds: the driver raises only SRF02Error, and every wrong answer comes
    with injected faults in the trace since the call began."""
    wrong = 0
    for seed in range(12):
        clock, trace, model, port = quiet_srf02_port({"seed": seed, **MIXED}, "drv-mixed")
        drv = SRF02SerialDriver(port, clock)
        previous = 0
        for i in range(8):
            start = clock.now_ns()
            try:
                value, expected = (drv.range_cm(), 100) if i % 2 else (drv.version(), 6)
            except SRF02Error:
                value = expected = None
            if value != expected:
                wrong += 1  # a late or duplicated byte of the call before can be read as this reply
                window = [f for f in injected_faults(trace.events) if previous <= f["t_ns"] <= clock.now_ns()]
                assert window, (seed, i, value)
            previous = start
    assert wrong > 0  # the fuzz found silent corruption (documented in docs/faults.md)


def test_srf02_i2c_driver_raises_on_naks_and_stuck_busy():
    # docs/devices/srf02.md SRF02-I2C-4, SRF02-I2C-5
    outcomes = collections.Counter()
    for seed in range(10):
        clock = VirtualClock()
        bus = I2CBus(Trace())
        dev = SRF02I2C(0xE0, FixedTarget(100.0), config=SRF02Config(noise_ns=0))
        bus.attach(0x70, FaultyI2C(dev, {"seed": seed, "nak": 0.05, "busy": 0.05, "busy_ms": 150}, "srf02"))
        drv = SRF02I2CDriver(VirtualSMBus(bus, clock), clock)
        for _ in range(6):
            try:
                outcomes["ok" if drv.range_cm() == 100 else "wrong"] += 1
            except SRF02Error as exc:
                outcomes[type(exc).__name__] += 1
            except OSError:  # a bus error that got past the driver (it wraps NAKs in SRF02NoDevice)
                outcomes["OSError"] += 1
    assert outcomes["wrong"] == 0 and outcomes["ok"] > 0
    assert outcomes["SRF02Timeout"] > 0 and outcomes["SRF02NoDevice"] > 0 and outcomes["OSError"] == 0


def test_compass_driver_raises_on_naks_and_stuck_busy():
    outcomes = collections.Counter()
    for seed in range(10):
        clock = VirtualClock()
        bus = I2CBus(Trace())
        quiet = CMPS03Config(noise_sigma_deg=0, deviation_deg=0)
        bus.attach(0x60, FaultyI2C(CMPS03(FixedHeading(123.4), config=quiet), {"seed": seed, "nak": 0.2, "busy": 0.1}))
        drv = CMPS03Driver(VirtualSMBus(bus, clock), clock)
        for _ in range(10):
            try:
                outcomes["ok" if drv.bearing_deg() == 123.4 else "wrong"] += 1
            except CMPS03Error as exc:
                outcomes[type(exc).__name__] += 1
            clock.sleep_ns(20 * MS)
    assert outcomes["wrong"] == 0 and outcomes["ok"] > 0
    assert outcomes["CMPS03NoDevice"] > 0 and outcomes["CMPS03BadReply"] > 0  # 0xffff is no bearing
