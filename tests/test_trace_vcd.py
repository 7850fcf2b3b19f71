"""`sonarhil trace vcd`: every golden trace exported to VCD and decoded by Debian's sigrok-cli
(uart 2 stop bits for the SRF02 (SRF02-SER-1; TIC-LINK-1), 1 for the Tic, i2c, spi mode 3 for the
ADNS-3080): the decoded bytes, addresses and ACK/NAKs must equal the trace's. The expectations
are built here from the trace events, independently of the VCD writer and of trace import."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conformance.trace_vcd import LEAD_NS, Options, export, signal_name
from protocol.trace import read_trace
from sonarhil import cli

TRACES = Path(__file__).resolve().parent.parent / "traces"
GOLDEN = sorted(TRACES.glob("*.jsonl"))
SIGROK = shutil.which("sigrok-cli")


def sigrok(vcd: Path, downsample: int, *decoders: str, shown: str) -> list[dict]:
    """Annotation B/E events, B only, in start order (ties: file order)."""
    assert SIGROK, "sigrok-cli is needed (apt-get install sigrok-cli; .ci/run installs it)"
    argv = [SIGROK, "-I", f"vcd:downsample={downsample}", "-i", str(vcd)]
    for d in decoders:
        argv += ["-P", d]
    out = subprocess.run(
        [*argv, "-A", shown, "--protocol-decoder-jsontrace"], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    begins = [e for e in json.loads(out)["traceEvents"] if e["ph"] == "B"]
    return sorted(begins, key=lambda e: e["ts"])


def expected_i2c(events: list[dict]) -> list[str]:
    """The i2c decoder's Address/Data row for each transaction, from the I2C spec."""
    out = []
    for ev in events:
        out.append("Start")
        for n, msg in enumerate(ev["msgs"]):
            if n:
                out.append("Start repeat")
            rw = "read" if msg["op"] == "r" else "write"
            out.append(f"Address {rw}: {msg['addr']:02X}")
            if msg.get("nak"):
                out.append("NACK")
                break
            out.append("ACK")
            data = bytes.fromhex(msg["data"])
            for i, b in enumerate(data):
                out.append(f"Data {rw}: {b:02X}")
                out.append("NACK" if rw == "read" and i == len(data) - 1 else "ACK")
        out.append("Stop")
    return out


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
def test_golden_trace_vcd_decodes_to_the_trace(tmp_path, path):
    trace = read_trace(path)
    vcd = tmp_path / "t.vcd"
    with open(vcd, "w") as f:
        export(path, f)
    by_kind: dict[str, list[dict]] = {}
    for ev in trace.events:
        by_kind.setdefault(ev["kind"], []).append(ev)
    checked = 0
    for port in sorted({e["port"] for e in by_kind.get("serial", [])}):
        stop = 2 if "srf02" in port else 1
        h2d, d2h = signal_name(port, "h2d"), signal_name(port, "d2h")
        anns = sigrok(
            vcd, 100, f"uart:rx={h2d}:tx={d2h}:baudrate=9600:stop_bits={stop}.0", shown="uart=rx-data:tx-data"
        )
        for row, direction in (("RX", "host>dev"), ("TX", "dev>host")):
            want = "".join(e["data"] for e in by_kind["serial"] if e["port"] == port and e["dir"] == direction)
            got = "".join(a["name"] for a in anns if a["tid"] == row).lower()
            assert got == want, (port, direction)
            checked += len(want) // 2
    if "i2c" in by_kind:
        anns = sigrok(vcd, 250, "i2c:scl=i2c_scl:sda=i2c_sda", shown="i2c=addr-data")
        got = [a["name"] for a in anns if a["name"] not in ("Read", "Write")]
        assert got == expected_i2c(by_kind["i2c"])
        checked += len(got)
    if "spi" in by_kind:
        p = "spi0_0"
        anns = sigrok(
            vcd,
            10,
            f"spi:clk={p}_sck:mosi={p}_mosi:miso={p}_miso:cs={p}_cs:cpol=1:cpha=1",
            shown="spi=mosi-transfer:miso-transfer",
        )
        tx = [a["name"].replace(" ", "").lower() for a in anns if a["tid"] == "MOSI transfer"]
        rx = [a["name"].replace(" ", "").lower() for a in anns if a["tid"] == "MISO transfer"]
        assert tx == [e["tx"] for e in by_kind["spi"]] and rx == [e["rx"] for e in by_kind["spi"]]
        assert {e["mode"] for e in by_kind["spi"]} == {3}
        checked += len(tx)
    assert checked > 10


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
def test_golden_traces_need_no_shift(path, tmp_path):
    """At 100 kHz an I2C transaction takes the emulated bus's own wire time (9 periods a byte + 2),
    SPI transfers fit their recorded byte time: every golden event is drawn at its recorded time."""
    with open(tmp_path / "g.vcd", "w") as f:
        assert export(path, f).shifted == 0


def test_serial_bytes_are_drawn_at_their_recorded_times(tmp_path):
    """No shift on a serial line: the first start bit of each event falls at t_ns + the lead-in."""
    path = TRACES / "srf02-serial.jsonl"
    vcd = tmp_path / "s.vcd"
    with open(vcd, "w") as f:
        plan = export(path, f)
    assert plan.shifted == 0
    anns = sigrok(vcd, 10, "uart:rx=srf02_h2d:tx=srf02_d2h:baudrate=9600:stop_bits=2.0", shown="uart=rx-start:tx-start")
    starts = [round(a["ts"] * 1000) - LEAD_NS for a in anns]  # 10 ns samples
    firsts = [e["t_ns"] for e in read_trace(path).events if e["kind"] == "serial"]
    for t in firsts:
        assert any(0 <= t - s < 10 for s in starts), t


def test_overlapping_i2c_transactions_are_shifted_later_and_noted(tmp_path):
    """At 10 kHz the SRF02 session's transactions overlap: each is drawn after the previous one
    ends, never earlier than recorded, and the header comment says so."""
    vcd = tmp_path / "slow.vcd"
    with open(vcd, "w") as f:
        plan = export(TRACES / "srf02-i2c.jsonl", f, Options(i2c_khz=10))
    assert plan.shifted > 0
    head = vcd.read_text().split("$end", 1)[0]
    assert f"{plan.shifted} events shifted later" in head and "drawn at" in head
    anns = sigrok(vcd, 1000, "i2c:scl=i2c_scl:sda=i2c_sda", shown="i2c=addr-data")
    got = [a["name"] for a in anns if a["name"] not in ("Read", "Write")]
    assert got == expected_i2c([e for e in read_trace(TRACES / "srf02-i2c.jsonl").events if e["kind"] == "i2c"])


def test_a_nak_and_a_break_and_parity_are_drawn(tmp_path):
    head = '{"format":"sonarhil-trace","version":1,"rig":{},"seed":0}'
    events = [
        {
            "t_ns": 0,
            "port": "i2c",
            "kind": "i2c",
            "addr": 0x61,
            "msgs": [{"addr": 0x61, "op": "w", "nak": True}],
            "ack": False,
        },
        {"t_ns": 0, "port": "tic", "kind": "line", "baud": 9600, "bits": 8, "parity": "E", "stop": 1},
        {"t_ns": 1_000_000, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "a1"},
        {
            "t_ns": 3_000_000,
            "port": "tic",
            "kind": "line",
            "why": "break",
            "duration_ns": 5_000_000,
            "baud": 9600,
            "bits": 8,
            "parity": "E",
            "stop": 1,
        },
    ]
    path = tmp_path / "t.jsonl"
    path.write_text("\n".join([head, *map(json.dumps, events)]) + "\n")
    vcd = tmp_path / "t.vcd"
    assert cli.main(["trace", "vcd", str(path), str(vcd)]) == 0
    i2c = [a["name"] for a in sigrok(vcd, 100, "i2c:scl=i2c_scl:sda=i2c_sda", shown="i2c=addr-data")]
    assert [n for n in i2c if n not in ("Read", "Write")] == ["Start", "Address write: 61", "NACK", "Stop"]
    uart = sigrok(vcd, 10, "uart:rx=tic_h2d:baudrate=9600:parity=even", shown="uart=rx-data:rx-parity-ok:rx-break")
    names = [a["name"] for a in uart]
    assert "A1" in names and any("break" in n.lower() for n in names) and any("parity" in n.lower() for n in names)


def test_vcd_refuses_an_unreadable_trace_without_writing(tmp_path, capsys):
    out = tmp_path / "o.vcd"
    assert cli.main(["trace", "vcd", str(tmp_path / "none.jsonl"), str(out)]) == 2
    assert not out.exists() and "no such trace file" in capsys.readouterr().err


def _write(path: Path, events: list[dict]) -> Path:
    head = {"format": "sonarhil-trace", "version": 1, "rig": {}, "seed": 0}
    path.write_text("".join(json.dumps(x) + "\n" for x in [head, *events]))
    return path


# The first events of a `sonarhil run` trace (seed 1): the Tic's start-up at 9600 8N1, written
# before the ADNS-3080's first transfers, which start at 0 (the file is not in time order).
TIC_START = [
    {"t_ns": 0, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "85", "line": "9600 8N1"},
    {"t_ns": 1041667, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "83", "line": "9600 8N1"},
    {"t_ns": 2083334, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "ec0000000000", "line": "9600 8N1"},
    {"t_ns": 8333334, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "e603000d5b00", "line": "9600 8N1"},
    {"t_ns": 14583334, "port": "tic", "kind": "serial", "dir": "host>dev", "data": "ea0360130400", "line": "9600 8N1"},
]
ADNS_START = [
    {"t_ns": t, "port": "spi0.0", "kind": "spi", "tx": tx, "rx": rx, "speed_hz": 1_000_000, "byte_ns": 8000, "mode": 3}
    for t, tx, rx in ((0, "00", "00"), (58000, "00", "17"), (66250, "3f", "17"), (124250, "00", "e8"))
]


def test_back_to_back_serial_writes_are_not_shifted_by_rounding(tmp_path):
    """A 6-byte write lasts round(6 x 10 bits x 104166.67 ns) = 6250000 ns, as the emulated line
    books it; drawing it as 6 x the rounded frame (1041667) ended it 2 ns after the next
    recorded write, which was then counted as shifted (291 on one run's trace)."""
    with open(tmp_path / "t.vcd", "w") as f:
        assert export(_write(tmp_path / "t.jsonl", TIC_START), f).shifted == 0


def test_events_out_of_file_order_are_drawn_at_their_own_times(tmp_path):
    """A run's trace has the Tic's first 15 ms before the ADNS-3080's transfers at 0 ms: drawn
    in file order they were clamped to 15 ms (all of the first 21 ms of SPI drawn up to 20.7 ms
    late and squeezed together). Within the reorder window they are drawn where recorded."""
    vcd = tmp_path / "o.vcd"
    with open(vcd, "w") as f:
        assert export(_write(tmp_path / "o.jsonl", TIC_START + ADNS_START), f).shifted == 0
    spi = "spi:clk=spi0_0_sck:mosi=spi0_0_mosi:miso=spi0_0_miso:cs=spi0_0_cs:cpol=1:cpha=1"
    anns = sigrok(vcd, 10, spi, shown="spi=mosi-transfer")
    assert [a["name"] for a in anns] == ["00", "00", "3F", "00"]
    for a, ev in zip(anns, ADNS_START, strict=True):
        assert 0 <= round(a["ts"] * 1000) - LEAD_NS - ev["t_ns"] < 200  # CS falls at the recorded time (+ setup)


# Bytes whose bits read one place off differ from themselves (not 00/ff), MOSI and MISO apart.
PHASE_TX, PHASE_RX = "a53c0f96", "5ac3f069"
ROWS = ("MOSI transfer", "MISO transfer")


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_spi_vcd_decodes_only_in_its_own_clock_phase(tmp_path, mode):
    """A VCD drawn in SPI mode M decodes to the transfer's bytes with sigrok's spi decoder in
    mode M, and to other bytes with the other CPHA (same CPOL): data changes a quarter of the
    SCK half-period after the SCK edge out of idle, so the two edges of a bit see different
    data. Drawn at the edge itself, sigrok read a mode-1/3 VCD the same in both phases."""
    spi = {"port": "spi0.0", "kind": "spi", "tx": PHASE_TX, "rx": PHASE_RX, "speed_hz": 1_000_000}
    events = [{"t_ns": 0, **spi, "mode": mode, "byte_ns": 8000}, {"t_ns": 40_000, **spi, "mode": mode, "byte_ns": 9000}]
    vcd = tmp_path / "m.vcd"
    with open(vcd, "w") as f:
        export(_write(tmp_path / "m.jsonl", events), f)
    cpol, cpha = mode >> 1, mode & 1

    def decoded(phase: int) -> tuple[list[str], list[str]]:
        p = "spi0_0"
        dec = f"spi:clk={p}_sck:mosi={p}_mosi:miso={p}_miso:cs={p}_cs:cpol={cpol}:cpha={phase}"
        anns = sigrok(vcd, 10, dec, shown="spi=mosi-transfer:miso-transfer")
        words = {r: [a["name"].replace(" ", "").lower() for a in anns if a["tid"] == r] for r in ROWS}
        return words["MOSI transfer"], words["MISO transfer"]

    assert decoded(cpha) == ([PHASE_TX, PHASE_TX], [PHASE_RX, PHASE_RX])
    tx, rx = decoded(1 - cpha)
    assert len(tx) == len(rx) == 2 and PHASE_TX not in tx and PHASE_RX not in rx


def changes(vcd: Path) -> list[tuple[int, str, int]]:
    """(time, signal, level) of every value change after the initial dump, read from the VCD text
    (1-bit wires only, as the exporter writes them)."""
    ids: dict[str, str] = {}
    out: list[tuple[int, str, int]] = []
    t, dump = None, False
    for line in vcd.read_text().splitlines():
        words = line.split()
        if words[:2] == ["$var", "wire"]:
            ids[words[3]] = words[4]
        elif line.startswith("#"):
            t = int(line[1:])
        elif line.startswith(("$dumpvars", "$end")):
            dump = line.startswith("$dumpvars")
        elif t is not None and not dump and line[:1] in ("0", "1") and line[1:] in ids:
            out.append((t, ids[line[1:]], int(line[0])))
    return out


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_spi_data_changes_a_quarter_half_period_after_a_leading_edge(tmp_path, mode):
    """The documented rule, edge by edge: MOSI/MISO never change at an SCK edge; every change
    after the first bit is 125 ns (1 MHz: half-period 500 ns / 4) after a leading SCK edge."""
    events = [{"t_ns": 0, "port": "s", "kind": "spi", "tx": PHASE_TX, "rx": PHASE_RX, "speed_hz": 10**6, "mode": mode}]
    vcd = tmp_path / "e.vcd"
    with open(vcd, "w") as f:
        export(_write(tmp_path / "e.jsonl", events), f)
    seen = changes(vcd)
    idle = mode >> 1
    sck = {t for t, s, _ in seen if s == "s_sck"}
    leading = sorted(t for t, s, v in seen if s == "s_sck" and v != idle)
    assert len(leading) == 8 * len(PHASE_TX) // 2
    data = sorted({t for t, s, _ in seen if s in ("s_mosi", "s_miso")})
    assert data and not sck & set(data)
    launched = data if mode & 1 else data[1:]  # CPHA 0: the first bit is set up before any edge
    assert all(t - 125 in leading for t in launched), [t for t in launched if t - 125 not in leading]
    if not mode & 1:
        assert data[0] == leading[0] - 500


def test_i2c_sda_changes_while_scl_is_high_only_at_start_and_stop(tmp_path):
    """SDA moves only while SCL is low (I2C data validity), except START, repeated START (falling)
    and STOP (rising): the SPI skew leaves the golden I2C session's waveform as it was."""
    path = TRACES / "srf02-i2c.jsonl"
    vcd = tmp_path / "i.vcd"
    with open(vcd, "w") as f:
        export(path, f)
    scl, starts, stops = 1, 0, 0
    for _t, sig, level in changes(vcd):
        if sig == "i2c_scl":
            scl = level
        elif sig == "i2c_sda" and scl:
            starts += level == 0
            stops += level == 1
    i2c = [e for e in read_trace(path).events if e["kind"] == "i2c"]
    assert starts == sum(len(e["msgs"]) for e in i2c) and stops == len(i2c) > 0
