"""The check registry and the two ways a check ends other than passing.

A check function raises `CheckFailed` (through `expect`) with the measured value when the part
does not do what its datasheet says, or `NotRun` with the reason (no port for that device given,
a physical set-up not confirmed). What it measured on the way it reports with
``target.measured(text)`` (shown in the table) and ``target.record(key, value)`` (for
``--write-bench``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


class CheckFailed(AssertionError):
    """The part did not do what the datasheet says; the message is the measured value."""


class NotRun(Exception):
    """The check could not run here: the message says why (and what to set up)."""


def expect(ok: bool, measured: str) -> None:
    """Fail with ``measured`` unless ``ok``."""
    if not ok:
        raise CheckFailed(measured)


@dataclass(frozen=True)
class Check:
    device: str  # "srf02", "srf02-i2c", "cmps03", "adns3080", "tic"
    name: str  # what the table shows
    facts: tuple[str, ...]  # docs/devices fact IDs the check holds the part to
    fn: Callable[[Any], None]
    setup: str | None = None  # the physical set-up it needs, in words, or None

    @property
    def key(self) -> str:
        return f"{self.device}/{self.fn.__name__.removeprefix('test_')}"


CHECKS: list[Check] = []


def check(device: str, name: str, *facts: str, setup: str | None = None) -> Callable[[Callable[[Any], None]], Any]:
    """Register a check function (its ``test_`` name lets pytest collect it as well)."""

    def register(fn: Callable[[Any], None]) -> Callable[[Any], None]:
        CHECKS.append(Check(device, name, tuple(facts), fn, setup))
        fn.selftest_check = CHECKS[-1]  # type: ignore[attr-defined]
        return fn

    return register


def ms(t_ns: int) -> str:
    return f"{t_ns / 1e6:.1f} ms"
