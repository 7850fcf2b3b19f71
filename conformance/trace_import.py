"""Logic-analyser captures into traces, through sigrok-cli's own protocol decoders.

A capture of the real robot's wires (a sigrok ``.sr`` session, a VCD from PulseView or from
`conformance.trace_vcd`) is decoded by sigrok-cli's uart, i2c and spi decoders; their
annotations, in the Trace Event JSON that ``sigrok-cli --protocol-decoder-jsontrace`` prints
(the one output form that keeps each annotation's row: RX/TX, MOSI/MISO), become trace events
so `sonarhil check` judges real hardware with the same rules:

- uart, rows RX and TX: decoded with ``rx=`` the host-to-device wire and ``tx=`` the
  device-to-host wire, so RX is ``host>dev`` and TX is ``dev>host``. Back-to-back bytes (each
  starting within 1.5 frames of the previous one) make one ``serial`` event at the first
  byte's start bit, as the emulator records them. A ``line`` event with the settings given
  opens each port. Parity and frame errors become ``violation`` events and a break a ``line``
  break (`_serial`), so a capture at the wrong line settings is judged, not read as clean.
- i2c, row Address/Data: Start, Address read/write, Data read/write, ACK/NACK, Start repeat,
  Stop become one ``i2c`` event per Start..Stop (``msgs`` one per address; an address NACK is
  ``{"op", "nak": true}`` and ``ack`` false), at the Start.
- spi, rows MOSI/MISO transfer (one per chip-select period): one ``spi`` event with ``tx``,
  ``rx``, the ``mode`` given and ``speed_hz`` measured from the data bytes' duration.

Channel names decide the decoders (`channel_groups`): ``P_h2d``/``P_d2h`` a serial port P,
``P_scl``/``P_sda`` an I2C port, ``P_sck``/``P_mosi``/``P_miso``/``P_cs`` an SPI port, the
names `trace vcd` writes; rename a real capture's channels to these (sigrok-cli ``-C D0=...``
through ``--channels``). Port names in the trace are those prefixes (``spi0_0`` for a VCD of
port ``spi0.0``: a VCD name has no dots).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from protocol.trace import dumps, event_error, header
from protocol.uart import LineConfig

DEFAULT_LINES = {"srf02": "9600 8N2", "tic": "9600 8N1"}
SUFFIXES = {
    "uart": ("h2d", "d2h"),
    "i2c": ("scl", "sda"),
    "spi": ("sck", "mosi", "miso", "cs"),
}


class ImportError_(ValueError):
    """A capture that cannot be turned into a trace; the message says why (exit 2)."""


@dataclass(frozen=True)
class Annotation:
    start_ns: int
    end_ns: int
    instance: str  # sigrok's decoder instance: uart-1, i2c-1, spi-1
    row: str  # RX, TX, Address/Data, MOSI transfer, ...
    text: str


@dataclass(frozen=True)
class Group:
    """One decoder to run: its kind, the trace port and the channels."""

    kind: str  # uart | i2c | spi
    port: str
    channels: dict[str, str]  # suffix -> channel name


def channel_groups(channels: Iterable[str]) -> list[Group]:
    """The decoders that a capture's channel names call for (see the module doc)."""
    names = set(channels)
    groups: list[Group] = []
    for kind, suffixes in SUFFIXES.items():
        prefixes = sorted({n[: -len(s) - 1] for n in names for s in suffixes if n.endswith("_" + s)})
        for prefix in prefixes:
            have = {s: f"{prefix}_{s}" for s in suffixes if f"{prefix}_{s}" in names}
            needed = {"uart": 1, "i2c": 2, "spi": 2}[kind]
            if kind == "spi" and "sck" not in have:
                continue
            if len(have) >= needed:
                groups.append(Group(kind, prefix, have))
    return groups


def line_for(port: str, lines: dict[str, str]) -> LineConfig:
    text = lines.get(port) or next((v for k, v in DEFAULT_LINES.items() if k in port.lower()), "9600 8N1")
    return LineConfig.parse(text)


def decoder_args(groups: list[Group], lines: dict[str, str], spi_modes: dict[str, int]) -> tuple[list[str], list[str]]:
    """sigrok-cli ``-P`` arguments (one instance per group, in order) and the ``-A`` classes."""
    args: list[str] = []
    shown: dict[str, str] = {}
    for g in groups:
        ch = g.channels
        if g.kind == "uart":
            cfg = line_for(g.port, lines)
            parity = {"N": "none", "E": "even", "O": "odd", "M": "one", "S": "zero"}[cfg.parity]
            spec = f"uart:baudrate={cfg.baud}:data_bits={cfg.bits}:parity={parity}:stop_bits={float(cfg.stop)}"
            spec += "".join(f":{pin}={ch[s]}" for pin, s in (("rx", "h2d"), ("tx", "d2h")) if s in ch)
            shown["uart"] = "rx-data:tx-data:rx-parity-err:tx-parity-err:rx-warnings:tx-warnings:rx-break:tx-break"
        elif g.kind == "i2c":
            spec = f"i2c:scl={ch['scl']}:sda={ch['sda']}"
            shown["i2c"] = "addr-data"
        else:
            mode = spi_modes.get(g.port, 0)
            spec = f"spi:clk={ch['sck']}:cpol={mode >> 1}:cpha={mode & 1}"
            spec += "".join(f":{s}={ch[s]}" for s in ("mosi", "miso", "cs") if s in ch)
            shown["spi"] = "mosi-transfer:miso-transfer:mosi-data"
        args += ["-P", spec]
    return args, [",".join(f"{k}={v}" for k, v in shown.items())] if shown else []


def sigrok_cli() -> str:
    path = shutil.which("sigrok-cli")
    if path is None:
        raise ImportError_("sigrok-cli is not installed (Debian: apt-get install sigrok-cli)")
    return path


def capture_channels(capture: str, input_format: str, extra: Iterable[str] = ()) -> list[str]:
    """The logic channel names of a capture (sigrok-cli --show)."""
    out = _run([sigrok_cli(), "-I", input_format, "-i", capture, *extra, "--show"])
    return re.findall(r"^- (\S+): logic$", out, re.M)


def _run(argv: list[str]) -> str:
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        why = (proc.stderr or proc.stdout).strip().splitlines()
        raise ImportError_(f"sigrok-cli failed: {why[-1] if why else proc.returncode}")
    return proc.stdout


def decode_capture(
    capture: str,
    input_format: str,
    groups: list[Group],
    lines: dict[str, str],
    spi_modes: dict[str, int],
    extra: Iterable[str] = (),
) -> str:
    """Run sigrok-cli's decoders over ``capture``; its Trace Event JSON."""
    pds, shown = decoder_args(groups, lines, spi_modes)
    if not pds:
        raise ImportError_("no channels named <port>_h2d/_d2h, _scl/_sda or _sck/_mosi/_miso/_cs in the capture")
    argv = [sigrok_cli(), "-I", input_format, "-i", capture, *extra, *pds, "-A", *shown]
    return _run([*argv, "--protocol-decoder-jsontrace"])


def parse_jsontrace(text: str) -> list[Annotation]:
    """sigrok-cli's --protocol-decoder-jsontrace output: B/E pairs -> annotations in time order
    (``ts`` is in microseconds)."""
    try:
        events = json.loads(text)["traceEvents"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ImportError_(f"not sigrok-cli jsontrace output ({type(exc).__name__}: {exc})"[:200]) from None
    open_: dict[tuple[str, str], list[tuple[int, str]]] = {}
    out: list[tuple[int, int, Annotation]] = []
    for n, ev in enumerate(events):
        if not isinstance(ev, dict) or ev.get("ph") not in ("B", "E"):
            continue
        key = (str(ev["pid"]), str(ev["tid"]))
        t = round(float(ev["ts"]) * 1000)
        if ev["ph"] == "B":
            open_.setdefault(key, []).append((t, str(ev["name"])))
        elif open_.get(key):
            start, name = open_[key].pop(0)
            out.append((start, n, Annotation(start, t, key[0], key[1], name)))
    out.sort(key=lambda x: (x[0], x[1]))
    return [a for _, _, a in out]


_LINE_ERRORS = {"Parity error": "parity", "Frame error": "framing"}  # sigrok uart annotation -> RxItem error
_WHY = {"parity": "parity error", "framing": "framing error (stop bit read low)"}


def _serial(anns: list[Annotation], port: str, cfg: LineConfig) -> list[dict[str, Any]]:
    """Bytes, and what the receiving UART would have flagged: sigrok's "Parity error" and
    "Frame error" become a ``violation`` on that byte, and a "Break condition" a ``line``
    break plus a break ``violation`` (the 0x00 sigrok decodes inside it is not a byte the
    host sent), as the emulator's own line records them (emulators.buses.serial_line), so
    ``sonarhil check``'s serial-clean-reception judges a capture at the wrong settings."""
    events: list[dict[str, Any]] = []
    last: dict[str, tuple[dict[str, Any], int]] = {}
    byte_end: dict[str, tuple[str, int]] = {}  # direction -> (the last byte's hex, its data bits' end)
    flagged: dict[str, dict[str, Any]] = {}  # direction -> the violation of its last byte, if any
    breaks: dict[str, int] = {}  # direction -> end of its last break
    frame_tail = round((1 + cfg.stop + 1) * cfg.bit_ns)  # parity and stop bits, plus a bit of slack
    for a in anns:
        direction = "host>dev" if a.row.startswith("RX") else "dev>host"
        if a.row in ("RX break", "TX break") and a.text == "Break condition":
            breaks[direction] = a.end_ns
            line = {"why": "break", "duration_ns": a.end_ns - a.start_ns, **cfg.as_dict()}
            events.append({"t_ns": a.start_ns, "port": port, "kind": "line", **line})
            why = "break (line low longer than a frame)"
            errors = ["framing", "break"]
            events.append(_violation(a.end_ns, port, direction, "00", errors, why))
            continue
        if a.start_ns < breaks.get(direction, -1):
            continue  # sigrok's 0x00 and frame error inside a break: the break says it
        if a.text in _LINE_ERRORS and a.row in ("RX", "TX", "RX warnings", "TX warnings"):
            byte = byte_end.get(direction)
            if byte is None or a.start_ns - byte[1] > frame_tail:
                continue
            error = _LINE_ERRORS[a.text]
            v = flagged.get(direction)
            if v is None:
                v = flagged[direction] = _violation(a.start_ns, port, direction, byte[0], [], "")
                events.append(v)
            if error not in v["errors"]:
                v["errors"].append(error)
                v["why"] = "; ".join(_WHY[e] for e in v["errors"]) + " (sigrok uart)"
            continue
        if a.row not in ("RX", "TX") or not re.fullmatch(r"[0-9A-Fa-f]{2}", a.text):
            continue
        byte_end[direction] = (a.text.lower(), a.end_ns)
        flagged.pop(direction, None)
        start = a.start_ns - round(cfg.bit_ns)  # the annotation covers the data bits; the frame starts a bit earlier
        prev = last.get(direction)
        if prev is not None and start - prev[1] <= 1.5 * cfg.byte_ns:
            prev[0]["data"] += a.text.lower()
            last[direction] = (prev[0], start)
            continue
        ev: dict[str, Any] = {"t_ns": start, "port": port, "kind": "serial", "dir": direction, "data": a.text.lower()}
        if direction == "host>dev":
            ev["line"] = cfg.describe()
        events.append(ev)
        last[direction] = (ev, start)
    return events


def _violation(t_ns: int, port: str, direction: str, rx: str, errors: list[str], why: str) -> dict[str, Any]:
    return {"t_ns": t_ns, "port": port, "kind": "violation", "dir": direction, "rx": rx, "errors": errors, "why": why}


_ADDR = re.compile(r"Address (read|write): ([0-9A-Fa-f]+)")
_DATA = re.compile(r"Data (read|write): ([0-9A-Fa-f]{2})")


def _i2c(anns: list[Annotation], port: str) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    expect_ack = False
    for a in anns:
        if a.row != "Address/Data":
            continue
        if a.text == "Start":
            cur = {"t_ns": a.start_ns, "port": port, "kind": "i2c", "addr": None, "msgs": [], "ack": True}
            continue
        if cur is None:
            continue
        m = _ADDR.fullmatch(a.text)
        if m:
            addr = int(m.group(2), 16)
            cur["addr"] = addr if cur["addr"] is None else cur["addr"]
            cur["msgs"].append({"addr": addr, "op": "r" if m.group(1) == "read" else "w", "data": ""})
            expect_ack = True
            continue
        m = _DATA.fullmatch(a.text)
        if m and cur["msgs"]:
            cur["msgs"][-1]["data"] += m.group(2).lower()
            expect_ack = False
        elif a.text in ("NACK", "ACK") and expect_ack:
            expect_ack = False
            if a.text == "NACK" and cur["msgs"]:
                msg = cur["msgs"][-1]
                cur["msgs"][-1] = {"addr": msg["addr"], "op": msg["op"], "nak": True}
                cur["ack"] = False
        elif a.text == "Stop":
            if cur["msgs"]:
                events.append(cur)
            cur = None
    return events


def _spi(anns: list[Annotation], port: str, mode: int) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = []
    byte_spans = [a.end_ns - a.start_ns for a in anns if a.row == "MOSI data" and a.end_ns > a.start_ns]
    pending: dict[int, dict[str, Any]] = {}
    for a in anns:
        if a.row not in ("MOSI transfer", "MISO transfer"):
            continue
        ev = pending.get(a.start_ns)
        if ev is None:
            ev = {"t_ns": a.start_ns, "port": port, "kind": "spi", "tx": "", "rx": "", "mode": mode}
            pending[a.start_ns] = ev
            events.append(ev)
        ev["tx" if a.row.startswith("MOSI") else "rx"] = a.text.replace(" ", "").lower()
    if byte_spans:
        byte_spans.sort()
        bit_ns = byte_spans[len(byte_spans) // 2] / 8
        for ev in events:
            ev["speed_hz"] = round(1e9 / bit_ns)
    for ev in events:  # one side may be absent (no MISO wire): as many zero bytes as the other side
        n = max(len(ev["tx"]), len(ev["rx"]))
        ev["tx"], ev["rx"] = ev["tx"].ljust(n, "0"), ev["rx"].ljust(n, "0")
    return events


def annotations_to_events(
    anns: list[Annotation],
    instances: dict[str, Group],
    lines: dict[str, str],
    spi_modes: dict[str, int],
    t0_ns: int = 0,
) -> list[dict[str, Any]]:
    """The trace events (sorted by time, ``t0_ns`` subtracted) of decoder ``instances``
    (sigrok instance name -> the group it decoded)."""
    events: list[dict[str, Any]] = []
    for name, g in instances.items():
        mine = [a for a in anns if a.instance == name]
        if g.kind == "uart":
            cfg = line_for(g.port, lines)
            events.append({"t_ns": 0, "port": g.port, "kind": "line", "why": "capture", **cfg.as_dict()})
            events += _serial(mine, g.port, cfg)
        elif g.kind == "i2c":
            events += _i2c(mine, g.port)
        else:
            events += _spi(mine, g.port, spi_modes.get(g.port, 0))
    for ev in events:
        ev["t_ns"] = max(0, ev["t_ns"] - t0_ns) if ev.get("why") != "capture" else 0
    events.sort(key=lambda e: e["t_ns"])
    return events


def instance_names(groups: list[Group]) -> dict[str, Group]:
    """sigrok-cli names decoder instances <decoder>-<n>, numbered per decoder in -P order."""
    count: dict[str, int] = {}
    out: dict[str, Group] = {}
    for g in groups:
        count[g.kind] = count.get(g.kind, 0) + 1
        out[f"{g.kind}-{count[g.kind]}"] = g
    return out


def renamed(group: Group, renames: dict[str, str]) -> Group:
    """The group with its port renamed (``--port spi0_0=spi0.0``: a VCD name has no dots)."""
    return Group(group.kind, renames.get(group.port, group.port), group.channels)


def groups_of_instances(instances: Iterable[str], renames: dict[str, str]) -> dict[str, Group]:
    """Decoder instances of an annotations file -> groups: the kind from the instance name
    (uart-1, i2c-2 ...), the port from ``renames`` (i2c-1 -> i2c, spi-1 -> spi by default;
    a uart instance must be named, its port is a device's serial line)."""
    out: dict[str, Group] = {}
    for name in instances:
        kind, _, n = name.rpartition("-")
        if kind not in SUFFIXES:
            continue
        port = renames.get(name)
        if port is None:
            if kind == "uart":
                raise ImportError_(f"name the serial port of decoder {name}: --port {name}=srf02 (or tic, ...)")
            port = kind if n == "1" else f"{kind}{n}"
        out[name] = Group(kind, port, {})
    unknown = set(renames) - set(out)
    if unknown:
        raise ImportError_(f"--port names a decoder the annotations do not have: {', '.join(sorted(unknown))}")
    return out


def write_trace(path: str, rig: dict[str, Any], events: list[dict[str, Any]]) -> int:
    """Write a trace (header, then the events, each checked as every reader checks it)."""
    for ev in events:
        why = event_error(ev)
        if why is not None:
            raise ImportError_(f"an imported event is not valid ({why}): {json.dumps(ev)[:120]}")
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(dumps(header(rig, None)) + "\n")
        for ev in events:
            f.write(dumps(ev) + "\n")
    return len(events)


def vcd_lead_ns(path: str) -> int:
    """The lead-in a `trace vcd` file declares in its header comment (0 for any other VCD)."""
    with open(path, encoding="ascii", errors="replace") as f:
        head = f.read(4096)
    m = re.search(r"VCD time = t_ns \+ (\d+) ns", head)
    return int(m.group(1)) if m else 0
