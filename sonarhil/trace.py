"""`sonarhil trace show|diff|vcd|import|replay`: the trace tools.

One subcommand with sub-verbs, each a small function here over the modules that do the work:
the decoding in `protocol.describe`, the streaming reader in `protocol.trace_stream`, the diff,
VCD export and capture import in `conformance.trace_*`, the replay in `sonarhil.replay`.
"""

from __future__ import annotations

import argparse
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from conformance.trace_diff import Item, diff_items, items_by_port, report
from protocol.describe import Describer, hex_summary
from protocol.trace import TraceFormatError, file_errors_named
from protocol.trace_stream import TraceStream
from sonarhil.options import HelpFormatter
from sonarhil.replay import add_parser as add_replay

DESCRIPTION = """\
Tools for recorded traces (the JSON Lines files of sonarhil run, serve --trace, exec --trace,
the golden traces in traces/, or an imported logic-analyser capture; docs/trace.md):

  show     a readable listing with each transaction decoded (streams: any size)
  diff     a semantic comparison of two traces, per port and transaction
  vcd      line-level waveforms (UART, I2C, SPI) for GTKWave, PulseView or sigrok-cli
  import   a sigrok-cli decoder capture turned into a trace, for sonarhil check
  replay   serve the recorded devices to a program and fail on the first request that differs

Times (--from, --to) are a number with a unit: 12.5ms, 3s, 250us, 100ns (no unit: ms)."""

EPILOG = """\
examples:
  sonarhil trace show traces/srf02-serial.jsonl
  sonarhil trace show run.jsonl --port i2c --from 100ms --to 2s --kind i2c
  sonarhil trace diff old.jsonl new.jsonl --tolerance-us 50 --ignore kind=truth
  sonarhil trace vcd run.jsonl run.vcd --i2c-khz 400
  sonarhil trace import capture.sr -o capture.jsonl --line "srf02=9600 8N2"
  sonarhil trace import annotations.json --port uart-1=srf02 -o capture.jsonl
  sonarhil exec --trace session.jsonl -- python3 my_driver.py {srf02_tty} {i2c_bus}
  sonarhil trace replay session.jsonl -- python3 my_driver.py {srf02_tty} {i2c_bus}
  sonarhil trace replay session.jsonl --against-emulator
"""

_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000}


def time_ns(text: str) -> int:
    """``12.5ms`` / ``3s`` / ``250us`` / ``100ns`` / ``7`` (ms) -> integer ns (an argparse type)."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*(ns|us|ms|s)?\s*", text)
    if m is None:
        raise argparse.ArgumentTypeError(f"a time is a number with ns, us, ms or s, got {text!r}")
    return round(float(m.group(1)) * _UNITS[m.group(2) or "ms"])


def open_trace(path: str) -> TraceStream:
    """A trace stream, every problem a ValueError naming the file (exit 2)."""
    try:
        with file_errors_named(path):
            return TraceStream(path)
    except TraceFormatError as exc:
        raise ValueError(f"{path}: {exc}") from None


# --- show ------------------------------------------------------------------------------------


def _add_show(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "show",
        help="a readable, filtered listing with decoded meaning",
        description="List a trace's events, one a line: time (ms), port, kind, the bytes, and what they "
        "meant to the device (SRF02 commands and ranges, Tic commands and variables, CMPS03 bearings, "
        "ADNS-3080 registers). Streams: constant memory on any size. Decoding state (a command waiting "
        "for its reply) is kept across the filters, so a filtered line reads as it would unfiltered.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("trace", metavar="TRACE")
    p.add_argument("--port", action="append", metavar="P", help="only this port (repeat for more)")
    p.add_argument("--kind", action="append", metavar="K", help="only this kind: serial, i2c, spi, line, truth, ...")
    p.add_argument("--from", dest="t_from", type=time_ns, metavar="T", help="only events at or after T")
    p.add_argument("--to", dest="t_to", type=time_ns, metavar="T", help="only events at or before T")
    p.set_defaults(verb=show)


def show(args: argparse.Namespace) -> int:
    if args.t_from is not None and args.t_to is not None and args.t_from > args.t_to:
        raise ValueError(f"--from {args.t_from / 1e6:g} ms is after --to {args.t_to / 1e6:g} ms: nothing to show")
    describer = Describer()
    shown = total = 0
    with open_trace(args.trace) as stream:
        rig = stream.header.get("rig") or {}
        print(
            f"# {args.trace}: trace version {stream.header['version']}, seed {stream.header.get('seed')}"
            + (f", {rig['summary']}" if "summary" in rig else "")
        )
        try:
            for ev in stream:
                total += 1
                text = describer.describe(ev)  # every event: the state stays right under any filter
                if args.port and ev["port"] not in args.port:
                    continue
                if args.kind and ev["kind"] not in args.kind:
                    continue
                t = ev["t_ns"]
                if (args.t_from is not None and t < args.t_from) or (args.t_to is not None and t > args.t_to):
                    continue
                shown += 1
                raw = hex_summary(ev)
                direction = {"host>dev": ">", "dev>host": "<"}.get(ev.get("dir", ""), " ")
                print(f"{t / 1e6:14.6f}  {ev['port']:<8} {ev['kind']:<9}{direction} {raw:<26} {text}")
        except TraceFormatError as exc:
            raise ValueError(f"{args.trace}: {exc}") from None
        print(f"# {shown} of {total} events shown" + ("; the last line was cut short" if stream.torn_tail else ""))
    return 0


# --- diff ------------------------------------------------------------------------------------


def _add_diff(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "diff",
        help="a semantic diff per port and transaction (exit 0 equal, 1 different, 2 unreadable)",
        description="Compare two traces per port and per transaction: serial bytes one by one (however "
        "they were chunked), I2C/SPI transactions, line changes and annotations, each with its time "
        "compared within --tolerance-us. Missing and extra transactions are aligned, not counted as "
        "shifts. Prints the first divergence (the earliest in time) with the items before it and a "
        "summary per port. Exit status: 0 equal, 1 different, 2 a trace cannot be read.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("a", metavar="A", help="the reference trace")
    p.add_argument("b", metavar="B", help="the trace compared with it")
    p.add_argument("--tolerance-us", type=int, default=0, metavar="N", help="times may differ by N us (default 0)")
    p.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="FIELD",
        help="leave this event field out of the comparison (src, why, rx, ...); kind=K drops events of kind K "
        "(kind=truth); repeat for more",
    )
    p.add_argument("--port", action="append", metavar="P", help="compare only this port (repeat for more)")
    p.add_argument(
        "--bus-only",
        action="store_true",
        help="compare only what crossed the wires (serial dir/data, I2C addr/msgs/ack, SPI tx/rx): a capture "
        "against an emulated session",
    )
    p.set_defaults(verb=diff)


def _read_all(path: str, torn: list[str], **kw: object) -> dict[str, list[Item]]:
    """``path``'s items; ``torn`` gets ``path`` if its last line was cut short (a killed run)."""
    with open_trace(path) as stream:
        try:
            items = items_by_port(stream, **kw)  # type: ignore[arg-type]
        except TraceFormatError as exc:
            raise ValueError(f"{path}: {exc}") from None
        if stream.torn_tail:
            torn.append(path)
        return items


def diff(args: argparse.Namespace) -> int:
    if args.tolerance_us < 0:
        raise ValueError("--tolerance-us must be >= 0")
    kinds = [x.split("=", 1)[1] for x in args.ignore if x.startswith("kind=")]
    fields = [x for x in args.ignore if not x.startswith("kind=")]
    seen: set[str] = set()
    kw = {"ignore_fields": fields, "ignore_kinds": kinds, "ports": args.port, "bus_only": args.bus_only, "seen": seen}
    torn: list[str] = []
    a, b = _read_all(args.a, torn, **kw), _read_all(args.b, torn, **kw)
    unknown = sorted(set(args.port or ()) - seen)
    if unknown:  # a misspelt port would compare nothing and pass as "equal"
        raise ValueError(f"--port {', '.join(unknown)}: in neither trace (ports: {', '.join(sorted(seen)) or 'none'})")
    tolerance_ns = args.tolerance_us * 1000
    result = diff_items(a, b, tolerance_ns)
    print("\n".join(report(result, args.a, args.b, tolerance_ns)))
    for path in torn:  # as show says it: what follows the cut is not compared
        print(f"note: {path}: the last line was cut short (compared up to it)")
    return 0 if result.equal else 1


# --- vcd -------------------------------------------------------------------------------------


def _add_vcd(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "vcd",
        help="line-level waveforms (UART, I2C, SPI) as a VCD file",
        description="Draw a trace's wires at the trace's timing into a VCD file for GTKWave, PulseView or "
        "sigrok-cli: per serial port a wire per direction (<port>_h2d, <port>_d2h) with the recorded line "
        "settings and breaks; I2C <port>_scl/<port>_sda (start, repeated start, address and R/W, ACK/NAK, "
        "stop); SPI <port>_sck/_mosi/_miso/_cs in the recorded mode. Non-alphanumerics in names become _. "
        "A waveform that cannot start at its recorded time (the wires are still busy with the previous "
        "one) is shifted later; the VCD header comment counts and lists the shifts. VCD time is the "
        "trace's t_ns plus a 10 us lead-in.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("trace", metavar="TRACE")
    p.add_argument("out", metavar="OUT.vcd")
    p.add_argument("--i2c-khz", type=float, default=100.0, metavar="K", help="I2C clock in kHz (default 100)")
    p.add_argument(
        "--spi-mhz", type=float, default=None, metavar="M", help="SPI clock in MHz (default: each transfer's speed_hz)"
    )
    p.set_defaults(verb=vcd)


def vcd(args: argparse.Namespace) -> int:
    from conformance.trace_vcd import Options, export

    if not 0 < args.i2c_khz <= 5000 or (args.spi_mhz is not None and not 0 < args.spi_mhz <= 500):
        raise ValueError("--i2c-khz must be in (0, 5000] and --spi-mhz in (0, 500]")
    open_trace(args.trace).close()  # a clear error before the output file is created
    try:
        with open(args.out, "w", encoding="ascii", newline="\n") as out:
            plan = export(args.trace, out, Options(args.i2c_khz, args.spi_mhz))
    except TraceFormatError as exc:
        raise ValueError(f"{args.trace}: {exc}") from None
    print(
        f"{args.out}: {plan.events} events, {len(plan.init)} signals ({', '.join(sorted(plan.init))}), "
        f"{plan.edges} edges; {plan.shifted} events shifted later (see the VCD header comment)"
    )
    return 0


# --- import ----------------------------------------------------------------------------------

IMPORT_FORMATS = ("sigrok-annotations", "vcd", "sr")


def _pairs(values: list[str], what: str) -> dict[str, str]:
    out = {}
    for v in values:
        key, sep, val = v.partition("=")
        if not sep or not key or not val:
            raise ValueError(f"{what} must look like NAME=VALUE, got {v!r}")
        out[key] = val
    return out


def _add_import(verbs: argparse._SubParsersAction) -> None:
    p = verbs.add_parser(
        "import",
        help="a logic-analyser capture (via sigrok-cli's decoders) into a trace",
        description="Turn a capture into a trace that sonarhil check, show and diff take. Formats: "
        "sigrok-annotations, the JSON that sigrok-cli prints with --protocol-decoder-jsontrace for its "
        "uart (rx= the host-to-device wire, tx= the other), i2c and spi decoders (name each decoder "
        "instance's port with --port uart-1=srf02; i2c-1 defaults to i2c, spi-1 to spi); vcd and sr, a "
        "capture that import runs through sigrok-cli itself, choosing decoders by channel name "
        "(<port>_h2d/_d2h, _scl/_sda, _sck/_mosi/_miso/_cs, as trace vcd writes them; --channels renames a "
        "capture's channels, e.g. D0=srf02_h2d). A VCD written by trace vcd has its 10 us lead-in removed.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("capture", metavar="CAPTURE")
    p.add_argument("-o", "--output", required=True, metavar="TRACE", help="the trace to write")
    p.add_argument("--format", choices=IMPORT_FORMATS, help="default: by extension (.vcd, .sr; else annotations)")
    p.add_argument(
        "--port",
        action="append",
        default=[],
        metavar="X=NAME",
        help="name a decoder instance's or a channel prefix's port (uart-1=srf02, spi0_0=spi0.0); repeat for more",
    )
    p.add_argument(
        "--line",
        action="append",
        default=[],
        metavar="PORT=SETTINGS",
        help="a serial port's line settings, e.g. 'srf02=9600 8N2' (default: SRF02 9600 8N2, Tic and others 9600 8N1)",
    )
    p.add_argument(
        "--spi-mode",
        action="append",
        default=[],
        metavar="PORT=M",
        help="an SPI port's mode 0..3 (default 3, the ADNS-3080's)",
    )
    p.add_argument("--channels", metavar="SPEC", help="passed to sigrok-cli -C (vcd, sr): select and rename channels")
    p.add_argument(
        "--downsample",
        type=int,
        default=10,
        metavar="N",
        help="vcd: sigrok's downsample factor (default 10: 100 MHz from a 1 ns VCD)",
    )
    p.add_argument(
        "--t0-us",
        type=float,
        default=None,
        metavar="T",
        help="subtract T us from every time (default: a trace vcd lead-in, else 0)",
    )
    p.set_defaults(verb=import_)


def import_(args: argparse.Namespace) -> int:
    """`_import`, with the capture's name on what went wrong with it."""
    from conformance.trace_import import ImportError_

    try:
        return _import(args)
    except ImportError_ as exc:
        why = str(exc)
        if "unknown input module 'srzip'" in why:  # sigrok-cli's words when a .sr will not open
            why = "not a sigrok session sigrok-cli can open (a damaged or cut .sr file)"
        raise ValueError(f"{args.capture}: {why}") from None


def _import(args: argparse.Namespace) -> int:
    from conformance import trace_import as ti

    fmt = args.format or {".vcd": "vcd", ".sr": "sr"}.get(Path(args.capture).suffix.lower(), "sigrok-annotations")
    if not Path(args.capture).is_file():
        raise ValueError(f"{args.capture}: no such capture file")
    renames = _pairs(args.port, "--port")
    lines = _pairs(args.line, "--line")
    modes = {k: int(v) for k, v in _pairs(args.spi_mode, "--spi-mode").items() if v in "0123" and len(v) == 1}
    if len(modes) != len(args.spi_mode):
        raise ValueError("--spi-mode must be PORT=0..3")
    if fmt == "sigrok-annotations":
        text = Path(args.capture).read_text(encoding="utf-8", errors="replace")
        anns = ti.parse_jsontrace(text)
        instances = ti.groups_of_instances(sorted({a.instance for a in anns}), renames)
        t0 = 0
    else:
        extra = ["-C", args.channels] if args.channels else []
        if args.downsample < 1:
            raise ValueError("--downsample must be >= 1")
        input_format = f"vcd:downsample={args.downsample}" if fmt == "vcd" else "srzip"
        channels = ti.capture_channels(args.capture, input_format, extra)
        groups = [ti.renamed(g, renames) for g in ti.channel_groups(channels)]
        modes = {g.port: modes.get(g.port, 3) for g in groups if g.kind == "spi"} | modes
        anns = ti.parse_jsontrace(ti.decode_capture(args.capture, input_format, groups, lines, modes, extra))
        instances = ti.instance_names(groups)
        t0 = ti.vcd_lead_ns(args.capture) if fmt == "vcd" else 0
    modes = {g.port: modes.get(g.port, 3) for g in instances.values() if g.kind == "spi"} | modes
    if args.t0_us is not None:
        t0 = round(args.t0_us * 1000)
    events = ti.annotations_to_events(anns, instances, lines, modes, t0)
    rig = {
        "import": {
            "capture": Path(args.capture).name,
            "format": fmt,
            "decoders": {k: f"{g.kind} {g.port}" for k, g in instances.items()},
        }
    }
    count = ti.write_trace(args.output, rig, events)
    kinds = Counter(e["kind"] for e in events)
    print(
        f"{args.output}: {count} events ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}) from "
        f"{len(anns)} sigrok annotations of {', '.join(instances) or 'no decoder'}"
    )
    return 0


# --- the subcommand ----------------------------------------------------------------------------

VERBS: list[Callable[[argparse._SubParsersAction], None]] = [_add_show, _add_diff, _add_vcd, _add_import, add_replay]


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "trace",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    verbs = parser.add_subparsers(dest="verb_name", required=True, title="verbs", metavar="VERB")
    for add in VERBS:
        add(verbs)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return int(args.verb(args))  # `| head`: sonarhil.cli ends a closed pipe quietly (141)
