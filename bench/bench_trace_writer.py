"""The trace writer's cost per event, by event kind: `Trace.emit` (line bodies kept by their
fields, emulators/trace.py) against the plain encoder path it replaced (``event()`` then the
kept C JSON encoder per event), measured in the same process on the same events.

The events are a default run's own (``sonarhil run --stops N``, seed 0): read back from its
trace, hex fields (``tx``, ``rx``, ``data``) turned into bytes again as the ports pass them,
then emitted in their order, per (port, kind), into a trace file with ``keep=False`` (what
`sonarhil run` does). Best of ``--repeat`` passes; both writers must write the same bytes.
The cost of the call itself (the keyword fields' dict, a no-op ``emit``) is measured too and
taken off for the writer's own ratio.

The ``spi`` events are also written the way `VirtualSpiDev` writes them now, through
`Trace.shape` (op, tx, rx varying; the port configuration's fields fixed, one shape per
configuration made before the clock starts, as the port's plan makes it once), into the same
kind of file; those bytes must be the same too. ``shaped`` is that writer per event, with its
call.

    .venv/bin/python bench/bench_trace_writer.py [--stops 24] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from emulators.trace import Trace  # noqa: E402
from protocol.trace import event  # noqa: E402

HEX_FIELDS = ("tx", "rx", "data")
_ENCODE = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True).encode  # the writer's encoder before
Emit = tuple[int, str, str, dict[str, Any]]


class EncoderTrace(Trace):
    """The writer before the kept bodies: one dict and one JSON encoding per event."""

    def emit(self, t_ns: int, port: str, kind: str, **fields: Any) -> None:  # type: ignore[override]
        text = _ENCODE(event(t_ns, port, kind, fields)) + "\n"
        with self._lock:
            if self._file is not None:
                self._file.write(text)
                self._dirty = True


class CallOnly(Trace):
    """No writing at all: what calling ``emit`` with its keyword fields costs by itself."""

    def emit(self, t_ns: int, port: str, kind: str, **fields: Any) -> None:  # type: ignore[override]
        return None


def run_events(stops: int, tmp: Path) -> list[Emit]:
    out = tmp / "run"
    cmd = [sys.executable, "-m", "sonarhil", "run", "--stops", str(stops), "--out", str(out), "--no-progress"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    emits = []
    with open(out / "trace.jsonl", encoding="ascii") as f:
        next(f)
        for line in f:
            ev = json.loads(line)
            t_ns, port, kind = ev.pop("t_ns"), ev.pop("port"), ev.pop("kind")
            for key in HEX_FIELDS:
                if isinstance(ev.get(key), str):
                    ev[key] = bytes.fromhex(ev[key])
            emits.append((t_ns, port, kind, ev))
    return emits


def time_writer(cls: type[Trace], emits: list[Emit], path: Path) -> float:
    """CPU seconds to emit ``emits`` into a fresh trace file (the close included)."""
    trace = cls(path, keep=False)
    t0 = time.process_time()
    emit = trace.emit
    for t_ns, port, kind, fields in emits:
        emit(t_ns, port, kind, **fields)
    trace.close()
    return time.process_time() - t0


def best(cls: type[Trace], emits: list[Emit], path: Path, repeat: int) -> float:
    return min(time_writer(cls, emits, path) for _ in range(repeat))


VARYING = ("op", "tx", "rx")  # what changes between a port's spi frames (emulators/ports/spidev.py)


def time_shaped(emits: list[Emit], path: Path) -> float:
    """CPU seconds to write ``spi`` events through one `Trace.shape` per port configuration."""
    trace = Trace(path, keep=False)
    shapes: dict[tuple[Any, ...], Any] = {}
    calls = []
    for t_ns, port, kind, fields in emits:
        fixed = {k: v for k, v in fields.items() if k not in VARYING}
        key = (port, kind, *fixed.items())
        if key not in shapes:
            shapes[key] = trace.shape(port, kind, *VARYING, **fixed)
        calls.append((shapes[key], t_ns, *(fields[k] for k in VARYING)))
    t0 = time.process_time()
    for write, t_ns, op, tx, rx in calls:
        write(t_ns, op, tx, rx)
    trace.close()
    return time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stops", type=int, default=24, help="stops of the run whose events are replayed (default 24)")
    ap.add_argument("--repeat", type=int, default=5, help="passes of each writer, best kept (default 5)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        emits = run_events(args.stops, tmp)
        groups: dict[tuple[str, str], list[Emit]] = defaultdict(list)
        for e in emits:
            groups[(e[1], e[2])].append(e)
        print(
            f"trace writer, {len(emits):,} events of a {args.stops}-stop default run, CPU time, best of {args.repeat}:"
        )
        rows = [("all events", emits)] + [
            (f"{p} {k}", g) for (p, k), g in sorted(groups.items(), key=lambda i: -len(i[1]))
        ]
        for label, group in rows:
            old = best(EncoderTrace, group, tmp / "old.jsonl", args.repeat)
            new = best(Trace, group, tmp / "new.jsonl", args.repeat)
            call = best(CallOnly, group, tmp / "call.jsonl", args.repeat)
            same = (tmp / "old.jsonl").read_bytes() == (tmp / "new.jsonl").read_bytes()
            us = 1e6 / len(group)
            print(
                f"  {label:20s} {len(group):6,} events: encoder {old * us:5.2f} us, kept bodies "
                f"{new * us:5.2f} us per event (x{old / new:.2f}); without the call's own "
                f"{call * us:4.2f} us: x{(old - call) / (new - call):.2f}; same bytes: {'yes' if same else 'NO'}"
            )
            if not same:
                return 1
        same = shaped_row([e for e in emits if e[2] == "spi" and all(k in e[3] for k in VARYING)], tmp, args.repeat)
        print(f"  load average {os.getloadavg()[0]:.1f} (other jobs running move these numbers)")
    return 0 if same else 1


def shaped_row(spi: list[Emit], tmp: Path, repeat: int) -> bool:
    """Print the spi events' cost through `emit` and through `Trace.shape`; the same bytes?"""
    shaped = min(time_shaped(spi, tmp / "shaped.jsonl") for _ in range(repeat))
    kept = best(Trace, spi, tmp / "kept.jsonl", repeat)
    same = (tmp / "kept.jsonl").read_bytes() == (tmp / "shaped.jsonl").read_bytes()
    us = 1e6 / len(spi)
    verdict = "yes" if same else "NO"
    print(f"  spi through Trace.shape {len(spi):,} events: emit (kept bodies) {kept * us:5.2f} us, shaped")
    print(f"    {shaped * us:5.2f} us per event, the call included (x{kept / shaped:.2f}); same bytes: {verdict}")
    return same


if __name__ == "__main__":
    raise SystemExit(main())
