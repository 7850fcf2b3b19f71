"""The serial-line and SRF02 rules at their boundaries: one trace that breaks each, one that does
not, and the edge (64.999 / 65 ms and the like). Traces from `trace_builder` (the documented
event format); thresholds from docs/devices, not from the code under test."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.rules import check_trace
from examples_budget import examples
from trace_builder import MS, TraceBuilder

RANGING_NS = 65 * MS  # docs/devices/srf02.md SRF02-TIMING-1


def hits(b: TraceBuilder, rule: str, header: dict | None = None) -> list[int]:
    return [f.t_ns for f in check_trace(b.events, [rule], header=header)]


# --- serial-line-settings / serial-clean-reception / serial-host-reception ------------------------


def test_open_at_8n1_then_set_2_stop_bits_before_the_first_byte_is_fine():
    # docs/devices/srf02.md SRF02-SER-1: settings are judged on the bytes sent at them
    b = TraceBuilder().line(1 * MS, "srf02", "9600 8N1", "9600 8N2", why="open")
    b.line(2 * MS, "srf02", "9600 8N2", "9600 8N2").host(3 * MS, "srf02", "0051", line="9600 8N2")
    assert hits(b, "serial-line-settings") == []


def test_a_byte_sent_at_1_stop_bit_to_the_srf02_is_one_finding_per_run():
    b = TraceBuilder().line(1 * MS, "srf02", "9600 8N1", "9600 8N2", why="open")
    b.host(2 * MS, "srf02", "0051").host(90 * MS, "srf02", "005e")  # no `line` field: the last line event
    b.line(95 * MS, "srf02", "9600 8N2", "9600 8N2").host(96 * MS, "srf02", "0051")
    b.line(200 * MS, "srf02", "9600 8N1", "9600 8N2").host(201 * MS, "srf02", "005e")
    assert hits(b, "serial-line-settings") == [2 * MS, 201 * MS]


def test_a_second_stop_bit_to_a_1_stop_bit_receiver_is_fine_but_one_fewer_is_not():
    # docs/devices/uart.md UART-RX-2: a 2-stop-bit sender is always readable by a 1-stop-bit
    # receiver (one serial config for both ports: the Tic, TIC-LINK-1, written to at 8N2)
    tic = TraceBuilder().line(1 * MS, "tic", "9600 8N2", "9600 8N1", why="open")
    tic.host(2 * MS, "tic", "83", line="9600 8N2").host(3 * MS, "tic", "85")
    assert hits(tic, "serial-line-settings") == []
    fast = TraceBuilder().line(1 * MS, "tic", "19200 8N2", "9600 8N1").host(2 * MS, "tic", "83")
    assert hits(fast, "serial-line-settings") == [2 * MS]  # the rest must still match (UART-RX-3)
    srf02 = TraceBuilder().line(1 * MS, "srf02", "9600 8N1", "9600 8N2").host(2 * MS, "srf02", "0051")
    assert hits(srf02, "serial-line-settings") == [2 * MS]  # SRF02-SER-1: fewer stop bits stay a finding


def test_an_8n1_host_reading_8n2_replies_gets_no_finding():
    # docs/devices/uart.md UART-RX-2: a receiver checks the first stop bit only
    b = TraceBuilder().line(1 * MS, "srf02", "9600 8N2", "9600 8N2", why="open")
    b.host(2 * MS, "srf02", "0054", line="9600 8N2").line(3 * MS, "srf02", "9600 8N1", "9600 8N2")
    b.dev(70 * MS, "srf02", "0064")
    b.note(71 * MS, "srf02", "violation", dir="dev>host", rx="00", errors=[], why="sender 9600 8N2 but receiver 8N1")
    b.note(72 * MS, "srf02", "violation", dir="dev>host", rx="64", errors=[], why="sender 9600 8N2 but receiver 8N1")
    assert check_trace(b.events, header={"rig": {}}) == []


def test_a_host_reading_at_another_baud_is_a_warning():
    # docs/devices/uart.md UART-RX-3
    b = TraceBuilder().line(1 * MS, "srf02", "19200 8N2", "9600 8N2")
    b.note(5 * MS, "srf02", "violation", dir="dev>host", rx="f8", errors=[], why="sender 9600 8N2 but receiver 19200")
    (f,) = check_trace(b.events, ["serial-host-reception"])
    assert f.severity == "warning" and f.evidence["host_line"] == "19200 8N2"


def test_device_reception_errors_are_findings_but_a_stop_bit_difference_alone_is_not():
    # docs/devices/uart.md UART-RX-1 (framing), UART-RX-2 (an 8N1 sender with gaps reaches an 8N2 receiver)
    b = TraceBuilder().line(1 * MS, "srf02", "9600 8N1", "9600 8N2")
    b.note(2 * MS, "srf02", "violation", dir="host>dev", rx="00", errors=[], why="sender 8N1 but receiver 8N2")
    b.note(3 * MS, "srf02", "violation", dir="host>dev", rx="51", errors=["framing"], why="framing error")
    assert hits(b, "serial-clean-reception") == [3 * MS]
    wrong_baud = TraceBuilder().line(1 * MS, "srf02", "19200 8N2", "9600 8N2")
    wrong_baud.note(2 * MS, "srf02", "violation", dir="host>dev", rx="e0", errors=[], why="19200 vs 9600")
    assert hits(wrong_baud, "serial-clean-reception") == [2 * MS]


# --- srf02-busy-command / srf02-serial-wait -----------------------------------------------------


def ranging_then(second: str, after_ns: int) -> TraceBuilder:
    return TraceBuilder().host(1 * MS, "srf02", "0051").host(1 * MS + after_ns, "srf02", second)


def test_a_command_during_the_ranging_is_found_up_to_65_ms():
    # SRF02-TIMING-1, SRF02-DEC-5
    assert hits(ranging_then("0051", RANGING_NS - 1), "srf02-busy-command") == [1 * MS + RANGING_NS - 1]
    assert hits(ranging_then("0051", 64 * MS), "srf02-busy-command") == [65 * MS]
    assert hits(ranging_then("0051", RANGING_NS), "srf02-busy-command") == []
    assert hits(ranging_then("005e", 10 * MS), "srf02-busy-command") == []  # srf02-serial-wait's case


def test_an_ignored_command_does_not_restart_the_65_ms():
    b = ranging_then("0051", 40 * MS).host(66 * MS, "srf02", "0051").host(131 * MS, "srf02", "005e")
    assert hits(b, "srf02-busy-command") == [41 * MS]
    assert hits(b, "srf02-serial-wait") == []  # 65 ms after the accepted ranging at 66 ms


def test_the_busy_clock_is_per_ranger():
    b = TraceBuilder().host(1 * MS, "srf02", "0051").host(2 * MS, "srf02", "0151")
    assert hits(b, "srf02-busy-command", {"rig": {"serial": {"srf02": {"addresses": [0, 1]}}}}) == []


# --- srf02-serial-frame --------------------------------------------------------------------------


def test_a_frame_without_its_address_byte_is_found():
    # SRF02-SER-2: address then command
    b = TraceBuilder().host(1 * MS, "srf02", "51").host(100 * MS, "srf02", "5e")
    assert hits(b, "srf02-serial-frame") == [100 * MS]
    good = TraceBuilder().host(1 * MS, "srf02", "00").host(2 * MS, "srf02", "51")  # a frame split over two writes
    assert hits(good, "srf02-serial-frame") == []


def test_a_frame_to_an_address_no_ranger_has_and_an_unknown_command_are_found():
    header = {"rig": {"serial": {"srf02": {"addresses": [0]}}}}
    b = TraceBuilder().host(1 * MS, "srf02", "0351").host(2 * MS, "srf02", "0099").host(3 * MS, "srf02", "0051")
    assert hits(b, "srf02-serial-frame", header) == [1 * MS, 2 * MS]
    assert hits(b, "srf02-serial-frame") == [2 * MS]  # no header: any of 0..15 may be on the bus


def test_a_lone_last_byte_is_a_warning():
    (f,) = check_trace(
        TraceBuilder().host(1 * MS, "srf02", "0051").host(200 * MS, "srf02", "00").events, ["srf02-serial-frame"]
    )
    assert f.severity == "warning" and f.t_ns == 200 * MS


# --- srf02-address-change ------------------------------------------------------------------------


def change(*steps: str, address: str = "00") -> TraceBuilder:
    b = TraceBuilder()
    for i, step in enumerate(steps):
        b.host((i + 1) * MS, "srf02", address + step)
    return b


def test_the_address_change_in_order_is_fine_and_each_break_is_found():
    # SRF02-CMD-6, SRF02-DEC-7
    assert hits(change("a0", "aa", "a5", "03"), "srf02-address-change") == []
    assert hits(change("a0", "a5", "aa", "03"), "srf02-address-change") == [2 * MS, 3 * MS]
    assert hits(change("a0", "aa", "51"), "srf02-address-change") == [3 * MS]
    assert hits(change("a0", "aa"), "srf02-address-change") == [1 * MS]  # never completed
    assert hits(change("a0", "aa", "a5", "10"), "srf02-address-change") == [4 * MS]  # 16 is not an address


def test_a_serial_address_change_to_an_address_two_rangers_share_is_found():
    # SRF02-SER-3: each ranger at its own address; two factory-default rangers both take the change
    shared = {"rig": {"serial": {"srf02": {"addresses": [0, 0, 1]}}}}
    assert hits(change("a0", "aa", "a5", "03"), "srf02-address-change", shared) == [1 * MS]
    alone = {"rig": {"serial": {"srf02": {"addresses": [0, 1]}}}}
    assert hits(change("a0", "aa", "a5", "03"), "srf02-address-change", alone) == []
    assert hits(change("a0", "aa", "a5", "01"), "srf02-address-change", alone) == [4 * MS]  # 1 is taken


def test_an_i2c_address_change_needs_the_ranger_alone_on_the_bus():
    b = TraceBuilder()
    for i, step in enumerate(("a0", "aa", "a5", "f2")):
        b.i2c((i + 1) * 10 * MS, 0x70, ("w", "00" + step))
    assert hits(b, "srf02-address-change", {"rig": {"i2c": ["0x70", "0x60"]}}) == []
    assert hits(b, "srf02-address-change", {"rig": {"i2c": ["0x70", "0x71"]}}) == [10 * MS]


# --- srf02-i2c-wait / srf02-i2c-command ----------------------------------------------------------


def pointer_then_read(wait_ns: int, data: str = "0064") -> TraceBuilder:
    """A ranging, then C write()/read(): the pointer in one transaction, the read in the next."""
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051"))
    return b.i2c(1 * MS + wait_ns, 0x70, ("w", "02")).i2c(1 * MS + wait_ns + 100_000, 0x70, ("r", data))


def test_the_register_pointer_is_kept_across_transactions_and_65_ms_is_the_boundary():
    # SRF02-I2C-1 (write the register, then read), SRF02-I2C-5, SRF02-TIMING-1
    early = RANGING_NS - 100_000 - 1  # the read lands 1 ns short of 65 ms
    assert hits(pointer_then_read(early), "srf02-i2c-wait") == [1 * MS + RANGING_NS - 1]
    assert hits(pointer_then_read(RANGING_NS - 100_000), "srf02-i2c-wait") == []


def test_0xffff_taken_as_a_range_and_a_pointer_left_by_the_command_are_found():
    # SRF02-I2C-4: 0xFF is the busy bus level, not data; SRF02-DEC-11: the pointer moves on after a write
    assert hits(pointer_then_read(80 * MS, "ffff"), "srf02-i2c-wait") == [81 * MS + 100_000]
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051")).i2c(80 * MS, 0x70, ("r", "8000"))
    (f,) = check_trace(b.events, ["srf02-i2c-wait"])
    assert f.evidence["register"] == 1


def test_an_i2c_ranging_polled_ready_may_be_read_early():
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051")).i2c(20 * MS, 0x70, ("w", "00"), ("r", "ff"))
    b.i2c(40 * MS, 0x70, ("w", "00"), ("r", "06")).i2c(41 * MS, 0x70, ("w", "02"), ("r", "0064"))
    assert hits(b, "srf02-i2c-wait") == []


def test_serial_only_commands_on_i2c_are_found():
    # SRF02-I2C-3
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0054")).i2c(100 * MS, 0x70, ("w", "0051"))
    assert hits(b, "srf02-i2c-command") == [1 * MS]


def test_a_write_the_busy_part_nakked_is_not_a_command():
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051")).i2c(2 * MS, 0x70, ("w", "nak"), ack=False)
    assert check_trace(b.events, ["srf02-busy-command", "srf02-i2c-command"]) == []


# --- reply-read-complete -------------------------------------------------------------------------


def test_a_command_before_the_reply_has_come_is_found():
    # SRF02-CMD-5: 0x5D sends 1 byte back
    b = TraceBuilder().host(1 * MS, "srf02", "005d").host(1 * MS + 500_000, "srf02", "0051")
    assert hits(b, "reply-read-complete") == [1 * MS + 500_000]
    ok = TraceBuilder().host(1 * MS, "srf02", "005d").dev(3 * MS, "srf02", "06").host(4 * MS, "srf02", "0051")
    assert hits(ok, "reply-read-complete") == []


def test_two_commands_in_one_write_are_judged_one_by_one():
    assert hits(TraceBuilder().host(1 * MS, "srf02", "005d0051"), "reply-read-complete") == [1 * MS]


def test_reading_only_half_of_the_i2c_range_is_found():
    # SRF02-RES-1: 16 bits, high byte first
    b = TraceBuilder().i2c(1 * MS, 0x70, ("w", "0051")).i2c(80 * MS, 0x70, ("w", "03"), ("r", "64"))
    b.i2c(90 * MS, 0x70, ("w", "0051"))
    assert hits(b, "reply-read-complete") == [90 * MS]


# --- against a reference model written from the facts ---------------------------------------------

RANGING_COMMANDS = [0x50, 0x51, 0x52, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x5B]  # SRF02-CMD-1..3
STEPS = st.sampled_from([0, 1, 200_000, 10 * MS, RANGING_NS - 1, RANGING_NS, RANGING_NS + 1, 70 * MS])


@settings(max_examples=examples(150))
@given(
    st.lists(
        st.tuples(STEPS, st.sampled_from([0, 1]), st.sampled_from([*RANGING_COMMANDS, 0x5C, 0x5D, 0x5E])), max_size=12
    )
)
def test_busy_and_wait_findings_follow_a_reference_ranger(frames):
    """SRF02-TIMING-1 (65 ms), SRF02-DEC-9 (a burst is busy 200 us), SRF02-DEC-5 (a command during a
    ranging is dropped and starts nothing): per address, which commands land in a busy window."""
    b, t = TraceBuilder(), 0
    busy_until: dict[int, int] = {}
    want_busy, want_wait = [], []
    for step, address, command in frames:
        t += step
        b.host(t, "srf02", bytes([address, command]).hex())
        if t < busy_until.get(address, -1):
            (want_wait if command == 0x5E else want_busy).append(t)
        elif command in RANGING_COMMANDS:
            busy_until[address] = t + RANGING_NS
        elif command == 0x5C:
            busy_until[address] = t + 200_000
    header = {"rig": {"serial": {"srf02": {"addresses": [0, 1]}}}}
    assert hits(b, "srf02-busy-command", header) == want_busy
    assert hits(b, "srf02-serial-wait", header) == want_wait
