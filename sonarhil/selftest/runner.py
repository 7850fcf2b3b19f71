"""Run the checks on a target without pytest, and turn a hardware run into a bench file.

A check's outcome is ``pass`` (with what it measured), ``fail`` (with the measured value, or
the error the port raised), or ``not run`` (with the reason). An I/O error from a real port is
a fail: the part did not answer as its datasheet says it would.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from sonarhil.selftest.core import CHECKS, Check, CheckFailed, NotRun

MODULES = ("check_srf02", "check_srf02_i2c", "check_cmps03", "check_adns3080", "check_tic")
DEVICES = ("srf02", "srf02-i2c", "cmps03", "adns3080", "tic")


def all_checks() -> list[Check]:
    """Every registered check, in module order (importing the modules registers them)."""
    for module in MODULES:
        importlib.import_module(f"sonarhil.selftest.{module}")
    return list(CHECKS)


@dataclass(frozen=True)
class Outcome:
    status: str  # "pass", "fail", "not run"
    detail: str

    def as_dict(self) -> dict[str, str]:
        return {"status": self.status, "detail": self.detail}

    def cell(self) -> str:
        return f"{self.status} ({self.detail})" if self.detail else self.status


def run_one(target: Any, chk: Check) -> Outcome:
    target.begin(chk)
    try:
        chk.fn(target)
    except CheckFailed as exc:
        return Outcome("fail", str(exc))
    except NotRun as exc:
        return Outcome("not run", str(exc))
    except Exception as exc:  # a port's error: what the part did
        return Outcome("fail", f"{type(exc).__name__}: {exc}")
    finally:
        target.end()
    return Outcome("pass", "; ".join(target.notes))


def run_checks(target: Any, checks: Iterable[Check]) -> dict[str, Outcome]:
    return {chk.key: run_one(target, chk) for chk in checks}


BUSY_TOLERANCE_NS = 1_500_000  # a measured window this close to 65 ms is the datasheet's


def bench_text(records: dict[str, Any], outcomes: dict[str, Outcome], header: str) -> str:
    """A bench file (emulators/bench.py) with the decisions the part showed; ValueError when the
    run measured nothing a bench can say (no SRF02 check ran)."""
    ran = {key.split("/")[0] for key, o in outcomes.items() if o.status != "not run"}
    lines = [f"# {header}", ""]
    if "srf02" in ran or "srf02-i2c" in ran:
        mode = "serial" if "srf02" in ran else "i2c"
        lines += ["[srf02]", f'mode = "{mode}"']
        if "srf02.version" in records:
            lines.append(f"version = {int(records['srf02.version'])}")
        busy = records.get("srf02.busy_ns")
        if busy is not None:
            lines.append(f'busy = "{"fixed" if busy >= 64_000_000 else "echo"}"')
            if abs(busy - 65_000_000) > BUSY_TOLERANCE_NS:
                lines.append(f"busy_ms = {min(70.0, max(0.001, round(busy / 1e6, 1)))}")
        policy = records.get("srf02.i2c_busy")
        if policy is not None:
            prefix = "" if mode == "i2c" else "# (serial mode) "
            lines.append(f'{prefix}i2c_busy = "{policy}"')
        lines.append("")
    if not any(line.startswith("[srf02]") for line in lines):
        raise ValueError("--write-bench needs an SRF02 check run on the hardware (--port or --i2c-bus)")
    present = {d: d in ran for d in ("cmps03", "adns3080", "tic")}
    lines += ["[devices]", *(f"{d} = {'true' if on else 'false'}" for d, on in present.items()), ""]
    return "\n".join(lines)
