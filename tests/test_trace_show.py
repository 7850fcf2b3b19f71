"""`sonarhil trace show` and its decoder (protocol.describe), and the streaming reader."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples_budget import examples
from protocol.describe import Describer
from protocol.trace import TraceFormatError, dumps, header
from protocol.trace_stream import TraceStream
from sonarhil import cli

TRACES = Path(__file__).resolve().parent.parent / "traces"


def ev(t_ns: int, port: str, kind: str, **fields) -> dict:
    return {"t_ns": t_ns, "port": port, "kind": kind, **fields}


def i2c(addr: int, w: str, r: str | None = None) -> dict:
    msgs = [{"addr": addr, "op": "w", "data": w}] + ([{"addr": addr, "op": "r", "data": r}] if r is not None else [])
    return ev(0, "i2c", "i2c", addr=addr, msgs=msgs, ack=True)


def test_srf02_serial_command_and_reply_pairs():
    d = Describer()
    assert d.describe(ev(0, "srf02", "serial", dir="host>dev", data="0051")) == "SRF02 0x00: real range cm"
    assert d.describe(ev(1, "srf02", "serial", dir="host>dev", data="005e")) == "SRF02 0x00: get range"
    # a reply split over two events (SRF02-CMD: 2 bytes, high first)
    assert d.describe(ev(2, "srf02", "serial", dir="dev>host", data="00")) == "SRF02 range (partial)"
    assert d.describe(ev(3, "srf02", "serial", dir="dev>host", data="7b")) == "SRF02 range -> 123"
    assert d.describe(ev(4, "srf02", "serial", dir="dev>host", data="7b")) == "SRF02 unrequested bytes"
    assert "send back" in d.describe(ev(5, "srf02", "serial", dir="host>dev", data="0354"))


def test_tic_i2c_commands_and_variables():
    d = Describer()
    assert d.describe(i2c(14, "e020030000")) == "Tic 0x0e: set target position 800"
    assert d.describe(i2c(14, "e0e0fcffff")) == "Tic 0x0e: set target position -800"
    text = d.describe(i2c(14, "a122", "20030000"))
    assert text == "Tic 0x0e: get variable offset 0x22 -> current_position 800"
    assert "short data" in d.describe(i2c(14, "e001"))


def test_tic_serial_get_variable_reply():
    d = Describer()
    assert d.describe(ev(0, "tic", "serial", dir="host>dev", data="a12204")) == (
        "Tic get variable offset 0x22 length 4"
    )
    assert d.describe(ev(1, "tic", "serial", dir="dev>host", data="e0fcffff")) == ("Tic reply: current_position -800")


def test_cmps03_bearing_word_and_byte():
    d = Describer()
    text = d.describe(i2c(0x60, "02", "04d2"))  # 1234 tenths
    assert text == "CMPS03 0x60: read reg 2..3: bearing word 2..3 -> 1234 (123.4 deg)"
    assert "bearing byte 128 (180.0 deg)" in d.describe(i2c(0x60, "01", "80"))
    assert "out of range" in d.describe(i2c(0x60, "02", "0e10"))  # 3600 is not a bearing (CMPS03-REG-3: 0..3599)


def test_srf02_i2c_registers_and_busy():
    d = Describer()
    assert d.describe(i2c(0x70, "0051")) == "SRF02 0x70: command real range cm"
    assert d.describe(i2c(0x70, "02", "007b")) == "SRF02 0x70: read reg 2: range -> 123"
    assert "busy" in d.describe(i2c(0x70, "00", "ffffff"))


def test_adns_register_pairs_and_motion_burst():
    d = Describer()
    spi = lambda tx, rx: ev(0, "spi0.0", "spi", tx=tx, rx=rx)  # noqa: E731
    assert d.describe(spi("02", "00")) == "ADNS-3080 read Motion (address)"
    assert d.describe(spi("00", "80")) == "ADNS-3080 read Motion -> 0x80 (MOT)"
    d.describe(spi("04", "00"))
    assert d.describe(spi("00", "ff")) == "ADNS-3080 read Delta_Y -> 0xff (dy -1)"
    assert d.describe(spi("8a10", "0000")) == "ADNS-3080 write Configuration_Bits <- 0x10"
    burst = d.describe(spi("5000000000000000", "0080" + "03ff64012c3f"))
    assert burst == "ADNS-3080 Motion_Burst: Motion 0x80, dx 3, dy -1, SQUAL 100, shutter 300, max pixel 63"


def test_nak_and_annotations():
    d = Describer()
    nak = ev(0, "i2c", "i2c", addr=0x61, msgs=[{"addr": 0x61, "op": "w", "nak": True}], ack=False)
    assert d.describe(nak) == "CMPS03 0x61: NAK on write"
    assert d.describe(ev(0, "srf02", "violation", why="8N1 on an 8N2 line")) == "violation: 8N1 on an 8N2 line"


hexes = st.binary(max_size=12).map(bytes.hex)
serial_events = st.builds(
    lambda d, p, data: ev(0, p, "serial", dir=d, data=data),
    st.sampled_from(["host>dev", "dev>host"]),
    st.sampled_from(["srf02", "tic"]),
    hexes,
)
i2c_events = st.builds(i2c, st.integers(0, 127), hexes, st.one_of(st.none(), hexes))
spi_events = st.builds(lambda tx, rx: ev(0, "spi0.0", "spi", tx=tx, rx=rx), hexes, hexes)


@settings(max_examples=examples(150))
@given(st.lists(st.one_of(serial_events, i2c_events, spi_events), max_size=20))
def test_any_bus_payload_gets_a_line_never_an_exception(events):
    d = Describer()
    for e in events:
        assert isinstance(d.describe(e), str)


class CountingLines(io.TextIOBase):
    """A text stream of N events that counts how many lines the reader pulled."""

    def __init__(self, n: int) -> None:
        self.n, self.pulled = n, 0

    def __iter__(self):
        yield dumps(header({}, 0)) + "\n"
        for i in range(self.n):
            self.pulled += 1
            yield dumps(ev(i, "srf02", "serial", dir="host>dev", data="0051")) + "\n"


def test_stream_reads_lazily():
    src = CountingLines(10**9)
    stream = TraceStream(src)
    it = iter(stream)
    for _ in range(3):
        next(it)
    assert src.pulled == 3


def test_stream_refuses_a_bad_event_naming_its_line_and_notes_a_torn_tail():
    text = dumps(header({}, 0)) + "\n" + json.dumps(ev(0, "p", "i2c")) + "\n"
    with pytest.raises(TraceFormatError, match="line 2: i2c event needs 'addr'"):
        list(TraceStream(io.StringIO(text)))
    torn = dumps(header({}, 0)) + "\n" + '{"t_ns":1,"po'
    s = TraceStream(io.StringIO(torn))
    assert list(s) == [] and s.torn_tail


def test_cli_show_filters(capsys):
    assert (
        cli.main(
            ["trace", "show", str(TRACES / "mouse-compass.jsonl"), "--port", "i2c", "--from", "100ms", "--to", "0.3s"]
        )
        == 0
    )
    out = capsys.readouterr().out.splitlines()
    body = [line for line in out if not line.startswith("#")]
    assert len(body) == 4 and all("CMPS03 0x60" in line for line in body)
    assert "bearing word 2..3 -> 493 (49.3 deg)" in body[0]
    assert out[-1] == "# 4 of 256 events shown"


def test_cli_show_every_golden_trace_decodes(capsys):
    for path in sorted(TRACES.glob("*.jsonl")):
        assert cli.main(["trace", "show", str(path)]) == 0
        assert "undecodable" not in capsys.readouterr().out


def test_cli_show_unreadable_is_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format":"other"}\n')
    assert cli.main(["trace", "show", str(bad)]) == 2
    assert "not a sonarhil-trace header" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["show", "{}"],
        ["diff", str(TRACES / "srf02-serial.jsonl"), "{}"],
        ["vcd", "{}", "{}.vcd"],
        ["replay", "{}", "--", "true"],
        ["replay", "{}", "--against-emulator"],
    ],
    ids=["show", "diff", "vcd", "replay", "against-emulator"],
)
def test_a_non_ascii_trace_is_one_line_naming_the_file_once(tmp_path, capsys, argv):
    """The path was written twice ("x.jsonl: x.jsonl: not an ASCII ...") and, from
    --against-emulator, Python's codec message besides."""
    head, *rest = (TRACES / "srf02-serial.jsonl").read_bytes().splitlines(keepends=True)
    bad = tmp_path / "x.jsonl"
    bad.write_bytes(b"".join([head, *rest[:4], '{"t_ns":9,"port":"sé","kind":"x"}\n'.encode()]))
    assert cli.main(["trace", *[a.replace("{}", str(bad)) for a in argv]]) == 2
    err = capsys.readouterr().err.strip()
    assert f"error: {bad}: not an ASCII JSON Lines trace (" in err  # (the whole-file reader words the byte its way)
    assert err.count(str(bad)) == 1 and len(err.splitlines()) == 1


def test_a_break_shows_its_length_and_truth_floats_are_rounded():
    """`line state (break)` did not say how long; a world's distances read 92.00000000000001."""
    d = Describer()
    brk = {"t_ns": 0, "port": "srf02", "kind": "line", "why": "break", "duration_ns": 5_000_000}
    assert d.describe(brk) == "line state (break 5.000 ms)"
    brk.update(baud=9600, bits=8, parity="N", stop=2)
    assert d.describe(brk) == "line 9600 8N2 (break 5.000 ms)"
    truth = {"t_ns": 0, "port": "srf02", "kind": "truth", "true_cm": 92.00000000000001, "pose": [60.0, 0.1 + 0.2, 90]}
    assert d.describe(truth) == "truth: true_cm 92.0, pose [60.0, 0.3, 90]"


def test_from_after_to_is_bad_input_not_an_empty_listing(capsys):
    """--from 10ms --to 5ms (swapped bounds) printed '0 of 26 events shown', exit 0."""
    path = str(TRACES / "srf02-serial.jsonl")
    assert cli.main(["trace", "show", path, "--from", "10ms", "--to", "5ms"]) == 2
    assert capsys.readouterr().err.strip().endswith("--from 10 ms is after --to 5 ms: nothing to show")
    assert cli.main(["trace", "show", path, "--from", "5.416668ms", "--to", "5.416668ms"]) == 0  # one instant: fine
    assert "# 1 of 26 events shown" in capsys.readouterr().out


def test_a_read_in_its_own_transaction_continues_from_the_register_pointer():
    """CMPS03-I2C-1 / SRF02-I2C-1: 24xx-style, a write sets the register pointer and a read
    continues from it. A driver that writes the register in one transaction and reads in the
    next was decoded as reading from register 0 ("revision 31, bearing byte 1" for the bytes
    of registers 1..3); with no pointer written in the trace, nothing is guessed."""
    d = Describer()

    def i2c(addr: int, *msgs: tuple[str, str]) -> dict:
        ms = [{"addr": addr, "op": op, "data": data} for op, data in msgs]
        return {"t_ns": 0, "port": "i2c", "kind": "i2c", "addr": addr, "msgs": ms, "ack": True}

    unknown = "CMPS03 0x60: read at the register pointer (none written in this trace): 0e"
    assert d.describe(i2c(0x60, ("r", "0e"))) == unknown
    assert d.describe(i2c(0x60, ("w", "01"))) == "CMPS03 0x60: write 01"
    assert d.describe(i2c(0x60, ("r", "1f01ae"))) == (
        "CMPS03 0x60: read reg 1..3: bearing byte 31 (43.6 deg), bearing word 2..3 -> 430 (43.0 deg)"
    )
    assert d.describe(i2c(0x60, ("r", "0000"))).startswith("CMPS03 0x60: read reg 4..5:")  # moved on by 3
    assert d.describe(i2c(0x70, ("w", "02"), ("r", "0057"))) == "SRF02 0x70: read reg 2: range -> 87"
    assert d.describe(i2c(0x70, ("r", "0016"))) == "SRF02 0x70: read reg 4: minimum -> 22"  # per address
    assert d.describe(i2c(0x60, ("r", "00"))).startswith("CMPS03 0x60: read reg 6")
