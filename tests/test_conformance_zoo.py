"""The bug zoo: small host programs written as hobbyists write them for the real parts, each
with one deliberate bug, run against the emulators exactly as a user runs theirs
(`sonarhil exec --trace T -- PROG`, the shim serving /dev/i2c-N and spidev, ptys for serial)
and then checked with every rule. Each must be caught by the rule meant for it; the reference
programs (one or more per device, including pyserial open-then-set and an 8N1 reader) must
give no finding at all.

Each program's first line says what it expects: ``zoo: expect=RULE [bench=NAME] [world=SCENARIO]``
(``none`` for a reference); ``bench=NAME`` runs it with tests/zoo/bench_NAME.toml, ``world=`` in
that scenario's moving world (``exec --scenario``: the robot drives, the Tic turns the sonar). Programs get the same
arguments: the SRF02 pty, the Tic pty, the I2C device node, the SPI device node. They run in
parallel (WORKERS at a time, longest first) so the whole zoo stays within its time budget.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conformance.rules import RULES, Finding, check_trace
from emulators.ports.shim_server import build_library
from protocol.trace import read_trace

ZOO = Path(__file__).parent / "zoo"
TAG = re.compile(
    r"zoo: expect=(?P<expect>[a-z0-9-]+)(?: bench=(?P<bench>[a-z0-9_]+))?(?: world=(?P<world>[a-z0-9-]+))?"
)
PROGRAM_TIMEOUT_S = 60
WORKERS = 8  # the programs mostly wait (sleeps, 9600 baud, the 65 ms ranging): more than the cores
LONGEST = (
    "z31_adns_overflow_in_a_moving_world.py",
    "z15_tic_timeout.py",
    "z17_sweep_cumulative.py",
    "ref_tic_sweep.py",
)


@dataclass
class Program:
    path: Path
    expect: str
    bench: str | None
    world: str | None = None
    findings: list[Finding] = field(default_factory=list)
    output: str = ""
    status: int | None = None
    torn: bool = False

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def reference(self) -> bool:
        return self.expect == "none"


def programs() -> list[Program]:
    out = []
    for path in sorted(ZOO.iterdir()):
        if path.suffix not in (".py", ".c"):
            continue
        match = TAG.search(path.read_text(encoding="utf-8").splitlines()[0])
        assert match, f"{path.name}: the first line must be a 'zoo: expect=RULE' tag"
        out.append(Program(path, match["expect"], match["bench"], match["world"]))
    return out


def _command(prog: Program, build: Path) -> list[str]:
    if prog.path.suffix == ".py":
        return [sys.executable, str(prog.path)]
    exe = build / prog.path.stem
    gcc = shutil.which("gcc")
    assert gcc, "gcc is needed (.ci/run installs it)"
    subprocess.run([gcc, "-O1", "-Wall", "-o", str(exe), str(prog.path)], check=True, timeout=60)
    return [str(exe)]


def run_one(prog: Program, build: Path) -> Program:
    trace = build / f"{prog.path.stem}.jsonl"
    cmd = [sys.executable, "-m", "sonarhil", "exec", "--trace", str(trace)]
    if prog.bench:
        cmd += ["--bench", str(ZOO / f"bench_{prog.bench}.toml")]
    if prog.world:
        cmd += ["--scenario", prog.world]  # a moving world: the shaft turns the sonar, the floor moves
    cmd += ["--", *_command(prog, build), "{srf02_tty}", "{tic_tty}", "{i2c_dev}", "{spi_dev}"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("SONARHIL_")}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=PROGRAM_TIMEOUT_S, env=env)
    prog.status, prog.output = proc.returncode, proc.stdout + proc.stderr
    recorded = read_trace(trace)
    prog.torn = recorded.torn_tail
    prog.findings = check_trace(recorded.events, header=recorded.header)
    return prog


@pytest.fixture(scope="module")
def zoo(tmp_path_factory) -> dict[str, Program]:
    build_library()  # the shim every program runs under
    build = tmp_path_factory.mktemp("zoo")
    progs = sorted(programs(), key=lambda p: p.name not in LONGEST)  # the longest start first
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        done = list(pool.map(lambda p: run_one(p, build), progs))
    return {p.name: p for p in done}


ALL = programs()


def _explain(prog: Program) -> str:
    lines = [f"{f.rule} [{f.severity}] {f.t_ns / 1e6:.3f} ms {f.port}: {f.message}" for f in prog.findings]
    return f"{prog.name} (exit {prog.status}):\n" + "\n".join(lines) + "\n--- output:\n" + prog.output[-1500:]


@pytest.mark.parametrize("name", [p.name for p in ALL if not p.reference])
def test_each_buggy_program_is_caught_by_its_rule(zoo, name):
    prog = zoo[name]
    assert prog.expect in RULES, f"{name}: expects an unknown rule {prog.expect}"
    assert prog.expect in {f.rule for f in prog.findings}, _explain(prog)
    assert not prog.torn


@pytest.mark.parametrize("name", [p.name for p in ALL if p.reference])
def test_each_reference_program_has_no_finding(zoo, name):
    prog = zoo[name]
    assert prog.status == 0, _explain(prog)
    assert prog.findings == [], _explain(prog)


def test_the_zoo_covers_every_rule_and_every_device(zoo, capsys):
    buggy = [p for p in zoo.values() if not p.reference]
    refs = [p for p in zoo.values() if p.reference]
    caught = [p for p in buggy if p.expect in {f.rule for f in p.findings}]
    false_positives = sum(len(p.findings) for p in refs)
    with capsys.disabled():
        print(
            f"\nzoo: {len(caught)}/{len(buggy)} buggy programs caught by their rule; "
            f"{len(refs)} references, {false_positives} findings on them"
        )
    assert len(buggy) >= 20 and len(refs) >= 6
    assert {p.path.suffix for p in buggy} == {".py", ".c"}
    # the bare stepper's rule judges firmware traces: its buggy programs are the firmware
    # variants of tests/test_firmware.py (a wrong phase order, stepping faster than pull-in)
    host_rules = set(RULES) - {"stepper-phase-sequence"}
    assert host_rules <= {p.expect for p in buggy}, host_rules - {p.expect for p in buggy}
    # a reference per device: the serial and I2C SRF02, the Tic on serial and I2C, the compass, the mouse
    text = " ".join(p.path.read_text() for p in refs)
    for needle in ("0x5E", "I2C_SLAVE, 0x70", "0xA1, 0x22", ".addr = 14", "0x60", "spi.mode = 3"):
        assert needle in text, needle
