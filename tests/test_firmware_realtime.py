"""Real-time mode (docs/firmware.md "Real time"): the firmware under s51 with UART0 on the SRF02
pty of `sonarhil serve`, paced to the wall clock (emulators/cosim/realtime.py), sweeps once
(`sonar_auto.ihx`: no base station on RXD) against the served SRF02's fixed target.

What it asserts is what real time can promise here: s51 runs under the shim (serve's env), so
its writes reach the SRF02 at the time of the call and no command arrives while it ranges; the
report arrives whole and every range the firmware got is the fixed target (100 cm, within the
SRF02's 1 cm resolution and the served model's noise); a position whose reply came after the
firmware's 20 ms reply timeout (serve's reply thread late on a loaded machine) reports 0 (no
echo), so zeros are allowed, not all 12.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import termios
import tty as ttymod
from pathlib import Path

from emulators.cosim.realtime import run_realtime
from protocol.robot_link import BOOT, REPORT_LEN, decode_report
from protocol.trace import read_trace

ROOT = Path(__file__).resolve().parents[1]


def _line_8n2(path: str) -> None:
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        ttymod.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[2] = (attrs[2] & ~(termios.CSIZE | termios.PARENB)) | termios.CS8 | termios.CSTOPB
        attrs[4] = attrs[5] = termios.B9600
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    finally:
        os.close(fd)


def test_the_firmware_in_real_time_on_the_served_srf02_reports_the_fixed_target(tmp_path, monkeypatch):
    missing = [tool for tool in ("sdcc", "s51") if shutil.which(tool) is None]
    assert not missing, f"{', '.join(missing)} not installed: apt-get install sdcc sdcc-ucsim (see .ci/run)"
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware")], check=True, capture_output=True)
    serve = subprocess.Popen(
        [sys.executable, "-m", "sonarhil", "serve", "--trace", str(tmp_path / "serve.jsonl")],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert serve.stdout is not None
        path, env = None, {}
        for line in serve.stdout:
            doc = json.loads(line)
            if doc.get("device") == "srf02" and doc.get("bus") == "serial":
                path, env = doc["path"], doc["env"]
            if doc.get("ready"):
                break
        assert path is not None and "LD_PRELOAD" in env
        _line_8n2(path)
        # s51 under the shim (serve's env for the pty): its write()s reach the SRF02 at the time
        # of the call. Written into the pty, they were stamped when serve's bridge thread read
        # them, and under 2-core load that thread ran late by up to 70 ms: the firmware's 70 ms
        # wait reached the SRF02 as 0-40 ms, the get-range was ignored while ranging
        # (SRF02-TIMING-2) and a sweep reported no range at all (docs/serial.md
        # "Host-stamped writes"). Ucsim starts s51 with this process's environment.
        with monkeypatch.context() as patch:
            for key, value in env.items():
                patch.setenv(key, value)
            run = run_realtime(str(ROOT / "firmware/build/sonar_auto.ihx"), path, 4.0, link_bytes=1 + REPORT_LEN)
    finally:
        serve.send_signal(signal.SIGINT)
        serve.wait(timeout=10)
    # the firmware's 70 ms wait (SRF02-TIMING-1) reached the SRF02 whole: no command while ranging
    served = read_trace(tmp_path / "serve.jsonl").events
    assert not [e for e in served if e["kind"] == "ignored" and e["port"] == "srf02"]
    assert run.link[:1] == BOOT and len(run.link) == 1 + REPORT_LEN, run
    report = decode_report(run.link[1:])
    got = [r for r in report.ranges_cm if r]
    assert got, f"no position got a reply in time: {report} ({run.stalls} stalls, {run.late_s:.2f} s behind)"
    assert all(abs(r - 100) <= 2 for r in got), report
    assert 2.2 < run.simulated_s < 3.5 and run.wall_s >= run.simulated_s * 0.95
