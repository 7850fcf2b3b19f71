"""Every rule takes every trace the reader accepts: findings or none, never an exception.

Traces from real captures and from other tools hold shapes our emulators never write (an empty
I2C write before a read, as `i2ctransfer w0@0x70 r1@0x70` makes; a NAKed message without data;
SPI transfers of any length). The events here are drawn to be valid by `protocol.trace`'s rules
and otherwise arbitrary.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from conformance.rules import RULES, check_trace
from examples_budget import examples
from protocol.trace import event_error

HEX = st.binary(max_size=6).map(bytes.hex)
PORTS = st.sampled_from(["srf02", "srf02_i2c", "tic", "i2c", "spi0.0", "world"])
SRF02_ADDR = st.sampled_from([0x70, 0x71, 0x7F, 0x60, 14, 0])  # SRF02s, the CMPS03, the Tic, none


def base(kind):
    return st.fixed_dictionaries({"t_ns": st.integers(0, 10**9), "port": PORTS, "kind": st.just(kind)})


def with_fields(kind, **fields):
    return st.tuples(base(kind), st.fixed_dictionaries(fields)).map(lambda p: {**p[0], **p[1]})


MSG = st.one_of(
    st.fixed_dictionaries({"op": st.sampled_from(["w", "r"]), "data": HEX}, optional={"addr": SRF02_ADDR}),
    st.fixed_dictionaries({"op": st.sampled_from(["w", "r"]), "nak": st.just(True)}, optional={"addr": SRF02_ADDR}),
)
EVENTS = st.one_of(
    with_fields("serial", dir=st.sampled_from(["host>dev", "dev>host"]), data=HEX),
    with_fields("serial", dir=st.just("host>dev"), data=HEX, line=st.sampled_from(["9600 8N2", "9600 8N1", "x"])),
    with_fields(
        "line",
        baud=st.sampled_from([9600, 19200, 1]),
        bits=st.integers(5, 9),
        parity=st.sampled_from("NEOMS"),
        stop=st.sampled_from([1, 1.5, 2]),
        device=st.sampled_from(["9600 8N2", "9600 8N1", "nonsense", ""]),
    ),
    with_fields("line", why=st.just("host closed the port")),
    with_fields("i2c", addr=SRF02_ADDR, msgs=st.lists(MSG, min_size=1, max_size=3), ack=st.booleans()),
    with_fields("spi", tx=HEX, rx=HEX),
    with_fields(
        "spi",
        tx=HEX,
        rx=HEX,
        speed_hz=st.sampled_from([1, 1_000_000, 3_000_000]),
        byte_ns=st.integers(1, 10_000),
        mode=st.integers(0, 3),
    ),
    with_fields("ignored", why=st.sampled_from(["address NAK while ranging", "x"]), data=HEX),
    with_fields("violation", dir=st.sampled_from(["host>dev", "dev>host", "x"]), why=st.text(max_size=5)),
    with_fields("fault", injected=st.booleans()),
    with_fields("truth", shaft_moving=st.booleans()),
    with_fields("gpio", level=st.sampled_from([0, 1])),
)


HEADERS = st.sampled_from(
    [
        None,
        {"rig": {}},
        {"rig": {"serial": {"srf02": {"addresses": [0, 3]}, "tic": {}}, "i2c": ["0x70", "0x0e", "0x60", "bad"]}},
        {"rig": {"serial": "nonsense", "i2c": "nonsense"}},
    ]
)


@settings(max_examples=examples(300))
@given(st.lists(EVENTS, max_size=25), HEADERS)
def test_every_rule_takes_every_valid_trace(events, header):
    assert all(event_error(ev) is None for ev in events)
    findings = check_trace(events, header=header)
    assert all(f.rule in RULES for f in findings)
    assert [(f.t_ns, f.rule) for f in findings] == sorted((f.t_ns, f.rule) for f in findings)


def test_an_empty_write_before_a_read_is_judged_not_crashed():
    ranging = {
        "t_ns": 0,
        "port": "i2c",
        "kind": "i2c",
        "addr": 0x70,
        "ack": True,
        "msgs": [{"op": "w", "data": "0051"}],
    }
    probe = {
        "t_ns": 1_000_000,
        "port": "i2c",
        "kind": "i2c",
        "addr": 0x70,
        "ack": True,
        "msgs": [{"op": "w", "data": ""}, {"op": "r", "data": "06"}],
    }
    # the probe sets no pointer: the read begins where the command write left it (register 1,
    # docs/devices/srf02.md SRF02-DEC-11), which is the one finding
    assert [(f.rule, f.evidence["register"]) for f in check_trace([ranging, probe])] == [("srf02-i2c-wait", 1)]
