"""The world under exec/serve/conform (TimedTour, world_sources) and `sonarhil conform` as a
user runs it: a correct program passes, a buggy one is found with evidence, the machine
reports are well formed, bad options and the program's own failures are reported."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from xml.etree import ElementTree as ET

from emulators.buses.i2c import I2CMsg
from emulators.clock import VirtualClock
from emulators.ports.spidev import VirtualSpiDev
from emulators.rig import build_rig
from emulators.session import TimedTour, world_sources
from emulators.trace import Trace
from emulators.world.scenario import load_scenario
from emulators.world.world import World
from protocol import adns3080 as adns
from protocol import tic
from protocol.trace import read_trace

MS = 1_000_000
S = 1_000_000_000
SONARHIL = [sys.executable, "-m", "sonarhil"]


def virtual_world(dwell_ns=S):
    scenario = load_scenario("paper-fig3")
    world, clock, trace = World.from_scenario(scenario, 0), VirtualClock(), Trace(keep=True)
    rig = build_rig(clock, trace, sources=world_sources(world))
    tour = TimedTour(world, clock, trace, dwell_ns=dwell_ns).start(0)
    return scenario, world, clock, trace, rig, tour


def test_the_timed_tour_visits_every_stop_and_writes_its_truth():
    scenario, world, clock, trace, _rig, _tour = virtual_world()
    clock.advance_to(60 * S)
    truth = [e for e in trace.events if e["kind"] == "truth" and e["port"] in ("world", "drive")]
    stops = [e for e in truth if e["port"] == "world"]
    assert [e["stop"] for e in stops] == list(range(len(scenario.stops)))
    for e, pose in zip(stops, scenario.stop_poses(), strict=True):
        assert e["pose"] == [round(v, 3) for v in pose]
    moves = [e for e in truth if e["port"] == "drive"]
    assert [e["move"] for e in moves] == [0, 1]
    # each departure is dwell_ns after the arrival before it, and arrives when the stop's truth says
    assert [m["t_ns"] - s["t_ns"] for m, s in zip(moves, stops, strict=False)] == [S, S]
    assert [m["arrive_ns"] for m in moves] == [s["t_ns"] for s in stops[1:]]
    assert world.arrival_ns == [s["t_ns"] for s in stops]


def test_the_devices_sense_the_moving_world():
    """While the robot drives, the ADNS-3080 counts (and overflows when polled too slowly,
    ADNS-MOT-1); the compass turns with it; the SRF02 pings the walls along the Tic's shaft and
    says in its truth when the shaft moved (the still-while-ranging rule's evidence)."""
    _scenario, world, clock, trace, rig, _tour = virtual_world()
    spi = VirtualSpiDev(rig.spi_devices["adns3080"], clock, trace, port="spi0.0")
    spi.open(0, 0)
    spi.mode, spi.max_speed_hz = 3, 1_000_000

    def motion():
        """Motion, then Delta_X and Delta_Y (ADNS-MOT-3), each address then tSRAD then data."""
        out = []
        for reg in (adns.MOTION, adns.DELTA_X, adns.DELTA_Y):
            spi.xfer2([reg])
            clock.advance_to(clock.now_ns() + adns.t_srad_ns(reg))
            out.append(spi.xfer2([0])[0])
            clock.advance_to(clock.now_ns() + adns.T_SRR_NS)
        return out[0]

    clock.advance_to(500 * MS)
    motion()
    clock.advance_to(900 * MS)
    assert not motion() & adns.MOTION_OVF  # standing still
    clock.advance_to(3 * S)  # driving since 1 s (20 cm/s, 400 cpi: ~3150 counts a second)
    motion()
    clock.advance_to(3 * S + 200 * MS)
    assert motion() & adns.MOTION_OVF  # 200 ms of counts do not fit 8 bits

    def word():  # CMPS03-REG-3: registers 2-3, tenths of a degree
        res = rig.i2c_bus.transfer(clock.now_ns(), [_w(0x60, b"\x02"), I2CMsg(0x60, read=True, length=2)])
        return int.from_bytes(res[-1], "big")

    first = word()  # driving east at 3.2 s: heading 0, north at 90: bearing 90
    clock.advance_to(40 * S)  # at the last stop, heading 50 (north at 90: bearing 40)
    assert abs(world.bearing_for_heading(world.true_pose(clock.now_ns()).heading_deg) - 40.0) < 1e-6
    assert abs(first - 900) <= 30 and abs(word() - 400) <= 30

    bus = rig.i2c_bus
    t = clock.now_ns()
    for cmd in (tic.encode_i2c(tic.EXIT_SAFE_START), tic.encode_i2c(tic.ENERGIZE)):
        bus.transfer(t, [_w(14, cmd)])
    bus.transfer(t, [_w(14, tic.encode_i2c(tic.SET_TARGET_POSITION, 400))])
    ep = rig.serial_endpoints["srf02"]
    for k in range(10):  # ranging every 80 ms while the shaft turns (it steps in 0.45° microsteps)
        clock.advance_to(t + (100 + 80 * k) * MS)
        ep.host_write(bytes([0, 0x54]))
    clock.advance_to(clock.now_ns() + 100 * MS)
    pings = [e for e in trace.events if e["kind"] == "truth" and "shaft_moving" in e and e["t_ns"] > t]
    assert len(pings) == 10 and any(p["shaft_moving"] for p in pings)
    assert len({p["shaft_deg"] for p in pings}) > 5 and len(ep.take_host_rx()) == 20


def _w(addr, data):
    return I2CMsg(addr, data=bytes(data))


# ---------------------------------------------------------------- sonarhil conform

DUT = textwrap.dedent("""
    import json, sys, time, serial
    mode = sys.argv[2]
    p = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
    for i in range(3):
        p.write(bytes([0, 0x51]))
        time.sleep(0.07 if mode != "early" else 0.03)
        p.write(bytes([0, 0x5E]))
        r = p.read(2)
        if len(r) == 2:
            v = r[0] << 8 | r[1] if mode != "swapped" else r[1] << 8 | r[0]
            print(json.dumps({"device": "srf02", "value": v, "unit": "cm"}))
        time.sleep(0.05)
    print("not a reading")
    sys.exit(3 if mode == "fails" else 0)
""")


def conform(tmp_path, mode, *options):
    dut = tmp_path / "dut.py"
    dut.write_text(DUT)
    out_json, out_xml = tmp_path / "out.jsonl", tmp_path / "out.xml"
    cmd = [*SONARHIL, "conform", "--json", str(out_json), "--junit", str(out_xml), *options]
    proc = subprocess.run(
        [*cmd, "--", sys.executable, str(dut), "{srf02_tty}", mode], capture_output=True, text=True, timeout=120
    )
    lines = [json.loads(x) for x in out_json.read_text().splitlines()] if out_json.exists() else []
    junit = ET.parse(out_xml).getroot() if out_xml.exists() else None
    return proc, lines, junit


def test_a_correct_program_passes_in_the_moving_scene(tmp_path):
    trace = tmp_path / "t.jsonl"
    proc, lines, junit = conform(tmp_path, "ok", "--trace", str(trace))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "PASS" in proc.stdout and "scenario paper-fig3" in proc.stdout and "not a reading" in proc.stdout
    (summary,) = lines
    s = summary["summary"]
    assert s["findings"] == 0 and s["readings"] == 3 and s["program"]["status"] == 0 and not s["failed"]
    assert junit.get("failures") == "0" and int(junit.get("tests")) == s["rules"] + 1
    events = read_trace(trace).events
    assert any(e["kind"] == "truth" and e["port"] == "world" and e.get("stop") == 0 for e in events)
    assert any(e["kind"] == "truth" and "shaft_moving" in e for e in events)  # the world's pings


def test_a_program_printing_swapped_bytes_is_found_with_evidence(tmp_path):
    proc, lines, junit = conform(tmp_path, "swapped", "--target-cm", "100")
    assert proc.returncode == 1
    findings, summary = lines[:-1], lines[-1]["summary"]
    assert summary["by_rule"] == {"readings-match-device": 3} and summary["scenario"] is None
    f = findings[0]
    assert f["rule"] == "readings-match-device" and f["severity"] == "error" and f["fact"] == "SRF02-RES-1"
    assert "bytes swapped" in f["message"] and f["evidence"]["line"].startswith('{"device": "srf02"')
    assert "ERROR readings-match-device: 3 findings" in proc.stdout and "how to fix:" in proc.stdout
    (case,) = [c for c in junit.iter("testcase") if c.get("name") == "readings-match-device"]
    assert case.find("failure") is not None


def test_a_program_that_reads_too_early_is_found_by_the_wire_rules(tmp_path):
    """docs/devices/srf02.md SRF02-TIMING-2: the get-range 30 ms after the command."""
    proc, lines, _ = conform(tmp_path, "early", "--target-cm", "100")
    assert proc.returncode == 1
    rules = {f["rule"] for f in lines[:-1]}
    assert any("srf02" in r for r in rules), rules
    assert all(f["port"] == "srf02" for f in lines[:-1])


def test_the_programs_own_failure_is_reported_and_fails_the_run(tmp_path):
    proc, lines, junit = conform(tmp_path, "fails", "--target-cm", "100")
    assert proc.returncode == 1 and "PROGRAM exited with status 3" in proc.stdout
    assert lines[-1]["summary"]["findings"] == 0 and lines[-1]["summary"]["program"]["status"] == 3
    (case,) = [c for c in junit.iter("testcase") if c.get("name") == "program exit"]
    assert "exit status 3" in case.find("failure").get("message")


def test_bad_options_are_one_line_and_exit_2(tmp_path):
    proc = subprocess.run(
        [*SONARHIL, "conform", "--target-cm", "50", "--scenario", "arena", "--", "true"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "exclude each other" in proc.stderr and len(proc.stderr.splitlines()) == 1
    proc = subprocess.run([*SONARHIL, "conform", "--scenario", "nowhere"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    proc = subprocess.run(
        [*SONARHIL, "conform", "--", "no-such-program-xyz"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "command not found" in proc.stderr


def test_a_program_over_its_timeout_is_killed_and_fails(tmp_path):
    out = tmp_path / "o.jsonl"
    proc = subprocess.run(
        [*SONARHIL, "conform", "--timeout", "1", "--target-cm", "100", "--json", str(out), "--", "sleep", "30"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1 and "killed after the timeout" in proc.stdout
    summary = json.loads(out.read_text().splitlines()[-1])["summary"]
    assert summary["program"]["timed_out"] is True and summary["wall_s"] < 10


def test_serve_with_a_scenario_tours_it_and_records_the_truth(tmp_path):
    import signal

    trace = tmp_path / "serve.jsonl"
    proc = subprocess.Popen(
        [*SONARHIL, "serve", "--scenario", "paper-fig3", "--trace", str(trace)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        for line in proc.stdout:
            if json.loads(line).get("ready"):
                break
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    parsed = read_trace(trace)
    assert parsed.header["rig"]["world"] == {"scenario": "paper-fig3", "tour": "timer", "dwell_ns": 2 * S}
    assert [e["stop"] for e in parsed.events if e["kind"] == "truth" and e["port"] == "world"] == [0]


def test_fail_on_counts_severities_and_the_junit_report_follows_it(tmp_path):
    """--fail-on error: a warning alone passes (it is the rule's system-out in JUnit);
    --fail-on warning: it fails; a finding without a severity counts as an error."""
    from sonarhil import conform as c

    class Old:  # a finding from before rules had severities
        def as_dict(self):
            return {"rule": "srf02-serial-wait", "t_ns": 5, "port": "srf02", "message": "early"}

    warning = {"rule": "readings-match-device", "severity": "warning", "message": "w", "t_ns": 1, "port": "stdout"}
    warning |= {"fact": "", "evidence": {}}
    v = c.Verdict(["p"], 0, False, 1.0, 10, None, None, findings=[warning])
    assert not v.failed and v.summary()["by_severity"] == {"error": 0, "warning": 1, "info": 0}
    c.write_junit(v, str(tmp_path / "a.xml"))
    root = ET.parse(tmp_path / "a.xml").getroot()
    (case,) = [x for x in root.iter("testcase") if x.get("name") == "readings-match-device"]
    assert root.get("failures") == "0" and case.find("system-out").text.endswith("[warning] w")
    v.fail_on = "warning"
    assert v.failed
    c.write_junit(v, str(tmp_path / "b.xml"))
    assert ET.parse(tmp_path / "b.xml").getroot().get("failures") == "1"
    old = c.normalise(Old())
    assert old["severity"] == "error" and old["fact"] == "" and old["evidence"] == {}
    v = c.Verdict(["p"], 0, False, 1.0, 10, None, None, findings=[old])
    assert v.failed
    c.write_json(v, str(tmp_path / "o.jsonl"))
    rows = [json.loads(x) for x in (tmp_path / "o.jsonl").read_text().splitlines()]
    assert rows[0]["rule"] == "srf02-serial-wait" and rows[-1]["summary"]["failed"] is True


SWEEPER = textwrap.dedent("""
    import os, sys, time
    tic = os.open(sys.argv[2], os.O_RDWR | os.O_NOCTTY)
    os.write(tic, bytes.fromhex(sys.argv[3]))  # exit safe start, energize, fast, target
    time.sleep(0.2)  # the shaft is turning now
    import serial
    p = serial.Serial(sys.argv[1], 9600, stopbits=2, timeout=0.5)
    for _ in range(3):
        p.write(bytes([0, 0x54]))  # ranging with send-back, while the shaft turns
        print(p.read(2).hex(), flush=True)
""")


def test_ranging_while_the_program_turns_the_shaft_is_found_from_the_worlds_truth(tmp_path):
    """The Tic's shaft is the program's (serial commands on {tic_tty}); the world's ping truth
    says it moved (the still-while-ranging rules; docs/devices/srf02.md SRF02-GEN-1)."""
    dut = tmp_path / "sweeper.py"
    dut.write_text(SWEEPER)
    cmds = b"".join(
        (
            tic.encode_compact(tic.EXIT_SAFE_START),
            tic.encode_compact(tic.ENERGIZE),
            tic.encode_compact(tic.SET_MAX_ACCEL, 4_000_000),
            tic.encode_compact(tic.SET_MAX_SPEED, 20_000_000),
            tic.encode_compact(tic.SET_TARGET_POSITION, 100_000),
        )
    )
    out = tmp_path / "o.jsonl"
    proc = subprocess.run(
        [*SONARHIL, "conform", "--json", str(out), "--", sys.executable, str(dut), "{srf02_tty}", "{tic_tty}"]
        + [cmds.hex()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    rules = [json.loads(x).get("rule") for x in out.read_text().splitlines()]
    assert any(r and "still-while-ranging" in r for r in rules), rules
