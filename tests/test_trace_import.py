"""`sonarhil trace import`: trace -> VCD -> sigrok-cli annotations -> import gives back the
trace's bus content (every golden trace; the .sr route too), and `sonarhil check` judges an
imported capture with the same rules (SRF02-TIMING-1: the 65 ms boundary survives the trip)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conformance.trace_diff import diff_items, items_by_port
from conformance.trace_import import Annotation, Group, annotations_to_events, parse_jsontrace
from protocol.trace import dumps, read_trace
from sonarhil import cli

TRACES = Path(__file__).resolve().parent.parent / "traces"
GOLDEN = sorted(TRACES.glob("*.jsonl"))
SIGROK = shutil.which("sigrok-cli")


def decoders_for(path: Path) -> list[str]:
    ports = {(e["kind"], e["port"]) for e in read_trace(path).events}
    out = []
    for kind, port in sorted(ports):
        if kind == "serial":
            stop = "2.0" if "srf02" in port else "1.0"
            out += ["-P", f"uart:rx={port}_h2d:tx={port}_d2h:baudrate=9600:stop_bits={stop}"]
        elif kind == "i2c":
            out += ["-P", "i2c:scl=i2c_scl:sda=i2c_sda"]
        elif kind == "spi":
            p = port.replace(".", "_")
            out += ["-P", f"spi:clk={p}_sck:mosi={p}_mosi:miso={p}_miso:cs={p}_cs:cpol=1:cpha=1"]
    return out


def to_vcd(path: Path, tmp: Path) -> Path:
    vcd = tmp / (path.stem + ".vcd")
    assert cli.main(["trace", "vcd", str(path), str(vcd)]) == 0
    return vcd


def bus_equal(a: Path, b: Path, tolerance_ns: int) -> bool:
    items = [items_by_port(read_trace(p).events, bus_only=True) for p in (a, b)]
    return diff_items(items[0], items[1], tolerance_ns).equal


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
def test_round_trip_through_sigrok_annotations(tmp_path, path, capsys):
    assert SIGROK, "sigrok-cli is needed (apt-get install sigrok-cli; .ci/run installs it)"
    vcd = to_vcd(path, tmp_path)
    annotations = tmp_path / "ann.json"
    decoders = decoders_for(path)
    classes = {"uart": "rx-data:tx-data", "i2c": "addr-data", "spi": "mosi-transfer:miso-transfer:mosi-data"}
    shown = ",".join(f"{k}={v}" for k, v in classes.items() if any(d.startswith(k + ":") for d in decoders))
    downsample = 10 if "spi" in shown else 250  # 100 MHz for 1 MHz SPI, 4 MHz for UART and 100 kHz I2C
    argv = [SIGROK, "-I", f"vcd:downsample={downsample}", "-i", str(vcd), *decoders, "-A", shown]
    out = subprocess.run([*argv, "--protocol-decoder-jsontrace"], capture_output=True, text=True, check=True)
    annotations.write_text(out.stdout)
    imported = tmp_path / "imported.jsonl"
    opts = ["--port", "uart-1=srf02"] if "serial" in path.stem else []
    opts += ["--port", "spi-1=spi0.0"] if "mouse" in path.stem else []
    # the annotations' times include the VCD's 10 us lead-in
    assert cli.main(["trace", "import", str(annotations), "-o", str(imported), "--t0-us", "10", *opts]) == 0
    assert "events" in capsys.readouterr().out
    # the same bytes, addresses, ACK/NAKs and transfers at the same times, within a microsecond
    # (sigrok's sample: 250 ns; no golden transaction needs a shift to be drawn)
    assert bus_equal(path, imported, 1_000)
    assert read_trace(imported).header["rig"]["import"]["format"] == "sigrok-annotations"


def test_serial_times_survive_the_trip_within_a_sample(tmp_path):
    path = TRACES / "srf02-serial.jsonl"
    imported = tmp_path / "i.jsonl"
    assert cli.main(["trace", "import", str(to_vcd(path, tmp_path)), "-o", str(imported)]) == 0
    assert bus_equal(path, imported, 10)  # 10 ns: sigrok's sample at downsample 10


def test_a_sigrok_session_file_imports_too(tmp_path):
    path = TRACES / "mouse-compass.jsonl"
    vcd = to_vcd(path, tmp_path)
    sr = tmp_path / "capture.sr"
    subprocess.run([SIGROK, "-I", "vcd:downsample=10", "-i", str(vcd), "-o", str(sr), "-O", "srzip"], check=True)
    imported = tmp_path / "i.jsonl"
    assert cli.main(["trace", "import", str(sr), "-o", str(imported), "--port", "spi0_0=spi0.0", "--t0-us", "10"]) == 0
    assert bus_equal(path, imported, 1_000)
    spi = [e for e in read_trace(imported).events if e["kind"] == "spi"]
    assert {e["mode"] for e in spi} == {3} and {e["speed_hz"] for e in spi} == {1_000_000}


@pytest.mark.parametrize(("after_ms", "findings"), [(64.9, 1), (65.01, 0)])
def test_check_judges_an_imported_capture_at_the_65ms_boundary(tmp_path, capsys, after_ms, findings):
    """A capture whose host asks for the range too early (SRF02-TIMING-1: 65 ms) is found."""
    lines = (TRACES / "srf02-serial.jsonl").read_text().splitlines()
    events = [json.loads(x) for x in lines[1:]]
    start = next(e["t_ns"] for e in events if e.get("data") == "0051")
    get = next(i for i, e in enumerate(events) if e.get("data") == "005e")
    shift = start + round(after_ms * 1e6) - events[get]["t_ns"]
    for e in events[get:]:
        e["t_ns"] += shift
    early = tmp_path / "early.jsonl"
    early.write_text("\n".join([lines[0], *map(dumps, events)]) + "\n")
    imported = tmp_path / "capture.jsonl"
    vcd = to_vcd(early, tmp_path)
    assert cli.main(["trace", "import", str(vcd), "-o", str(imported), "--downsample", "100"]) == 0  # 100 ns samples
    capsys.readouterr()
    assert cli.main(["check", str(imported), "--rule", "srf02-serial-wait", "--json"]) == (1 if findings else 0)
    *found, summary = (json.loads(line) for line in capsys.readouterr().out.splitlines())
    assert len(found) == findings and summary["summary"]["findings"] == findings
    assert all(f["rule"] == "srf02-serial-wait" for f in found)


def test_an_address_nack_becomes_a_nak_message():
    def ann(t, text):
        return Annotation(t, t + 1, "i2c-1", "Address/Data", text)

    anns = [ann(10, "Start"), ann(20, "Address write: 61"), ann(30, "NACK"), ann(40, "Stop")]
    anns += [ann(100, "Start"), ann(110, "Address write: 60"), ann(120, "ACK"), ann(130, "Data write: 02")]
    anns += [ann(140, "ACK"), ann(150, "Start repeat"), ann(160, "Address read: 60"), ann(170, "ACK")]
    anns += [ann(180, "Data read: 04"), ann(190, "ACK"), ann(200, "Data read: D2"), ann(210, "NACK"), ann(220, "Stop")]
    events = annotations_to_events(anns, {"i2c-1": Group("i2c", "i2c", {})}, {}, {})
    assert events[0]["msgs"] == [{"addr": 0x61, "op": "w", "nak": True}] and events[0]["ack"] is False
    assert events[1]["msgs"] == [{"addr": 0x60, "op": "w", "data": "02"}, {"addr": 0x60, "op": "r", "data": "04d2"}]
    assert events[1]["ack"] is True and events[1]["t_ns"] == 100


def test_jsontrace_pairs_begin_and_end_per_row():
    text = json.dumps(
        {
            "traceEvents": [
                {"ph": "B", "ts": 2.0, "pid": "uart-1", "tid": "TX", "name": "06"},
                {"ph": "B", "ts": 1.0, "pid": "uart-1", "tid": "RX", "name": "5D"},
                {"ph": "E", "ts": 1.5, "pid": "uart-1", "tid": "RX", "name": "5D"},
                {"ph": "E", "ts": 2.5, "pid": "uart-1", "tid": "TX", "name": "06"},
            ]
        }
    )
    anns = parse_jsontrace(text)
    assert [(a.start_ns, a.end_ns, a.row, a.text) for a in anns] == [(1000, 1500, "RX", "5D"), (2000, 2500, "TX", "06")]


def test_bad_captures_are_one_line_errors(tmp_path, capsys):
    junk = tmp_path / "junk.json"
    junk.write_text("not json")
    assert cli.main(["trace", "import", str(junk), "-o", str(tmp_path / "o.jsonl")]) == 2
    assert "not sigrok-cli jsontrace output" in capsys.readouterr().err
    uart = tmp_path / "uart.json"
    pair = [{"ph": ph, "ts": 1, "pid": "uart-1", "tid": "RX", "name": "00"} for ph in "BE"]
    uart.write_text(json.dumps({"traceEvents": pair}))
    assert cli.main(["trace", "import", str(uart), "-o", str(tmp_path / "o.jsonl")]) == 2
    assert "--port uart-1=srf02" in capsys.readouterr().err
    assert cli.main(["trace", "import", str(tmp_path / "none.sr"), "-o", str(tmp_path / "o.jsonl")]) == 2
    assert "no such capture file" in capsys.readouterr().err


def test_a_cut_session_file_is_named_and_said_to_be_damaged(tmp_path, capsys):
    """A .sr cut short gave 'sigrok-cli failed: Error: unknown input module 'srzip'.', with
    no file name and words that pointed at the tool rather than the file."""
    vcd = to_vcd(TRACES / "srf02-serial.jsonl", tmp_path)
    sr = tmp_path / "capture.sr"
    subprocess.run([SIGROK, "-I", "vcd:downsample=100", "-i", str(vcd), "-o", str(sr), "-O", "srzip"], check=True)
    cut = tmp_path / "cut.sr"
    cut.write_bytes(sr.read_bytes()[: sr.stat().st_size // 2])
    assert cli.main(["trace", "import", str(cut), "-o", str(tmp_path / "o.jsonl")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"{cut}: not a sigrok session sigrok-cli can open (a damaged or cut .sr file)"), err
    assert len(err.splitlines()) == 1 and not (tmp_path / "o.jsonl").exists()


def test_a_host_at_the_wrong_line_settings_is_found_in_the_capture(tmp_path, capsys):
    """A host sending 9600 8E1 to the SRF02 (SRF02-SER-1: 9600 8N2): sigrok's uart decoder at
    the part's settings flags the frames (a 0x00's even-parity bit 0 lands on the first stop
    bit: "Frame error"). The import dropped those annotations, so the capture read as clean
    bytes and `sonarhil check` found nothing; now each is a violation, as the emulated line
    records it, and serial-clean-reception reports it."""
    head, *rest = (TRACES / "srf02-serial.jsonl").read_text().splitlines()
    events = [json.loads(x) for x in rest]
    for e in events:
        if e["kind"] == "line" and "baud" in e:
            e["parity"], e["stop"] = "E", 1
        if e.get("line"):
            e["line"] = "9600 8E1"
    wrong = tmp_path / "wrong.jsonl"
    wrong.write_text("\n".join([head, *map(dumps, events)]) + "\n")
    for trace, bad in ((TRACES / "srf02-serial.jsonl", False), (wrong, True)):
        imported = tmp_path / f"{trace.stem}.imported.jsonl"
        assert cli.main(["trace", "import", str(to_vcd(trace, tmp_path)), "-o", str(imported)]) == 0
        violations = [e for e in read_trace(imported).events if e["kind"] == "violation"]
        assert bool(violations) == bad
        capsys.readouterr()
        assert cli.main(["check", str(imported), "--rule", "serial-clean-reception", "--json"]) == int(bad)
    first = violations[0]
    assert (first["dir"], first["rx"], first["errors"]) == ("host>dev", "00", ["framing"])
    assert abs(first["t_ns"] - (events[2]["t_ns"] + 9 * 104_167)) < 2_000  # the 0x00's first stop bit


def test_a_break_is_a_line_break_not_a_byte(tmp_path):
    """sigrok decodes a break as a 0x00 with a frame error plus "Break condition"; the trace
    says what the emulated line says: a break ``line`` event and its violation, no 0x00."""
    head = dumps({"format": "sonarhil-trace", "version": 1, "rig": {}, "seed": 0})
    events = [
        {"t_ns": 1_000_000, "port": "srf02", "kind": "line", "why": "break", "duration_ns": 5_000_000},
        {"t_ns": 7_000_000, "port": "srf02", "kind": "serial", "dir": "host>dev", "data": "005d"},
    ]
    trace = tmp_path / "brk.jsonl"
    trace.write_text("\n".join([head, *map(dumps, events)]) + "\n")
    imported = tmp_path / "i.jsonl"
    assert cli.main(["trace", "import", str(to_vcd(trace, tmp_path)), "-o", str(imported)]) == 0
    got = [(e["kind"], e.get("why"), e.get("data"), e.get("duration_ns")) for e in read_trace(imported).events]
    assert got[1:] == [
        ("line", "break", None, 5_000_000),
        ("violation", "break (line low longer than a frame)", None, None),
        ("serial", None, "005d", None),
    ]
