"""conformance/readings.py: a program's printed readings against what the devices presented.

Traces are written here from the device facts (the command and reply bytes of
docs/devices/*.md), not taken from the emulator, plus one run through the real rig in
virtual time; property tests cover the value ranges and units.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from conformance import readings as rd
from emulators.clock import VirtualClock
from emulators.rig import build_rig
from emulators.trace import Trace
from tests.examples_budget import examples
from tests.trace_builder import TraceBuilder

MS = 1_000_000
UNIT_CMD = {"inch": 0x50, "cm": 0x51, "us": 0x52}  # SRF02-CMD-1
AUTO_CMD = {"inch": 0x53, "cm": 0x54, "us": 0x55}  # SRF02-CMD-2


def ser(t_ms, direction, data, port="srf02"):
    return {"t_ns": int(t_ms * MS), "port": port, "kind": "serial", "dir": direction, "data": bytes(data).hex()}


def srf02_serial_trace(values, unit="cm", auto=False, start_ms=0, period_ms=100):
    """Ranging then (without auto) get range 0x5E 70 ms later; the 2-byte result high byte
    first (SRF02-RES-1, SRF02-CMD-5) 2 ms after."""
    evs = []
    for i, v in enumerate(values):
        t = start_ms + i * period_ms
        if auto:
            evs.append(ser(t, "host>dev", [0, AUTO_CMD[unit]]))
        else:
            evs += [ser(t, "host>dev", [0, UNIT_CMD[unit]]), ser(t + 70, "host>dev", [0, 0x5E])]
        evs.append(ser(t + 72, "dev>host", v.to_bytes(2, "big")))
    return evs


def reading(t_ms, **obj):
    text = json.dumps(obj)
    r = rd.parse_reading(text, int(t_ms * MS), 1)
    assert r is not None
    return r


# ---------------------------------------------------------------- SRF02


@given(v=st.integers(0, 0xFFFF), unit=st.sampled_from(["cm", "inch", "us"]), auto=st.booleans())
def test_the_srf02_value_as_presented_matches(v, unit, auto):
    """SRF02-RES-1: 16 bits, high byte first, in the commanded unit."""
    evs = srf02_serial_trace([v], unit, auto)
    assert rd.check_readings(evs, [reading(80, device="srf02", value=v, unit=unit)]) == []


@given(v=st.integers(0, 0xFFFF))
def test_swapped_bytes_are_found_and_named(v):
    swapped = (v & 0xFF) << 8 | v >> 8
    assume(abs(swapped - v) > 1)
    (f,) = rd.check_readings(srf02_serial_trace([v]), [reading(80, device="srf02", value=swapped, unit="cm")])
    assert f.rule == "readings-match-device" and f.severity == "error" and f.fact == ("SRF02-RES-1",)
    assert "bytes swapped" in f.message and f.evidence["device_value"] == {"range": v}
    assert f.evidence["bytes"] == v.to_bytes(2, "big").hex() and f.t_ns == 80 * MS


@given(us=st.integers(0, 36_000))
def test_a_correct_conversion_to_another_unit_matches(us):
    """SRF02-DEC-1: cm = us // 58, inch = us // 148; a DUT that ranged in cm and prints inches
    (cm / 2.54) or microseconds (cm * 58) says the same distance within the units' resolution."""
    cm = us // 58
    evs = srf02_serial_trace([cm], "cm")
    for value, unit in ((cm / 2.54, "inch"), (cm * 58, "us"), (round(cm / 2.54), "inch")):
        assert rd.check_readings(evs, [reading(80, device="srf02", value=value, unit=unit)]) == [], (value, unit)


@given(inch=st.integers(3, 250))
def test_the_number_in_the_wrong_unit_is_found(inch):
    """Ranged in inches (0x50), printed as cm: off by 2.5x, and the hint names the unit."""
    evs = srf02_serial_trace([inch], "inch")
    (f,) = rd.check_readings(evs, [reading(80, device="srf02", value=inch, unit="cm")])
    assert "in inch" in f.message and "labelled cm" in f.message


def test_a_stale_value_is_found_and_a_fresh_one_is_not():
    """The line after the second reply prints the first reply: stale (it matches the reading
    presented 100 ms before, not the latest)."""
    evs = srf02_serial_trace([120, 150])
    fresh = [reading(80, device="srf02", value=120, unit="cm"), reading(180, device="srf02", value=150, unit="cm")]
    assert rd.check_readings(evs, fresh) == []
    stale = [reading(80, device="srf02", value=120, unit="cm"), reading(180, device="srf02", value=120, unit="cm")]
    (f,) = rd.check_readings(evs, stale)
    assert f.message.startswith("stale srf02 range") and f.evidence["matches_t_ns"] == 72 * MS


def test_a_line_seen_just_after_the_next_read_still_matches_within_the_lag():
    """The DUT printed reading 1 and at once read again: its line reached us 1 ms after reply
    2 (within DEFAULT_LAG_NS), so it is judged against reply 1."""
    evs = srf02_serial_trace([120, 150], period_ms=10)
    lines = [reading(83, device="srf02", value=120, unit="cm")]
    assert rd.check_readings(evs, lines) == []
    late = [reading(82 + rd.DEFAULT_LAG_NS / MS + 5, device="srf02", value=120, unit="cm")]
    assert rd.check_readings(evs, late)[0].message.startswith("stale")


def test_a_reading_before_any_reply_and_a_reading_of_the_wrong_address():
    evs = srf02_serial_trace([120])
    (f,) = rd.check_readings(evs, [reading(50, device="srf02", value=120, unit="cm")])
    assert "before the device presented any" in f.message
    (g,) = rd.check_readings(evs, [reading(90, device="srf02", value=120, unit="cm", address=3)])
    assert "before the device presented any" in g.message
    assert rd.check_readings(evs, [reading(90, device="srf02", value=120, unit="cm", address=0)]) == []


def test_no_echo_is_null_or_zero():
    """SRF02-RES-1: 0 means no echo."""
    evs = srf02_serial_trace([0])
    assert rd.check_readings(evs, [reading(80, device="srf02", value=None, unit="cm")]) == []
    (f,) = rd.check_readings(srf02_serial_trace([7]), [reading(80, device="srf02", value=None, unit="cm")])
    assert f.evidence["device_value"] == {"range": 7}


def test_an_injected_serial_fault_is_undone_with_its_reply():
    """What the device presented before the fault counts: the fault event's ``reply``."""
    evs = srf02_serial_trace([300])
    wire_ev = evs[-1]
    fault = {"t_ns": wire_ev["t_ns"], "port": "srf02", "kind": "fault", "injected": True, "fault": "corrupt"}
    evs[-1:] = [{**fault, "reply": "012c"}, {**wire_ev, "data": "012d"}]
    assert rd.check_readings(evs, [reading(80, device="srf02", value=300, unit="cm")]) == []


def test_the_srf02_over_i2c_with_the_pointer_kept_across_transactions():
    """I2C: the command in register 0 sets the unit; registers 2-3 high byte first, read with
    [pointer write, read] in one transaction or split over two (the pointer stays)."""

    def i2c(t_ms, *msgs):
        return {"t_ns": int(t_ms * MS), "port": "i2c", "kind": "i2c", "addr": 0x70, "msgs": list(msgs), "ack": True}

    evs = [
        i2c(0, {"op": "w", "data": "0051"}),
        i2c(70, {"op": "w", "data": "02"}, {"op": "r", "data": "0102"}),
        i2c(100, {"op": "w", "data": "0050"}),
        i2c(170, {"op": "w", "data": "02"}),
        i2c(171, {"op": "r", "data": "0017"}),
    ]
    lines = [
        reading(75, device="srf02", value=0x0102, unit="cm", address=0xE0),
        reading(175, device="srf02", value=0x17, unit="inch"),
    ]
    assert rd.check_readings(evs, lines) == []


# ---------------------------------------------------------------- CMPS03, ADNS-3080, Tic


def cmps03_trace(word, byte, corrupt=None):
    evs = [
        {
            "t_ns": 10 * MS,
            "port": "i2c",
            "kind": "i2c",
            "addr": 0x60,
            "msgs": [{"op": "w", "data": "00"}, {"op": "r", "data": bytes([14, byte, word >> 8, word & 0xFF]).hex()}],
            "ack": True,
        }
    ]
    if corrupt is not None:
        data = bytearray(bytes.fromhex(evs[0]["msgs"][1]["data"]))
        data[corrupt[0]] ^= 1 << corrupt[1]
        evs[0]["msgs"][1]["data"] = data.hex()
        evs.append(
            {"t_ns": 10 * MS, "port": "i2c", "kind": "fault", "injected": True, "fault": "corrupt", "byte": corrupt[0]}
            | {"bit": corrupt[1]}
        )
    return evs


@given(tenths=st.integers(0, 3599), bit=st.integers(0, 7), which=st.integers(0, 3))
def test_the_compass_in_degrees_raw_and_under_a_corrupt_fault(tenths, bit, which):
    """CMPS03-REG-2 / CMPS03-REG-3: byte 0..255 and word 0..3599 of one bearing; the
    reading is judged against them before an injected bit flip."""
    byte = round(tenths / 10 * 256 / 360) % 256
    for evs in (cmps03_trace(tenths, byte), cmps03_trace(tenths, byte, corrupt=(which, bit))):
        ok = [
            reading(11, device="cmps03", value=tenths / 10, unit="deg"),
            reading(11, device="cmps03", value=byte * 360 / 256, unit="deg"),
            reading(11, device="cmps03", value=tenths, unit="raw"),
            reading(11, device="cmps03", value=byte, unit="raw"),
        ]
        assert rd.check_readings(evs, ok) == []


@given(tenths=st.integers(100, 3599))
def test_the_compass_word_printed_as_degrees_is_found(tenths):
    byte = round(tenths / 10 * 256 / 360) % 256
    (f,) = rd.check_readings(cmps03_trace(tenths, byte), [reading(11, device="cmps03", value=tenths, unit="deg")])
    assert "tenths of a degree" in f.message


def adns_burst(t_ms, dx, dy):
    """Motion_Burst (ADNS-MOT-5): the address byte, then Motion, Delta_X, Delta_Y, ..."""
    rx = bytes([0, 0x80, dx & 0xFF, dy & 0xFF, 100, 0, 0])
    return {"t_ns": int(t_ms * MS), "port": "spi0.0", "kind": "spi", "tx": bytes(7).hex().replace("00", "50", 1)}, rx


@given(dx=st.integers(-128, 127), dy=st.integers(-128, 127))
def test_adns_deltas_are_signed_counts(dx, dy):
    """ADNS-MOT-2: 8-bit two's complement; a DUT that forgets the sign prints dx + 256."""
    ev, rx = adns_burst(5, dx, dy)
    evs = [{**ev, "rx": rx.hex()}]
    ok = [reading(6, device="adns3080", quantity=q, value=v) for q, v in (("dx", dx), ("dy", dy))]
    assert rd.check_readings(evs, ok) == []
    if dx < 0:
        (f,) = rd.check_readings(evs, [reading(6, device="adns3080", quantity="dx", value=dx + 256)])
        assert f.fact == ("ADNS-MOT-2",)


def test_adns_register_reads_split_over_two_transfers():
    evs = [
        {"t_ns": 1 * MS, "port": "spi0.0", "kind": "spi", "tx": "02", "rx": "00"},
        {"t_ns": 2 * MS, "port": "spi0.0", "kind": "spi", "tx": "00", "rx": "80"},
        {"t_ns": 3 * MS, "port": "spi0.0", "kind": "spi", "tx": "0300", "rx": "00fd"},
        {"t_ns": 4 * MS, "port": "spi0.0", "kind": "spi", "tx": "04", "rx": "00"},
        {"t_ns": 5 * MS, "port": "spi0.0", "kind": "spi", "tx": "00", "rx": "05"},
    ]
    ok = [reading(6, device="adns3080", quantity=q, value=v) for q, v in (("dx", -3), ("dy", 5))]
    assert rd.check_readings(evs, ok) == []


@given(pos=st.integers(-(2**31), 2**31 - 1), serial=st.booleans())
def test_the_tic_position_is_little_endian(pos, serial):
    """TIC-VAR-1 / TIC-I2C-1: current position at 0x22, i32 little-endian, in a block read
    (here max accel + position + velocity from 0x1E, as the mapper's driver reads them)."""
    block = (1000).to_bytes(4, "little") + pos.to_bytes(4, "little", signed=True) + bytes(4)
    if serial:
        evs = [ser(1, "host>dev", [0xA1, 0x1E, 12], port="tic"), ser(3, "dev>host", block, port="tic")]
    else:
        evs = [
            {
                "t_ns": MS,
                "port": "i2c",
                "kind": "i2c",
                "addr": 14,
                "msgs": [{"op": "w", "data": "a11e"}, {"op": "r", "data": block.hex()}],
                "ack": True,
            }
        ]
    assert rd.check_readings(evs, [reading(5, device="tic", value=pos)]) == []
    big = int.from_bytes(pos.to_bytes(4, "little", signed=True), "big", signed=True)
    if big != pos:
        (f,) = rd.check_readings(evs, [reading(5, device="tic", value=big, unit="steps")])
        assert "big-endian" in f.message


def test_the_tic_position_read_in_the_smbus_form():
    """TIC-I2C-2: write byte [0xA1, 0x22], then an SMBus block read whose command is 0xA1 alone
    (smbus2 write_byte_data then read_i2c_block_data(14, 0xA1, 4)); a lone [0xA1] with no set-up
    before it sets up nothing."""

    def i2c(t_ms, *msgs):
        return {"t_ns": t_ms * MS, "port": "i2c", "kind": "i2c", "addr": 14, "ack": True,
                "msgs": [{"op": op, "data": d} for op, d in msgs]}  # fmt: skip

    pos = (200).to_bytes(4, "little").hex()
    evs = [i2c(1, ("w", "a122")), i2c(2, ("w", "a1"), ("r", pos))]
    assert rd.check_readings(evs, [reading(5, device="tic", value=200)]) == []
    (f,) = rd.check_readings(evs[1:], [reading(5, device="tic", value=200)])
    assert "before the device presented" in f.message


# ---------------------------------------------------------------- the schema


@pytest.mark.parametrize(
    "text",
    [
        '{"device": "sfr02", "value": 1, "unit": "cm"}',
        '{"device": "srf02", "value": 1}',
        '{"device": "srf02", "value": "12", "unit": "cm"}',
        '{"device": "srf02", "value": true, "unit": "cm"}',
        '{"device": "adns3080", "value": 1}',
        '{"device": "cmps03", "value": 1, "unit": "rad"}',
        '{"device": "srf02", "value": 1, "unit": "cm", "address": "0xe0"}',
        '{"device": "tic", "value": 1e999}',
    ],
)
def test_lines_that_name_a_device_but_break_the_schema(text):
    with pytest.raises(rd.ReadingError):
        rd.parse_reading(text, 0)


@given(st.text(max_size=80))
def test_any_other_line_is_not_a_reading_or_a_clear_error(text):
    try:
        r = rd.parse_reading(text, 0)
    except rd.ReadingError:
        return
    assert r is None or r.device in rd.DEVICES


@given(st.dictionaries(st.sampled_from(["device", "value", "unit", "quantity", "x"]), st.integers(), max_size=4))
def test_json_objects_without_a_known_device_never_crash(obj):
    try:
        rd.parse_reading(json.dumps(obj), 0)
    except rd.ReadingError:
        pass


# ---------------------------------------------------------------- through the emulated rig


def test_readings_of_the_emulated_srf02_in_virtual_time(tmp_path):
    """The serial SRF02 model's reply (fixed target 100 cm) is what a correct driver prints;
    the driver that prints the reply's bytes swapped is found. The trace is the rig's own."""
    clock, trace = VirtualClock(), Trace(keep=True)
    rig = build_rig(clock, trace, target_cm=100.0, options={"tic": False, "cmps03": False, "adns3080": False})
    ep = rig.serial_endpoints["srf02"]
    lines, swapped = [], []
    for i in range(3):
        ep.host_write(bytes([0, 0x51]))
        clock.advance_to(clock.now_ns() + 70 * MS)
        ep.host_write(bytes([0, 0x5E]))
        clock.advance_to(clock.now_ns() + 10 * MS)
        reply = ep.take_host_rx()
        assert len(reply) == 2, i
        value = reply[0] << 8 | reply[1]
        lines.append(reading(clock.now_ns() / MS, device="srf02", value=value, unit="cm"))
        swapped.append(reading(clock.now_ns() / MS, device="srf02", value=reply[1] << 8 | reply[0], unit="cm"))
        clock.advance_to(clock.now_ns() + 20 * MS)
    assert abs(lines[0].value - 100) <= 3
    assert rd.check_readings(trace.events, lines) == []
    assert len(rd.check_readings(trace.events, swapped)) == 3
    assert examples(1) >= 1


# ---------------------------------------------------------------- across injected faults (docs/faults.md)


def faulty_srf02_run(schedule, calls=4):
    """The SRF02 serial bus behind a fault schedule, read by the project's careful driver
    (send-back, resync and re-alignment probes after a failure) in virtual time. The ranger
    sees a fixed 100 cm, so a correct DUT prints 100 for each range it got; (trace, lines,
    what the driver returned, how many faults were injected)."""
    import serial

    from emulators.ports import protocol_sonarhil
    from mapper.drivers.srf02 import SRF02Error, SRF02SerialDriver

    clock, trace = VirtualClock(), Trace(keep=True)
    options = {"tic": False, "cmps03": False, "adns3080": False, "faults": {"srf02": {"seed": 1, "schedule": schedule}}}
    rig = build_rig(clock, trace, target_cm=100.0, options=options)
    protocol_sonarhil.install()
    protocol_sonarhil.register_endpoint("readings-faults", rig.serial_endpoints["srf02"])
    port = serial.serial_for_url("sonarhil://readings-faults", baudrate=9600, stopbits=2, timeout=0.1)
    driver = SRF02SerialDriver(port, clock, send_back=True)
    lines, got = [], []
    for _ in range(calls):
        try:
            got.append(driver.range_cm())
        except SRF02Error:
            continue
        lines.append(reading(clock.now_ns() / MS, device="srf02", value=100, unit="cm"))
    return trace.events, lines, got, rig.faults["srf02"].injected


def wrong_last(lines, value=137):
    last = lines[-1]
    return [*lines[:-1], reading(last.t_ns / MS, device="srf02", value=value, unit="cm")]


@pytest.mark.parametrize(
    ("fault", "at"),
    [
        ("truncate", 1),  # a reply cut short: its byte was paired with the version probe's reply
        ("noise", 2),  # a garbled command byte: the device's parser saw another frame
        ("reopen", 1),  # a lost command byte: the probe's 1-byte version reply read as a range ("bytes 0600")
        ("reset", 1),  # a lost byte and a power-up device
        ("drop", 1),
        ("duplicate", 1),
        ("delay", 1),
        ("corrupt", 1),
    ],
)
def test_every_serial_fault_pairs_replies_with_their_requests(fault, at):
    """A reply after a fault is judged by the request it answers: the correct line (100 cm)
    gives no finding, a wrong one (137) a finding on the device's latest value. Before the
    fault-aware pairing, truncate, noise, reopen and reset gave false findings here."""
    evs, lines, got, injected = faulty_srf02_run([{"fault": fault, "at": at}])
    assert lines and injected >= 1
    assert rd.check_readings(evs, lines) == [], fault
    (f,) = rd.check_readings(evs, wrong_last(lines))
    assert f.evidence["device_value"] == {"range": 100} and "137" in f.message
    if fault == "corrupt":
        # no checksum: the driver returned the flipped value, and that line is found wrong
        assert got[0] != 100
        assert rd.check_readings(evs, [reading(lines[0].t_ns / MS, device="srf02", value=got[0], unit="cm")])


def fault_note(t_ms, fault, reply, reply_no, **fields):
    fields = {"fault": fault, "injected": True, "target": "srf02", "reply": reply, "reply_no": reply_no, **fields}
    return {"t_ns": int(t_ms * MS), "port": "srf02", "kind": "fault", "why": fault, **fields}


def test_a_dropped_version_reply_is_not_taken_for_the_next_range():
    """Drop: the 1-byte version reply never reached the host; the next range reply is the range."""
    evs = [
        ser(0, "host>dev", [0, 0x5D]),  # get version (SRF02-CMD-5)
        fault_note(1, "drop", "06", 1, byte=0),
        *srf02_serial_trace([120], start_ms=10),
    ]
    assert rd.check_readings(evs, [reading(85, device="srf02", value=120, unit="cm")]) == []
    assert rd.check_readings(evs, [reading(85, device="srf02", value=6, unit="cm")])


def test_a_delayed_reply_counts_when_it_arrives_and_does_not_shift_the_others():
    """Delay: the version reply is held back past the range reply; each is paired with its request."""
    evs = [
        ser(0, "host>dev", [0, 0x5D]),
        fault_note(1, "delay", "06", 1, delay_ns=150 * MS),
        *srf02_serial_trace([120], start_ms=10),
        ser(151, "dev>host", [6]),
    ]
    assert rd.check_readings(evs, [reading(85, device="srf02", value=120, unit="cm")]) == []
    assert rd.check_readings(evs, [reading(160, device="srf02", value=120, unit="cm")]) == []
    assert rd.check_readings(evs, [reading(85, device="srf02", value=6, unit="cm")])


def test_a_truncated_reply_presents_nothing_and_a_duplicate_is_undone():
    """Truncate: the host got 1 of 2 bytes: no value it could have known; the last one counts.
    Duplicate: the wire had 3 bytes; the reply as meant counts and the next pairs right."""
    evs = [
        *srf02_serial_trace([120]),
        ser(100, "host>dev", [0, 0x51]),
        ser(170, "host>dev", [0, 0x5E]),
        fault_note(172, "truncate", "0096", 2, keep=1),
        ser(172, "dev>host", [0]),
        ser(200, "host>dev", [0, 0x51]),
        ser(270, "host>dev", [0, 0x5E]),
        fault_note(272, "duplicate", "00a0", 3, byte=1),
        ser(272, "dev>host", [0, 0xA0, 0xA0]),
        *srf02_serial_trace([170], start_ms=300),
    ]
    assert rd.check_readings(evs, [reading(180, device="srf02", value=120, unit="cm")]) == []
    assert rd.check_readings(evs, [reading(180, device="srf02", value=150, unit="cm")])  # never got it
    ok = [reading(280, device="srf02", value=160, unit="cm"), reading(380, device="srf02", value=170, unit="cm")]
    assert rd.check_readings(evs, ok) == []


def test_i2c_faults_a_lost_write_and_unknowable_reads():
    """I2C: a ``drop``ped pointer write leaves the pointer (the read is from where it was); a read
    under ``truncate``/``duplicate``/``busy``/``reset`` presents nothing, so the earlier value counts."""

    def i2c(t_ms, *msgs):
        return {"t_ns": int(t_ms * MS), "port": "i2c", "kind": "i2c", "addr": 0x70, "msgs": list(msgs), "ack": True}

    def note(t_ms, fault, **fields):
        return {"t_ns": int(t_ms * MS), "port": "i2c", "kind": "fault", "injected": True, "fault": fault} | fields

    base = [i2c(0, {"op": "w", "data": "0051"}), i2c(70, {"op": "w", "data": "02"}, {"op": "r", "data": "0102"})]
    for fault in ("truncate", "duplicate", "busy", "reset"):
        evs = [*base, i2c(170, {"op": "w", "data": "02"}, {"op": "r", "data": "01ff"}), note(170, fault, length=2)]
        assert rd.check_readings(evs, [reading(175, device="srf02", value=0x0102, unit="cm")]) == [], fault
        assert rd.check_readings(evs, [reading(175, device="srf02", value=0x01FF, unit="cm")]), fault
    lost = [
        *base,
        i2c(170, {"op": "w", "data": "00"}, {"op": "r", "data": "0103"}),
        note(170, "drop", why="write of 00 acknowledged but lost"),
    ]
    # the pointer stayed at 4 after the read of 2-3 (no wrap here): not a range read
    assert rd.check_readings(lost, [reading(175, device="srf02", value=0x0102, unit="cm")]) == []


@given(
    schedule=st.lists(
        st.fixed_dictionaries(
            {
                "fault": st.sampled_from(["drop", "duplicate", "delay", "truncate", "noise", "reopen", "reset"]),
                "at": st.integers(1, 8),
            }
        ),
        min_size=1,
        max_size=3,
    )
)
@settings(max_examples=examples(15), deadline=None)
def test_any_serial_fault_schedule_gives_no_false_finding(schedule):
    """Whatever the faults, a DUT that prints what its careful driver got (and the driver got
    100 cm every time) has no finding; a line that says 137 has one."""
    evs, lines, got, _ = faulty_srf02_run(schedule)
    assume(lines and all(g == 100 for g in got))
    assert rd.check_readings(evs, lines) == []
    assert len(rd.check_readings(evs, wrong_last(lines))) == 1


def test_a_frame_noise_sent_to_another_address_expects_no_reply():
    """Noise turned the address byte 00 into 6a (the fuzz campaign's case): the device at
    address 0 (``src`` srf02@0) ignores that frame, so the next version reply (06) is not a
    range; the range after it is."""
    b = TraceBuilder()
    b.host(0, "srf02", "0054")
    b.note(MS, "srf02", "fault", fault="noise", injected=True, target="srf02", why="noise")
    b.events[-1] |= {"dir": "host>dev", "value": 0, "got": 0x6A}
    b.host(300 * MS, "srf02", "005d").dev(302 * MS, "srf02", "06")
    b.host(310 * MS, "srf02", "0054").dev(380 * MS, "srf02", "0064")
    lines = [reading(385, device="srf02", value=100, unit="cm")]
    assert rd.check_readings(b.events, lines) == []
    (f,) = rd.check_readings(b.events, [reading(385, device="srf02", value=1536, unit="cm")])
    assert f.evidence["bytes"] == "0064"


def test_a_host_fault_applies_to_the_byte_arriving_at_its_time():
    """The campaign's ``noise at #4, reset``: a fault names its byte by value; an equal byte
    sent 200 ms before (long arrived, no reply since) is not it. Bytes arrive one 8N2 frame
    (1.146 ms at 9600 baud) after another."""
    b = TraceBuilder()

    def host_fault(t_ns, fault, value, **fields):
        b.note(t_ns, "srf02", "fault", fault=fault, injected=True, target="srf02", why=fault)
        b.events[-1] |= {"dir": "host>dev", "value": value, **fields}

    b.host(0, "srf02", "0054", line="9600 8N2")
    host_fault(1_146_000, "reset", 0, lost=True)  # the device starts over and gets 54
    b.host(300 * MS, "srf02", "005d", line="9600 8N2")  # (54, 00): 5d waits
    b.host(500 * MS, "srf02", "00", line="9600 8N2")
    host_fault(501_146_000, "noise", 0, got=0xAD)  # (5d, ad): not for address 0
    b.host(600 * MS, "srf02", "005d", line="9600 8N2")
    host_fault(602_292_000, "reset", 0x5D, lost=True)  # 00 arrived, then the glitch
    b.host(900 * MS, "srf02", "0054", line="9600 8N2").dev(967 * MS, "srf02", "0064")
    assert rd.check_readings(b.events, [reading(970, device="srf02", value=100, unit="cm")]) == []
    (f,) = rd.check_readings(b.events, [reading(970, device="srf02", value=25600, unit="cm")])
    assert f.evidence["bytes"] == "0064"
