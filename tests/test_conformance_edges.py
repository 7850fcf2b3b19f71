"""Conformance rules at their edges: exact thresholds, directions, flags and ordering.

The thresholds come from docs/devices/srf02.md (SRF02-TIMING-1, SRF02-TIMING-2: 65 ms), not
from protocol.srf02's constants; events are written by hand in the trace format the ports
emit (`emulators.trace`, `emulators.buses.i2c`), so each boundary is exact to the ns.
"""

from hypothesis import given
from hypothesis import strategies as st

from conformance.rules import RULES, check_trace

MS = 1_000_000
RANGING_MS = 65  # docs/devices/srf02.md SRF02-TIMING-1: a ranging lasts up to 65 ms
JUST_BEFORE = [round(64.999 * MS), RANGING_MS * MS - 1]  # 64.999 ms and one ns short
AT_OR_AFTER = [RANGING_MS * MS, round(65.001 * MS), 69 * MS, 70 * MS, 71 * MS]


def ev(t, port, kind, **fields):
    return dict(t_ns=t, port=port, kind=kind, **fields)


def serial_session(wait_ns, address=0, t0=3 * MS):
    """A host that starts a cm ranging (0x51) and asks for the range (0x5E) wait_ns later."""
    return [
        ev(t0, "srf02", "serial", dir="host>dev", data=bytes([address, 0x51]).hex()),
        ev(t0 + wait_ns, "srf02", "serial", dir="host>dev", data=bytes([address, 0x5E]).hex()),
    ]


def test_serial_wait_boundary_is_65_ms():
    for wait in JUST_BEFORE:
        findings = check_trace(serial_session(wait), ["srf02-serial-wait"])
        assert [(f.rule, f.t_ns) for f in findings] == [("srf02-serial-wait", 3 * MS + wait)], wait
    for wait in AT_OR_AFTER:
        assert check_trace(serial_session(wait), ["srf02-serial-wait"]) == [], wait


def test_serial_wait_is_per_address_and_restarts_with_each_ranging():
    events = serial_session(66 * MS, address=1)
    # address 2 starts at 10 ms and is asked at 74.999 ms: early for it, though address 1 waited
    events += [
        ev(10 * MS, "srf02", "serial", dir="host>dev", data="0251"),
        ev(10 * MS + 64_999_000, "srf02", "serial", dir="host>dev", data="025e"),
    ]
    events.sort(key=lambda e: e["t_ns"])
    assert [f.t_ns for f in check_trace(events, ["srf02-serial-wait"])] == [10 * MS + 64_999_000]
    # a second ranging of address 1 sent during the first is ignored (SRF02-DEC-5): it does not restart the
    # clock, so 65 ms after the first is in time; the ignored command is srf02-busy-command's finding
    again = serial_session(65 * MS, address=1)
    again.insert(1, ev(40 * MS, "srf02", "serial", dir="host>dev", data="0151"))
    assert check_trace(again, ["srf02-serial-wait"]) == []
    assert [f.t_ns for f in check_trace(again, ["srf02-busy-command"])] == [40 * MS]
    # a ranging after the first one ended does restart it
    later = serial_session(65 * MS - 1, address=1, t0=70 * MS)
    assert [f.t_ns for f in check_trace(serial_session(66 * MS, address=1) + later, ["srf02-serial-wait"])] == [
        135 * MS - 1
    ]


def i2c_event(t, *msgs, addr=0x70, ack=True):
    return ev(t, "i2c", "i2c", addr=addr, ack=ack, msgs=[{"addr": addr, "op": op, "data": data} for op, data in msgs])


def i2c_session(wait_ns, register=2, t0=5 * MS):
    """Command a cm ranging, then read the range registers wait_ns later without polling."""
    return [i2c_event(t0, ("w", "0051")), i2c_event(t0 + wait_ns, ("w", f"{register:02x}"), ("r", "0064"))]


def test_i2c_wait_boundary_is_65_ms_for_both_range_registers():
    for register in (2, 3):
        for wait in JUST_BEFORE:
            findings = check_trace(i2c_session(wait, register), ["srf02-i2c-wait"])
            assert [f.t_ns for f in findings] == [5 * MS + wait], (register, wait)
        for wait in AT_OR_AFTER:
            assert check_trace(i2c_session(wait, register), ["srf02-i2c-wait"]) == [], (register, wait)


def test_i2c_ready_poll_excuses_an_early_read_but_a_busy_poll_does_not():
    t0 = 5 * MS
    polled = [
        i2c_event(t0, ("w", "0051")),
        i2c_event(t0 + 10 * MS, ("w", "00"), ("r", "06")),
        i2c_event(t0 + 11 * MS, ("w", "02"), ("r", "0064")),
    ]
    assert check_trace(polled, ["srf02-i2c-wait"]) == []
    busy_poll = [
        i2c_event(t0, ("w", "0051")),
        i2c_event(t0 + 10 * MS, ("w", "00"), ("r", "ff")),
        i2c_event(t0 + 11 * MS, ("w", "02"), ("r", "0064")),
    ]
    assert [f.t_ns for f in check_trace(busy_poll, ["srf02-i2c-wait"])] == [t0 + 11 * MS]


def test_device_side_violations_are_found_and_serial_ones_belong_to_the_reception_rules():
    events = [
        ev(1, "srf02", "violation", dir="dev>host", rx="00", errors=["framing"], why="framing error"),
        ev(2, "srf02", "violation", dir="host>dev", rx="d1", errors=["parity"], why="parity error"),
        ev(3, "tic", "violation", why="read with timeout=None would block forever"),
    ]
    assert [(f.t_ns, f.port) for f in check_trace(events, ["no-device-timing-violations"])] == [(3, "tic")]
    assert "block forever" in check_trace(events, ["no-device-timing-violations"])[0].message
    assert [f.t_ns for f in check_trace(events, ["serial-clean-reception"])] == [2]
    assert [f.t_ns for f in check_trace(events, ["serial-host-reception"])] == [1]


def test_only_injected_faults_are_counted():
    modelled = {
        "why": "missed steps: commanded acceleration exceeds the motor's limit",
        "device": "tic",
        "lost_deg": 1.8,
        "accel": 40000,
    }  # what the Tic model notes (no `injected`)
    events = [
        ev(1, "tic", "fault", **modelled),
        ev(2, "tic", "fault", **modelled, injected=False),
        ev(3, "srf02", "fault", dir="dev>host", why="host not reading"),  # the pty bridge's note
        ev(4, "i2c", "fault", fault="nak", injected=True, target="srf02@0xe0", why="scheduled"),
        ev(5, "i2c", "fault", fault="drop", injected="true", target="srf02@0xe0", why="not a bool"),
    ]
    findings = check_trace(events, ["no-injected-faults"])
    assert [f.t_ns for f in findings] == [4]
    assert "nak" in findings[0].message and "srf02@0xe0" in findings[0].message


# --- ordering: every rule's findings merged in (time, rule) order --------------------------------


def _event(kind, t):
    if kind == "violation-dev":
        return [ev(t, "srf02", "violation", dir="dev>host", rx="00", why="x")]
    if kind == "violation-host":
        return [ev(t, "srf02", "violation", dir="host>dev", rx="00", why="x")]
    if kind == "fault":
        return [ev(t, "i2c", "fault", fault="nak", injected=True, target="x", why="x")]
    if kind == "truth":
        return [ev(t, "srf02", "truth", shaft_moving=True, shaft_deg=1.0)]
    if kind == "line":
        return [ev(t, "srf02", "line", baud=19200, bits=8, parity="N", stop=2, device="9600 8N2")]
    return serial_session(10 * MS, t0=t)  # an early get-range: finding at t + 10 ms


kinds = st.sampled_from(["violation-dev", "violation-host", "fault", "truth", "line", "early"])


@given(st.lists(st.tuples(kinds, st.integers(0, 40).map(lambda k: k * 5 * MS)), min_size=2, max_size=12))
def test_findings_come_sorted_by_time_then_rule(items):
    events = sorted((e for kind, t in items for e in _event(kind, t)), key=lambda e: e["t_ns"])
    findings = check_trace(events)
    keys = [(f.t_ns, f.rule) for f in findings]
    assert keys == sorted(keys)
    each = sorted((f.t_ns, f.rule, f.message) for name in RULES for f in RULES[name].check(events))
    assert sorted((f.t_ns, f.rule, f.message) for f in findings) == each  # nothing lost or added


def test_findings_at_one_instant_are_ordered_by_rule_name():
    # the rules are passed (and registered) in an order other than by name: equal times sort by name
    events = [
        ev(7, "i2c", "fault", fault="nak", injected=True, target="x", why="x"),
        ev(7, "srf02", "violation", rx="00", why="x"),
        ev(7, "srf02", "violation", dir="host>dev", rx="00", why="x"),
        ev(2, "srf02", "truth", shaft_moving=True, shaft_deg=1.0),
    ]
    names = ["no-injected-faults", "serial-clean-reception", "still-while-ranging", "no-device-timing-violations"]
    assert [(f.t_ns, f.rule) for f in check_trace(events, names)] == [
        (2, "still-while-ranging"),
        (7, "no-device-timing-violations"),
        (7, "no-injected-faults"),
        (7, "serial-clean-reception"),
    ]


# --- from `make mutate`'s survivors ---------------------------------------------------------------


def test_early_get_range_message_gives_the_wait_in_ms():
    (finding,) = check_trace(serial_session(12_345_678), ["srf02-serial-wait"])
    assert "12.346 ms" in finding.message and "address 0" in finding.message


def test_serial_wait_reads_only_host_frames_on_srf02_ports_each_with_its_own_framing():
    early = serial_session(10 * MS)
    on_tic = [dict(e, port="tic") for e in early]  # the Tic's line is not an SRF02's
    from_dev = [dict(e, dir="dev>host") for e in early]  # the ranger's own replies are not commands
    assert check_trace(on_tic + from_dev, ["srf02-serial-wait"]) == []
    # two SRF02 lines, each with a lone address byte pending: frames pair up per line
    events = [
        ev(0, "srf02", "serial", dir="host>dev", data="00"),
        ev(1, "srf02b", "serial", dir="host>dev", data="00"),
        ev(2, "srf02", "serial", dir="host>dev", data="51"),
        ev(3, "srf02b", "serial", dir="host>dev", data="5e"),  # srf02b: get range, no ranging
        ev(5 * MS, "srf02", "serial", dir="host>dev", data="005e"),
    ]
    assert [(f.t_ns, f.port) for f in check_trace(events, ["srf02-serial-wait"])] == [(5 * MS, "srf02")]


def test_adns_reads_in_one_transfer_split_and_on_two_ports():
    events = [
        ev(1, "spi0.0", "spi", tx="0200", rx="0090"),  # one transfer: Motion = MOT|OVF
        ev(2, "spi0.1", "spi", tx="02", rx="00"),  # split read on another port...
        ev(3, "spi0.0", "spi", tx="02", rx="00"),
        ev(4, "spi0.1", "spi", tx="00", rx="90"),  # ...completed there while spi0.0 waits
        ev(5, "spi0.0", "spi", tx="00", rx="90"),
        ev(6, "spi0.0", "spi", tx="0200", rx="0010"),  # OVF bit only, no MOT: still an overflow
        ev(7, "spi0.0", "spi", tx="8200", rx="0090"),  # a write, not a read
        ev(8, "spi0.0", "truth", tx="0200", rx="0090"),  # not a transfer (a note on the SPI port)
        ev(9, "spi0.0", "spi", tx="0050", rx="0090"),  # register 0 (product id), not Motion
        ev(10, "spi0.0", "spi", tx="", rx=""),  # an empty transfer: nothing, and no crash
    ]
    assert [(f.t_ns, f.port) for f in check_trace(events, ["adns-no-overflow"])] == [
        (1, "spi0.0"),
        (4, "spi0.1"),
        (5, "spi0.0"),
        (6, "spi0.0"),
    ]


def test_unknown_rule_error_names_it_and_the_known_ones():
    try:
        check_trace([], ["srf02-serial-wait", "no-such-rule"])
    except ValueError as exc:
        text = str(exc)
    else:
        raise AssertionError("an unknown rule must be refused")
    assert "no-such-rule" in text and "srf02-serial-wait, " in text and "srf02-serial-wait," not in text.split(";")[0]
