"""The Tic, CMPS03, ADNS-3080 and cross-device rules at their boundaries, and the catalogue itself
(every rule names facts that docs/devices defines, a severity and a fix). Traces from
`trace_builder`; thresholds derived here from the facts, not read from the rules."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.rules import RULES, SEVERITIES, Finding, check_trace
from conformance.rules.tic import move_time_ns
from examples_budget import examples
from trace_builder import MS, US, TraceBuilder, tic32

ROOT = Path(__file__).resolve().parent.parent


def hits(b: TraceBuilder, rule: str, header: dict | None = None) -> list[int]:
    return [f.t_ns for f in check_trace(b.events, [rule], header=header)]


# --- the catalogue ------------------------------------------------------------------------------


def defined_facts() -> set[str]:
    ids = set()
    for page in (ROOT / "docs" / "devices").glob("*.md"):
        ids |= set(re.findall(r"^\| ((?:SRF02|TIC|CMPS03|ADNS|UART|STEP)-[A-Z0-9]+-\d+) \|", page.read_text(), re.M))
    return ids


def test_every_rule_rests_on_facts_docs_devices_defines_and_says_how_to_fix():
    facts = defined_facts()
    assert len(RULES) >= 24
    for rule in RULES.values():
        assert rule.facts and set(rule.facts) <= facts, (rule.name, set(rule.facts) - facts)
        assert rule.severity in SEVERITIES and rule.summary and rule.fix, rule.name


def test_every_rule_is_in_the_catalogue_page():
    page = (ROOT / "docs" / "conformance.md").read_text()
    for name, rule in RULES.items():
        row = next((line for line in page.splitlines() if line.startswith(f"| `{name}` |")), None)
        assert row is not None, name
        assert rule.severity in row and all(fid in row for fid in rule.facts), name


def test_a_finding_as_a_dict_has_the_report_keys():
    f = Finding("srf02-serial-wait", 5, "srf02", "early", "error", ("SRF02-TIMING-1",), {"t_ns": 5})
    d = f.as_dict()
    assert {"rule", "severity", "message", "t_ns", "port", "fact", "evidence"} <= set(d)
    assert d["fact"] == "SRF02-TIMING-1" and d["facts"] == ["SRF02-TIMING-1"]
    with pytest.raises(ValueError, match="severity"):
        Finding("x", 0, "p", "m", "fatal")


def test_findings_name_the_host_action_before_them():
    b = TraceBuilder().host(1 * MS, "srf02", "0051").host(10 * MS, "srf02", "005e")
    (f,) = check_trace(b.events, ["srf02-serial-wait"])
    assert f.evidence["before"] == {"t_ns": 1 * MS, "action": "w 0051"}


# --- Tic ----------------------------------------------------------------------------------------


def test_tic_packets_bit_7_top_bits_and_i2c_lengths():
    # docs/devices/tic.md TIC-LINK-3, TIC-LINK-6, TIC-I2C-1
    good = TraceBuilder().host(1 * MS, "tic", "83" + tic32(0xE0, 400)).i2c(2 * MS, 14, ("w", "e090010000"))
    assert hits(good, "tic-packet-format") == []
    le_on_serial = TraceBuilder().host(1 * MS, "tic", "e090010000" + "8c")  # 0x90 has bit 7: interrupts E0
    assert hits(le_on_serial, "tic-packet-format") == [1 * MS]
    top_bits = TraceBuilder().host(1 * MS, "tic", "e01000000000")
    assert hits(top_bits, "tic-packet-format") == [1 * MS]
    serial_on_i2c = TraceBuilder().i2c(1 * MS, 14, ("w", "e00110030000"))
    assert hits(serial_on_i2c, "tic-packet-format") == [1 * MS]
    unfinished = TraceBuilder().host(1 * MS, "tic", "e00010")
    (f,) = check_trace(unfinished.events, ["tic-packet-format"])
    assert f.severity == "warning"


def test_a_target_needs_exit_safe_start_and_again_after_the_timeout_ran_out():
    # TIC-ERR-3, TIC-ERR-2; TIC-DEC-1: a command at exactly last + 1000 ms is late
    never = TraceBuilder().host(1 * MS, "tic", tic32(0xE0, 10))
    assert hits(never, "tic-safe-start") == [1 * MS]
    for gap, found in ((1000 * MS - 1, []), (1000 * MS, [1 * MS + 1000 * MS])):
        b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", tic32(0xE0, 10))
        b.host(1 * MS + gap, "tic", tic32(0xE0, 20))
        assert hits(b, "tic-safe-start") == found, gap
    deenergized = TraceBuilder().host(0, "tic", "83" + "86").host(1 * MS, "tic", tic32(0xE0, 10))
    assert hits(deenergized, "tic-safe-start") == [1 * MS]


def test_a_target_after_a_timeout_lapse_names_the_lapse_even_when_polls_came_in_it():
    # TIC-ERR-3: the command timeout's soft error sets the safe-start violation again; the host
    # did exit safe start once, so "never exited" would send its author the wrong way (TIC-DEC-1:
    # the get-variable polls in the lapse are no keep-alives)
    b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", "85").host(2 * MS, "tic", tic32(0xE0, 800))
    b.host(500 * MS, "tic", "a12204").host(1500 * MS, "tic", "a12204").host(1600 * MS, "tic", tic32(0xE0, 0))
    (f,) = check_trace(b.events, ["tic-safe-start"])
    assert f.t_ns == 1600 * MS and "timeout ran out at 1002.000 ms" in f.message, f.message
    never = TraceBuilder().host(0, "tic", "85").host(1 * MS, "tic", tic32(0xE0, 10))
    (g,) = check_trace(never.events, ["tic-safe-start"])
    assert "never exited" in g.message


def test_a_spin_stopped_with_velocity_0_decelerates_before_the_ping():
    # TIC-DEC-4 / TIC-CMD-2 with the power-up values (TIC-DEC-7): 200 steps/s reached after
    # 0.5 s at 400 steps/s^2; "set target velocity 0" slows at the same rate: 500 ms to a stop
    def spin_then_ping(ping_after_ms: float, *reads: tuple[float, int]) -> list[int]:
        b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", tic32(0xE3, 2_000_000))
        for t in (300, 600, 900):
            b.host(t * MS, "tic", "8c")
        b.host(1000 * MS, "tic", tic32(0xE3, 0))
        for t_ms, velocity in reads:
            b.host(int(t_ms * MS), "tic", "a12604").dev(
                int(t_ms * MS) + 2 * MS, "tic", velocity.to_bytes(4, "little", signed=True).hex(), "tic"
            )
        b.host(1000 * MS + int(ping_after_ms * MS), "srf02", "0051")
        return hits(b, "tic-still-while-ranging")

    assert spin_then_ping(499.9) == [int(1499.9 * MS)]
    assert spin_then_ping(500) == []
    assert spin_then_ping(120, (1100, 0)) == []  # the host read current velocity 0: stopped
    assert spin_then_ping(120, (1100, 4000)) == [1120 * MS]  # still turning


def test_the_command_timeout_while_the_motor_holds():
    # TIC-SET-2: 1000 ms; TIC-DEC-1: get variable (A1) is no keep-alive
    for gap, found in ((999 * MS, []), (1000 * MS, [1 * MS + 1000 * MS])):
        b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", tic32(0xE0, 0))
        b.host(1 * MS + gap // 2, "tic", "a12204").host(1 * MS + gap, "tic", "8c")
        assert hits(b, "tic-command-timeout") == found, gap
    idle = TraceBuilder().host(0, "tic", "83").host(5000 * MS, "tic", "83")  # no target: nothing to hold
    assert hits(idle, "tic-command-timeout") == []
    # one finding per lapse: the get-variable polls after it (no keep-alives) are the same lapse
    polls = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", tic32(0xE0, 0))
    for t in (1001, 1100, 1200, 1300):
        polls.host(t * MS, "tic", "a12204")
    polls.host(1400 * MS, "tic", "8c").host(2400 * MS, "tic", "a12204").host(2500 * MS, "tic", "a12204")
    assert hits(polls, "tic-command-timeout") == [1001 * MS, 2400 * MS]
    # a host that sets a move and exits: the move's end, not the host's, is the horizon
    # (TIC-DEC-7 power-up speed 2,000,000 and accel 40,000: 1600 microsteps take 8.5 s, 50 take 0.5 s)
    for steps, found in ((1600, [1 * MS + 1000 * MS]), (50, [])):
        b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", "85").host(1 * MS, "tic", tic32(0xE0, steps))
        assert hits(b, "tic-command-timeout") == found, steps


def move(ping_after_ns: int, *, read_at: int | None = None, read_pos: int = 100) -> TraceBuilder:
    """A 100-microstep move at the power-up settings, then a ping ``ping_after_ns`` later."""
    b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "tic", tic32(0xE0, 100))
    if read_at is not None:
        b.host(1 * MS + read_at, "tic", "a12204").add(
            1 * MS + read_at + 2 * MS, "tic", "serial", dir="dev>host", data=read_pos.to_bytes(4, "little").hex()
        )
    return b.host(1 * MS + ping_after_ns, "srf02", "0054")


def test_ranging_while_the_shaft_moves_is_found_from_the_wire():
    # TIC-DEC-7 power-up: max speed 2,000,000 (200 microsteps/s, TIC-CMD-2), accel 40,000 (400/s^2).
    # 100 microsteps: 50 accelerating for 0.5 s to 200/s, 50 decelerating for 0.5 s: 1 s in all.
    assert hits(move(1000 * MS - 1), "tic-still-while-ranging") == [1 * MS + 1000 * MS - 1]
    assert hits(move(1000 * MS), "tic-still-while-ranging") == []
    # a position read that equals the target confirms the shaft stopped, whatever the estimate
    assert hits(move(300 * MS, read_at=200 * MS), "tic-still-while-ranging") == []
    assert hits(move(1200 * MS, read_at=1100 * MS, read_pos=90), "tic-still-while-ranging") == [1201 * MS]


def test_a_target_sent_during_the_ranging_is_found():
    b = TraceBuilder().host(0, "tic", "83").host(1 * MS, "srf02", "0051").host(30 * MS, "tic", tic32(0xE0, 5))
    assert hits(b, "tic-still-while-ranging") == [30 * MS]


def sweep(*targets: int) -> TraceBuilder:
    b = TraceBuilder().host(0, "tic", "83")
    t = 1 * MS
    for target in targets:
        b.host(t, "tic", tic32(0xE0, target))
        b.host(t + 10 * MS, "tic", "a12204").dev(t + 12 * MS, "tic", target.to_bytes(4, "little").hex(), src="tic")
        b.host(t + 13 * MS, "srf02", "0054").dev(t + 80 * MS, "srf02", "0064")
        t += 100 * MS
    return b


def test_sweep_readings_within_half_a_microstep_of_k_times_30_degrees():
    # TIC-DEC-5: 1600 microsteps a turn (TIC-DEC-3), 133.33 a step; round(2 * 133.33) = 267
    assert hits(sweep(0, 133, 267, 400), "tic-sweep-bearing") == []
    assert hits(sweep(0, 133, 266, 399), "tic-sweep-bearing") == [214 * MS, 314 * MS]  # 0.67 and 1 off
    assert hits(sweep(133, 133), "tic-sweep-bearing") == []  # one bearing: not a sweep


# --- CMPS03 -------------------------------------------------------------------------------------


def test_the_bearing_word_in_one_read():
    # docs/devices/cmps03.md CMPS03-REG-3, CMPS03-I2C-1
    split = TraceBuilder().i2c(1 * MS, 0x60, ("w", "02"), ("r", "0e")).i2c(2 * MS, 0x60, ("w", "03"), ("r", "10"))
    assert hits(split, "cmps03-word-read") == [1 * MS, 2 * MS]
    assert hits(TraceBuilder().i2c(1 * MS, 0x60, ("w", "02"), ("r", "0e10")), "cmps03-word-read") == []


def test_reading_the_bearing_faster_than_it_updates_is_information():
    # CMPS03-DEC-4: a new bearing every 66 ms; three reads in a row within it are a fast loop
    def reads(interval_ns: int, n: int = 3) -> TraceBuilder:
        b = TraceBuilder()
        for i in range(n):
            b.i2c(1 * MS + i * interval_ns, 0x60, ("w", "01"), ("r", "40"))
        return b

    (f,) = check_trace(reads(66 * MS - 1).events, ["cmps03-read-rate"])
    assert f.severity == "info"
    assert hits(reads(66 * MS), "cmps03-read-rate") == []
    assert hits(reads(1 * MS, n=2), "cmps03-read-rate") == []  # a word and a byte together


# --- ADNS-3080 ----------------------------------------------------------------------------------


def split_read(b: TraceBuilder, t: int, reg: int, value: int, gap_ns: int = 100 * US) -> int:
    """Address transfer, then the data transfer ``gap_ns`` after its end; returns the end time."""
    b.spi(t, f"{reg:02x}")
    b.spi(t + 8 * US + gap_ns, "00", f"{value:02x}")
    return t + 16 * US + gap_ns


def test_motion_before_the_deltas_and_the_deltas_before_the_next_motion():
    # docs/devices/adns3080.md ADNS-MOT-3
    b = TraceBuilder()
    t = split_read(b, 1 * MS, 0x02, 0x80)
    t = split_read(b, t + 1 * MS, 0x03, 0x05)
    split_read(b, t + 1 * MS, 0x04, 0x01)
    assert hits(b, "adns-motion-order") == []
    lost = TraceBuilder()
    split_read(lost, split_read(lost, 1 * MS, 0x02, 0x80) + 1 * MS, 0x02, 0x00)
    assert len(hits(lost, "adns-motion-order")) == 1
    alone = TraceBuilder()
    split_read(alone, 1 * MS, 0x03, 0x00)
    assert len(hits(alone, "adns-motion-order")) == 1


def poll(interval_ns: int, n: int = 4, *, cpi_1600: bool = False) -> TraceBuilder:
    b = TraceBuilder()
    t = 1 * MS
    if cpi_1600:
        b.spi(t, "8a19")  # Configuration_bits bit 4: 1600 cpi (ADNS-REG-4)
    for i in range(n):
        split_read(b, t + 1 * MS + i * interval_ns, 0x02, 0x00)
    return b


def test_the_poll_interval_for_the_resolution_at_the_design_speed():
    # ADNS-DRV-1 / ADNS-MOT-2: 127 counts; 0.5 m/s = 19.685 in/s: 7874 counts/s at 400 cpi (16.129 ms),
    # 31496 at 1600 (4.032 ms); a still floor gives no speed of its own, so the design speed holds
    assert hits(poll(16_129_000), "adns-poll-interval") == []
    assert len(hits(poll(16_200_000), "adns-poll-interval")) == 1
    assert hits(poll(4_032_000, cpi_1600=True), "adns-poll-interval") == []
    assert len(hits(poll(4_100_000, cpi_1600=True), "adns-poll-interval")) == 1
    pause = TraceBuilder()
    for t in (1, 5, 9, 2000, 2004):  # polling every 4 ms, a 2 s pause, polling again
        split_read(pause, t * MS, 0x02, 0x00)
    assert hits(pause, "adns-poll-interval") == []


def test_tsrad_and_tsww_at_their_boundaries():
    # ADNS-TIME-1: tSRAD 75 us for Motion, from the address byte's last rising edge (half a bit
    # before its end: 0.5 us at 1 MHz) to the data byte; ADNS-TIME-2: tSWW 50 us after a write
    for gap, n in ((75 * US - 500 - 1, 1), (75 * US - 500, 0)):
        b = TraceBuilder().spi(1 * MS, "02").spi(1 * MS + 8 * US + gap, "00")
        assert len(hits(b, "adns-timing")) == n, gap
    assert len(hits(TraceBuilder().spi(1 * MS, "0200"), "adns-timing")) == 1  # one transfer
    for gap, n in ((50 * US - 1, 1), (50 * US, 0)):
        b = TraceBuilder().spi(1 * MS, "8a10").spi(1 * MS + 16 * US + gap, "8a10")
        assert len(hits(b, "adns-timing")) == n, gap


def test_a_motion_byte_clocked_before_tsrad_is_no_evidence_of_an_overflow():
    # ADNS-TIME-1 / ADNS-DEC-1: data clocked before tSRAD (75 us for Motion) is whatever MISO
    # held (here a stale Product_ID 0x17, OVF bit set): adns-timing's finding, not an overflow
    # (ADNS-MOT-1); at the boundary the byte is Motion's and its OVF is found
    for gap, n in ((75 * US - 500 - 1, 0), (75 * US - 500, 1)):
        b = TraceBuilder().spi(1 * MS, "02").spi(1 * MS + 8 * US + gap, "00", "17")
        assert len(hits(b, "adns-no-overflow")) == n, gap
    assert hits(TraceBuilder().spi(1 * MS, "0200", "0017"), "adns-no-overflow") == []  # one transfer
    assert (
        len(
            hits(
                TraceBuilder()
                .spi(1 * MS, "8a10")
                .spi(1 * MS + 16 * US + 50 * US, "02")
                .spi(1 * MS + 200 * US, "00", "90"),
                "adns-no-overflow",
            )
        )
        == 1
    )  # after a write, tSWR kept: a real OVF


def test_an_overflow_after_one_stall_of_a_fast_enough_loop_is_a_warning():
    # ADNS-MOT-4: an overflow loses counts either way; ADNS-DRV-1: 127 counts at 0.5 m/s and
    # 400 cpi is 16.13 ms. A loop polling every 5 ms that stalls once (2 x its median or more)
    # is a warning with the gap in evidence; a loop slower than 16.13 ms stays an error
    def loop(period_ms: float, n: int, stall_ms: float) -> TraceBuilder:
        b, t = TraceBuilder(), 1 * MS
        for i in range(n):
            t += int((stall_ms if i == n - 1 else period_ms) * MS)
            b.spi(t, "02").spi(t + 100 * US, "00", "90" if i == n - 1 else "00")
        return b

    def severities(b: TraceBuilder) -> list[str]:
        return [f.severity for f in check_trace(b.events, ["adns-no-overflow"])]

    assert severities(loop(5, 20, 9.99)) == ["error"]
    (f,) = check_trace(loop(5, 20, 10).events, ["adns-no-overflow"])
    assert f.severity == "warning" and f.evidence["gap_ns"] == 10 * MS and f.evidence["interval_ns"] == 5 * MS
    assert severities(loop(16.2, 20, 40)) == ["error"]  # the loop itself is too slow
    assert severities(loop(16.1, 20, 40)) == ["warning"]


def test_spi_mode_3_and_at_most_2_mhz():
    # ADNS-SPI-1
    assert hits(TraceBuilder().spi(1 * MS, "8a10", speed_hz=2_000_000), "adns-spi-mode") == []
    assert len(hits(TraceBuilder().spi(1 * MS, "8a10", speed_hz=2_000_001), "adns-spi-mode")) == 1
    b = TraceBuilder().spi(1 * MS, "8a10", mode=0).spi(2 * MS, "8a10", mode=0)
    assert len(hits(b, "adns-spi-mode")) == 1  # once per setting


# --- cross-device ---------------------------------------------------------------------------------


def test_read_only_registers():
    # SRF02-I2C-2 (only 0), CMPS03-REG-8 (12..15), ADNS-REG-6
    ok = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051")).i2c(100 * MS, 0x60, ("w", "0fff")).spi(200 * MS, "8a10")
    assert hits(ok, "no-readonly-writes") == []
    bad = TraceBuilder().i2c(1 * MS, 0x70, ("w", "005100")).i2c(100 * MS, 0x60, ("w", "0100"))
    bad.spi(200 * MS, "8200")
    assert hits(bad, "no-readonly-writes") == [1 * MS, 100 * MS, 200 * MS]


def test_device_ignores_are_findings_except_the_busy_nak_a_poll_expects():
    # SRF02-I2C-5: polling a busy ranger meets NAKs by design
    b = TraceBuilder().note(1 * MS, "tic", "ignored", device="tic", why="step mode code 7 not in 0..5")
    b.note(2 * MS, "i2c", "ignored", device="srf02@0xe0", why="address NAK while ranging")
    (f,) = check_trace(b.events, ["device-ignored"])
    assert f.t_ns == 1 * MS and f.severity == "warning"


def test_a_busy_ranger_dropping_another_rangers_frame_is_no_finding():
    # SRF02-SER-2 / SRF02-SER-3: every ranger hears every frame on the bus and takes only its
    # own; ranger 0, busy (SRF02-DEC-5), drops ranger 1's "01 51" and loses nothing by it
    def bus(frames: str) -> TraceBuilder:
        b = TraceBuilder().host(1 * MS, "srf02", frames, line="9600 8N2")
        why = "bytes while ranging"
        return b.note(4 * MS, "srf02", "ignored", device="srf02@0", why=why, data=frames[4:], busy_until_ns=66 * MS)

    assert grep_rules(bus("00510151")) == set()
    assert grep_rules(bus("0051005e")) == {"device-ignored", "srf02-serial-wait"}  # its own frame: lost
    assert grep_rules(bus("00510151005e")) == {"device-ignored", "srf02-serial-wait"}  # one of them its own
    assert grep_rules(bus("00510151").host(70 * MS, "srf02", "005e")) == set()  # after its ranging


def grep_rules(b: TraceBuilder) -> set[str]:
    return {f.rule for f in check_trace(b.events, ["device-ignored", "srf02-serial-wait", "srf02-busy-command"])}


def test_injected_faults_are_information():
    b = TraceBuilder().note(1, "i2c", "fault", fault="nak", injected=True, target="cmps03", why="scheduled")
    (f,) = check_trace(b.events, ["no-injected-faults"])
    assert f.severity == "info"


@settings(max_examples=examples(60))
@given(
    distance=st.integers(1, 20_000),
    max_speed=st.integers(100_000, 100_000_000),
    accel=st.integers(100, 10_000_000),
    decel=st.one_of(st.just(0), st.integers(100, 10_000_000)),
    start_speed=st.one_of(st.just(0), st.integers(0, 100_000_000)),
)
def test_the_wire_motion_model_ends_where_the_tic_model_ends(distance, max_speed, accel, decel, start_speed):
    """Two implementations of docs/devices/tic.md TIC-DEC-4 (the rule's, from the wire; the
    emulator's planner) agree to a microsecond on when a move from rest ends."""
    from emulators.devices.tic import TicController

    tic = TicController()
    for cmd, value in ((0x83, None), (0xE6, max_speed), (0xEA, accel), (0xE9, decel), (0xE5, start_speed)):
        tic.command(0, cmd, value)
    tic.command(1000, 0xE0, distance)
    assert abs(tic.profile().end_ns - (1000 + move_time_ns(distance, max_speed, start_speed, accel, decel))) < 1000


def test_a_position_read_on_i2c_in_the_smbus_form_confirms_arrival():
    # docs/devices/tic.md TIC-I2C-1 (4 bytes little-endian), TIC-I2C-2 (set-up, then a lone [cmd] and a read)
    b = TraceBuilder().i2c(0, 14, ("w", "83")).i2c(1 * MS, 14, ("w", "e064000000"))  # target 100
    b.i2c(200 * MS, 14, ("w", "a122")).i2c(201 * MS, 14, ("w", "a1"), ("r", "64000000"))
    assert hits(b.host(300 * MS, "srf02", "0054"), "tic-still-while-ranging") == []
    early = TraceBuilder().i2c(0, 14, ("w", "83")).i2c(1 * MS, 14, ("w", "e064000000"))
    assert hits(early.host(300 * MS, "srf02", "0054"), "tic-still-while-ranging") == [300 * MS]
