"""The s51 simulator (ucsim 0.6.4, Debian's sdcc-ucsim) as a process with a command console.

The console is s51's own (``-c -``: stdin/stdout pipes, made interactive so every answer
ends with a NUL prompt, ``-P``). Not the TCP console (``-Z PORT``): ucsim binds it to
0.0.0.0, every network listener of this project binds 127.0.0.1. Port pins are recorded by
ucsim's VCD dumper (exact simulated times, no stop); UART input comes from a FIFO (``-S in=``).

Facts of this ucsim (its source, sim/ucsim in SDCC 4.2.0, and measured: docs/firmware.md):
``step N`` counts instructions (``step N clk`` does not stop); an event breakpoint (``break
sfr w 0x99``) stops a step after the writing instruction; console input that arrives while
a step runs stops it ("User stopped"), so a step is sent alone. While stopped, s51's main
loop sleeps 100 ms whenever no console has input (``loop_delay``), so each exchange cost
~100 ms of wall time: s51 runs with `emulators.cosim.wake`'s preload library, which turns
that sleep into a wait for console input, and an exchange costs well under a millisecond.
Otherwise the UART's receiver reads its input FIFO only in that idle loop or every 10^6
loop turns while running (``cperiod``), whose phase depends on the host's timing; with
``uart0_check_often`` it reads it at every simulated cycle, so a byte written before a step
is taken at the step's first cycle the receiver is free, whatever the host's timing. That
costs a system call a cycle (s51 runs ~4x slower), so it is on only while a byte given to
the receiver may not have been taken yet (`Ucsim.watch_rx`).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from emulators.cosim.wake import wake_library

S51 = "s51"
_STEPPED = re.compile(r"\(109\) stepped (\d+) ticks")
_TOTAL = re.compile(r"Total time since last reset= [0-9.]+ sec \((\d+) clks\)")
_SFR = re.compile(r"0x([0-9a-f]{2}) [A-Z0-9_]+:\s+0b[01]{8} 0x([0-9a-f]{2})")
_TXBUF = re.compile(r"Transmitter TB8=(\d) irq=\d buf=0x([0-9a-f]{2})")


class UcsimError(RuntimeError):
    """s51 is missing, died, or answered what this runner cannot read."""


def s51_path() -> str:
    """The s51 binary, or a UcsimError saying how to get it."""
    path = shutil.which(S51)
    if path is None:
        raise UcsimError("s51 (ucsim) not found: install Debian's sdcc-ucsim (apt-get install sdcc sdcc-ucsim)")
    return path


@dataclass
class StepResult:
    ticks: int  # oscillator periods simulated since reset
    sbuf_write: bool  # the step stopped at a write to SBUF
    tx_value: int | None  # the transmit buffer after the step
    sfr: dict[int, int]  # the SFRs asked for


class Ucsim:
    """One s51 process running ``ihx`` at ``xtal_hz``; close() ends it."""

    def __init__(self, ihx: str | os.PathLike[str], xtal_hz: int = 11_059_200, tty: str | None = None) -> None:
        """``tty``: UART0 on that terminal (``-s TTY``: real time, emulators/cosim/realtime.py)
        instead of the FIFO the lockstep runner writes."""
        exe = s51_path()
        if not Path(ihx).is_file():
            raise UcsimError(f"{ihx}: no such firmware image")
        if any(c in str(Path(ihx).resolve()) for c in '"\n\r'):
            raise UcsimError(f"{ihx!r}: a path with a quote or a line break cannot be given to s51's console")
        self.dir = Path(tempfile.mkdtemp(prefix="sonarhil-s51-"))
        self.rx_fifo = self.dir / "rx.fifo"
        os.mkfifo(self.rx_fifo)
        self.vcd = self.dir / "pins.vcd"
        # our end of the FIFO first, read-write, so s51's open does not block
        self._rx = os.open(self.rx_fifo, os.O_RDWR | os.O_NONBLOCK)
        wake = wake_library()
        env = dict(os.environ)
        if wake is not None:
            env["LD_PRELOAD"] = " ".join(p for p in (str(wake), env.get("LD_PRELOAD", "")) if p)
        self.proc = subprocess.Popen(
            [exe, "-t", "51", "-X", str(xtal_hz), "-P", "-b", "-c", "-"]
            + (["-s", tty] if tty is not None else ["-S", f"in={self.rx_fifo},out=/dev/null"]),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            bufsize=0,
            env=env,
        )
        self.fast_console = wake is not None  # the idle loop wakes on input (emulators/cosim/wake.py)
        self._buf = b""
        self.exchanges = 0
        self._watching_rx = False
        self.ticks = 0  # oscillator periods simulated since reset
        self._vcd_offset = 0
        self._vcd_partial = b""
        self._vcd_time_ps = 0
        self._vcd_names: dict[str, str] = {}
        try:
            self._send(b"set console interactive on\n")
            self.batch(
                [
                    f'file "{Path(ihx).resolve()}"',
                    "break sfr w 0x99",
                    f'set hw vcd[0] output "{self.vcd}"',
                    "set hw vcd[0] add sfr[0x90]",
                    "set hw vcd[0] add sfr[0xb0]",
                    "set hw vcd[0] start",
                ]
            )
        except BaseException:
            self.close()  # no s51 or temporary directory left behind
            raise

    # --- console -------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(data)
        except (BrokenPipeError, ValueError):
            raise UcsimError(f"s51 exited ({self.proc.poll()})") from None

    def _until_marker(self, marker: str) -> str:
        """Everything s51 printed up to the line that is exactly ``marker`` (the answer to the
        batch's last command, ``expression <marker>``). Echoed input may be interleaved with
        it; callers search it with patterns the echo cannot match."""
        assert self.proc.stdout is not None
        pattern = re.compile(rb"(?:^|[\n\0])" + re.escape(marker.encode()) + rb"\n")
        while True:
            m = pattern.search(self._buf)
            if m is not None and b"\0" in self._buf[m.end() :]:
                out = self._buf[: m.start()]
                self._buf = self._buf[m.end() :].partition(b"\0")[2]  # through the marker's prompt
                return out.replace(b"\0", b"\n").decode("ascii", "replace")
            data = os.read(self.proc.stdout.fileno(), 65536)
            if not data:
                raise UcsimError(f"s51 exited ({self.proc.poll()}): {self._buf[-200:]!r}")
            self._buf += data

    def _prompt(self) -> str:
        """Wait for the NUL prompt that ends the answer to a single command."""
        assert self.proc.stdout is not None
        while b"\0" not in self._buf:
            data = os.read(self.proc.stdout.fileno(), 65536)
            if not data:
                raise UcsimError(f"s51 exited ({self.proc.poll()}): {self._buf[-200:]!r}")
            self._buf += data
        self.exchanges += 1
        head, _, self._buf = self._buf.partition(b"\0")
        if b"User stopped" in head:
            raise UcsimError("s51 step was interrupted by console input: the run would not be deterministic")
        return head.decode("ascii", "replace")

    def batch(self, commands: list[str]) -> str:
        """Send the commands at once and return what s51 printed for them."""
        self.exchanges += 1
        marker = str(1_000_000 + self.exchanges)
        self._send("".join(c + "\n" for c in [*commands, f"expression {marker}"]).encode("ascii"))
        return self._until_marker(marker)

    def step(self, instructions: int, sfrs: tuple[int, ...]) -> StepResult:
        """Run up to ``instructions``, stopping at a write to SBUF.

        The step is sent alone: input that arrives while it runs stops it early ("User
        stopped") at a point that depends on the host's timing. A step that ran its count
        says so ("stepped N ticks"); only one that stopped at the breakpoint costs a second
        exchange, for the clock (``state``), the transmit buffer and the SFRs."""
        self._send(f"step {max(1, int(instructions))}\n".encode("ascii"))
        head = self._prompt()
        counted = _STEPPED.findall(head)
        if "Event `write' at sfr[0x99]" not in head and counted:
            self.ticks += int(counted[-1])
            return StepResult(self.ticks, False, None, {})
        sfr_cmd = "get sfr " + " ".join(f"0x{a:02x}" for a in sfrs)
        text = self.batch(["info hw uart", sfr_cmd, "state"])
        totals = _TOTAL.findall(text)
        tx = _TXBUF.findall(text)
        values = {int(a, 16): int(v, 16) for a, v in _SFR.findall(text)}
        missing = [a for a in sfrs if a not in values]
        if not totals or not tx or missing:
            raise UcsimError(f"s51 answer not understood (SFRs missing: {missing}): {text[-300:]!r}")
        self.ticks = int(totals[-1])
        wrote = "Event `write' at sfr[0x99]" in head
        return StepResult(self.ticks, wrote, int(tx[-1][1], 16), values)

    def receive(self, data: bytes) -> None:
        """Bytes for the UART's receiver, taken from the next step on (with `watch_rx` on:
        the write is in the FIFO before the step command is sent, so the byte's frame starts
        at that step's first cycle the receiver is free, and ucsim sets RI one frame later)."""
        self.watch_rx(True)
        os.write(self._rx, data)

    def watch_rx(self, on: bool) -> None:
        """Have the UART check its input at every cycle (``uart0_check_often``), or not."""
        if on != self._watching_rx:
            self._watching_rx = on
            self.batch([f"expression uart0_check_often={int(on)}"])

    # --- pins ----------------------------------------------------------------------------
    def pin_changes(self) -> list[tuple[int, str, int]]:
        """(t_ps, "P1"|"P3", value) recorded since the last call."""
        try:
            with open(self.vcd, "rb") as f:
                f.seek(self._vcd_offset)
                data = f.read()
        except FileNotFoundError:
            return []
        self._vcd_offset += len(data)
        lines = (self._vcd_partial + data).split(b"\n")
        self._vcd_partial = lines.pop()
        out: list[tuple[int, str, int]] = []
        for raw in lines:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("$var"):
                parts = line.split()  # $var wire 8 ! P1 $end
                self._vcd_names[parts[3]] = parts[4]
            elif line.startswith("#"):
                self._vcd_time_ps = int(line[1:])
            elif line.startswith("b") and " " in line:
                bits, ident = line[1:].split(" ", 1)
                name = self._vcd_names.get(ident)
                if name is not None and set(bits) <= {"0", "1"}:
                    out.append((self._vcd_time_ps, name, int(bits, 2)))
        return out

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self._send(b"kill\n")
                self.proc.wait(timeout=2)
            except (UcsimError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=5)
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()
        os.close(self._rx)
        shutil.rmtree(self.dir, ignore_errors=True)
