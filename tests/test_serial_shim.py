"""Serial line settings through the LD_PRELOAD shim: a pty hides CSIZE and PARENB from the
bridge (Linux pty_set_termios forces CS8, clears PARENB), the shim reports what the program
asked tcsetattr / TCSETS* for, so a 7E1 host gets what a real 9600 8N2 UART would give it.

Expected values come from the SRF02 notes (time of flight at 343.2 m/s, cm = us // 58) and
the UART notes (a 7E1 frame is 10 bits, the device samples 11: framing errors, wrong bytes).
"""

from __future__ import annotations

import errno
import os
import socket
import struct
import subprocess
import sys
import textwrap
import time

from protocol.trace import read_trace
from shim_support import PTY_TARGET_CM, pty_served, shim_lib

__all__ = ["pty_served", "shim_lib"]  # fixtures

TARGET_CM = PTY_TARGET_CM
SONARHIL = [sys.executable, "-m", "sonarhil"]

# plain pyserial: ranging command 0x51 (real ranging, cm), 70 ms, get range 0x5E, 2 bytes back
CLIENT = textwrap.dedent("""
    import serial, sys, time
    path, baud, bits, parity, stop = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
    wait_s = float(sys.argv[6]) if len(sys.argv) > 6 else 0.07
    p = serial.Serial(path, baudrate=baud, bytesize=bits, parity=parity, stopbits=stop, timeout=0.5)
    p.write(bytes([0x00, 0x51])); time.sleep(wait_s); p.write(bytes([0x00, 0x5E]))
    print(p.read(2).hex())
    p.close()
""")

# the same with a bare ioctl(TCSETS2) and a custom-speed (BOTHER) baud, as some C programs do
IOCTL_CLIENT = textwrap.dedent("""
    import fcntl, os, struct, sys, termios, time
    path, cflag_bits = sys.argv[1], int(sys.argv[2])
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    TCGETS2, TCSETS2, BOTHER = 0x802C542A, 0x402C542B, 0o10000
    buf = bytearray(fcntl.ioctl(fd, TCGETS2, bytes(44)))
    iflag, oflag, cflag, lflag = struct.unpack_from("4I", buf, 0)
    cflag = (cflag & ~(termios.CBAUD | termios.CSIZE | termios.PARENB | termios.PARODD | termios.CSTOPB)) \\
        | BOTHER | cflag_bits
    struct.pack_into("4I", buf, 0, iflag, oflag, cflag, lflag)
    struct.pack_into("2I", buf, 36, 9600, 9600)
    print(fcntl.ioctl(fd, TCSETS2, bytes(buf)) == bytes(buf), flush=True)
    os.write(fd, bytes([0x00, 0x5D]))  # software version
    time.sleep(0.1)
    os.close(fd)
""")


def expected_cm(target_cm: float) -> int:
    us = 2 * target_cm / 100 / 343.2 * 1e6
    return int(us // 58)


def reply_value(stdout: str) -> int | None:
    reply = bytes.fromhex(stdout.strip().splitlines()[-1]) if stdout.strip() else b""
    return (reply[0] << 8 | reply[1]) if len(reply) == 2 else None


def correct(value: int | None) -> bool:
    return value is not None and abs(value - expected_cm(TARGET_CM)) <= 1


def lines(events, source=None):
    return [
        e
        for e in events
        if e["kind"] == "line" and e["port"] == "srf02" and (source is None or e.get("source") == source)
    ]


# --- sonarhil exec: the user's way in ---------------------------------------------------------


def exec_client(tmp_path, bits: int, parity: str, stop: int):
    trace = tmp_path / f"t{bits}{parity}{stop}.jsonl"
    proc = subprocess.run(
        [
            *SONARHIL,
            "exec",
            "--trace",
            str(trace),
            "--target-cm",
            str(TARGET_CM),
            "--",
            sys.executable,
            "-c",
            CLIENT,
            "{srf02_tty}",
            "9600",
            str(bits),
            parity,
            str(stop),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    return reply_value(proc.stdout), read_trace(trace).events


def test_exec_7e1_gets_no_valid_range_and_the_trace_shows_the_shim_line_and_violations(shim_lib, tmp_path):
    value, events = exec_client(tmp_path, 7, "E", 1)
    assert not correct(value)
    shim = lines(events, "shim")
    assert any((e["baud"], e["bits"], e["parity"], e["stop"]) == (9600, 7, "E", 1) for e in shim)
    # the 7E1 settings were in force before the first host byte went on the wire
    first_tx = next(e for e in events if e["kind"] == "serial" and e["dir"] == "host>dev")
    assert first_tx["line"] == "9600 7E1"
    bad = [e for e in events if e["kind"] == "violation" and e["port"] == "srf02"]
    assert any(e.get("dir") == "host>dev" for e in bad)
    assert any("7E1" in e.get("why", "") for e in bad)


def test_exec_9600_8n2_gets_the_correct_range_with_the_shim_source(shim_lib, tmp_path):
    value, events = exec_client(tmp_path, 8, "N", 2)
    assert correct(value), value
    assert any((e["bits"], e["parity"], e["stop"]) == (8, "N", 2) for e in lines(events, "shim"))
    assert not [e for e in events if e["kind"] == "violation"]


# --- the bridge and the shim server in process --------------------------------------------------


def run(env, *argv, timeout=20):
    proc = subprocess.run(list(argv), env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_client_env_names_the_served_ptys(pty_served):
    bridge, server, _ = pty_served
    env = server.client_env({})
    assert env["SONARHIL_SERIAL_DEVICES"] == bridge.path
    assert env["LD_PRELOAD"].endswith("libsonarhil_preload.so")


def test_a_bare_tcsets2_ioctl_with_a_custom_speed_is_reported(pty_served):
    import termios

    bridge, server, trace = pty_served
    out = run(
        server.client_env(),
        sys.executable,
        "-c",
        IOCTL_CLIENT,
        bridge.path,
        str(termios.CS7 | termios.PARENB | termios.PARODD),
    )
    assert out.strip() == "True"  # the kernel still got (and answered) the call
    shim = lines(trace.events, "shim")
    assert any((e["baud"], e["bits"], e["parity"], e["stop"]) == (9600, 7, "O", 1) for e in shim)
    assert any(e["kind"] == "violation" and e.get("dir") == "host>dev" for e in trace.events)


def test_closing_the_port_releases_the_report_for_a_later_program_without_the_shim(pty_served):
    bridge, server, trace = pty_served
    env = server.client_env()
    run(env, sys.executable, "-c", CLIENT, bridge.path, "9600", "7", "E", "1")
    assert bridge.host_source == "termios"  # released on close
    seen = lines(trace.events)
    assert [e.get("source") for e in seen[-2:]] == ["shim", "termios"]
    assert (seen[-1]["bits"], seen[-1]["parity"], seen[-1]["stop"]) == (8, "N", 1)
    n = len(trace.events)
    # 8N1 looks exactly like 7E1 to the kernel: only the release tells the two apart
    plain = {k: v for k, v in os.environ.items() if not k.startswith("SONARHIL_") and k != "LD_PRELOAD"}
    run(plain, sys.executable, "-c", CLIENT, bridge.path, "9600", "8", "N", "1")
    assert all(e.get("source") == "termios" for e in lines(trace.events[n:]))
    tx = [e for e in trace.events[n:] if e["kind"] == "serial" and e["dir"] == "host>dev"]
    assert tx and all(e["line"] == "9600 8N1" for e in tx)


def test_without_a_server_the_shim_changes_nothing_and_never_waits(pty_served, tmp_path):
    bridge, server, trace = pty_served
    env = server.client_env()
    env["SONARHIL_SOCKET"] = str(tmp_path / "nobody.sock")
    t0 = time.monotonic()
    # no server, so no stamped writes: the bridge times each byte when its thread reads it, which
    # under load can bring a 70 ms wait under the 65 ms ranging window; wait 0.5 s (docs/serial.md)
    out = run(env, sys.executable, "-c", CLIENT, bridge.path, "9600", "8", "N", "2", "0.5")
    assert time.monotonic() - t0 < 10
    assert correct(reply_value(out))
    out = run(env, sys.executable, "-c", CLIENT, bridge.path, "9600", "7", "E", "1")
    # as before the shim: the bridge sees 8N1 through termios
    assert not lines(trace.events, "shim")
    assert any(
        (e["bits"], e["parity"], e["stop"], e.get("source")) == (8, "N", 1, "termios") for e in lines(trace.events)
    )


def test_line_requests_on_the_wire(pty_served):
    """LINE for an unserved path is ENOENT; an unknown version is EPROTONOSUPPORT; a v1 request
    is answered in version 1 (old shims keep working)."""
    bridge, server, _ = pty_served
    head = struct.Struct("<2sBBII")
    rep = struct.Struct("<2sBBIiI")

    def ask(version, op, payload):
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(5)
            s.connect(server.socket_path)
            s.sendall(head.pack(b"SH", version, op, 7, len(payload)) + payload)
            data = b""
            while len(data) < rep.size:
                chunk = s.recv(rep.size - len(data))
                assert chunk
                data += chunk
            return rep.unpack(data)

    me = os.getpid()  # the server takes reports only for the connecting process's pid
    line = struct.pack("<IIIIIBBH", me, 0o4275, 9600, 9600, 0, 1, 0, 0)
    assert ask(2, 0x05, line + b"/dev/pts/999")[4] == errno.ENOENT
    assert ask(3, 0x05, line + b"/dev/pts/999")[4] == errno.ENOENT
    assert ask(5, 0x05, line + bridge.path.encode())[4] == errno.EPROTONOSUPPORT
    magic, version, op, seq, status, _ = ask(1, 0x01, bytes([1, 0, 0, 0]) + struct.pack("<I", 1) + b"/dev/i2c-9")
    assert (magic, version, op, seq, status) == (b"SH", 1, 0x81, 7, errno.ENOENT)
    assert ask(2, 0x06, struct.pack("<I", me) + bridge.path.encode())[4] == 0
    assert ask(3, 0x06, struct.pack("<I", me) + bridge.path.encode())[4] == 0


def test_serve_serial_lines_carry_the_shim_env_and_7e1_with_it_fails(shim_lib, tmp_path):
    import json
    import signal

    trace = tmp_path / "serve.jsonl"
    proc = subprocess.Popen(
        [*SONARHIL, "serve", "--target-cm", str(TARGET_CM), "--trace", str(trace)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        descs = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            descs.append(json.loads(line))
            if descs[-1] == {"ready": True}:
                break
        srf = next(d for d in descs if d.get("device") == "srf02" and d.get("bus") == "serial")
        assert srf["path"] in srf["env"]["SONARHIL_SERIAL_DEVICES"].split(":")
        env = dict(os.environ, **srf["env"])
        assert not correct(reply_value(run(env, sys.executable, "-c", CLIENT, srf["path"], "9600", "7", "E", "1")))
        assert correct(reply_value(run(env, sys.executable, "-c", CLIENT, srf["path"], "9600", "8", "N", "2")))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
    shim = lines(read_trace(trace).events, "shim")
    assert any((e["bits"], e["parity"], e["stop"]) == (7, "E", 1) for e in shim)
