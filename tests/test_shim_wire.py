"""protocol/shim_wire.py agrees with the C shim's shim/wire.h and with docs/shim.md, and
its codecs round-trip."""

from __future__ import annotations

import errno
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import shim_wire as wire

ROOT = Path(__file__).resolve().parents[1]


def c_defines() -> dict[str, int]:
    text = (ROOT / "shim" / "wire.h").read_text()
    out = {}
    for name, value in re.findall(r"^#define\s+(\w+)\s+(0x[0-9A-Fa-f]+|\d+|'.')", text, re.M):
        out[name] = ord(value[1]) if value.startswith("'") else int(value, 0)
    return out


def test_the_c_header_and_the_python_module_have_the_same_numbers():
    c = c_defines()
    for name in (
        "OP_OPEN",
        "OP_I2C",
        "OP_SPI",
        "OP_SET",
        "OP_LINE",
        "OP_RELEASE",
        "OP_REPLY",
        "KIND_I2C",
        "KIND_SPI",
        "MAX_REPLY",
    ):
        assert c.get(name) == getattr(wire, name), name
    assert bytes([c["WIRE_MAGIC0"], c["WIRE_MAGIC1"]]) == wire.MAGIC
    assert c["WIRE_VERSION"] in wire.WIRE_VERSIONS and c["WIRE_VERSION_WRITE"] == wire.WIRE_VERSION
    assert c["WIRE_VERSION_LINE"] == wire.WIRE_VERSION_HELD  # the held report connection
    assert c["WIRE_VERSION_WRITE"] == wire.WIRE_VERSION_WRITE  # host-stamped serial writes
    assert (c["WRITE_HDR"], c["WRITE_MAX"]) == (wire.WRITE_HEAD.size, wire.WRITE_MAX)
    assert (c["REQ_HDR"], c["REP_HDR"]) == (wire.REQ.size, wire.REP.size)
    assert (c["I2C_WIRE_MSG_HDR"], c["I2C_WIRE_READ"]) == (wire.I2C_MSG.size, wire.I2C_READ)
    assert (c["SPI_WIRE_HDR"], c["SPI_WIRE_XFER_HDR"]) == (wire.SPI_HEAD.size, wire.SPI_XFER.size)
    assert (c["SPI_WIRE_TX"], c["SPI_WIRE_RX"]) == (wire.SPI_TX, wire.SPI_RX)
    assert {c[f"LINE_CALL_{n.upper()}"]: n for n in ("tcsetattr", "tcsets", "tcsets2", "tcseta")} == {
        k: v.lower() for k, v in wire.LINE_CALLS.items()
    }
    shim_h = (ROOT / "shim" / "shim.h").read_text()
    assert re.search(r"#define I2C_MAX_MSG_LEN (\d+)", shim_h).group(1) == str(wire.I2C_MAX_MSG_LEN)


def test_the_docs_op_table_matches_the_module():
    doc = (ROOT / "docs" / "shim.md").read_text()
    ops = dict((name, int(code, 16)) for code, name in re.findall(r"^\| `0x(0[0-9])` (\w+)", doc, re.M))
    assert ops == {
        "OPEN": wire.OP_OPEN,
        "I2C": wire.OP_I2C,
        "SPI": wire.OP_SPI,
        "SET": wire.OP_SET,
        "LINE": wire.OP_LINE,
        "RELEASE": wire.OP_RELEASE,
        "WRITE": wire.OP_WRITE,
    }


def test_codecs_round_trip():
    msgs = [wire.I2CWireMsg(0x60, False, 2, b"\x01\x02"), wire.I2CWireMsg(0x60, True, 3)]
    assert wire.decode_i2c(wire.encode_i2c(msgs)) == msgs
    xfers = [wire.SpiWireXfer(b"\x00\x01", 1000, 75, True, 2, wire.SPI_TX), wire.SpiWireXfer(b"\x00", 500, flags=2)]
    assert wire.decode_spi(wire.encode_spi(3, xfers)) == (3, xfers)
    assert wire.decode_open(wire.encode_open(wire.KIND_SPI, 42, "/dev/spidev0.0")) == (2, 42, "/dev/spidev0.0")
    req = wire.encode_request(wire.OP_I2C, b"abc", seq=7, version=2)
    assert wire.decode_request_header(req[: wire.REQ.size]) == (2, wire.OP_I2C, 7, 3)
    rep = wire.encode_reply(wire.OP_SET, 7, errno.EINVAL, b"", version=2)
    assert wire.decode_reply_header(rep) == (2, wire.OP_SET, 7, errno.EINVAL, 0)
    assert wire.decode_request_header(b"XX" + req[2 : wire.REQ.size]) is None


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\x01",
        wire.I2C_HEAD.pack(2, 0) + wire.I2C_MSG.pack(0x60, 1, 1),
        wire.I2C_HEAD.pack(1, 0) + wire.I2C_MSG.pack(0x60, 0, 4) + b"ab",
    ],
)
def test_truncated_i2c_payloads_are_eproto(payload):
    with pytest.raises(wire.WireError) as exc:
        wire.decode_i2c(payload)
    assert exc.value.errno == errno.EPROTO


@given(
    pid=st.integers(0, 2**32 - 1),
    path=st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40),
    t=st.integers(0, 2**64 - 1),
    data=st.binary(min_size=1, max_size=300),
)
def test_write_round_trips(pid, path, t, data):
    """WRITE (v4): pid, path, the CLOCK_MONOTONIC time of the call and the bytes come back as sent."""
    assert wire.decode_write(wire.encode_write(pid, path, t, data)) == wire.SerialWrite(pid, path, t, data)


def test_write_layout_is_the_documented_one():
    """u32 pid, u16 path_len, u16 0, u64 t_ns, path, data (docs/shim.md, op 0x07)."""
    raw = wire.encode_write(0x01020304, "/p", 0x1122334455667788, b"\x00\x51")
    assert raw == bytes.fromhex("04030201020000008877665544332211") + b"/p" + b"\x00\x51"


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (b"", errno.EPROTO),
        (wire.WRITE_HEAD.pack(1, 10, 0, 5) + b"/dev", errno.EPROTO),  # path runs past the payload
        (wire.WRITE_HEAD.pack(1, 4, 0, 5) + b"/dev", errno.EINVAL),  # no bytes
        (wire.encode_write(1, "/d", 5, bytes(wire.WRITE_MAX + 1)), errno.EMSGSIZE),
    ],
)
def test_bad_write_payloads_get_the_errno(payload, code):
    with pytest.raises(wire.WireError) as exc:
        wire.decode_write(payload)
    assert exc.value.errno == code


@given(st.binary(max_size=64))
def test_any_write_payload_decodes_or_is_refused(payload):
    """Whatever reaches the socket: a SerialWrite or a WireError, never another exception."""
    try:
        w = wire.decode_write(payload)
    except wire.WireError:
        return
    assert 1 <= len(w.data) <= wire.WRITE_MAX and w.t_mono_ns >= 0
